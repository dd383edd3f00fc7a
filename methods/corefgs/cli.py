"""`coquad run corefgs` and `coquad train corefgs` (each a `coquad.clikit.Command`).

Light at import: the stage modules (torch) are imported inside the functions, so the command table
and `--help` stay fast.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from coquad.clikit import Command, UsageError, add_quiet_argument, add_scenes_argument
from coquad.executor import GIB, add_executor_arguments

#: Where `coquad train corefgs` writes by default: the shipped weights.
WEIGHTS_DIR = Path(__file__).with_name("weights")

# --------------------------------------------------------------------------- run corefgs


def _run_arguments(p: argparse.ArgumentParser) -> None:
    from methods.corefgs import coarse, mapping, referring, refine
    from methods.corefgs.run import STAGES, TASK_CPUS, TASK_MEMORY_BYTES, TRACKS

    p.add_argument("dataset", help="dataset root (format 1)")
    p.add_argument(
        "--out", required=True, help="submission folder to write (new or empty; put in place whole when the run ends)"
    )
    add_scenes_argument(p)
    p.add_argument("--stage", choices=STAGES, default="full", help="coarse: two-view geometry only; full: + refinement")
    p.add_argument("--mapping-conf", choices=sorted(mapping.confs), default=mapping.DEFAULT_CONF)
    p.add_argument("--coarse-conf", choices=sorted(coarse.confs), default=coarse.DEFAULT_CONF)
    p.add_argument(
        "--refine-conf",
        choices=sorted(refine.confs),
        help=f"L_CAA settings (default: {refine.DEFAULT_CONF}; with --track rgb: rgb, docs/METHOD.md §5.2)",
    )
    p.add_argument("--referring-conf", choices=sorted(referring.confs), default=referring.DEFAULT_CONF)
    p.add_argument("--no-referring", action="store_true", help="registration only (no masks)")
    p.add_argument(
        "--no-fusion",
        action="store_true",
        help="ablation: no cross-map instance fusion (every leaf keeps its own identity)",
    )
    p.add_argument("--visual-weights", help="visual head weights (default: the shipped ones)")
    p.add_argument("--gnn-weights", help="relation GNN weights (default: the shipped ones)")
    p.add_argument(
        "--fast", action="store_true", help="the fast mapping, refinement and referring settings (for a quick look)"
    )
    p.add_argument("--no-maps", action="store_true", help="do not save the maps (stage coarse then builds none)")
    p.add_argument(
        "--track",
        choices=TRACKS,
        default="rgbd-posed",
        help="rgbd-posed: the dataset's depth and poses; rgb: images only, poses and sparse points "
        "from SfM, scale estimated (docs/METHOD.md §5.2)",
    )
    p.add_argument(
        "--sfm",
        metavar="SUB",
        help="rgb track: start from this `coquad run sfm` output instead of running SfM per scene",
    )
    p.add_argument(
        "--no-point-align",
        action="store_true",
        help="rgb track, stage full: skip the Sim(3) from matches lifted into the SfM points "
        "(docs/METHOD.md §5.2 step 4); L_CAA then starts from the coarse transform",
    )
    add_executor_arguments(p, TASK_CPUS, f"{TASK_MEMORY_BYTES / GIB:g} GiB")
    add_quiet_argument(p)


def _fresh(out: Path) -> str | None:
    """Why the folder `out` may not be replaced by a run's output (None: it is empty)."""
    if (out / "submission.json").exists():
        return "it holds a submission.json; choose a new folder"
    return "it is not empty; choose a new or empty folder" if any(out.iterdir()) else None


