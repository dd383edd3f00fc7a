"""CoRef-GS for more than two robots (docs/METHOD.md §6): the overlap graph found, synchronised,
refined agent by agent.

1. **Pairwise coarse Sim(3)** (`coarse`, unchanged) on every pair of agents. A pair whose
   cross-agent image pairs do not verify gives no edge: the method finds the overlap graph from
   its own image matching and never reads the truth's graph in scene.json. On the rgb track
   each pair's lifted-match Sim(3) (`point_align`) replaces its coarse one where accepted.
2. **Synchronisation** (`coquad.synchronization.synchronize_sim3`): a robust spanning-tree
   initialisation, the edges inconsistent with it rejected, a Sim(3) pose graph over the rest;
   each edge weighted by the inliers of its kept image pairs.
3. **Refinement** (`refine`, the paper's L_CAA), over the graph in one of two ways, measured in
   docs/METHOD.md §6: "pairs" (the default) refines every kept pair of maps on that pair's
   verified views and synchronises the refined pairs again; "sequential" refines each agent in
   breadth-first order from A onto the union of the maps already placed in A's frame.

With two agents `run.register_scene` keeps the paper's two-map path; this module is for N ≥ 3.
"""

from __future__ import annotations

import time
from itertools import combinations
from pathlib import Path

from coquad.geometry import Sim3


def coarse_edges(scene, cfg, progress: bool = False) -> tuple[list, dict, dict]:
    """Coarse Sim(3) of every pair of agents (X, Y), X before Y: the synchronisation's edges
    (Y → X, weighted by the inliers of the kept image pairs), the CoarseResult per pair that
    gave one, and stats per pair (`failed` where none)."""
    from coquad.synchronization import PairwiseSim3
    from methods.corefgs import coarse

    edges, results, stats = [], {}, {}
    for x, y in combinations(scene.agents, 2):
        try:
            co = coarse.main(scene, cfg.coarse, (x, y), progress)
        except coarse.CoarseAlignmentError as e:
            stats[f"{x}-{y}"] = {"failed": str(e)}
            continue
        weight = float(sum(p.num_inliers for p in co.pairs))
        if weight <= 0:
            stats[f"{x}-{y}"] = {"failed": "no kept image pair", **co.stats}
            continue
        edges.append(PairwiseSim3(y, x, co.S_B_to_A, weight))
        results[(x, y)] = co
        stats[f"{x}-{y}"] = {**co.stats, "weight": weight, f"S_{y}_to_{x}": co.S_B_to_A.to_json()}
    return edges, results, stats


def _point_align_edges(scene, cfg, edges: list, pair_results: dict) -> tuple[list, dict]:
    """The rgb track: each pair's coarse Sim(3) replaced by its lifted-match Sim(3) where that is
    accepted (`point_align`, as for two agents: docs/METHOD.md §5.2 step 4), before the
    synchronisation; the edges' weights are kept."""
    from coquad.synchronization import PairwiseSim3
    from methods.corefgs import point_align

    out, stats = [], {}
    for e in edges:
        x, y = e.dst, e.src  # the edge Y → X of the pair (X, Y)
        pa = point_align.main(scene, pair_results[(x, y)].pairs, e.S_src_to_dst, cfg.point_align, (x, y))
        out.append(PairwiseSim3(e.src, e.dst, pa.S_B_to_A, e.weight))
        stats[f"{x}-{y}"] = pa.stats
    return out, stats


def _bfs_order(agents: list[str], kept: list[tuple[str, str]], S_to_A: dict) -> list[str]:
    """A first, then each agent reached over the kept edges, nearest first (ties by letter)."""
    nbrs: dict[str, set[str]] = {a: set() for a in agents}
    for s, d in kept:
        nbrs[s].add(d)
        nbrs[d].add(s)
    order, frontier = ["A"], ["A"]
    while frontier:
        nxt = sorted({n for f in frontier for n in nbrs[f]} - set(order))
        nxt = [n for n in nxt if n in S_to_A]
        order += nxt
        frontier = nxt
    return order


#: how the refinement covers the graph (docs/METHOD.md §6, measured there): "pairs" refines every
#: kept pair of maps and synchronises the refined pairs again; "sequential" refines each agent in
#: turn onto the maps already placed
REFINE_GRAPHS = ("pairs", "sequential")
DEFAULT_REFINE_GRAPH = "pairs"


def _pair_views(scene, co, S_p: Sim3, S_q: Sim3, p: str, q: str) -> list:
    """The cameras of a pair's verified image pairs, from both agents, in A's frame."""
    Tp, Tq = scene.poses(p), scene.poses(q)
    views = [S_p.apply_to_pose(Tp.pose(g.frame_a)).matrix() for g in co.pairs]
    return views + [S_q.apply_to_pose(Tq.pose(g.frame_b)).matrix() for g in co.pairs]


