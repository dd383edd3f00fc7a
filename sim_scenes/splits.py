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
    #: a scanned scene's files (split `scanned`): the folder or file, its format
    #: (sim_scenes.scanned.FORMATS) and, for glTF / OBJ / PLY, the file's up axis (None: the rule)
    source: str | None = None
    format: str | None = None
    up: str | None = None

    @property
    def key(self) -> str:
        return f"{self.split}/{self.name}"


SPLITS: dict[str, tuple[SceneDef, ...]] = {
    "sim": tuple(SceneDef("sim", f"S{i + 1}", ROOM_CYCLE[i], 1000 + i) for i in range(7)),
    "train": tuple(SceneDef("train", f"T{i + 1:02d}", ROOM_CYCLE[i % 7], 5000 + 17 * i) for i in range(13)),
}


class SplitError(CoquadError):
    """Unknown split or scene name."""


#: The split of scanned scenes: its scenes are the user's (`scanned_scene`), not a fixed list.
SCANNED_SPLIT = "scanned"


def scanned_scene(name: str, source: str, fmt: str, up: str | None = None, split: str = SCANNED_SPLIT) -> SceneDef:
    """A scanned scene of the user's: its seed comes from its name (a scene keeps its paths and
    frames whatever else is generated with it)."""
    import re
    import zlib

    if not re.fullmatch(r"[A-Za-z0-9_-]{1,64}", name or ""):  # docs/FORMAT.md §4: the scene-name rule
        raise SplitError(f"scene name {name!r}: use 1–64 letters, digits, '_' or '-' (e.g. R01)")
    return SceneDef(split, name, f"scanned:{fmt}", 7000 + zlib.crc32(name.encode()) % 100_000, str(source), fmt, up)


def scenes_of(split: str, names: list[str] | None = None) -> list[SceneDef]:
    if split == SCANNED_SPLIT:
        raise SplitError("the scanned split has no fixed scenes: give --scene-dir and --format, or --scene-list")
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


def read_scene_list(path: str) -> list[SceneDef]:
    """Scanned scenes from a JSON list file (docs/GENERATION.md, "Generating the paper's split from
    Replica and HM3D"): `{"scenes": [{"name": "R01", "format": "replica", "path": "room_0"}, ...]}`
    (or the list alone), optional `"up"` per scene; relative paths are relative to the file."""
    import json
    from pathlib import Path

    p = Path(path)
    try:
        obj = json.loads(p.read_text())
    except OSError as e:
        raise SplitError(f"{p}: cannot read the scene list ({e.strerror or e})") from None
    except json.JSONDecodeError as e:
        raise SplitError(f"{p}: not JSON ({e.msg}, line {e.lineno})") from None
    rows = obj.get("scenes") if isinstance(obj, dict) else obj
    if not isinstance(rows, list) or not rows:
        raise SplitError(f'{p}: expected {{"scenes": [{{"name", "format", "path"}}, ...]}} with at least one scene')
    out = []
    for k, r in enumerate(rows):
        if not isinstance(r, dict) or not all(isinstance(r.get(f), str) for f in ("name", "format", "path")):
            raise SplitError(f"{p}: scene {k + 1} needs the strings name, format and path")
        src = Path(r["path"]).expanduser()
        src = src if src.is_absolute() else p.parent / src
        out.append(scanned_scene(r["name"], str(src), r["format"], r.get("up")))
    return out
