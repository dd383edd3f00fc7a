"""The simulated split definitions: fixed room types, seeds and names.

`sim` holds the seven test scenes S1–S7 (seven room types and sizes, as in the paper's simulated
split); `train` holds T01–T13, scene-disjoint from `sim` (different seeds, hence different
layouts, materials and paths) for the learned parts of methods. Never train on `sim`.
"""

from __future__ import annotations

from dataclasses import dataclass

from coquad.errors import CoquadError

ROOM_CYCLE = ("living", "bedroom", "office", "dining", "study", "lounge", "studio")


@dataclass(frozen=True)
class SceneDef:
    split: str
    name: str
    room_type: str
    seed: int  # the scene's own seed; the generator's --seed is mixed in

    @property
    def key(self) -> str:
        return f"{self.split}/{self.name}"


SPLITS: dict[str, tuple[SceneDef, ...]] = {
    "sim": tuple(SceneDef("sim", f"S{i + 1}", ROOM_CYCLE[i], 1000 + i) for i in range(7)),
    "train": tuple(SceneDef("train", f"T{i + 1:02d}", ROOM_CYCLE[i % 7], 5000 + 17 * i) for i in range(13)),
}


class SplitError(CoquadError):
    """Unknown split or scene name."""


def scenes_of(split: str, names: list[str] | None = None) -> list[SceneDef]:
    if split not in SPLITS:
        raise SplitError(f"unknown split {split!r} (splits: {', '.join(SPLITS)})")
    defs = list(SPLITS[split])
    if names:
        known = {d.name: d for d in defs}
        bad = [n for n in names if n not in known]
        if bad:
            raise SplitError(f"unknown scene(s) {', '.join(bad)} in split {split} (scenes: {', '.join(known)})")
        defs = [known[n] for n in names]
    return defs