def _refine_sequential(scene, cfg, maps, pair_results, sync, S_to_A, est_scale, progress):
    """Each agent in breadth-first order, refined onto the union of the maps already placed."""
    from methods.corefgs import refine

    kept = set(sync.kept) | {(d, s) for s, d in sync.kept}
    S_all = {"A": Sim3.identity(), **S_to_A}
    target, placed, stats = maps["A"].gmap, ["A"], {}
    for x in _bfs_order(list(scene.agents), sync.kept, S_all)[1:]:
        views = []
        for (p, q), co in pair_results.items():
            if x in (p, q) and (p, q) in kept and (q if p == x else p) in placed:
                views += _pair_views(scene, co, S_all[p], S_all[q], p, q)
        if views:
            rr = refine.main(
                target, maps[x].gmap, S_all[x], views, scene.camera("A"), cfg.refine_conf, est_scale, progress
            )
            S_all[x] = rr.S_B_to_A
            stats[x] = {**rr.stats, "onto": list(placed)}
        target = target.concat(maps[x].gmap.transformed(S_all[x], target.frame))
        placed.append(x)
    return {x: S_all[x] for x in S_to_A}, stats


def _refine_pairs(scene, cfg, maps, pair_results, sync, S_to_A, est_scale, progress):
    """Every kept pair (X, Y): Y's map refined onto X's from the synchronised S_Y_to_X, on that
    pair's views; then the refined pairs synchronised again (initialised at the coarse solution's
    graph, the same weights)."""
    from coquad.synchronization import PairwiseSim3, synchronize_sim3
    from methods.corefgs import refine

    S_all = {"A": Sim3.identity(), **S_to_A}
    kept = {frozenset(e) for e in sync.kept}
    edges, stats = [], {}
    for (x, y), co in pair_results.items():
        if frozenset((x, y)) not in kept:
            continue
        S_y_to_x = S_all[x].inverse() @ S_all[y]
        # the views in X's frame: X's cameras as they are, Y's moved by S_Y_to_X (as for two agents)
        views = _pair_views(scene, co, Sim3.identity(), S_y_to_x, x, y)
        rr = refine.main(
            maps[x].gmap, maps[y].gmap, S_y_to_x, views, scene.camera(x), cfg.refine_conf, est_scale, progress
        )
        w = float(sum(p.num_inliers for p in co.pairs))
        edges.append(PairwiseSim3(y, x, rr.S_B_to_A, w))
        stats[f"{x}-{y}"] = rr.stats
    resync = synchronize_sim3(edges, list(scene.agents), "A", estimate_scale=est_scale)
    S_new = {x: resync.S_to_reference[x] for x in S_to_A if x in resync.S_to_reference}
    # an agent the refined pairs no longer reach keeps its coarse transform
    S_new = {x: S_new.get(x, S_to_A[x]) for x in S_to_A}
    info = {
        "kept": [list(e) for e in resync.kept],
        "rejected": [list(e) for e in resync.rejected],
        "unreached": list(resync.unreached),
        **resync.stats,
    }
    return S_new, stats, info


def register_agents(
    scene, cfg, progress: bool = False, maps_dir: Path | None = None, refine_graph: str = DEFAULT_REFINE_GRAPH
) -> dict:
    """Maps, coarse pairs, synchronised and (stage full) refined `S_to_A` (agent X → S_X_to_A)
    for a scene of three or more agents; the same stats keys as `run.register_scene` where they
    apply, plus `pairwise` and `synchronization`. An agent no kept edge reaches has no transform
    (scored as missing)."""
    from coquad.synchronization import synchronize_sim3
    from methods.corefgs import coarse, mapping

    if refine_graph not in REFINE_GRAPHS:
        raise ValueError(f"refine_graph must be one of {REFINE_GRAPHS}, got {refine_graph!r}")
    agents = list(scene.agents)
    times, out = {}, {"scene": scene.key}
    t0 = time.time()
    est_scale = not coarse.scene_has_metric_depth(scene, agents)
    edges, pair_results, pair_stats = coarse_edges(scene, cfg, progress)
    times["coarse"] = time.time() - t0
    out["pairwise"] = pair_stats
    if not edges:
        raise coarse.CoarseAlignmentError(f"{scene.key}: no pair of agents verified a coarse alignment")
    if cfg.stage == "full" and cfg.point_align is not None and getattr(scene, "track", None) == "rgb":
        t = time.time()
        edges, out["point_align"] = _point_align_edges(scene, cfg, edges, pair_results)
        times["point_align"] = time.time() - t
    t = time.time()
    sync = synchronize_sim3(edges, agents, "A", estimate_scale=est_scale)
    times["synchronization"] = time.time() - t
    S_to_A = {a: S for a, S in sync.S_to_reference.items() if a != "A"}
    out["S_coarse"] = dict(S_to_A)
    out["synchronization"] = {
        "kept": [list(e) for e in sync.kept],
        "rejected": [list(e) for e in sync.rejected],
        "unreached": list(sync.unreached),
        **sync.stats,
    }
    maps = {}
    if cfg.stage == "full" or cfg.save_maps or cfg.referring is not None:
        maps = mapping.agent_maps(scene, agents, cfg.mapping, progress, maps_dir if cfg.save_maps else None, times, out)
    if cfg.stage == "full":
        t = time.time()
        if refine_graph == "pairs":
            S_to_A, out["refine"], out["resynchronization"] = _refine_pairs(
                scene, cfg, maps, pair_results, sync, S_to_A, est_scale, progress
            )
        else:
            S_to_A, out["refine"] = _refine_sequential(
                scene, cfg, maps, pair_results, sync, S_to_A, est_scale, progress
            )
        times["refine"] = time.time() - t
    out["S_to_A"] = S_to_A
    out["maps"] = {ag: maps[ag].gmap for ag in maps}
    out["seconds"] = {**times, "total": time.time() - t0}
    return out
