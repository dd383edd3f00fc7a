"""`coquad demo`: the whole benchmark on a small built-in scene, end to end, through the stages'
library functions: dataset → check → submissions → evaluate → tables → leaderboard → report.

Without the `sim` extra the dataset is the ray-cast toy scene and the methods are skipped (they
need a rendered scene); without the `method` extra CoRef-GS and the baselines built on it are
skipped. The demo says which, and how to install what is missing.
"""

from __future__ import annotations

import time
from pathlib import Path

from coquad.clikit import is_available
from coquad.errors import CoquadError

#: The file that marks a folder as a demo's own output (written last, so only a finished demo has it).
DEMO_MARKER = "demo.json"
DEMO_FORMAT = "coquad-demo/1"
#: Everything the demo writes at the top of its folder: an earlier demo holding anything else was
#: added to by hand, and is not replaced.
DEMO_ENTRIES = frozenset(
    {
        DEMO_MARKER,
        "data",
        "data_d435i",
        "sensor_contact_sheet.png",
        "submissions",
        "results",
        "queries",
        "sim_S1_contact_sheet.png",
        "leaderboard.html",
        "leaderboard.md",
        "report.html",
        "data_scanned",
        "scanned_source",
        "scanned_R01_contact_sheet.png",
        "scale_out",
        "data_agents3",
        "sim_S1_agents3_contact_sheet.png",
    }
)


def _slug(label: str) -> str:
    return label.replace(" ", "_").replace("(", "").replace(")", "")


def earlier_demo(out: Path) -> str | None:
    """None where the existing folder `out` may be replaced by a demo (it is empty, or a finished
    demo's own output: its demo.json and nothing the demo does not write); else why not."""
    from coquad.io import IOFormatError, read_json

    names = {p.name for p in out.iterdir()}
    if not names:
        return None
    try:
        marker = read_json(out / DEMO_MARKER) if DEMO_MARKER in names else None
    except IOFormatError:
        marker = None
    if not isinstance(marker, dict) or marker.get("format") != DEMO_FORMAT:
        return f"it is not an earlier `coquad demo` output (no {DEMO_MARKER}); choose another --out"
    extra = sorted(names - DEMO_ENTRIES)
    if extra:
        return f"it holds files the demo did not write ({', '.join(extra[:3])}); choose another --out"
    return None


def run_demo(out: str | Path = "demo_out", fast: bool = False) -> dict[str, Path]:
    """Run the demo into `out` and return {submission label: results.json path}.

    The demo is built in a hidden sibling folder and put in place whole when it ends
    (`coquad.io.atomic_directory`), replacing an earlier demo there (`earlier_demo`), never another
    folder; an error or Ctrl-C leaves `out` as it was."""
    from coquad import __version__
    from coquad.io import atomic_directory, atomic_write_json, check_output_folder

    out = Path(out)
    check_output_folder(out, option="--out")  # a file, a file on the way, a read-only folder: before any work
    t0 = time.time()
    with atomic_directory(out, overwrite=True, replaceable=earlier_demo) as tmp:
        results, done, skipped = _run(tmp, out, fast)
        atomic_write_json(tmp / DEMO_MARKER, {"format": DEMO_FORMAT, "coquad_version": __version__, "fast": fast})
    print()
    print(f"demo finished in {time.time() - t0:.1f} s. Written:")
    for d in done:
        print(f"  {d}")
    for s in skipped:
        print(f"  not run: {s}")
    return {label: out / p.relative_to(tmp) for label, p in results.items()}


