"""Adapters: a published method's own output files turned into a coquad submission (`coquad adapt`;
docs/BASELINES.md §2 says how to produce each input).

    ADAPTERS["reggs"].read(native, scene, frames=...) -> AdapterOutput
    adapt("langsplat", native, dataset, out, "sim/S1", setting="A", view_order=...) -> AdaptResult

`ADAPTERS` is the one registry (METHOD → Adapter): the command line and anything listing the
adapters read it. Adding one = a reader and an `Adapter(...)` entry.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from interop.adapters.base import Adapter, AdapterError, AdapterOutput
from interop.adapters.masks import MASK_ADAPTERS
from interop.adapters.registration import REGISTRATION_ADAPTERS

ADAPTERS: dict[str, Adapter] = {**REGISTRATION_ADAPTERS, **MASK_ADAPTERS}

__all__ = ["ADAPTERS", "AdaptResult", "Adapter", "AdapterError", "AdapterOutput", "adapt", "check_output", "get"]


@dataclass(frozen=True)
class AdaptResult:
    """What `adapt` wrote: the submission folder, the scene, and the adapter's report lines."""

    path: Path
    scene_key: str
    lines: list[str]


def get(method: str) -> Adapter:
    if method not in ADAPTERS:
        raise AdapterError(f"unknown method {method!r} (adapters: {', '.join(ADAPTERS)})")
    return ADAPTERS[method]


def check_output(
    method: str,
    native: str | os.PathLike,
    dataset: str | os.PathLike,
    out: str | os.PathLike,
    merge: bool = False,
    **options: Any,
) -> None:
    """Refuse, before anything is read, an `out` that cannot take the submission: a file, a folder
    that cannot be written, on, inside or around the dataset, the native output or a file an
    option names, or one holding a submission already (unless `merge`). One CoquadError line."""
    from coquad.io import check_output_file, check_output_folder
    from coquad.submission import check_submission_writable

    ad = get(method)
    inputs = [dataset, native, *(options.get(o) for o in ad.path_options)]
    check_output_folder(out, inputs, option="--out")
    check_output_file(Path(out) / "submission.json", inputs, option="--out")
    check_submission_writable(out, merge)


def adapt(
    method: str,
    native: str | os.PathLike,
    dataset: str | os.PathLike,
    out: str | os.PathLike,
    scene_key: str,
    merge: bool = False,
    **options: Any,
) -> AdaptResult:
    """Read `method`'s native output for scene `scene_key` (split/scene) of `dataset` and write
    it as `out/submission.json` (with `merge`, into the submission already there: its other
    scenes, keys and settings stay). `options`: the adapter's own (`Adapter.options`).

    Bad input raises a `CoquadError`; nothing is
    written then.
    """
    from coquad import __version__
    from coquad.dataset import Dataset
    from coquad.submission import write_submission

    ad = get(method)
    unknown = sorted(set(options) - set(ad.options))
    if unknown:
        raise AdapterError(f"{method}: unknown option(s) {', '.join(unknown)} (options: {', '.join(ad.options)})")
    check_output(method, native, dataset, out, merge, **options)
    scene = Dataset(dataset).scene(scene_key)
    res = ad.read(Path(native), scene, **options)
    if merge and res.track != "rgbd-posed":
        from coquad.submission import read_submission_json

        old = read_submission_json(out) if Path(out).is_dir() else None
        if old is not None and old.get("method", {}).get("track", "rgbd-posed") != res.track:
            raise AdapterError(
                f"--merge: {out} is a {old['method'].get('track', 'rgbd-posed')} submission, this is {res.track}"
            )
    from coquad.io import atomic_write_text

    for rel, text in res.files.items():  # the trajectories first: the submission names them
        atomic_write_text(Path(out) / rel, text)
    info = {
        "name": ad.name,
        "version": f"coquad-adapt {__version__}",
        "url": "",
        "track": res.track,
        "inputs": res.inputs,
    }
    path = write_submission(out, info, {scene.key: res.body}, merge=merge)
    return AdaptResult(path, scene.key, res.lines)
