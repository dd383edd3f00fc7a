"""Reading `results.json` (format coquad-results/1, docs/FORMAT.md §12.1): the one results reader,
for the leaderboard, the report and the pipelines."""

from __future__ import annotations

import math
import os
from pathlib import Path

from coquad import RESULTS_FORMAT
from coquad.errors import CoquadError

RESULTS_FILE = "results.json"
PER_QUERY_FILE = "per_query.csv"


class ResultsError(CoquadError):
    """A results file that is missing or not in the documented format."""


def results_path(path: str | os.PathLike) -> Path:
    """`DIR/results.json` for a results folder, the path itself for a file."""
    p = Path(path)
    return p / RESULTS_FILE if p.is_dir() else p


def read_results(path: str | os.PathLike) -> dict:
    """The results of one evaluation (a folder holding results.json, or the file), checked to be
    coquad-results/1 with `scenes` and `splits` objects."""
    from coquad.io import IOFormatError, read_json

    p = results_path(path)
    if not p.is_file():
        raise ResultsError(f"results file not found: {path} (run `coquad evaluate` first)")
    try:
        data = read_json(p)
    except IOFormatError as e:
        raise ResultsError(str(e)) from None
    if not isinstance(data, dict) or data.get("format") != RESULTS_FORMAT:
        raise ResultsError(f"{p}: not a coquad results file (format must be {RESULTS_FORMAT!r})")
    for k in ("scenes", "splits"):
        if not isinstance(data.get(k), dict):
            raise ResultsError(f"{p}: {k}: expected an object keyed by {k[:-1]}, got {_what(data.get(k))}")
    check_results(data, p)
    return data


_REG_KEYS = ("rot_deg", "tdir_deg", "scale_err", "ate_rmse")  # every registration metric a table or the CSV shows
_REF_KEYS = ("mIoU", "mAcc")  # the referring metrics they show (fractions 0-1)
_AGENT_KEYS = ("rot_deg", "tdir_deg", "scale_err")  # per agent (more than two agents: a table per agent)


def _what(v) -> str:
    """The JSON type of `v`, for an error message."""
    if v is None:
        return "null"
    if isinstance(v, bool):
        return f"a boolean ({str(v).lower()})"
    if isinstance(v, (int, float)):
        return f"the number {v!r}"
    if isinstance(v, str):
        return f"a string ({v[:40]!r})"
    return "a list" if isinstance(v, list) else "an object"


def check_results(data: dict, path: str | Path) -> None:
    """Check the fields of a results.json (docs/FORMAT.md §12.1) that the tables, the report and
    the plots read: a wrong type there is one ResultsError naming the file and the field, never a
    traceback later, nor a value silently shown as missing. Absent metrics are allowed (shown
    as "–")."""

    def fail(field: str, expected: str, v) -> None:
        raise ResultsError(f"{path}: {field}: expected {expected}, got {_what(v)}")

    def obj(v, field: str) -> dict:
        if not isinstance(v, dict):
            fail(field, "an object", v)
        return v

    def member(d: dict, key: str, field: str) -> dict:
        return obj(d[key], f"{field}.{key}") if key in d else {}

    def number(d: dict, key: str, field: str, high: float = math.inf) -> None:
        v = d.get(key)
        if key not in d or v is None:
            return
        # bool is an int in Python, and json reads 1e999 as infinity: neither is a metric
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            fail(f"{field}.{key}", "a finite number or null", v)
        if not 0 <= v <= high:
            fail(f"{field}.{key}", "a fraction 0-1" if high == 1 else "a number >= 0", v)

    def referring(ref: dict, field: str) -> None:
        for setting, masks in ref.items():
            for mask, e in obj(masks, f"{field}.{setting}").items():
                f = f"{field}.{setting}.{mask}"
                obj(e, f)
                for k in _REF_KEYS:
                    number(e, k, f, 1)
                for grp, vals in member(e, "breakdown", f).items():
                    for val, be in obj(vals, f"{f}.breakdown.{grp}").items():
                        bf = f"{f}.breakdown.{grp}.{val}"
                        obj(be, bf)
                        for k in _REF_KEYS:
                            number(be, k, bf, 1)

    if "method" not in data:
        raise ResultsError(f"{path}: field 'method' is missing (the evaluated submission's method)")
    name = obj(data["method"], "method").get("name")
    if not isinstance(name, str) or not name.strip():
        fail("method.name", "a non-empty string", name)
    track = data["method"].get("track", "rgbd-posed")
    if not isinstance(track, str):
        fail("method.track", "a string", track)
    cond = data.get("sensor_condition", "ideal")
    if not isinstance(cond, str) or not cond:
        fail("sensor_condition", "a non-empty string", cond)

    def split_means(sp: dict, f: str) -> dict:
        reg = member(obj(sp, f), "registration", f)
        for k in _REG_KEYS:
            number(member(reg, k, f"{f}.registration"), "mean", f"{f}.registration.{k}")
        referring(member(sp, "referring", f), f"{f}.referring")
        return reg

    for key, sc in data["scenes"].items():
        f = f"scenes.{key}"
        reg = member(obj(sc, f), "registration", f)
        for k in _REG_KEYS:
            number(reg, k, f"{f}.registration")
        for a, pa in member(reg, "per_agent", f"{f}.registration").items():
            for k in _AGENT_KEYS:
                number(obj(pa, f"{f}.registration.per_agent.{a}"), k, f"{f}.registration.per_agent.{a}")
        if "num_agents" in sc:
            v = sc["num_agents"]
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                fail(f"{f}.num_agents", "a positive integer", v)
        referring(member(sc, "referring", f), f"{f}.referring")
    for split, sp in data["splits"].items():
        f = f"splits.{split}"
        split_means(sp, f)
        for n, group in member(sp, "by_agents", f).items():
            g = f"{f}.by_agents.{n}"
            if not n.isdigit() or int(n) < 1:
                raise ResultsError(f"{path}: {g}: the key must be a number of agents (1, 2, …)")
            reg = split_means(group, g)
            for a, pa in member(reg, "per_agent", f"{g}.registration").items():
                for k in _AGENT_KEYS:
                    pf = f"{g}.registration.per_agent.{a}"
                    number(member(obj(pa, pf), k, pf), "mean", f"{pf}.{k}")


def num_agents(scene: dict) -> int:
    """A scene record's number of agents: its `num_agents` (written when an evaluation has a scene
    of other than two agents), else A and the agents of its `registration.per_agent` (results
    from before `num_agents`), else 2 (the only count written without `num_agents`)."""
    n = scene.get("num_agents")
    if isinstance(n, int) and not isinstance(n, bool):
        return n
    reg = scene.get("registration")
    per_agent = reg.get("per_agent") if isinstance(reg, dict) else None
    return 1 + len(per_agent) if isinstance(per_agent, dict) and per_agent else 2


def sensor_condition(data: dict) -> str:
    """The sensor condition a results.json was scored on (docs/FORMAT.md §8.1); results written
    before conditions existed were scored on ideal renders."""
    return str(data.get("sensor_condition", "ideal"))


def method_name(data: dict, path: str | os.PathLike) -> str:
    """The method's name as recorded, else the results folder's name."""
    p = results_path(path)
    return str((data.get("method") or {}).get("name") or p.parent.name or p.stem)