def _run(tmp: Path, out: Path, fast: bool) -> tuple[dict[str, Path], list[str], list[str]]:
    """The demo's stages, writing under `tmp`; what they print names `out`, where it will be."""
    from coquad.dataset import Dataset, check_dataset
    from coquad.evaluate import format_results_table
    from coquad.sanity import reference_submission
    from coquad.toyscene import ToyConfig, make_toy_dataset

    def shown(x) -> str:
        # the stages name the hidden folder they write in; say where the file will be
        return str(x).replace(str(tmp), str(out))

    def say(x="") -> None:
        print(shown(x))

    done: list[str] = []
    skipped: list[str] = []
    rgb_subs: dict[str, Path] = {}
    on_sim = is_available("mujoco")
    with_method = on_sim and is_available("torch")

    data = tmp / "data"
    if on_sim:
        from coquad.show import show
        from sim_scenes.generate import GenerateConfig
        from sim_scenes.generate import main as generate
        from sim_scenes.sheet import contact_sheet

        say("[1/8] dataset: one small MuJoCo scene (sim/S1: two quadrupeds walking a living room)")
        gcfg = GenerateConfig(
            frames=24 if fast else 60,
            query_views=6 if fast else 10,
            width=320,
            height=240,
            motion="kinematic" if fast else "physics",
        )
        for line in generate("sim", str(data), ["S1"], gcfg, progress=True).summary_lines():
            say(line)
        contact_sheet(data, "sim/S1", tmp / "sim_S1_contact_sheet.png")
        done.append(f"contact sheet {tmp / 'sim_S1_contact_sheet.png'}")
        done.append(f"query gallery {show(data, 'sim/S1', tmp / 'queries')}")
    else:
        say('[1/8] dataset: toy scene (analytic ray casting; for MuJoCo scenes: pip install "coquad[sim]")')
        make_toy_dataset(
            data, ("T0",) if fast else ("T0", "T1"), config=ToyConfig(frames=4 if fast else 8, query_views=3)
        )
        skipped.append(
            'MuJoCo scene, CoRef-GS and the baselines (they need a rendered scene): pip install "coquad[sim]"'
        )
    done.append(f"dataset      {data}")

    say("[2/8] check: manifest and format")
    rep = check_dataset(data)
    say("      " + rep.summary().replace("\n", "\n      "))
    if not rep.ok:
        raise CoquadError("the demo dataset failed its own check")

    say("[3/8] submissions: evaluator reference submissions (oracle, perturbed, empty)")
    subs = {
        kind: reference_submission(data, tmp / "submissions" / kind, kind) for kind in ("oracle", "perturbed", "empty")
    }
    if with_method:
        say(
            "      CoRef-GS: local Gaussian maps of A and B, coarse Sim(3), rendering refinement, referring "
            "(leaf semantics, instance fusion, relation graph) for the settings A, B and fused; "
            "baselines: identity; point-to-plane ICP from CoRef-GS's estimate; semantic-only referring "
            "(CoRef-GS's maps and candidates, no relation reasoning)"
        )
        subs.update(_run_methods(data, tmp / "submissions", fast, say))
        say(
            "      rgb track (images only): local SfM per robot (pycolmap; the identity row), then "
            "CoRef-GS on the SfM poses and points with the scale estimated"
        )
        rgb_subs = _run_rgb_track(data, tmp / "submissions", fast, say)
        subs.update(rgb_subs)
    elif on_sim:
        skipped.append('CoRef-GS and the baselines: pip install "coquad[method]"')
    done.append(f"submissions  {tmp / 'submissions'}")

    say("[4/8] evaluate")
    results, table = {}, {}
    for label, sub in subs.items():
        table[label], results[label] = _score(data, sub, tmp / "results" / label, out / "data")
    done.append(f"results      {tmp / 'results'}/<submission>/results.json, per_query.csv")

    say()
    for res in table.values():
        say(format_results_table(res))
        say()
    say(comparison(table))

    paths = [str(p) for p in results.values()]
    if on_sim:
        paths += _sensor_condition(tmp, data, gcfg, subs, with_method, fast, say, done, out)
        paths += _scanned_scene(tmp, gcfg, with_method, fast, say, done, out)
        paths += _three_robots(tmp, gcfg, with_method, fast, say, done, out)
        _scale_out(tmp, data, gcfg, subs, say, done, skipped)
    else:
        skipped.append('the D435i sensor condition (it renders the scene again): pip install "coquad[sim]"')
        skipped.append('the scanned scene (Replica layout, rendered with pyrender): pip install "coquad[sim]"')
        skipped.append('the scene with three robots: pip install "coquad[sim]"')
        skipped.append('the scene and the evaluations again as Ray tasks: pip install "coquad[sim,ray]"')

    from leaderboard import write as write_leaderboard

    write_leaderboard(paths, True, "html", str(tmp / "leaderboard.html"))
    write_leaderboard(paths, False, "md", str(tmp / "leaderboard.md"))
    say()
    say((tmp / "leaderboard.md").read_text())
    done.append(
        f"leaderboard  {tmp / 'leaderboard.html'} (with the paper's published numbers), {tmp / 'leaderboard.md'}"
    )

    from pipelines.report import write_report

    key = Dataset(data).scene_keys[0]
    # the report draws trajectories in A's local frame: the rgb track's frames are the methods' own
    rgbd_subs = {k: v for k, v in subs.items() if k not in rgb_subs}
    report = write_report(tmp / "report.html", data, key, rgbd_subs, results, tmp / "leaderboard.html")
    done.insert(0, f"REPORT       {report}  (open in a browser)")
    return results, [shown(d) for d in done], skipped


