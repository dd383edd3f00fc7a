"""Reference submissions built from a dataset's truth, for checking the evaluator end to end.

They are not methods: `oracle` answers with the truth itself (must score 0° / 100 %), `empty`
answers nothing (identity transform, no masks: must score 0 %), and `perturbed` corrupts the
truth by known amounts (a rotation of `rot_deg` about a random axis, masks shifted by
`shift_px`, local-map answers withheld for cooperative queries) so the demo has something
between the two.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from coquad.dataset import Dataset
from coquad.geometry import Sim3, axis_angle_rotation
from coquad.io import rle_decode, rle_encode
from coquad.submission import FUSED, MethodInfo, write_submission

KINDS = ("oracle", "perturbed", "empty")


def _shift(mask: np.ndarray, dx: int, dy: int) -> np.ndarray:
    out = np.zeros_like(mask)
    H, W = mask.shape
    ys, xs = slice(max(dy, 0), H + min(dy, 0)), slice(max(dx, 0), W + min(dx, 0))
    yd, xd = slice(max(-dy, 0), H + min(-dy, 0)), slice(max(-dx, 0), W + min(-dx, 0))
    out[ys, xs] = mask[yd, xd]
    return out


def reference_submission(
    data: str | Path, out: str | Path, kind: str = "oracle", seed: int = 0, rot_deg: float = 2.0, shift_px: int = 3
) -> Path:
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}")
    ds = Dataset(data)
    rng = np.random.default_rng(seed)
    scenes = {}
    for key in ds.scene_keys:
        sc, ann = ds.scene(key), ds.annotations(key)
        truth = ann.truth
        reg, ref = {}, {s: {} for s in [FUSED] + sc.agents}
        for a in sc.agents:
            if a == "A":
                continue
            T = truth.T_to_A(a)
            if kind == "perturbed":
                dR = axis_angle_rotation(rng.normal(size=3), rot_deg)
                T = Sim3(T.scale * 1.02, dR @ T.R, T.t + rng.normal(0, 0.05, 3))
            if kind != "empty":
                reg[f"T_{a}_to_A"] = T.to_json()
        if kind != "empty":
            for q in sc.queries():
                amodal = ann.query_masks_rle(q.query_id)["amodal"]
                if kind == "oracle":
                    for s in ref:
                        ref[s][q.query_id] = amodal
                    continue
                m = rle_decode(amodal)
                dx, dy = rng.integers(-shift_px, shift_px + 1, 2)
                shifted = rle_encode(_shift(m, int(dx), int(dy)))
                ref[FUSED][q.query_id] = shifted
                if truth.queries[q.query_id].kind == "local":
                    ref[q.agent][q.query_id] = shifted
        scenes[key] = {"registration": reg, "referring": ref}
    method = MethodInfo(
        name=f"reference-{kind}",
        version="1",
        track="rgbd-posed",
        inputs=["annotations (evaluator check, not a method)"],
    )
    return write_submission(out, method, scenes, overwrite=True)  # a reference is rebuilt from the truth
