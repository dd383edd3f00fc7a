"""CoRef-GS visual head (methods/corefgs/visual.py, visual_train.py): train on the finished train scenes with one
scene held out, and print its phrase / category / colour top-1 accuracy on the held-out scene
(nearest MiniLM anchor among every category × colour of the train ∪ held-out labels), the
training accuracy, and the collection and training times.

    python bench/visual_head.py --data data [--val T13] [--conf default|fast] [--scenes T01,...] [--out FILE.json]
    python bench/visual_head.py --data data --weights methods/corefgs/weights/visual_head.pt [--eval-split sim]

The held-out scene defaults to the last finished one. Nothing is written unless --out is given
(the shipped weights come from `methods.corefgs.visual_train.main`, trained on all scenes).
"""

from __future__ import annotations

import argparse
import collections
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import methods.corefgs  # noqa: E402,F401  (sets OMP_WAIT_POLICY before torch loads)


def _annotated_scenes(root: str, split: str) -> list[str]:
    """Names of the finished scenes of `split` with annotations (the core's finished-scene rule)."""
    from coquad.dataset import finished_scene_keys, has_annotations

    return [k.split("/", 1)[1] for k in finished_scene_keys(root, split) if has_annotations(root, k)]


def main() -> int:
    import numpy as np

    from coquad.confs import resolve_conf
    from coquad.io import atomic_write_json
    from methods.corefgs import visual
    from methods.corefgs import visual_train as V
    from methods.corefgs.text_encoder import default_encoder

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", default="data", help="dataset root with train/ and annotations/train/")
    p.add_argument("--val", help="held-out scene (default: the last finished train scene)")
    p.add_argument("--conf", default="default", choices=sorted(V.confs))
    p.add_argument("--scenes", help="comma-separated train scenes to use (default: all finished)")
    p.add_argument("--epochs", type=int, help="override the conf's epochs")
    p.add_argument("--out", help="also write the figures and history as JSON")
    p.add_argument(
        "--weights",
        help="instead of training: score this weights file (e.g. the shipped "
        "methods/corefgs/weights/visual_head.pt) on --eval-split",
    )
    p.add_argument("--eval-split", default="sim", help="split scored with --weights (needs its annotations)")
    a = p.parse_args()
    if a.weights:
        return score_weights(a)
    scenes = a.scenes.split(",") if a.scenes else _annotated_scenes(a.data, "train")
    if len(scenes) < 2:
        print(f"need ≥ 2 finished train scenes under {a.data}, have {scenes}", file=sys.stderr)
        return 2
    val = a.val or scenes[-1]
    conf = {**resolve_conf(V.confs, a.conf), "val_scenes": [val]}
    if a.epochs:
        conf["epochs"] = a.epochs
    enc = default_encoder()
    t0 = time.time()
    crops = V.collect_training_crops(
        a.data, "train", scenes=scenes, frame_step=conf["frame_step"], min_pixels=conf["min_pixels"], progress=True
    )
    t_collect = time.time() - t0
    model, hist = V.train_visual_head(crops, enc, conf, progress=True)
    va, tr = hist["val_accuracy"], hist["train_accuracy"]
    nv = hist["val_vocabulary"]
    print(
        f"scenes: {len(scenes)} ({', '.join(scenes)}); held out: {val}; conf {a.conf}, epochs {conf['epochs']}, "
        f"frame_step {conf['frame_step']}"
    )
    print(
        f"crops: {hist['n_train']} train, {hist['n_val']} held-out; vocabulary {len(nv['categories'])} categories × "
        f"{len(nv['colours'])} colours = {len(nv['categories']) * len(nv['colours'])} phrases"
    )
    print(f"{'top-1':10} {'phrase':>8} {'category':>9} {'colour':>8}")
    print(f"{'held-out':10} {va['phrase']:8.3f} {va['category']:9.3f} {va['colour']:8.3f}")
    print(f"{'train':10} {tr['phrase']:8.3f} {tr['category']:9.3f} {tr['colour']:8.3f}")
    # chance levels for reference: the most frequent held-out label
    vs = crops.subset(np.flatnonzero([s.split("/")[-1] == val for s in crops.scene]))
    maj = {
        k: collections.Counter(v).most_common(1)[0][1] / len(vs)
        for k, v in (
            ("phrase", [V.phrase(c, col) for c, col in zip(vs.category, vs.colour)]),
            ("category", vs.category),
            ("colour", vs.colour),
        )
    }
    print(f"{'majority':10} {maj['phrase']:8.3f} {maj['category']:9.3f} {maj['colour']:8.3f}")
    # per-category held-out accuracy, to see where it fails
    z = visual._forward_batched(model, vs.images, vs.extras)
    voc = V.Vocabulary(nv["categories"], nv["colours"])
    _, A_cat, _ = voc.anchors(enc)
    _, y_cat, _ = voc.labels(vs)
    pred = np.argmax(z @ A_cat.T, 1)
    per = {c: float(np.mean(pred[y_cat == i] == i)) for i, c in enumerate(voc.categories) if np.any(y_cat == i)}
    print(
        "held-out category accuracy: "
        + ", ".join(f"{c} {v:.2f} ({int(np.sum(y_cat == voc.categories.index(c)))})" for c, v in sorted(per.items()))
    )
    print(
        f"time: collect {t_collect:.1f} s, train {hist['seconds']:.1f} s "
        f"({hist['seconds'] / max(1, conf['epochs']):.1f} s/epoch on {hist['n_train']} crops)"
    )
    if a.out:
        atomic_write_json(
            a.out,
            {
                "scenes": scenes,
                "val": val,
                "conf": conf,
                "val_accuracy": va,
                "train_accuracy": tr,
                "majority": maj,
                "per_category": per,
                "seconds_collect": t_collect,
                "seconds_train": hist["seconds"],
                "history": hist["epochs"],
            },
        )
    return 0


