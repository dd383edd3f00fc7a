"""`coquad adapt METHOD NATIVE_OUTPUT --data DATASET --out SUB`: other methods' own output files
turned into a coquad submission (docs/BASELINES.md says how to produce each input)."""

from __future__ import annotations

import argparse
from pathlib import Path

from coquad import __version__

from baselines.adapters.masks import MASK_METHODS, match_masks, read_view_order
from baselines.adapters.registration import AdapterError, load_photoreg, load_reggs

REGISTRATION_METHODS = {"reggs": "RegGS", "photoreg": "PhotoReg"}


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, help="dataset root (public part read)")
    p.add_argument("--out", required=True, help="submission folder to write")
    p.add_argument("--scene", help="split/scene the output belongs to (default: the dataset's only scene)")
    p.add_argument("--merge", action="store_true",
                   help="add to an existing submission in --out (e.g. RegGS's transform + LangSplat's masks)")


def build_adapt_parser(parser_class=argparse.ArgumentParser) -> argparse.ArgumentParser:
    p = parser_class(prog="coquad adapt",
                     description="Turn a published method's native output into a coquad submission "
                                 "(one scene per call; --merge to collect scenes and parts).")
    sub = p.add_subparsers(dest="method", metavar="METHOD", parser_class=parser_class)
    r = sub.add_parser("reggs", help="RegGS: estimated_c2w.ckpt of a joint run over both agents' frames")
    r.add_argument("native", metavar="NATIVE_OUTPUT", help="RegGS output folder (holding estimated_c2w.ckpt) or the file")
    r.add_argument("--frames", help="frame list, one 'AGENT FRAME' line per row of estimated_c2w.ckpt "
                                    "(default: NATIVE_OUTPUT/coquad_frames.txt)")
    _common(r)
    ph = sub.add_parser("photoreg", help="PhotoReg: gnew.pth and the two source checkpoints")
    ph.add_argument("native", metavar="NATIVE_OUTPUT", help="gnew.pth (or the folder holding it)")
    ph.add_argument("--source1", required=True, help="the checkpoint given as --start_checkpoint (chkpnt*.pth)")
    ph.add_argument("--source2", required=True, help="the checkpoint given as --start_checkpoint2")
    ph.add_argument("--agent1", default="A", help="agent whose map --source1 is (default: A)")
    ph.add_argument("--agent2", default="B", help="agent whose map --source2 is (default: B)")
    _common(ph)
    for key, mm in MASK_METHODS.items():
        m = sub.add_parser(key, help=f"{mm.name}: rendered masks ({mm.produced_by})")
        m.add_argument("native", metavar="NATIVE_OUTPUT", help=f"{mm.name}'s mask folder")
        m.add_argument("--setting", default="fused",
                       help="map the masks were rendered from: fused (default) or an agent letter")
        m.add_argument("--view-order", help="the method's query-view order, one 'AGENT VIEW' per line "
                                            "(default: A's views, then B's)")
        _common(m)
    return p


def _scene(ds, key: str | None):
    if key is None:
        if len(ds.scene_keys) != 1:
            raise AdapterError(f"--scene is needed: {ds.root} has {len(ds.scene_keys)} scenes "
                               f"({', '.join(ds.scene_keys[:6])}{' …' if len(ds.scene_keys) > 6 else ''})")
        key = ds.scene_keys[0]
    if key not in ds.scene_keys:
        hits = [k for k in ds.scene_keys if "/" not in key and k.split("/")[1] == key]
        if len(hits) != 1:
            raise AdapterError(f"--scene: no scene {key!r} in {ds.root} (scenes: {', '.join(ds.scene_keys)})")
        key = hits[0]
    return ds.scene(key)


def run_adapter(args: argparse.Namespace) -> int:
    from baselines import output
    from coquad.dataset import Dataset

    output.check_writable(args.out, args.merge)
    ds = Dataset(args.data)
    scene = _scene(ds, args.scene)
    if args.method in REGISTRATION_METHODS:
        if args.method == "reggs":
            T, info = load_reggs(Path(args.native), Path(args.frames) if args.frames else None, scene)
        else:
            T, info = load_photoreg(Path(args.native), Path(args.source1), Path(args.source2), scene,
                                    args.agent1, args.agent2)
        body = {"registration": {f"T_{a}_to_A": S.to_json() for a, S in T.items()}}
        name = REGISTRATION_METHODS[args.method]
        inputs = [f"{name} native output ({Path(args.native).name})"]
        lines = [f"{name} → {scene.key}: " + ", ".join(
            f"T_{a}_to_A scale {S.scale:.4g}, |t| {float((S.t ** 2).sum() ** 0.5):.4g}" for a, S in T.items())]
    else:
        settings = ["fused"] + scene.agents
        if args.setting not in settings:
            raise AdapterError(f"--setting must be one of {', '.join(settings)}, got {args.setting!r}")
        vidx = read_view_order(Path(args.view_order), scene) if args.view_order else None
        preds, rep = match_masks(args.method, Path(args.native), scene, args.setting, vidx)
        body = {"referring": {args.setting: preds}}
        name = MASK_METHODS[args.method].name
        inputs = [f"{name} rendered masks ({args.setting})"]
        lines = rep.lines()
    method = {"name": name, "version": f"coquad-adapt {__version__}", "url": "", "track": "rgbd-posed",
              "inputs": inputs}
    output.write(args.out, method, {scene.key: body}, merge=args.merge)
    for ln in lines:
        print(ln)
    print(f"wrote {args.out}/submission.json")
    return 0
