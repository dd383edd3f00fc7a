"""Where everything of a dataset lives (docs/FORMAT.md §4): file names, folder names, keys, and the
one rule for a finished scene. Every path of a dataset is built from these."""

from __future__ import annotations

import os
import re
from pathlib import Path

MANIFEST = "coquad.json"
ANNOTATIONS = "annotations"
SCENE_FILE = "scene.json"
QUERIES_FILE = "queries.json"
GT_FILE = "gt.json"
AGENT_RE = re.compile(r"^[A-Z]$")
QUERY_ID_RE = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")
NAME_RE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def frame_name(i: int) -> str:
    return f"{i:06d}"


def view_name(i: int) -> str:
    return f"v{i:03d}"


def scene_key(split: str, scene: str) -> str:
    return f"{split}/{scene}"


def agent_dirname(agent: str) -> str:
    return f"agent_{agent}"


def scene_dir(root: str | os.PathLike, key: str) -> Path:
    """`<root>/<split>/<scene>`, the public part of a scene."""
    return Path(root) / key


def annotations_dir(root: str | os.PathLike, key: str) -> Path:
    """`<root>/annotations/<split>/<scene>`, the evaluator's part of a scene."""
    return Path(root) / ANNOTATIONS / key


def is_finished_scene(root: str | os.PathLike, key: str) -> bool:
    """The one rule for a finished scene: its public `scene.json` exists.

    `SceneWriter.close` writes scene.json last and moves the annotations into place before the
    public folder, so a scene.json means every file of the scene (annotations included, unless
    it is a public copy) is there; a scene being written lives under a dot-name and is invisible.
    """
    return (scene_dir(root, key) / SCENE_FILE).is_file()


def has_annotations(root: str | os.PathLike, key: str) -> bool:
    """True when the scene's annotations are there (a public copy has none)."""
    return (annotations_dir(root, key) / GT_FILE).is_file()


def finished_scene_keys(root: str | os.PathLike, split: str | None = None) -> list[str]:
    """Finished scenes under a root (or of one split), as sorted `split/scene` keys; folders
    being written (dot-names) and `annotations/` are skipped."""
    root = Path(root)
    keys = []
    if not root.is_dir():
        return keys
    for split_dir in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")):
        if split_dir.name == ANNOTATIONS or (split is not None and split_dir.name != split):
            continue
        for sd in sorted(p for p in split_dir.iterdir() if p.is_dir() and not p.name.startswith(".")):
            key = scene_key(split_dir.name, sd.name)
            if is_finished_scene(root, key):
                keys.append(key)
    return keys
