"""Writing (or adding to) a submission from baselines and adapters, atomically."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from coquad import SUBMISSION_FORMAT
from coquad.errors import CoquadError
from coquad.io import atomic_write_json


class OutputError(CoquadError):
    """A submission folder that cannot be written or added to."""


def read_existing(out: Path) -> dict | None:
    p = Path(out) / "submission.json"
    if not p.is_file():
        return None
    try:
        obj = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise OutputError(f"{p}: cannot add to it, not a readable submission ({e})") from None
    if not isinstance(obj, dict) or obj.get("format") != SUBMISSION_FORMAT or not isinstance(obj.get("scenes"), dict):
        raise OutputError(f"{p}: cannot add to it, not a {SUBMISSION_FORMAT} file")
    return obj


def check_writable(out: str | Path, merge: bool) -> None:
    """Fail before any work when `out` cannot take the submission (checked again by `write`)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a folder")
    if (out / "submission.json").is_file():
        if not merge:
            raise OutputError(f"{out}/submission.json exists; choose a new folder or pass --merge to add to it")
        read_existing(out)


def write(out: str | Path, method: dict, scenes: dict[str, dict], merge: bool = False) -> Path:
    """Write `out/submission.json`. With `merge`, an existing submission there keeps everything
    that `scenes` does not replace: per scene, the registration keys and the referring settings
    given here overwrite theirs, the rest stays (so RegGS's transform and LangSplat's masks can be
    put into one submission). Without `merge` an existing submission.json is an error."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a folder")
    old = read_existing(out) if out.is_dir() else None
    if old is not None and not merge:
        raise OutputError(f"{out}/submission.json exists; choose a new folder or pass --merge to add to it")
    if old is None:
        body = {"format": SUBMISSION_FORMAT, "method": method, "scenes": {}}
    else:
        body = old
        m = body.setdefault("method", {})
        if method.get("name") and method["name"] not in str(m.get("name", "")):
            m["name"] = f"{m.get('name')} + {method['name']}" if m.get("name") else method["name"]
        m["inputs"] = list(dict.fromkeys(list(m.get("inputs", [])) + list(method.get("inputs", []))))
    for key, sc in scenes.items():
        dst: dict[str, Any] = body["scenes"].setdefault(key, {})
        if "registration" in sc:
            dst.setdefault("registration", {}).update(sc["registration"])
        for setting, preds in sc.get("referring", {}).items():
            dst.setdefault("referring", {})[setting] = preds
    try:
        atomic_write_json(out / "submission.json", body, indent=None)
    except OSError as e:
        raise OutputError(f"{out}: cannot write the submission ({e.strerror or e})") from None
    return out
