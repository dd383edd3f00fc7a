"""`coquad generate --agents N`: regions and the overlap graph for N robots, a generated 3-robot
scene (folders, queries from every robot, cooperative kinds, the overlap graph, `coquad check`),
the option's refusals, and the default being byte for byte `--agents 2` (small and fast)."""

import json

import numpy as np
import pytest
from conftest import assert_refused, run_cli, tree_digest
from scipy import ndimage

from coquad.clikit import is_available
from coquad.dataset import Dataset, DatasetError, QueryTruth, SceneInfo
from coquad.io import rle_decode
from sim_scenes.generate import GenerateConfig, GenerateError, agent_names, stage_rngs
from sim_scenes.layout import make_layout
from sim_scenes.paths import edge_min_fraction, plan_paired_paths
from sim_scenes.splits import SPLITS

# find_spec, not importorskip: importing mujoco here would bind it to no GL backend before
# sim_scenes.render chooses one (it must come first)
needs_mujoco = pytest.mark.skipif(not is_available("mujoco"), reason="needs mujoco (the sim extra)")

TINY = ("--resolution", "64x48", "--frames", "12", "--query-views", "3", "--motion", "kinematic", "--quiet")


def _edges(regions: dict, free: np.ndarray, threshold: float) -> list:
    """The overlap graph recomputed from regions: [X, Y, |X ∩ Y| / |free|] at or above the threshold."""
    names, n_free = sorted(regions), int(free.sum())
    out = []
    for i, x in enumerate(names):
        for y in names[i + 1 :]:
            f = int((regions[x] & regions[y]).sum()) / n_free
            if f >= threshold:
                out.append([x, y, f])
    return out


def _connected(names, edges) -> bool:
    reach, todo = {names[0]}, [names[0]]
    while todo:
        a = todo.pop()
        for x, y, _ in edges:
            for p, q in ((x, y), (y, x)):
                if p == a and q not in reach:
                    reach.add(q)
                    todo.append(q)
    return reach == set(names)


@pytest.mark.parametrize("n", [3, 4, 8])
def test_plan_for_n_agents_gives_walkable_overlapping_regions_and_a_connected_graph(n):
    d = SPLITS["sim"][0]
    rngs = stage_rngs(d, 0)
    plan = plan_paired_paths(make_layout(rngs["layout"], d.room_type), rngs["paths"], agents=agent_names(n))
    names = list(agent_names(n))
    assert plan.agents == names and sorted(plan.region) == names
    union = np.zeros_like(plan.free)
    for a in names:
        r = plan.region[a]
        assert r.any() and not (r & ~plan.free).any()
        union |= r
        # walkable: one connected piece (8-connected, as the planner's grid graph)
        assert ndimage.label(r, structure=np.ones((3, 3)))[1] == 1, a
        for p in plan.waypoints[a]:
            rc = plan.xy_cell(p)[0]
            assert plan.free[rc[0], rc[1]]
    assert (union == plan.free).all()  # the regions cover the free floor
    edges = _edges(plan.region, plan.free, edge_min_fraction(n))
    assert [list(e) for e in plan.overlap_edges()] == edges
    assert _connected(names, edges)
    for a in names:  # every robot overlaps at least one other
        assert any(a in e[:2] for e in edges)
    g = plan.overlap_graph()
    assert g["edges"] == edges and g["edge_min_fraction"] == edge_min_fraction(n)
    n_free = int(plan.free.sum())
    assert g["region_fraction"] == {a: int(plan.region[a].sum()) / n_free for a in names}


def test_config_and_records_of_n_agents():
    assert "agents" not in GenerateConfig().to_json()  # two robots: the config as before
    assert GenerateConfig(agents=3).to_json()["agents"] == 3
    for bad in (1, 9):
        with pytest.raises(GenerateError, match="agents"):
            GenerateConfig(agents=bad)
    graph = {"edges": [["A", "B", 0.2], ["B", "C", 0.1]], "region_fraction": {"A": 0.5, "B": 0.5, "C": 0.4}}
    info = SceneInfo("sim", "S1", "sim", 64, 48, {}, overlap_graph=graph)
    obj = info.to_json()
    obj["agents"] = {a: {"num_frames": 1, "num_query_views": 1} for a in "ABC"}
    assert SceneInfo.from_json(obj).overlap_graph == graph
    del obj["overlap_graph"]
    assert SceneInfo.from_json(obj).overlap_graph is None  # older scene.json files
    obj["overlap_graph"] = {"edges": [["A", "D", 0.2]], "region_fraction": {}}
    with pytest.raises(DatasetError, match="overlap_graph"):
        SceneInfo.from_json(obj)
    q = QueryTruth("q", 3, "cooperative", "none", target_seen_by=("B", "C"), landmark_seen_by=None)
    j = q.to_json()
    assert j["target_seen_by"] == ["B", "C"] and j["landmark_seen_by"] is None
    assert QueryTruth.from_json("q", j, "gt.json") == q
    assert "target_seen_by" not in QueryTruth("q", 3, "local", "none").to_json()


