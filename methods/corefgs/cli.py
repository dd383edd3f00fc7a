"""`coquad run corefgs ...` and `coquad train corefgs ...` (forwarded here by coquad.cli)."""

from __future__ import annotations

import sys

from coquad.cli import Parser
from coquad.errors import CoquadError


def run_main(argv: list[str]) -> int:
    from methods.corefgs import coarse, mapping, referring, refine
    from methods.corefgs.run import STAGES, RunConfig, main

    p = Parser(prog="coquad run corefgs",
                description="CoRef-GS on a dataset: local Gaussian maps per agent, coarse Sim(3) from cross-agent "
                            "two-view geometry, rendering refinement (L_CAA), then referring (leaf semantics, "
                            "cross-map fusion, view-conditioned relation grounding); writes a submission with "
                            "T_B_to_A and a mask per query for the settings A, B and fused, and the maps "
                            "(maps/<scene>/<agent>.npz|.ply) for reuse.")
    p.add_argument("dataset", help="dataset root (format 1)")
    p.add_argument("--out", required=True, help="submission folder to write (must not hold a submission.json)")
    p.add_argument("--scenes", help="comma-separated scene keys, e.g. sim/S1,sim/S3 (default: all)")
    p.add_argument("--stage", choices=STAGES, default="full", help="coarse: two-view geometry only; full: + refinement")
    p.add_argument("--mapping-conf", choices=sorted(mapping.confs), default=mapping.DEFAULT_CONF)
    p.add_argument("--coarse-conf", choices=sorted(coarse.confs), default=coarse.DEFAULT_CONF)
    p.add_argument("--refine-conf", choices=sorted(refine.confs), default=refine.DEFAULT_CONF)
    p.add_argument("--referring-conf", choices=sorted(referring.confs), default=referring.DEFAULT_CONF)
    p.add_argument("--no-referring", action="store_true", help="registration only (no masks)")
    p.add_argument("--no-fusion", action="store_true",
                   help="ablation: no cross-map instance fusion (every leaf keeps its own identity)")
    p.add_argument("--visual-weights", help="visual head weights (default: the shipped ones)")
    p.add_argument("--gnn-weights", help="relation GNN weights (default: the shipped ones)")
    p.add_argument("--fast", action="store_true",
                   help="the fast mapping, refinement and referring settings (for a quick look)")
    p.add_argument("--no-maps", action="store_true", help="do not save the maps (stage coarse then builds none)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    a = p.parse_args(argv)
    scenes = [s.strip() for s in a.scenes.split(",") if s.strip()] if a.scenes else None
    cfg = RunConfig(stage=a.stage, mapping="fast" if a.fast else a.mapping_conf, coarse=a.coarse_conf,
                    refine="fast" if a.fast else a.refine_conf, save_maps=not a.no_maps,
                    referring=None if a.no_referring else ("fast" if a.fast else a.referring_conf),
                    fusion=not a.no_fusion, visual_weights=a.visual_weights, gnn_weights=a.gnn_weights)
    return main(a.dataset, a.out, scenes, cfg, progress=not a.quiet)


def train_main(argv: list[str]) -> int:
    from pathlib import Path

    from methods.corefgs import relation_train, visual

    weights = Path(visual.__file__).with_name("weights")
    p = Parser(prog="coquad train corefgs",
                description="Reproduce CoRef-GS's learned parts from the train split (T01–T13, never the test "
                            "scenes): the visual head that embeds masked crops into the MiniLM text space, then the "
                            "relation GNN on view graphs labelled by coquad.relations, with node embeddings from "
                            "that head. Registration needs no training.")
    p.add_argument("--data", required=True, help="dataset root holding the train split (coquad generate --split train)")
    p.add_argument("--out", default=str(weights), help=f"folder for visual_head.pt and relation_gnn.pt (default: {weights})")
    p.add_argument("--visual-conf", choices=sorted(visual.confs), default="default")
    p.add_argument("--gnn-conf", choices=sorted(relation_train.confs), default="default")
    p.add_argument("--only", choices=("visual", "gnn"), help="train one part only (gnn uses the visual head in --out)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    a = p.parse_args(argv)
    out = Path(a.out)
    if not (Path(a.data) / "train").is_dir():
        raise CoquadError(f"{a.data}: no train split (make one with: coquad generate --split train --out {a.data})")
    out.mkdir(parents=True, exist_ok=True)
    if a.only in (None, "visual"):
        s = visual.main(a.data, out / "visual_head.pt", a.visual_conf, progress=not a.quiet)
        print(f"wrote {out / 'visual_head.pt'}: {s}")
    if a.only in (None, "gnn"):
        from coquad.io import sha256_file

        head = out / "visual_head.pt"
        emb = visual.load_crop_embedder(head)
        s = relation_train.main(a.data, out / "relation_gnn.pt", a.gnn_conf, embed_fn=emb.embed, progress=not a.quiet,
                                extra_meta={"embedder_weights": head.name, "embedder_weights_sha256": sha256_file(head)})
        print(f"wrote {out / 'relation_gnn.pt'}: {s}")
    return 0


if __name__ == "__main__":
    sys.exit(run_main(sys.argv[1:]))
