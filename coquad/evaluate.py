"""`coquad evaluate`: score a submission against a dataset, in the steps of COCOeval.

    ev = Evaluator(dataset, submission)
    ev.load()         # truth and predictions per scene, validated (nothing scored yet)
    ev.evaluate()     # one record per (query, map setting, mask type), one per scene registration
    ev.accumulate()   # per scene, per setting, split means (macro over scenes), breakdowns
    print(ev.summarize())
    ev.write(out_dir) # results.json (coquad-results/1) and per_query.csv, atomically

`coquad evaluate` runs one `evaluate_task` per submission on an executor (coquad.executor): in
this process or as Ray tasks, with one `evaluated_at` for the whole run, so that the results
files are the same bytes wherever they were computed.

Each step leaves its output on the object (`query_records`, `registration_records`, `results`)
so it can be inspected. Missing predictions score zero and are counted, never skipped; a missing
transform is scored as the identity (the no-alignment starting point) and counted.
"""

from __future__ import annotations

import csv
import io as _io
import math
import os
import re
import shutil
from collections import defaultdict
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from coquad import RESULTS_FORMAT, __version__
from coquad.dataset import MASK_TYPES, Dataset, SceneTruth
from coquad.errors import CoquadError
from coquad.geometry import GeometryError, Sim3, umeyama_alignment
from coquad.io import IOFormatError, atomic_directory, atomic_write_text, dumps_json, rle_to_coco
from coquad.metrics import (
    ACC50_IOU_THRESHOLD,
    fill_unregistered,
    joint_ate,
    macc,
    miou,
    registration_errors,
    registration_induced_rmse,
    rle_iou,
)
from coquad.submission import (
    FUSED,
    Submission,
    associate,
    decode_mask,
    read_trajectory,
    transform,
    validate_submission,
)


class EvaluationError(CoquadError):
    """The submission cannot be scored against this dataset."""


#: What one submission's task declares to a scheduler (Ray). Measured on two sim scenes at
#: 640×480 (40 frames, 160 queries; oracle and perturbed submissions): 0.12–0.20 s CPU, one
#: thread (CPU time ≈ wall time); peak RSS 40 MB in a fresh process (35 MB of it the imports),
#: 109 MB in a Ray worker (100 MB before the task); the toy dataset: 38 MB. Memory grows little
#: with the scenes (masks are decoded one at a time), so 512 MiB leaves room for a full split and
#: PNG-mask submissions while letting many submissions share a node.
TASK_CPUS = 1.0
TASK_MEMORY_BYTES = 512 << 20


def evaluation_time(environ: dict | None = None) -> str:
    """The `evaluated_at` of results.json: ISO 8601 UTC, seconds. `SOURCE_DATE_EPOCH` (the
    reproducible-builds convention: integer seconds since 1970-01-01 UTC) when set, so that an
    evaluation run twice writes the same bytes; now otherwise. A malformed value is an error."""
    env = os.environ if environ is None else environ
    raw = env.get("SOURCE_DATE_EPOCH", "")
    if not raw:  # unset or empty: as py_compile does, empty counts as unset
        return datetime.now(timezone.utc).isoformat(timespec="seconds")
    # digits only: int() would also take "+5", " 5", "5_0", and the convention is `date +%s`'s output
    if not re.fullmatch(r"[0-9]+", raw):
        raise EvaluationError(
            f"SOURCE_DATE_EPOCH must be an integer number of seconds since 1970-01-01 UTC, got {raw!r}"
        )
    try:
        t = datetime.fromtimestamp(int(raw), timezone.utc)
    except (OverflowError, OSError, ValueError):
        raise EvaluationError(f"SOURCE_DATE_EPOCH {raw} is beyond the dates this system can represent") from None
    return t.isoformat(timespec="seconds")


@dataclass
class QueryRecord:
    scene: str
    query_id: str
    agent: str
    view: str
    setting: str
    mask: str  # amodal | visible
    iou: float
    intersection: int
    union: int
    pred_area: int
    gt_area: int
    missing: bool
    kind: str
    relation_type: str
    relation: str
    num_distractors: int
    text: str
    phrasing: str = "unrecorded"  # seen | unseen (truth parse["phrasing"]; docs/METRICS.md)
    relation_kind: str = "unrecorded"  # attribute | pairwise | unary | negated


@dataclass
class RegistrationRecord:
    scene: str
    agent: str
    rot_deg: float
    tdir_deg: float
    scale_err: float
    induced_rmse: float
    missing: bool
    undefined: dict[str, str] = field(default_factory=dict)  # metric → why it is undefined here


@dataclass
class SceneRegistration:
    scene: str
    per_agent: list[RegistrationRecord]
    ate_rmse: float | None
    ate_num_poses: int
    frames_without_pose: int
    note: str = ""
    #: the ATE over the registered frames only (= ate_rmse when all are; rgb track §1.5.1)
    ate_rmse_registered: float = float("nan")
    registered_fraction: dict[str, float] = field(default_factory=dict)  # agent → fraction of frames


