"""CoRef-GS relation GNN on the train split: train with a conf while holding out scene(s), then
top-1 grounding accuracy on the held-out views (per relation, view-dependent / -independent,
overall, macro) beside chance, and the time.

    python bench/relation_gnn.py --data data [--conf default] [--val-scenes T12,T13 | --val-scenes 2]
                                 [--embedder visual|colour] [--set epochs=80 --set frame_step=5] [--out FILE.json]

Labels come from coquad.relations (methods/corefgs/relation_train.py); no weights are written
unless --save is given. Needs finished train scenes (`coquad generate --split train`).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coquad.confs import resolve_conf  # noqa: E402
from coquad.errors import CoquadError  # noqa: E402
from coquad.io import atomic_write_json  # noqa: E402


def _value(s: str):
    try:
        return json.loads(s)
    except json.JSONDecodeError:
        return s


def main() -> int:
    from methods.corefgs import relation_train as rt

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", default="data", help="dataset root with train/ and annotations/train/")
    p.add_argument("--conf", choices=sorted(rt.confs), default=rt.DEFAULT_CONF)
    p.add_argument("--val-scenes", help="held-out scenes: comma-separated names, or a number n (the last n finished)")
    p.add_argument(
        "--embedder",
        choices=("visual", "colour"),
        default="colour",
        help="node embeddings: methods.corefgs.visual's CropEmbedder, or the weight-free colour stand-in",
    )
    p.add_argument("--scenes", help="comma-separated train scenes to use (default: every finished one)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a conf entry")
    p.add_argument("--save", help="also write the weights here (default: none)")
    p.add_argument("--out", help="also write the summary as JSON")
    p.add_argument("--quiet", action="store_true")
    a = p.parse_args()
    conf = resolve_conf(rt.confs, a.conf)
    conf["refit_all"] = False  # the bench measures the held-out model
    for kv in a.set:
        k, _, v = kv.partition("=")
        conf[k] = _value(v)
    if a.val_scenes:
        conf["val_scenes"] = int(a.val_scenes) if a.val_scenes.isdigit() else a.val_scenes.split(",")
    try:
        if a.embedder == "visual":
            from methods.corefgs.visual import load_crop_embedder

            emb = load_crop_embedder().embed
        else:
            emb = rt.colour_embed_fn
        scenes = a.scenes.split(",") if a.scenes else None
        t0 = time.time()
        s = rt.main(a.data, a.save, conf, emb, progress=not a.quiet, scenes=scenes)
        wall = time.time() - t0
    except CoquadError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"embedder {s['embedder']} (D = {s['embed_dim']}), text encoder {s['text_encoder']}")
    print(
        f"train scenes {','.join(s['train_scenes'])}: {s['num_samples']['train']} views, "
        f"{s['num_edges']['train']} edges; held out {','.join(s['val_scenes'])}: {s['num_samples']['val']} views"
    )
    print(f"conf {json.dumps(dict(s['conf'].items()))}")
    print(f"loss {s['loss'][0]:.3f} → {s['loss'][-1]:.3f} over {len(s['loss'])} epochs")
    tm = s["train_metrics"]["overall"]
    print(f"train views: top1 {100 * tm['top1']:.1f}% (chance {100 * tm['chance']:.1f}%)")
    if s["val_metrics"]:
        print("held-out views:")
        print(rt.format_grounding(s["val_metrics"]))
    print(f"time: collect {s['seconds']['collect']:.0f} s, total {s['seconds']['total']:.0f} s (wall {wall:.0f} s)")
    if a.out:
        atomic_write_json(a.out, rt._json_safe(s))
    return 0


if __name__ == "__main__":
    sys.exit(main())
