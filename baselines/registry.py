"""The runnable baselines, by name, each with named configurations (as hloc's `confs`).

    BASELINES["icp"].run(scene, conf, init) -> SceneOutput

A baseline reads only the public part of a scene (`coquad.dataset.Scene`) and returns the JSON
body of that scene in a submission (registration and/or referring). Adding one = one function
and one `Baseline(...)` entry: the CLI (`coquad run baseline NAME`), `--conf` and `--set` pick it
up. The referring baselines (semantic-only, nearest-landmark, random-candidate) run on CoRef-GS's
maps, leaf semantics and candidates (methods/corefgs/referring.py) and differ from it only in
the rule that picks the answer, so a table row isolates what relation reasoning adds
(docs/BASELINES.md). They take T_B_to_A (with more than two agents: each `T_<X>_to_A` it has)
from `--init SUB` (a CoRef-GS output) and its saved maps when SUB has them. The registration
baselines register every pair of agents of such a scene and synchronise the pairs
(`_register_agents`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from coquad.confs import resolve_conf
from coquad.dataset import Scene
from coquad.errors import CoquadError
from coquad.geometry import Sim3


class BaselineError(CoquadError):
    """A baseline that cannot run: unknown name or configuration, unusable input."""


@dataclass
class SceneOutput:
    """What a baseline produced for one scene: `T_<X>_to_A` per agent X ≠ A (and later masks)."""

    transforms: dict[str, Sim3] = field(default_factory=dict)
    referring: dict[str, dict[str, Any]] = field(default_factory=dict)
    # per-agent diagnostics (fitness, time …); with more than two agents "pairs" and "sync" instead
    info: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict:
        reg = {f"T_{a}_to_A": T.to_json() for a, T in sorted(self.transforms.items())}
        body: dict[str, Any] = {"registration": reg}
        if self.referring:
            body["referring"] = self.referring
        return body


Runner = Callable[[Scene, dict, dict[str, Sim3]], SceneOutput]


@dataclass
class Baseline:
    name: str
    run: Runner
    confs: dict[str, dict]
    description: str
    inputs: list[str]
    default_conf: str = "default"

    def conf(self, conf: str | Mapping[str, Any] | None = None, overrides: Mapping[str, Any] | None = None) -> dict:
        """The settings of configuration `conf` (a name, a dict over the default conf, or None: the
        default; `coquad.confs.resolve_conf`), with `overrides` (`--set KEY=VALUE`) parsed to the
        type of the setting they replace."""
        c = resolve_conf(self.confs, conf, self.default_conf, what=f"baseline {self.name!r} configuration")
        for k, v in (overrides or {}).items():
            if k not in c:
                raise BaselineError(f"baseline {self.name!r}: unknown setting {k!r} (settings: {', '.join(sorted(c))})")
            if isinstance(c[k], (list, tuple, bool)):
                c[k] = _parse_like(c[k], v)
            else:
                try:
                    c[k] = type(c[k])(v)
                except ValueError:
                    raise BaselineError(
                        f"baseline {self.name!r}: {k} must be a {type(c[k]).__name__}, got {v!r}"
                    ) from None
        return c


def _parse_like(ref: Any, v: Any) -> Any:
    if isinstance(ref, bool):
        if isinstance(v, bool):
            return v
        s = str(v).lower()
        if s in ("1", "true", "yes", "on"):
            return True
        if s in ("0", "false", "no", "off"):
            return False
        raise BaselineError(f"expected a boolean, got {v!r}")
    if isinstance(ref, (list, tuple)):
        try:
            return tuple(float(x) for x in str(v).split(",") if x.strip())
        except ValueError:
            raise BaselineError(f"expected comma-separated numbers, got {v!r}") from None
    raise BaselineError(f"setting of type {type(ref).__name__} cannot be set from the command line")


# --------------------------------------------------------------------------- registration baselines

RGBD_INPUTS = ["depth", "poses.txt (local poses T_L_C)", "camera.json (intrinsics)"]


def _others(scene: Scene) -> list[str]:
    return [a for a in scene.agents if a != "A"]


def run_identity(scene: Scene, conf: dict, init: dict[str, Sim3]) -> SceneOutput:
    """`T_<X>_to_A = I` for every agent: the paper's RegGS (ID) starting point, no alignment."""
    return SceneOutput({a: Sim3.identity() for a in _others(scene)})


def _clouds(scene: Scene, conf: dict) -> dict:
    from baselines.clouds import backproject_agent

    return {
        a: backproject_agent(scene, a, conf["pixel_stride"], conf["frame_stride"], conf["max_depth_m"]).points
        for a in scene.agents
    }