def _nan_to_none(x: float) -> float | None:
    return None if x is None or (isinstance(x, float) and not math.isfinite(x)) else x


def _mean(xs: Iterable[float]) -> float | None:
    a = [x for x in xs if x is not None and math.isfinite(x)]
    return float(np.mean(a)) if a else None


def _median(xs: Iterable[float]) -> float | None:
    a = [x for x in xs if x is not None and math.isfinite(x)]
    return float(np.median(a)) if a else None


def _seg_stats(records: list[QueryRecord]) -> dict:
    ious = np.array([r.iou for r in records], dtype=np.float64)
    n = int(ious.size)
    inter = sum(r.intersection for r in records)
    union = sum(r.union for r in records)
    return {
        "mIoU": miou(ious) if n else None,
        "mAcc": macc(ious) if n else None,
        "acc50": macc(ious, ACC50_IOU_THRESHOLD) if n else None,
        "oIoU": (inter / union) if union else None,
        "num_queries": n,
        "num_missing": sum(r.missing for r in records),
    }


BREAKDOWNS = {
    "kind": lambda r: r.kind,
    "relation_type": lambda r: r.relation_type,
    "num_distractors": lambda r: str(r.num_distractors),
    "phrasing": lambda r: r.phrasing,
    "relation_kind": lambda r: r.relation_kind,
}


def _relation_kind(qt) -> str:
    """attribute | pairwise | unary | negated, from the truth (older truths: from relation_type)."""
    p = qt.parse or {}
    if p.get("negated"):
        return "negated"
    if "relation_kind" in p:
        return str(p["relation_kind"])
    return "attribute" if qt.relation is None else "pairwise"


#: The per-agent registration values that `splits.<split>.by_agents.<N>` averages per agent.
PER_AGENT_METRICS = ("rot_deg", "tdir_deg", "scale_err", "registration_induced_rmse")


def _group_order(v: str) -> tuple:
    return (0, int(v), "") if v.isdigit() else (1, 0, v)