def score_weights(a) -> int:
    """Top-1 accuracy of a trained head on every finished scene of another split, against the
    anchors of its own vocabulary (meta) extended by that split's labels."""
    import numpy as np

    from coquad.confs import resolve_conf
    from methods.corefgs import visual
    from methods.corefgs import visual_train as V
    from methods.corefgs.text_encoder import default_encoder

    model, meta = visual.load_visual_head(a.weights)
    enc = default_encoder()
    scenes = _annotated_scenes(a.data, a.eval_split)
    if not scenes:
        print(f"no finished {a.eval_split} scenes with annotations under {a.data}", file=sys.stderr)
        return 2
    d = resolve_conf(V.confs)
    crops = V.collect_training_crops(
        a.data, a.eval_split, scenes=scenes, frame_step=d["frame_step"], min_pixels=d["min_pixels"], progress=True
    )
    known = meta.get("vocabulary", {})
    vocab = V.Vocabulary(
        sorted(set(known.get("categories", [])) | set(crops.category)),
        sorted(set(known.get("colours", [])) | set(crops.colour)),
    )
    print(
        f"weights {a.weights} (trained on {len(meta.get('scenes', []))} scenes); scored on {a.eval_split}: "
        f"{len(scenes)} scenes, {len(crops)} crops; {len(vocab.categories)} × {len(vocab.colours)} phrases"
    )
    print(f"{'top-1':10} {'phrase':>8} {'category':>9} {'colour':>8}")
    rows = {}
    for s in sorted(set(crops.scene)) + ["all"]:
        sub = crops if s == "all" else crops.subset(np.flatnonzero([c == s for c in crops.scene]))
        acc = V.accuracy(model, sub, vocab, vocab.anchors(enc))
        rows[s] = acc
        print(f"{s:10} {acc['phrase']:8.3f} {acc['category']:9.3f} {acc['colour']:8.3f}   ({acc['n']} crops)")
    if a.out:
        from coquad.io import atomic_write_json

        atomic_write_json(a.out, {"weights": str(a.weights), "split": a.eval_split, "accuracy": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