def _schedule(conf: dict) -> list[tuple[float, float, int]]:
    return [(float(v), float(v) * conf["corr_factor"], int(conf["iterations"])) for v in conf["voxels_m"]]


def _pairs(scene: Scene) -> list[tuple[str, str]]:
    """Every pair of agents once, as (src, dst) with the later agent registered onto the earlier:
    (X, A) for every X ≠ A first, then (Y, X) for X < Y."""
    ags = ["A"] + [a for a in scene.agents if a != "A"]
    return [(y, x) for i, x in enumerate(ags) for y in ags[i + 1 :]]


#: What one pair's registration returns: T_src_to_dst, its weight (fitness, in [0, 1]) and info.
PairFn = Callable[[str, str, Sim3, bool], tuple[Sim3, float, dict]]


def _register_agents(
    scene: Scene, conf: dict, init: dict[str, Sim3], pair: PairFn, estimate_scale: bool
) -> SceneOutput:
    """Each agent onto A: with two agents, B's registration onto A is the answer (as before N
    agents); with more, every pair (`_pairs`) is registered, pairs whose weight (fitness) is
    under `min_pair_fitness` are dropped, and the rest are synchronised
    (`coquad.synchronization.synchronize_sim3`, conf `sync`) into T_X_to_A. Agents the kept
    pairs do not connect to A get no transform (the evaluation scores a missing one as identity).
    `init` starts the pairs (X, A) from init[X]; every other pair starts from the identity."""
    if len(scene.agents) <= 2:
        out = SceneOutput()
        for a in _others(scene):
            T, _w, info = pair(a, "A", init.get(a, Sim3.identity()), a in init)
            out.transforms[a] = T
            out.info[a] = info
        return out
    from coquad.synchronization import PairwiseSim3, synchronize_sim3

    edges, pairs, dropped = [], {}, []
    for src, dst in _pairs(scene):
        given = dst == "A" and src in init
        T, w, info = pair(src, dst, init[src] if given else Sim3.identity(), given)
        used = bool(w > 0 and w >= conf["min_pair_fitness"])
        pairs[f"{src}->{dst}"] = {**info, "weight": float(w), "used": used}
        if used:
            edges.append(PairwiseSim3(src, dst, T, float(w)))
        else:
            dropped.append(f"{src}->{dst}")
    r = synchronize_sim3(edges, scene.agents, "A", estimate_scale=estimate_scale, conf=conf["sync"])
    out = SceneOutput({a: S for a, S in r.S_to_reference.items() if a != "A"})
    name = lambda e: f"{e[0]}->{e[1]}"
    out.info["pairs"] = pairs
    out.info["sync"] = {
        "kept": [name(e) for e in r.kept],
        "rejected": [name(e) for e in r.rejected],
        "dropped": dropped,
        "unreached": r.unreached,
        "residuals": {name(e): v for e, v in r.residuals.items()},
        **r.stats,
    }
    return out


def _icp_pair(
    clouds: dict, src: str, dst: str, T0: Sim3, given: bool, conf: dict, key: str
) -> tuple[Sim3, float, dict]:
    """ICP of `src`'s cloud onto `dst`'s from T0: (T_src_to_dst, fitness, info)."""
    from baselines.icp import multiscale_icp

    t0 = time.perf_counter()
    if len(clouds[src]) < 6 or len(clouds[dst]) < 6:
        raise BaselineError(f"{key}: too few valid depth points for ICP (agent {src} or {dst})")
    res = multiscale_icp(clouds[src], clouds[dst], T0, _schedule(conf), conf["with_scale"], conf["tukey_factor"])
    info = {
        "fitness": res.fitness,
        "inlier_rmse_m": res.inlier_rmse,
        "iterations": res.iterations,
        "init": "given" if given else "identity",
        "seconds": time.perf_counter() - t0,
    }
    return res.T_dst_src, res.fitness, info


def run_icp(scene: Scene, conf: dict, init: dict[str, Sim3]) -> SceneOutput:
    """Multi-scale point-to-plane ICP of each agent's depth cloud onto A's, from `init` (identity
    when none is given). See `baselines.icp` for what is estimated (SE(3) unless with_scale).
    With more than two agents: every pair, synchronised (`_register_agents`)."""
    clouds = _clouds(scene, conf)
    scaled = conf["with_scale"] or any(abs(T.scale - 1.0) > 1e-12 for T in init.values())
    return _register_agents(
        scene,
        conf,
        init,
        lambda src, dst, T0, given: _icp_pair(clouds, src, dst, T0, given, conf, scene.key),
        estimate_scale=scaled,
    )