class Evaluator:
    def __init__(
        self,
        dataset: Dataset,
        submission: Submission,
        scene_keys: list[str] | None = None,
        progress: bool = False,
        allow_modified: bool = False,
        evaluated_at: str | None = None,
    ):
        self.ds = dataset
        self.sub = submission
        self.progress = progress
        self.allow_modified = allow_modified
        #: results.json's `evaluated_at` (None: `evaluation_time()` when accumulating)
        self.evaluated_at = evaluated_at
        if scene_keys is None:
            scene_keys = list(dataset.scene_keys)
        for k in scene_keys:
            if k not in dataset.scene_keys:
                raise EvaluationError(f"no scene {k!r} in {dataset.root} (scenes: {', '.join(dataset.scene_keys)})")
        self.scene_keys = list(dict.fromkeys(scene_keys))  # a scene named twice is scored once
        #: files read whose sha256 differs from the manifest (only with allow_modified)
        self.modified_files: list[str] = []
        self.query_records: list[QueryRecord] = []
        self.registration_records: list[SceneRegistration] = []
        self.results: dict | None = None
        self.occluded_queries: list[str] = []  # empty visible truth: not in the visible scores
        self._loaded: dict[str, dict] = {}

    # ------------------------------------------------------------------ load

    def load(self) -> Evaluator:
        """Validate the submission against the dataset and read every scene's truth."""
        rep = validate_submission(self.sub, self.ds, self.scene_keys, check_masks=False)
        if not rep.ok:
            more = (
                f" (and {len(rep.problems) - 1} more; run `coquad validate-submission`)"
                if len(rep.problems) > 1
                else ""
            )
            raise EvaluationError(rep.problems[0] + more)
        for key in self.scene_keys:
            sc = self.ds.scene(key)
            ann = self.ds.annotations(key)
            self._loaded[key] = {"scene": sc, "ann": ann, "truth": ann.truth}
        return self

    # ------------------------------------------------------------------ evaluate

    def evaluate(self) -> Evaluator:
        if not self._loaded:
            self.load()
        keys: Iterable[str] = self.scene_keys
        if self.progress:
            from tqdm import tqdm

            keys = tqdm(keys, desc="evaluate", unit="scene")
        self.query_records, self.registration_records = [], []
        self.occluded_queries = []
        for key in keys:
            self.registration_records.append(self._evaluate_registration(key))
            self.query_records.extend(self._evaluate_referring(key))
        self._check_read_files()
        return self

    def _check_read_files(self) -> None:
        """Every dataset file the evaluation read must be the one the manifest lists (by the
        sha256 of the bytes read, docs/FORMAT.md §12.1): an edited truth is refused, or with
        `allow_modified` scored and listed in results.json."""
        bad = []
        for path, digest in sorted(self.ds.ledger.sha256.items()):
            if Path(path).name == "coquad.json" and Path(path).parent == self.ds.root:
                continue
            listed = self.ds.manifest_digest(path)
            if listed != digest:
                rel = (
                    Path(path).relative_to(self.ds.root).as_posix() if Path(path).is_relative_to(self.ds.root) else path
                )
                bad.append(f"{rel} ({'not in the manifest' if listed is None else 'sha256 differs from the manifest'})")
        if bad and not self.allow_modified:
            more = f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""
            raise EvaluationError(
                f"{self.ds.root}: {bad[0]}{more}; the dataset was changed after it was written "
                "(run `coquad check`; --allow-modified scores it anyway)"
            )
        self.modified_files = bad

    def read_sha256(self) -> str:
        """One digest of every dataset file the evaluation read (sorted 'path sha256' lines)."""
        import hashlib

        lines = []
        for path, digest in sorted(self.ds.ledger.sha256.items()):
            p = Path(path)
            rel = p.relative_to(self.ds.root).as_posix() if p.is_relative_to(self.ds.root) else path
            lines.append(f"{rel} {digest}\n")
        return hashlib.sha256("".join(sorted(lines)).encode()).hexdigest()

    def _evaluate_registration(self, key: str) -> SceneRegistration:
        L = self._loaded[key]
        sc, ann, truth = L["scene"], L["ann"], L["truth"]
        ss = self.sub.scenes.get(key)
        # a scene left out of an rgb-track submission has no trajectories: it is scored like a
        # missing transform over the dataset's own local poses
        rgb_track = self.sub.method.track == "rgb" and ss is not None
        where = f"submission.json: scenes.{key}"
        local, world, T_est, missing, unfit = {}, {}, {}, {}, {}
        registered: dict[str, np.ndarray] = {}  # rgb track: which frames have a submitted pose
        frames_without_pose = 0
        S_W_L_truth = dict(truth.S_W_L)
        for a in sc.agents:
            n_frames = sc.info.agents[a].num_frames
            W = ann.world_poses(a, n_frames).positions
            if rgb_track:
                tw = f"{where}.registration.trajectories.{a}"
                tr = read_trajectory(self.sub, ss, a, tw)
                reg = np.zeros(n_frames, bool)
                pos = np.zeros((n_frames, 3))
                if tr is not None:
                    fi, pi = associate(tr, sc.timestamps(a), tw)
                    reg[fi] = True
                    pos[fi] = tr.positions[pi]
                frames_without_pose += n_frames - int(reg.sum())
                registered[a] = reg
                # every frame counts in the ATE: one without a pose holds the nearest registered
                # one's (docs/METRICS.md §1.5.1)
                local[a], world[a] = fill_unregistered(sc.timestamps(a), reg, pos), W
                # the truth for this estimate's frames: its own local frame fitted onto the world
                try:
                    if reg.sum() < 3:
                        raise GeometryError(f"{int(reg.sum())} registered frame(s), at least 3 are needed")
                    S_W_L_truth[a] = umeyama_alignment(pos[reg], W[reg], with_scale=True)
                except GeometryError as e:
                    unfit[a] = f"agent {a}'s trajectory cannot be fitted to the truth: {e}"
            else:
                local[a], world[a] = sc.poses(a).positions, W
        for a in sc.agents:
            if a == "A":
                continue
            T = transform(ss, a, where) if ss is not None else None
            missing[a] = T is None
            T_est[a] = T if T is not None else Sim3.identity()
        per_agent = []
        for a in T_est:
            why = unfit.get("A") or unfit.get(a)
            if why:
                # no truth to compare with. In the rgb track that is a registration failure of the
                # method (too few frames registered): scored as the worst rotation and direction,
                # so that failing never improves a mean (§1.5.1); scale and the diagnostic undefined
                nan = float("nan")
                undefined = dict.fromkeys(("scale_err", "registration_induced_rmse"), why)
                per_agent.append(RegistrationRecord(key, a, 180.0, 180.0, nan, nan, missing[a], undefined))
                continue
            T_gt = S_W_L_truth["A"].inverse() @ S_W_L_truth[a]
            e = registration_errors(T_est[a], T_gt)
            ca = local[a][registered[a]] if rgb_track else local[a]
            per_agent.append(
                RegistrationRecord(
                    key,
                    a,
                    e.rot_deg,
                    e.tdir_deg,
                    e.scale_err,
                    registration_induced_rmse(ca, T_est[a], T_gt),
                    missing[a],
                    e.undefined(),
                )
            )
        note = ""
        ate_reg = float("nan")
        try:
            ate = joint_ate(local, world, T_est, registered if rgb_track else None)
            ate_rmse, n, ate_reg = ate.rmse, ate.num_poses, ate.rmse_registered
        except GeometryError as e:
            ate_rmse, n, note = float("nan"), 0, f"ATE undefined: {e}"
        if not math.isfinite(ate_rmse) and not note:
            note = "ATE undefined: not finite"
        fractions = {a: float(registered[a].mean()) for a in sc.agents} if rgb_track else dict.fromkeys(sc.agents, 1.0)
        return SceneRegistration(key, per_agent, ate_rmse, n, frames_without_pose, note, ate_reg, fractions)

    def _evaluate_referring(self, key: str) -> list[QueryRecord]:
        from pycocotools import mask as mask_utils

        L = self._loaded[key]
        sc, ann, truth = L["scene"], L["ann"], L["truth"]
        truth: SceneTruth
        ss = self.sub.scenes.get(key)
        size = (sc.info.height, sc.info.width)
        settings = [FUSED] + sc.agents
        out = []
        where = f"submission.json: scenes.{key}.referring"
        for q in sc.queries():
            qt = truth.queries.get(q.query_id)
            if qt is None:
                raise EvaluationError(f"{ann.dir / 'gt.json'}: no truth for query {q.query_id}")
            gt_raw = ann.query_masks_rle(q.query_id)
            # the dataset's own masks: their run lengths were verified by `coquad check`
            gt = {
                m: rle_to_coco(gt_raw[m], f"{ann.dir}/masks/{q.query_id}.json: {m}", check_cover=False)
                for m in MASK_TYPES
            }
            gt_empty_visible = int(mask_utils.area(gt["visible"])) == 0
            if gt_empty_visible:
                self.occluded_queries.append(f"{key}:{q.query_id}")
            for s in settings:
                raw = ss.referring.get(s, {}).get(q.query_id) if ss is not None else None
                pred = None if raw is None else decode_mask(self.sub, raw, f"{where}.{s}.{q.query_id}", size)
                for m in MASK_TYPES:
                    if m == "visible" and gt_empty_visible:
                        continue  # fully occluded target: scored amodally only (counted in results)
                    sc_ = rle_iou(pred, gt[m])
                    out.append(
                        QueryRecord(
                            key,
                            q.query_id,
                            q.agent,
                            q.view,
                            s,
                            m,
                            sc_.iou,
                            sc_.intersection,
                            sc_.union,
                            sc_.pred_area,
                            sc_.gt_area,
                            raw is None,
                            qt.kind,
                            qt.relation_type,
                            qt.relation or "",
                            qt.num_distractors,
                            q.text,
                            str((qt.parse or {}).get("phrasing", "unrecorded")),
                            _relation_kind(qt),
                        )
                    )
        return out

    # ------------------------------------------------------------------ accumulate

    def accumulate(self) -> dict:
        if not self.registration_records and not self.query_records:
            self.evaluate()
        by_scene: dict[str, dict] = {}
        groups: dict[tuple, list[QueryRecord]] = defaultdict(list)
        for r in self.query_records:
            groups[(r.scene, r.setting, r.mask)].append(r)
        # scenes with other than two agents (docs/METRICS.md "More than two agents"): each scene
        # record says how many it has and each split is also summarised per agent count; a
        # two-agent evaluation writes neither, so its results.json stays what it always was
        num_agents = {k: len(self.ds.scene(k).agents) for k in self.scene_keys}
        by_agents = any(n != 2 for n in num_agents.values())
        for reg in self.registration_records:
            rec = {"num_agents": num_agents[reg.scene]} if by_agents else {}
            by_scene[reg.scene] = {**rec, "registration": self._scene_registration_json(reg), "referring": {}}
        for (scene, setting, mask), recs in groups.items():
            st = _seg_stats(recs)
            st["breakdown"] = {
                name: {
                    val: _seg_stats([r for r in recs if f(r) == val])
                    for val in sorted({f(r) for r in recs}, key=_group_order)
                }
                for name, f in BREAKDOWNS.items()
            }
            by_scene[scene]["referring"].setdefault(setting, {})[mask] = st
        for scene in by_scene:
            if not by_scene[scene]["referring"]:
                by_scene[scene]["referring"] = {}
        splits: dict[str, dict] = {}
        for split in sorted({k.split("/")[0] for k in self.scene_keys}):
            keys = [k for k in self.scene_keys if k.split("/")[0] == split]
            splits[split] = self._split_summary(keys, by_scene, groups)
            if by_agents:
                splits[split]["by_agents"] = {
                    str(n): self._agents_summary([k for k in keys if num_agents[k] == n], by_scene, groups)
                    for n in sorted({num_agents[k] for k in keys})
                }
        missing_pred = defaultdict(int)
        for r in self.query_records:
            if r.missing and r.mask == "amodal":
                missing_pred[r.setting] += 1
        conditions = {k: self.ds.scene(k).info.sensor.condition for k in self.scene_keys}
        self.results = {
            "format": RESULTS_FORMAT,
            "coquad_version": __version__,
            "evaluated_at": self.evaluated_at or evaluation_time(),
            "method": self.sub.method.to_json(),
            # the sensor condition the scores hold for (docs/FORMAT.md §8.1): tables never mix them
            "sensor_condition": (
                next(iter(set(conditions.values()))) if len(set(conditions.values())) == 1 else "mixed"
            )
            if conditions
            else "ideal",
            "dataset": {
                "root": str(self.ds.root),
                "format": self.ds.manifest.get("format"),
                "generator": self.ds.manifest.get("generator", {}),
                "manifest_sha256": self.ds.manifest_sha256,
                "read_sha256": self.read_sha256(),
                "files_read": len(self.ds.ledger.sha256),
                "modified_files": list(self.modified_files),
                "scenes": list(self.scene_keys),
                "sensor_conditions": conditions,
            },
            "units": {
                "rot_deg": "degrees",
                "tdir_deg": "degrees",
                "scale_err": "|log(s_e/s_g)|",
                "ate_rmse": "metres (world)",
                "mIoU": "fraction 0-1",
                "mAcc": "fraction 0-1, IoU > 0.25",
            },
            "official": {"mask": "amodal", "setting": FUSED},
            "scenes": by_scene,
            "splits": splits,
            "missing": {
                "transforms": [
                    f"{r.scene}:{p.agent}" for r in self.registration_records for p in r.per_agent if p.missing
                ],
                "frames_without_pose": {
                    r.scene: r.frames_without_pose for r in self.registration_records if r.frames_without_pose
                },
                "ate_undefined": [r.scene for r in self.registration_records if not math.isfinite(r.ate_rmse)],
                "undefined_metrics": {
                    r.scene: u
                    for r in self.registration_records
                    if (u := self._scene_registration_json(r).get("undefined"))
                },
                "predictions": dict(missing_pred),
                "occluded_targets_not_in_visible_scores": list(self.occluded_queries),
                "queries_per_setting": {
                    s: sum(1 for r in self.query_records if r.setting == s and r.mask == "amodal")
                    for s in sorted({r.setting for r in self.query_records})
                },
            },
        }
        return self.results

    @staticmethod
    def _scene_registration_json(reg: SceneRegistration) -> dict:
        undefined: dict[str, str] = {}
        for p in reg.per_agent:
            for m, why in p.undefined.items():
                undefined.setdefault(m, f"agent {p.agent}: {why}")
        if not reg.per_agent:  # a scene of agent A alone: nothing to register
            for m in ("rot_deg", "tdir_deg", "scale_err"):
                undefined[m] = "the scene has no agent other than the reference A"
        if not math.isfinite(reg.ate_rmse):
            undefined["ate_rmse"] = reg.note or "ATE undefined"

        # a scene metric is defined only when it is for every agent (a mean over part of them
        # would compare differently with other scenes)
        def scene_mean(m: str) -> float | None:
            return None if m in undefined else _mean(getattr(p, m) for p in reg.per_agent)

        return {
            "rot_deg": scene_mean("rot_deg"),
            "tdir_deg": scene_mean("tdir_deg"),
            "scale_err": scene_mean("scale_err"),
            "ate_rmse": _nan_to_none(reg.ate_rmse),
            "ate_num_poses": reg.ate_num_poses,
            "frames_without_pose": reg.frames_without_pose,
            "ate_rmse_registered": _nan_to_none(reg.ate_rmse_registered),
            "registered_fraction": _mean(reg.registered_fraction.values()),
            "missing": any(p.missing for p in reg.per_agent),
            "per_agent": {
                p.agent: {
                    "rot_deg": _nan_to_none(p.rot_deg),
                    "tdir_deg": _nan_to_none(p.tdir_deg),
                    "scale_err": _nan_to_none(p.scale_err),
                    "registration_induced_rmse": _nan_to_none(p.induced_rmse),
                    "registered_fraction": reg.registered_fraction.get(p.agent),
                    "missing": p.missing,
                    **({"undefined": dict(p.undefined)} if p.undefined else {}),
                }
                for p in reg.per_agent
            },
            **({"undefined": undefined} if undefined else {}),
            **({"note": reg.note} if reg.note else {}),
        }

    @classmethod
    def _agents_summary(cls, keys: list[str], by_scene: dict, groups: dict) -> dict:
        """`splits.<split>.by_agents.<N>`: the split summary over its scenes of N agents, and in
        its registration `per_agent.<X>.<metric>`: each agent's values over those scenes."""
        out = cls._split_summary(keys, by_scene, groups)
        agents = sorted({a for k in keys for a in by_scene[k]["registration"]["per_agent"]})
        per_agent = {}
        for a in agents:
            pa = [
                by_scene[k]["registration"]["per_agent"][a]
                for k in keys
                if a in by_scene[k]["registration"]["per_agent"]
            ]
            per_agent[a] = {}
            for m in PER_AGENT_METRICS:
                vals = [p.get(m) for p in pa]
                per_agent[a][m] = {
                    "mean": _mean(vals),
                    "median": _median(vals),
                    "num_undefined": sum(v is None for v in vals),
                }
        out["registration"]["per_agent"] = per_agent
        return out

    @staticmethod
    def _split_summary(keys: list[str], by_scene: dict, groups: dict) -> dict:
        reg = {}
        for m in ("rot_deg", "tdir_deg", "scale_err", "ate_rmse", "ate_rmse_registered", "registered_fraction"):
            vals = [by_scene[k]["registration"][m] for k in keys]
            reg[m] = {"mean": _mean(vals), "median": _median(vals), "num_undefined": sum(v is None for v in vals)}
        ref: dict[str, dict] = {}
        settings = sorted({s for (k, s, _) in groups if k in keys})
        for s in settings:
            for mask in MASK_TYPES:
                per = [by_scene[k]["referring"][s][mask] for k in keys if mask in by_scene[k]["referring"].get(s, {})]
                pooled = _seg_stats([r for k in keys for r in groups.get((k, s, mask), [])])
                entry = {
                    "mIoU": _mean(p["mIoU"] for p in per),
                    "mAcc": _mean(p["mAcc"] for p in per),
                    "acc50": _mean(p["acc50"] for p in per),
                    "num_scenes": len(per),
                    "num_queries": pooled["num_queries"],
                    "num_missing": pooled["num_missing"],
                    "pooled": {"mIoU": pooled["mIoU"], "mAcc": pooled["mAcc"], "oIoU": pooled["oIoU"]},
                    "breakdown": {},
                }
                # breakdowns: macro over the scenes that have queries of that group
                for name in BREAKDOWNS:
                    vals = sorted({v for p in per for v in p["breakdown"][name]}, key=_group_order)
                    entry["breakdown"][name] = {
                        v: {
                            "mIoU": _mean(p["breakdown"][name][v]["mIoU"] for p in per if v in p["breakdown"][name]),
                            "mAcc": _mean(p["breakdown"][name][v]["mAcc"] for p in per if v in p["breakdown"][name]),
                            "num_scenes": sum(v in p["breakdown"][name] for p in per),
                            "num_queries": sum(
                                p["breakdown"][name][v]["num_queries"] for p in per if v in p["breakdown"][name]
                            ),
                        }
                        for v in vals
                    }
                ref.setdefault(s, {})[mask] = entry
        return {"num_scenes": len(keys), "registration": reg, "referring": ref}

    # ------------------------------------------------------------------ summarize

    def summarize(self) -> str:
        if self.results is None:
            self.accumulate()
        return format_results_table(self.results)

    # ------------------------------------------------------------------ write

    def per_query_csv(self) -> str:
        buf = _io.StringIO()
        fields = list(QueryRecord.__dataclass_fields__)
        wr = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
        wr.writeheader()
        for r in self.query_records:
            d = asdict(r)
            d["iou"] = f"{r.iou:.6f}"
            wr.writerow(d)
        return buf.getvalue()

    def write(self, out_dir: str | os.PathLike, overwrite: bool = True) -> Path:
        """Write results.json and per_query.csv into `out_dir` as one unit (docs/FORMAT.md §1.1):
        the folder is built aside and exchanged with the old one in a step, so it always holds
        one run's pair. An existing folder is replaced only if it is an earlier results folder."""
        if self.results is None:
            self.accumulate()
        out = Path(out_dir)
        text = dumps_json(self.results)  # fails before anything is written
        csv_text = self.per_query_csv()
        try:
            with atomic_directory(out, overwrite=overwrite, replaceable=not_a_results_folder) as tmp:
                atomic_write_text(tmp / "per_query.csv", csv_text)
                atomic_write_text(tmp / "results.json", text)
        except IOFormatError as e:
            raise EvaluationError(f"--out {e}") from None
        except OSError as e:
            raise EvaluationError(f"--out {out}: cannot write there ({e.strerror or e})") from None
        return out


