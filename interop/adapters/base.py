"""What every adapter is: a reader of one method's native output that gives the JSON body of one
scene of a submission (docs/BASELINES.md §2)."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from coquad.errors import CoquadError


class AdapterError(CoquadError):
    """A native output that cannot be read or does not fit the dataset."""


@dataclass
class AdapterOutput:
    """One scene's submission body read from a native output, and what to say about it."""

    body: dict[str, Any]  # {"registration": {...}} or {"referring": {setting: {query_id: RLE}}}
    inputs: list[str]  # the submission's method.inputs
    lines: list[str] = field(default_factory=list)  # what the command prints (matches, transforms)
    track: str = "rgbd-posed"  # the submission's track
    files: dict[str, str] = field(default_factory=dict)  # path in the submission → text (trajectories)


@dataclass(frozen=True)
class Adapter:
    """One published method: `read(native, scene, **options)` and the command-line options it takes.

    `add_arguments(p)` adds NATIVE_OUTPUT and the method's own options to its `coquad adapt METHOD`
    parser; `options` names their destinations, passed to `read` as keywords; `path_options` are
    those of them that name files read (so `--out` may not overwrite or hold them).
    """

    key: str  # the METHOD word of `coquad adapt METHOD`
    name: str  # the method's own name (the submission's method.name)
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    read: Callable[..., AdapterOutput]
    options: tuple[str, ...] = ()
    path_options: tuple[str, ...] = ()


def as_path(p: str | Path | None) -> Path | None:
    return None if p is None else Path(p)