def _fpfh_prepare(clouds: dict, conf: dict, key: str) -> dict:
    from baselines.clouds import estimate_normals, voxel_downsample
    from baselines.fpfh import compute_fpfh

    v = float(conf["voxel_m"])
    prep = {}
    for a, pts in clouds.items():
        p = voxel_downsample(pts, v)
        if len(p) < 10:
            raise BaselineError(f"{key}: agent {a} has too few depth points for FPFH ({len(p)})")
        n = estimate_normals(p, conf["normal_radius_factor"] * v)
        prep[a] = (p, compute_fpfh(p, n, conf["feature_radius_factor"] * v, conf["feature_max_nn"]))
    return prep


def _fpfh_pair(clouds: dict, prep: dict, src: str, dst: str, conf: dict) -> tuple[Sim3, float, dict]:
    """FPFH + RANSAC of `src` onto `dst` (+ ICP): (T_src_to_dst, weight, info); the weight is the
    ICP fitness when refine_icp, else the RANSAC inlier ratio."""
    from baselines.fpfh import mutual_matches, ransac_registration
    from baselines.icp import multiscale_icp

    v = float(conf["voxel_m"])
    t0 = time.perf_counter()
    p, f = prep[src]
    pD, fD = prep[dst]
    m = mutual_matches(f, fD)
    rr = ransac_registration(p, pD, m, conf["ransac_corr_factor"] * v, conf["ransac_hypotheses"], seed=conf["seed"])
    T = rr.T_dst_src
    info = {"matches": rr.num_matches, "ransac_inliers": rr.num_inliers, "hypotheses": rr.hypotheses}
    weight = rr.num_inliers / max(rr.num_matches, 1)
    if conf["refine_icp"]:
        res = multiscale_icp(clouds[src], clouds[dst], T, _schedule(conf), False, conf["tukey_factor"])
        T = res.T_dst_src
        info.update(fitness=res.fitness, inlier_rmse_m=res.inlier_rmse)
        weight = res.fitness
    info["seconds"] = time.perf_counter() - t0
    return T, weight, info


def run_fpfh_ransac(scene: Scene, conf: dict, init: dict[str, Sim3]) -> SceneOutput:
    """FPFH + RANSAC global registration on the depth clouds, refined by point-to-plane ICP (no
    initial transform is used). With more than two agents: every pair, synchronised."""
    clouds = _clouds(scene, conf)
    prep = _fpfh_prepare(clouds, conf, scene.key)
    return _register_agents(
        scene, conf, {}, lambda src, dst, T0, given: _fpfh_pair(clouds, prep, src, dst, conf), estimate_scale=False
    )


# --------------------------------------------------------------------------- referring baselines


def _referring_runner(policy: str) -> Runner:
    def run(scene: Scene, conf: dict, init: dict[str, Sim3]) -> SceneOutput:
        from pathlib import Path

        from coquad.io import rle_encode
        from methods.corefgs import lifting, mapping, referring
        from methods.corefgs.gaussians import GaussianMap

        agents = list(scene.agents)
        others = [ag for ag in agents if ag != "A"]
        placed = [ag for ag in others if ag in init]
        two = agents == ["A", "B"]
        if not placed or (two and "B" not in init):
            need = "T_B_to_A" if two else f"T_<X>_to_A of some agent of {', '.join(others)}"
            raise BaselineError(
                f"{scene.key}: the referring baselines need {need}: pass --init SUB, a CoRef-GS "
                "output (coquad run corefgs) that registered this scene"
            )
        t0 = time.perf_counter()
        maps = {}
        saved = Path(conf["maps_from"]) / "maps" / scene.key if conf["maps_from"] else None
        for ag in agents:
            if saved is not None and (saved / f"{ag}.npz").is_file():
                gm = GaussianMap.load_npz(saved / f"{ag}.npz")
                gm.leaf_ids = lifting.main(gm, scene, ag)  # the current leaf lifting, whatever the run used
            else:
                gm = mapping.main(scene, ag, conf["mapping"]).gmap
            maps[ag] = gm
        models = referring.load_models()
        rconf = {**resolve_conf(referring.confs, conf["referring"], what="referring conf"), "policy": policy}
        if two:  # the paper's two maps, exactly as before N agents
            r = referring.answer_scene(scene, maps, init["B"], models, rconf)
        else:  # every agent placed by --init, its map in the fused one (docs/METHOD.md §6)
            S_to_A = {ag: init[ag] for ag in placed}
            r = referring.answer_scene(scene, maps, S_to_A, models, rconf, settings=(*agents, "fused"))
        out = SceneOutput({ag: init[ag] for ag in placed})
        out.referring = {s: {q: rle_encode(m) for q, m in ms.items()} for s, ms in r["masks"].items()}
        n_inst = r["stats"]["instances"]
        if two:
            out.info["B"] = {
                "seconds": time.perf_counter() - t0,
                "maps": "saved" if saved is not None else "built",
                "instances_A": n_inst["A"],
                "instances_B": n_inst["B"],
            }
        else:  # one entry of diagnostics (the scene's line prints each entry's fields)
            out.info["referring"] = {
                "seconds": time.perf_counter() - t0,
                "maps": "saved" if saved is not None else "built",
                "placed": ["A", *placed],
                "fused": r["stats"]["fusion"].get("fused_agents", []),
                **{f"instances_{ag}": n for ag, n in n_inst.items()},
            }
        return out

    return run