#: What a results folder holds (and the plots and tables `coquad leaderboard` may put next to it).
RESULTS_FILES = ("results.json", "per_query.csv")


def not_a_results_folder(path: Path) -> str | None:
    """Why `path` may not be replaced by a results folder (None: it is empty or an earlier one)."""
    names = {p.name for p in path.iterdir()}
    if not names:
        return None
    if "results.json" not in names:
        return "it is not empty and holds no results.json (not an earlier results folder)"
    other = sorted(names - set(RESULTS_FILES))  # dot-files too: a .git is not ours to erase
    if other:
        return f"it holds files that are not results ({', '.join(other[:3])})"
    return None


def _fmt(x: Any, pct: bool = False, nd: int = 3) -> str:
    if x is None:
        return "—"
    return f"{100 * x:.1f}" if pct else f"{x:.{nd}f}"


def format_results_table(results: dict) -> str:
    """A plain-text table of one results.json: registration and referring per scene, split means."""
    lines = [f"method: {results['method']['name']} ({results['method']['track']})"]
    scenes = results["scenes"]
    hdr = f"{'scene':<12} {'Rot°':>8} {'T-dir°':>8} {'ATE m':>8}"
    settings = []
    for s in scenes.values():
        for k in s["referring"]:
            if k not in settings:
                settings.append(k)
    settings = sorted(settings, key=lambda s: (s != "fused", s))
    for s in settings:
        hdr += f" {s + ' mIoU':>11} {s + ' mAcc':>11}"
    lines.append(hdr)
    lines.append("-" * len(hdr))
    for key, s in scenes.items():
        r = s["registration"]
        row = f"{key:<12} {_fmt(r['rot_deg']):>8} {_fmt(r['tdir_deg']):>8} {_fmt(r['ate_rmse']):>8}"
        for st in settings:
            a = s["referring"].get(st, {}).get("amodal")
            row += f" {_fmt(a and a['mIoU'], True):>11} {_fmt(a and a['mAcc'], True):>11}"
        lines.append(row)

    def mean_row(label: str, sp: dict) -> str:
        r = sp["registration"]
        row = (
            f"{label:<12} {_fmt(r['rot_deg']['mean']):>8} {_fmt(r['tdir_deg']['mean']):>8} "
            f"{_fmt(r['ate_rmse']['mean']):>8}"
        )
        for st in settings:
            a = sp["referring"].get(st, {}).get("amodal")
            row += f" {_fmt(a and a['mIoU'], True):>11} {_fmt(a and a['mAcc'], True):>11}"
        return row

    for split, sp in results["splits"].items():
        lines.append("-" * len(hdr))
        lines.append(mean_row(split + " mean", sp))
        # scenes of other than two agents: the split's means per agent count too
        for n, group in sp.get("by_agents", {}).items():
            lines.append(mean_row(f"  {n} agent{'' if n == '1' else 's'}", group))
    lines.append("mIoU / mAcc in %, amodal masks (official); mAcc = IoU > 0.25. Lower is better for Rot, T-dir, ATE.")
    miss = results["missing"]
    if miss["transforms"] or any(miss["predictions"].values()):
        parts = []
        if miss["transforms"]:
            parts.append(f"{len(miss['transforms'])} transform(s) missing (scored as identity)")
            if any("by_agents" in sp for sp in results["splits"].values()):
                # with more than two agents, which ones (a two-agent table says as it always did)
                parts[-1] += f": {', '.join(miss['transforms'])}"
        for s, n in sorted(miss["predictions"].items()):
            if n:
                parts.append(f"{s}: {n}/{miss['queries_per_setting'].get(s, '?')} predictions missing (scored 0)")
        lines.append("missing: " + "; ".join(parts))
    return "\n".join(lines)