def _score(data: Path, sub: Path, res: Path, shown_root: Path) -> tuple[dict, Path]:
    """`coquad evaluate` of one submission into `res`: the results and the results.json path.
    results.json records the dataset "as given": the folder it will be in (`shown_root`), not
    the hidden one the demo builds in."""
    from coquad.evaluate import evaluate
    from coquad.io import atomic_write_json, read_json

    table = evaluate(data, sub, res)
    rec = read_json(res / "results.json")
    rec["dataset"]["root"] = str(shown_root)
    atomic_write_json(res / "results.json", rec)
    return table, res / "results.json"


def _run_methods(data: Path, root: Path, fast: bool, say) -> dict[str, Path]:
    """CoRef-GS on `data`, then the baselines that start from it; {label: submission folder}."""
    from baselines import run_baseline
    from methods.corefgs.run import RunConfig
    from methods.corefgs.run import main as corefgs

    sub = root / "CoRef-GS"
    # default maps even with --fast: the refinement needs dense maps (sparse ones bias L_CAA)
    run = corefgs(
        str(data),
        str(sub),
        None,
        RunConfig(stage="full", mapping="default", refine="fast", referring="fast" if fast else "default"),
        progress=True,
    )
    say("      " + run.summary())
    subs = {"CoRef-GS": sub}
    for label, name, kw in (
        ("identity", "identity", {}),
        ("icp (CoRef-GS init)", "icp", {"init": str(sub)}),
        ("semantic-only", "semantic-only", {"init": str(sub), "conf": "fast" if fast else None}),
    ):
        subs[label] = run_baseline(name, str(data), str(root / _slug(label)), **kw).path
    return subs


def _run_rgb_track(data: Path, root: Path, fast: bool, say) -> dict[str, Path]:
    """The rgb track on `data`: `coquad run sfm` (scored as the identity) and CoRef-GS from it."""
    from methods.corefgs.run import RunConfig
    from methods.corefgs.run import main as corefgs
    from methods.sfm.run import main as sfm

    sub_sfm = root / "SfM_rgb"
    run = sfm(str(data), str(sub_sfm), conf="fast" if fast else "default", progress=True)
    say("      " + run.summary())
    sub = root / "CoRef-GS_rgb"
    cfg = RunConfig(
        stage="full", mapping="default", refine="rgb-fast", referring="fast" if fast else "default", track="rgb",
        sfm=str(sub_sfm),
    )  # fmt: skip
    say("      " + corefgs(str(data), str(sub), None, cfg, progress=True).summary())
    return {"SfM identity (rgb)": sub_sfm, "CoRef-GS (rgb)": sub}