_REFERRING_CONF = {
    "default": {"maps_from": "", "mapping": "default", "referring": "default"},
    "fast": {"maps_from": "", "mapping": "fast", "referring": "fast"},
}
REFERRING_INPUTS = [
    "rgb",
    "depth",
    "poses.txt",
    "masks2d",
    "camera.json",
    "query views",
    "T_B_to_A and maps of the --init CoRef-GS run",
]

_CLOUD = {"pixel_stride": 4, "frame_stride": 1, "max_depth_m": 8.0}
#: More than two agents (`_register_agents`): the least fitness of a pair that is used, and the
#: synchronisation conf (a name of `coquad.synchronization.confs`).
_MULTI = {"min_pair_fitness": 0.3, "sync": "default"}

BASELINES: dict[str, Baseline] = {
    "identity": Baseline(
        "identity",
        run_identity,
        {"default": {}},
        "T_B_to_A = identity (no alignment; the RegGS (ID) starting point)",
        [],
    ),
    "icp": Baseline(
        "icp",
        run_icp,
        {
            "default": {
                **_CLOUD,
                "voxels_m": (0.2, 0.1, 0.05),
                "corr_factor": 4.0,
                "iterations": 30,
                "with_scale": False,
                "tukey_factor": 1.0,
                **_MULTI,
            },
            "fine": {
                **_CLOUD,
                "pixel_stride": 2,
                "voxels_m": (0.1, 0.05, 0.025),
                "corr_factor": 3.0,
                "iterations": 40,
                "with_scale": False,
                "tukey_factor": 1.0,
                **_MULTI,
            },
            "sim3": {
                **_CLOUD,
                "voxels_m": (0.2, 0.1, 0.05),
                "corr_factor": 4.0,
                "iterations": 30,
                "with_scale": True,
                "tukey_factor": 1.0,
                **_MULTI,
            },
        },
        "point-to-plane ICP on the depth clouds (from identity, or from --init)",
        RGBD_INPUTS,
    ),
    "fpfh-ransac": Baseline(
        "fpfh-ransac",
        run_fpfh_ransac,
        {
            "default": {
                **_CLOUD,
                "voxel_m": 0.1,
                "normal_radius_factor": 2.5,
                "feature_radius_factor": 5.0,
                "feature_max_nn": 100,
                "ransac_corr_factor": 1.5,
                "ransac_hypotheses": 20000,
                "seed": 0,
                "refine_icp": True,
                "voxels_m": (0.1, 0.05),
                "corr_factor": 3.0,
                "iterations": 30,
                "tukey_factor": 1.0,
                **_MULTI,
            }
        },
        "FPFH features + RANSAC global registration, refined by point-to-plane ICP",
        RGBD_INPUTS,
    ),
    "semantic-only": Baseline(
        "semantic-only",
        _referring_runner("semantic-only"),
        _REFERRING_CONF,
        "referring: the most relevant in-view candidate of the target phrase, no relation reasoning "
        "(CoRef-GS maps and semantics; --init a CoRef-GS run)",
        REFERRING_INPUTS,
    ),
    "nearest-landmark": Baseline(
        "nearest-landmark",
        _referring_runner("nearest-landmark"),
        _REFERRING_CONF,
        "referring: the target-phrase candidate nearest (3D) to the landmark-phrase candidate "
        "(CoRef-GS maps and semantics; --init a CoRef-GS run)",
        REFERRING_INPUTS,
    ),
    "random-candidate": Baseline(
        "random-candidate",
        _referring_runner("random-candidate"),
        _REFERRING_CONF,
        "referring: a random in-view candidate of the target phrase (CoRef-GS maps and semantics; "
        "--init a CoRef-GS run)",
        REFERRING_INPUTS,
    ),
}


def get(name: str) -> Baseline:
    if name not in BASELINES:
        raise BaselineError(f"unknown baseline {name!r} (baselines: {', '.join(BASELINES)})")
    return BASELINES[name]