def evaluate(
    dataset_root: str | os.PathLike,
    submission_path: str | os.PathLike,
    out_dir: str | os.PathLike | None = None,
    scene_keys: list[str] | None = None,
    progress: bool = False,
    allow_modified: bool = False,
    evaluated_at: str | None = None,
) -> dict:
    """Load, evaluate, accumulate and (if `out_dir`) write; returns the results dict."""
    return _evaluate_one(dataset_root, submission_path, out_dir, scene_keys, progress, allow_modified, evaluated_at)[0]


def _evaluate_one(
    dataset_root, submission_path, out_dir, scene_keys, progress, allow_modified, evaluated_at, dataset_label=None
) -> tuple[dict, list[str], Path | None]:
    """The four steps on one submission: (results, the files that differ from the manifest, the
    results folder written or None). `dataset_label`: recorded as `dataset.root` instead."""
    from coquad.submission import load_submission

    ds = Dataset(dataset_root)
    with load_submission(submission_path) as sub:
        ev = Evaluator(ds, sub, scene_keys, progress=progress, allow_modified=allow_modified, evaluated_at=evaluated_at)
        ev.load().evaluate()
        res = ev.accumulate()
        if dataset_label is not None:
            res["dataset"]["root"] = dataset_label
        out = ev.write(out_dir) if out_dir is not None else None
    return res, list(ev.modified_files), out