def _sensor_condition(tmp, data, gcfg, subs, with_method, fast, say, done, out) -> list[str]:
    """The same scene under the D435i camera model (docs/GENERATION.md, "Sensor models"): the
    methods run again on it and are scored; the leaderboard's robustness table sets both side by side."""
    from dataclasses import replace

    from coquad.sanity import reference_submission
    from sim_scenes.generate import main as generate
    from sim_scenes.sheet import sensor_sheet

    say(
        "[5/8] sensor: the same scene through a RealSense D435i model (stereo depth noise and holes, "
        "registration, motion blur, noise, auto exposure), the methods again"
    )
    data2 = tmp / "data_d435i"
    generate("sim", str(data2), ["S1"], replace(gcfg, sensor="d435i"), progress=True)
    sensor_sheet(data, data2, "sim/S1", tmp / "sensor_contact_sheet.png")
    done.append(f"sensor sheet {tmp / 'sensor_contact_sheet.png'} (ideal vs d435i frames)")
    done.append(f"dataset      {data2} (sensor d435i)")
    subs2 = {
        kind: reference_submission(data2, tmp / "submissions" / "d435i" / kind, kind)
        for kind in ("oracle", "perturbed", "empty")
    }
    if with_method:
        subs2.update(_run_methods(data2, tmp / "submissions" / "d435i", fast, say))
    paths = []
    for label, sub in subs2.items():
        paths.append(str(_score(data2, sub, tmp / "results" / "d435i" / label, out / "data_d435i")[1]))
    return paths


def _scanned_scene(tmp, gcfg, with_method, fast, say, done, out) -> list[str]:
    """A scanned scene (docs/GENERATION.md, "Scanned scenes"): a room written in Replica's exact
    file layout (no dataset download: `sim_scenes.scanned.export`), loaded with trimesh, rendered
    with pyrender, generated, checked and scored like the procedural scene; the methods run on it
    unchanged."""
    from coquad.dataset import check_dataset
    from coquad.sanity import reference_submission
    from sim_scenes.generate import main as generate
    from sim_scenes.scanned.export import export_procedural
    from sim_scenes.sheet import contact_sheet
    from sim_scenes.splits import scanned_scene

    say(
        "[6/8] scanned: a room in Replica's file layout (mesh.ply, habitat/mesh_semantic.ply, "
        "info_semantic.json) loaded with trimesh and rendered with pyrender, the methods again"
    )
    src = export_procedural(tmp / "scanned_source" / "room_0", "replica", room_type="office", seed=3)
    data3 = tmp / "data_scanned"
    r = generate("scanned", str(data3), None, gcfg, progress=True, defs=[scanned_scene("R01", str(src), "replica")])
    for line in r.summary_lines():
        say(line)
    if not check_dataset(data3).ok:
        raise CoquadError("the demo's scanned dataset failed its own check")
    contact_sheet(data3, "scanned/R01", tmp / "scanned_R01_contact_sheet.png")
    done.append(f"dataset      {data3} (a scanned scene, Replica layout: {src})")
    done.append(f"contact sheet {tmp / 'scanned_R01_contact_sheet.png'}")
    subs3 = {kind: reference_submission(data3, tmp / "submissions" / "scanned" / kind, kind) for kind in ("oracle",)}
    if with_method:
        subs3.update(_run_methods(data3, tmp / "submissions" / "scanned", fast, say))
    paths = []
    for label, sub in subs3.items():
        table, path = _score(data3, sub, tmp / "results" / "scanned" / label, out / "data_scanned")
        paths.append(str(path))
        if label != "oracle":
            reg = table["scenes"]["scanned/R01"]["registration"]
            fused = table["scenes"]["scanned/R01"]["referring"]["fused"]["amodal"]["mIoU"]
            say(f"      {label}: rotation {reg['rot_deg']:.3f}°, fused mIoU {100 * fused:.1f}")
    return paths