@pytest.fixture(scope="module")
def three_agents(tmp_path_factory):
    root = tmp_path_factory.mktemp("agents3") / "data"
    r = run_cli("generate", "--split", "sim", "--scenes", "S1", "--out", root, *TINY, "--agents", "3")
    assert r.returncode == 0, r.stderr[-2000:]
    return root


@needs_mujoco
def test_a_three_robot_scene(three_agents):
    root = three_agents
    ds = Dataset(root)
    sc, ann = ds.scene("sim/S1"), ds.annotations("sim/S1")
    assert sc.agents == ["A", "B", "C"]
    assert sorted(p.name for p in (root / "sim/S1").glob("agent_*")) == ["agent_A", "agent_B", "agent_C"]
    assert json.loads((root / "coquad.json").read_text())["generator"]["config"]["agents"] == 3
    qs = sc.queries()
    assert {q.agent for q in qs} == {"A", "B", "C"}  # asked from every robot's query views
    kinds = set()
    for q in qs:
        t = ann.truth.queries[q.query_id]
        assert t.target_seen_by, q.query_id  # no query about an object nobody mapped
        if t.landmark_id is None:
            assert t.landmark_seen_by is None
            own = q.agent in t.target_seen_by
        else:
            assert t.landmark_seen_by
            own = q.agent in t.target_seen_by and q.agent in t.landmark_seen_by
        assert t.kind == ("local" if own else "cooperative"), q.query_id
        kinds.add(t.kind)
    assert kinds == {"local", "cooperative"}
    # the overlap graph recomputed from the written regions
    info = json.loads((root / "sim/S1/scene.json").read_text())
    graph, paths = info["overlap_graph"], info["extra"]["paths"]
    free = rle_decode(paths["free"])
    regions = {a: rle_decode(m) for a, m in paths["regions"].items()}
    assert graph["edges"] == _edges(regions, free, graph["edge_min_fraction"])
    assert graph["edge_min_fraction"] == edge_min_fraction(3)
    assert graph["region_fraction"] == {a: int(r.sum()) / int(free.sum()) for a, r in regions.items()}
    assert _connected(["A", "B", "C"], graph["edges"])
    assert sc.info.overlap_graph == graph
    # the view-angle rule, pair by pair of the graph
    pairs = info["extra"]["summary"]["pairs"]
    assert sorted(pairs) == sorted(f"{x}-{y}" for x, y, _ in graph["edges"])
    assert all(p["shared_view_angle_deg"]["count_widest_pair_ge_90"] >= 3 for p in pairs.values())
    r = run_cli("check", root, "--quiet")
    assert r.returncode == 0, r.stdout + r.stderr


@needs_mujoco
def test_the_contact_sheet_draws_n_robots(three_agents, tmp_path):
    from sim_scenes.sheet import contact_sheet

    out = contact_sheet(three_agents, "sim/S1", tmp_path / "sheet.png", per_agent=2)
    assert out.stat().st_size > 10_000


@needs_mujoco
@pytest.mark.parametrize("n", ["1", "9"])
def test_agents_outside_2_to_8_are_refused_in_one_line(tmp_path, n):
    out = tmp_path / "out"
    assert_refused(
        ("generate", "--split", "sim", "--scenes", "S1", "--out", out, *TINY, "--agents", n),
        out,
        names=["--agents", "2–8", n],
    )


@needs_mujoco
def test_the_default_is_byte_for_byte_two_agents(tmp_path):
    small = ("--resolution", "64x48", "--frames", "4", "--query-views", "2", "--motion", "kinematic", "--quiet")
    trees = {}
    for name, extra in (("default", ()), ("two", ("--agents", "2"))):
        root = tmp_path / name
        r = run_cli("generate", "--split", "sim", "--scenes", "S1", "--out", root, *small, *extra)
        assert r.returncode == 0, r.stderr[-2000:]
        trees[name] = {k[len(str(root)) :]: v for k, v in tree_digest(root).items()}
    assert trees["default"] == trees["two"]
    info = json.loads((tmp_path / "two/sim/S1/scene.json").read_text())
    assert "overlap_graph" not in info and "agents" not in info["extra"]["config"]