# --------------------------------------------------------------------------- one task per submission


def evaluate_task(
    dataset_root: str,
    submission_path: str,
    out_dir: str,
    scene_keys: list[str] | None,
    allow_modified: bool,
    evaluated_at: str,
    progress: bool = False,
    dataset_label: str | None = None,
) -> dict:
    """One submission's task (`coquad.executor.Task`): load, evaluate, accumulate and write its
    results folder `out_dir`. `dataset_label` is the dataset path as the user gave it, recorded
    as `dataset.root` in place of the (absolute) path the task read, so that a Ray task writes
    what a local run does. Returns a summary for the driver (it pickles: strings and lists)."""
    res, modified, out = _evaluate_one(
        dataset_root, submission_path, out_dir, scene_keys, progress, allow_modified, evaluated_at, dataset_label
    )
    return {
        "method": res["method"]["name"],
        "track": res["method"]["track"],
        "modified_files": modified,
        "table": format_results_table(res),
        "out": str(out),
    }


def results_name(submission: str | os.PathLike) -> str:
    """The name of a submission's results folder among several: its folder's name, a .zip's
    stem, or the folder of a submission.json given itself."""
    p = Path(os.path.abspath(submission))  # abspath: `.` and `..` have the folder's real name
    if p.is_file():
        return p.parent.name if p.name == "submission.json" else p.stem
    return p.name