def _run(a: argparse.Namespace) -> int:
    import dataclasses

    from coquad.executor import executor_from_args, task_resources
    from coquad.io import atomic_directory, check_output_folder
    from methods.corefgs.run import TASK_CPUS, TASK_MEMORY_BYTES, RunConfig, main

    out = Path(a.out)
    # before any work: --out must not be, hold or lie inside an input (the dataset, the weights)
    check_output_folder(out, (a.dataset, a.visual_weights, a.gnn_weights, WEIGHTS_DIR, a.sfm), option="--out")
    if a.sfm is not None and a.track != "rgb":
        raise UsageError("--sfm is for the rgb track: add --track rgb")
    if a.no_point_align and a.track != "rgb":
        raise UsageError("--no-point-align is for the rgb track: add --track rgb")
    if a.track == "rgb" and (a.sfm is None or (a.stage == "full" and not a.no_point_align)):
        from coquad.clikit import require

        require("pycolmap")  # SfM or its LO-RANSAC runs here: one line naming the extra if missing
    why = _fresh(out) if out.is_dir() else None
    if why:
        raise UsageError(f"--out {out}: {why}")
    refine_conf = a.refine_conf  # given: it wins over --fast; None: the track's own (RunConfig)
    if refine_conf is None and a.fast:
        refine_conf = "rgb-fast" if a.track == "rgb" else "fast"
    cfg = RunConfig(
        stage=a.stage,
        mapping="fast" if a.fast else a.mapping_conf,
        coarse=a.coarse_conf,
        refine=refine_conf,
        save_maps=not a.no_maps,
        referring=None if a.no_referring else ("fast" if a.fast else a.referring_conf),
        fusion=not a.no_fusion,
        visual_weights=a.visual_weights,
        gnn_weights=a.gnn_weights,
        track=a.track,
        sfm=a.sfm,
        point_align=None if a.no_point_align else "default",
    )
    cpus, memory = task_resources(a, TASK_CPUS, TASK_MEMORY_BYTES)
    # built in a hidden sibling folder and put in place whole when the run ends, so an error, a
    # failed scene or Ctrl-C leaves no half-written maps (the files record no path of their folder)
    with executor_from_args(a) as ex, atomic_directory(out, overwrite=True, replaceable=_fresh) as tmp:
        res = main(a.dataset, str(tmp), a.scenes, cfg, not a.quiet, ex, cpus, memory)
    print(dataclasses.replace(res, path=out).summary())
    return 0


run = Command(
    "CoRef-GS on a dataset: registration and referring into a submission",
    _run_arguments,
    _run,
    description="CoRef-GS on a dataset: local Gaussian maps per agent, coarse Sim(3) from cross-agent "
    "two-view geometry, rendering refinement (L_CAA), then referring (leaf semantics, "
    "cross-map fusion, view-conditioned relation grounding); writes a submission with "
    "T_B_to_A and a mask per query for the settings A, B and fused, and the maps "
    "(maps/<scene>/<agent>.npz|.ply) for reuse.",
    needs=("torch",),
)

# --------------------------------------------------------------------------- train corefgs


def _train_arguments(p: argparse.ArgumentParser) -> None:
    from methods.corefgs import relation_train, visual_train

    p.add_argument("--data", required=True, help="dataset root holding the train split (coquad generate --split train)")
    p.add_argument(
        "--out",
        default=str(WEIGHTS_DIR),
        help=f"folder for visual_head.pt and relation_gnn.pt (default: {WEIGHTS_DIR})",
    )
    p.add_argument("--visual-conf", choices=sorted(visual_train.confs), default="default")
    p.add_argument("--gnn-conf", choices=sorted(relation_train.confs), default="default")
    p.add_argument("--only", choices=("visual", "gnn"), help="train one part only (gnn uses the visual head in --out)")
    add_quiet_argument(p)


def _train(a: argparse.Namespace) -> int:
    from coquad.io import check_output_file, check_output_folder, sha256_file
    from methods.corefgs import relation_train, visual, visual_train

    out = Path(a.out)
    # before any work: the weights' folder and files must be writable and apart from the dataset
    check_output_folder(out, (a.data,), option="--out")
    for name, part in (("visual_head.pt", "visual"), ("relation_gnn.pt", "gnn")):
        if a.only in (None, part):
            check_output_file(out / name, (a.data,), option="--out")
    if not (Path(a.data) / "train").is_dir():
        raise UsageError(f"{a.data}: no train split (make one with: coquad generate --split train --out {a.data})")
    # no mkdir here: each weights file is written atomically, its folder made then (nothing on error)
    if a.only in (None, "visual"):
        s = visual_train.main(a.data, out / "visual_head.pt", a.visual_conf, progress=not a.quiet)
        print(f"wrote {out / 'visual_head.pt'}: {s}")
    if a.only in (None, "gnn"):
        head = out / "visual_head.pt"
        emb = visual.load_crop_embedder(head)
        # the GNN's node inputs are this head's embeddings: record which head (referring.load_models checks)
        extra = {"embedder_weights": head.name, "embedder_weights_sha256": sha256_file(head)}
        s = relation_train.main(
            a.data, out / "relation_gnn.pt", a.gnn_conf, embed_fn=emb.embed, progress=not a.quiet, extra_meta=extra
        )
        print(f"wrote {out / 'relation_gnn.pt'}: {s}")
    return 0


train = Command(
    "train CoRef-GS's visual head and relation GNN on the train split",
    _train_arguments,
    _train,
    description="Reproduce CoRef-GS's learned parts from the train split (T01–T13, never the test "
    "scenes): the visual head that embeds masked crops into the MiniLM text space, then the "
    "relation GNN on view graphs labelled by coquad.relations, with node embeddings from "
    "that head. Registration needs no training.",
    needs=("torch",),
)