def _three_robots(tmp, gcfg, with_method, fast, say, done, out) -> list[str]:
    """The scene with three robots (docs/GENERATION.md, "More than two robots"; docs/METHOD.md §6):
    generated, checked and drawn; CoRef-GS registers every pair it finds overlapping and
    synchronises them, and answers in each robot's map and the fused map of all three; ICP and
    the semantic-only baseline start from it; everything is scored per agent."""
    from dataclasses import replace

    from baselines import run_baseline
    from coquad.dataset import check_dataset
    from coquad.sanity import reference_submission
    from methods.corefgs.run import RunConfig
    from methods.corefgs.run import main as corefgs
    from sim_scenes.generate import main as generate
    from sim_scenes.sheet import contact_sheet

    say(
        "[7/8] three robots: sim/S1 walked by robots A, B and C (overlapping regions, the view-angle "
        "rule per overlapping pair), CoRef-GS on every pair, synchronised, all three maps fused"
    )
    data3 = tmp / "data_agents3"
    # at least 40 frames a robot: a third of the floor each leaves fewer shared views per pair
    cfg3 = replace(gcfg, agents=3, frames=max(gcfg.frames, 40))
    for line in generate("sim", str(data3), ["S1"], cfg3, progress=True).summary_lines():
        say(line)
    if not check_dataset(data3).ok:
        raise CoquadError("the demo's three-robot dataset failed its own check")
    sheet = tmp / "sim_S1_agents3_contact_sheet.png"
    contact_sheet(data3, "sim/S1", sheet)
    done.append(f"dataset      {data3} (three robots)")
    done.append(f"contact sheet {sheet}")
    root = tmp / "submissions" / "agents3"
    subs = {"oracle": reference_submission(data3, root / "oracle", "oracle")}
    if with_method:
        sub = root / "CoRef-GS"
        cfg = RunConfig(stage="full", mapping="default", refine="fast", referring="fast" if fast else "default")
        say("      " + corefgs(str(data3), str(sub), None, cfg, progress=True).summary())
        subs["CoRef-GS"] = sub
        for label, name, kw in (
            ("icp (CoRef-GS init)", "icp", {"init": str(sub)}),
            ("semantic-only", "semantic-only", {"init": str(sub), "conf": "fast" if fast else None}),
        ):
            subs[label] = run_baseline(name, str(data3), str(root / _slug(label)), **kw).path
    paths = []
    for label, sub in subs.items():
        table, path = _score(data3, sub, tmp / "results" / "agents3" / label, out / "data_agents3")
        paths.append(str(path))
        if label != "oracle":
            sc = table["scenes"]["sim/S1"]
            per = sc["registration"].get("per_agent", {})
            rot = ", ".join(f"{x} {per[x]['rot_deg']:.2f}°" for x in sorted(per) if per[x].get("rot_deg") is not None)
            if label.startswith("icp"):  # registration only
                say(f"      {label}: rotation {rot}")
                continue
            miou = {s: 100 * v["amodal"]["mIoU"] for s, v in sc["referring"].items()}
            say(
                f"      {label}: rotation {rot}; mIoU "
                + ", ".join(f"{s} {miou[s]:.1f}" for s in ("A", "B", "C", "fused") if s in miou)
            )
    return paths