def results_names(submissions: list[str]) -> list[str]:
    """`results_name` of each submission, refused (EvaluationError, one line) when two would
    share a folder (also by case: a case-insensitive file system would merge them) or a name
    cannot be a visible folder name."""
    names = [results_name(s) for s in submissions]
    seen: dict[str, str] = {}
    for s, n in zip(submissions, names, strict=True):
        if not n or n.startswith("."):
            raise EvaluationError(
                f"--submission {s}: its results folder would be named {n!r}, which is hidden or empty "
                "(several submissions are written to folders named after them); rename it"
            )
        key = n.casefold()
        if key in seen:
            raise EvaluationError(
                f"--submission {seen[key]} and {s} would both be written to the results folder {n!r} "
                "(named after the submission's folder, .zip stem, or the folder of its submission.json); "
                "rename one"
            )
        seen[key] = s
    return names


def not_a_results_collection(path: Path) -> str | None:
    """Why `path` may not be replaced by a folder of results folders (None: it is empty or an
    earlier one: every entry a results folder)."""
    entries = sorted(path.iterdir())
    if "results.json" in {e.name for e in entries}:
        return "it is the results folder of one submission, not a folder of results folders"
    for e in entries:
        if e.is_symlink() or not e.is_dir() or e.name.startswith("."):
            return f"it holds {e.name}, which is not a results folder (not an earlier results collection)"
        if why := not_a_results_folder(e):
            return f"{e.name}: {why}"
    return None