def _digest(root: Path) -> dict[str, str]:
    import hashlib

    return {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def _scale_out(tmp, data, gcfg, subs, say, done, skipped) -> None:
    """The scene generated again and every submission evaluated again as Ray tasks
    (docs/SCALING.md): on a local Ray instance the demo starts (or the cluster of RAY_ADDRESS),
    with the same bytes as the local runs."""
    import shutil

    if not is_available("ray"):
        skipped.append('the scene and the evaluations again as Ray tasks: pip install "coquad[ray]"')
        return
    from coquad.evaluate import evaluate_submissions, evaluation_time
    from coquad.executor import RayExecutor
    from sim_scenes.generate import main as generate

    say(
        "[8/8] scale out: sim/S1 generated again and the submissions evaluated again as Ray tasks "
        "(a local Ray instance, or the cluster of RAY_ADDRESS; docs/SCALING.md)"
    )
    root = tmp / "scale_out"
    stamp = evaluation_time()  # one time for both evaluations, so that their files can be compared
    paths = [str(p) for p in subs.values()]
    t0 = time.time()
    with RayExecutor() as ex:
        generate("sim", str(root / "data"), ["S1"], gcfg, progress=False, executor=ex)
        t_gen = time.time() - t0
        on_ray = evaluate_submissions(data, paths, root / "results_ray", ex, evaluated_at=stamp)
    t_ray = time.time() - t0
    here = evaluate_submissions(data, paths, root / "results_local", evaluated_at=stamp)
    failed = [f"{o.key}: {o.error}" for o in (*on_ray, *here) if not o.ok]
    if failed:
        raise CoquadError("the demo's evaluations as Ray tasks failed: " + "; ".join(failed))
    same_data = _digest(root / "data") == _digest(data)
    same_results = _digest(root / "results_ray") == _digest(root / "results_local")
    n_files = len(_digest(data))
    shutil.rmtree(root / "data")  # a copy of data/, kept only to be compared
    shutil.rmtree(root / "results_local")
    say(
        f"      generated as a Ray task in {t_gen:.0f} s: {n_files} files, "
        + ("byte-identical to data/" if same_data else "DIFFERENT from data/")
    )
    say(
        f"      {len(subs)} submissions evaluated as Ray tasks ({t_ray - t_gen:.0f} s): results "
        + ("byte-identical to the local evaluation" if same_results else "DIFFERENT from the local evaluation")
    )
    if not (same_data and same_results):
        raise CoquadError("the demo's Ray run did not reproduce the local one")
    done.append(f"scale out    {root / 'results_ray'} (the evaluations as Ray tasks, identical to the local ones)")


def comparison(results: dict[str, dict]) -> str:
    """One line per submission: split means of registration and fused referring (all queries,
    then those in seen and in unseen phrasing, docs/GENERATION.md "Query language")."""
    lines = [
        f"{'submission':<22} {'Rot°':>7} {'T-dir°':>7} {'ATE m':>7} {'fused mIoU':>11} {'fused mAcc':>11} "
        f"{'A mIoU':>7} {'B mIoU':>7} {'seen phr.':>10} {'unseen phr.':>12}"
    ]

    def p(x):
        return "—" if x is None else f"{100 * x:.1f}"

    def g(x):
        return "—" if x is None else f"{x:.3f}"

    for name, res in results.items():
        if res.get("method", {}).get("track", "rgbd-posed") != "rgbd-posed" and "rgb" not in name:
            name = f"{name} [{res['method']['track']}]"
        for split, sp in res["splits"].items():
            r = sp["registration"]
            f = sp["referring"].get("fused", {}).get("amodal", {})
            a = sp["referring"].get("A", {}).get("amodal", {})
            b = sp["referring"].get("B", {}).get("amodal", {})
            ph = f.get("breakdown", {}).get("phrasing", {})
            lines.append(
                f"{name + ' (' + split + ')':<22} {g(r['rot_deg']['mean']):>7} {g(r['tdir_deg']['mean']):>7} "
                f"{g(r['ate_rmse']['mean']):>7} {p(f.get('mIoU')):>11} {p(f.get('mAcc')):>11} "
                f"{p(a.get('mIoU')):>7} {p(b.get('mIoU')):>7} {p(ph.get('seen', {}).get('mIoU')):>10} "
                f"{p(ph.get('unseen', {}).get('mIoU')):>12}"
            )
    return "\n".join(lines)