class _NothingEvaluated(Exception):
    """Every submission failed: the collection is not written (an old one stays as it was)."""


def _nearest_folder(path: Path) -> Path:
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def evaluate_submissions(
    dataset_root: str | os.PathLike,
    submissions: list[str],
    out_dir: str | os.PathLike,
    executor=None,
    scene_keys: list[str] | None = None,
    allow_modified: bool = False,
    evaluated_at: str | None = None,
    progress: bool = True,
    task_cpus: float = TASK_CPUS,
    task_memory_bytes: int = TASK_MEMORY_BYTES,
) -> list:
    """Evaluate each submission as a task on `executor` (default: this process); one Outcome per
    submission, keyed by its results folder name, in submission order.

    One submission: `out_dir` is its results folder, written as `Evaluator.write` does; run in
    this process its error is raised (as it always was), elsewhere it is a failed Outcome.
    Several: `out_dir` holds one results folder per submission (`results_names`), built aside
    and put in place whole (an earlier collection is replaced), with the folders of the
    submissions that succeeded; when none did, nothing is written. `evaluated_at` (default
    `evaluation_time()`) is stamped on every results.json of the run."""
    from coquad.executor import LocalExecutor, Outcome, Task

    ex = executor if executor is not None else LocalExecutor()
    stamp = evaluated_at or evaluation_time()
    one = len(submissions) == 1
    names = [results_name(submissions[0])] if one else results_names(submissions)
    here = ex.in_process

    def where(p) -> str:  # a Ray worker's working folder is not ours: absolute paths there
        return str(p) if here else os.path.abspath(p)

    label = str(Path(dataset_root))  # what results.json records, whoever reads the files

    def tasks(folder_of) -> list:
        return [
            Task(
                n,
                evaluate_task,
                (
                    where(dataset_root),
                    where(s),
                    where(folder_of(n)),
                    scene_keys,
                    allow_modified,
                    stamp,
                    progress and here and one,  # per-scene bars only where they are not under the run's
                    label,
                ),
                num_cpus=task_cpus,
                memory_bytes=task_memory_bytes,
            )
            for n, s in zip(names, submissions, strict=True)
        ]

    shared = {"the dataset": dataset_root}
    shared.update({f"the submission {n}": s for n, s in zip(names, submissions, strict=True)})
    out = Path(out_dir)
    if one:
        (task,) = tasks(lambda n: out)
        if here:
            return [Outcome(task.key, evaluate_task(*task.args))]
        ex.check_shared(shared, writable=_nearest_folder(out.parent))
        return ex.map([task], desc="evaluate", unit="submission", progress=False)
    outcomes: list = []
    try:
        with atomic_directory(out, overwrite=True, replaceable=not_a_results_collection) as tmp:
            ex.check_shared(shared, writable=tmp)
            outcomes = ex.map(tasks(lambda n: tmp / n), desc="evaluate", unit="submission", progress=progress)
            ok = {o.key for o in outcomes if o.ok}
            for e in tmp.iterdir():  # what a failed or killed task left (a dot-named partial folder)
                if e.name in ok:
                    continue
                if e.is_dir() and not e.is_symlink():
                    shutil.rmtree(e, ignore_errors=True)
                else:
                    e.unlink()
            if not ok:
                raise _NothingEvaluated
    except _NothingEvaluated:
        pass
    except IOFormatError as e:
        raise EvaluationError(f"--out {e}") from None
    return outcomes
