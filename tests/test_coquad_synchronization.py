"""Robust Sim(3) synchronisation of pairwise agent transforms (coquad.synchronization)."""

import itertools
import math

import numpy as np
import pytest

from coquad.geometry import Sim3, axis_angle_rotation, random_rotation, rotation_angle_deg
from coquad.synchronization import PairwiseSim3, SynchronizationError, synchronize_sim3

AGENTS = ["A", "B", "C", "D", "E"]


def _truth(seed=0, scale=True):
    rng = np.random.default_rng(seed)
    T = {"A": Sim3.identity()}
    for a in AGENTS[1:]:
        s = float(np.exp(rng.uniform(-0.3, 0.3))) if scale else 1.0
        T[a] = Sim3(s, random_rotation(rng), rng.normal(size=3) * 4.0)
    return T


def _noise(S: Sim3, rng, rot_deg=0.2, trans=0.01, log_s=0.002) -> Sim3:
    P = Sim3(
        float(np.exp(rng.normal() * log_s)),
        axis_angle_rotation(rng.normal(size=3), rot_deg),
        rng.normal(size=3) * trans,
    )
    return P @ S


def _edge(T, x, y, rng=None, w=1.0, **noise) -> PairwiseSim3:
    S = T[y].inverse() @ T[x]  # x_Y = S x_X
    return PairwiseSim3(x, y, _noise(S, rng, **noise) if rng is not None else S, w)


def _err(S: Sim3, G: Sim3):
    return rotation_angle_deg(S.R, G.R), float(np.linalg.norm(S.t - G.t)), abs(math.log(S.scale / G.scale))


def _all_pairs(T, rng, wrong=None, w_wrong=None):
    edges = []
    for x, y in itertools.combinations(AGENTS, 2):
        src, dst = (y, x) if rng.uniform() < 0.5 else (x, y)  # both directions appear
        e = _edge(T, src, dst, rng, w=float(rng.uniform(1, 3)))
        if wrong is not None and {x, y} == set(wrong):
            bad = Sim3(1.0, axis_angle_rotation([1, 2, 0.5], 30.0), np.array([8.0, -6.0, 5.0])) @ e.S_src_to_dst
            e = PairwiseSim3(e.src, e.dst, bad, w_wrong)
        edges.append(e)
    return edges


def test_noisy_complete_graph_is_recovered_tightly():
    T = _truth(0)
    rng = np.random.default_rng(1)
    edges = _all_pairs(T, rng)
    r = synchronize_sim3(edges, AGENTS)
    assert r.unreached == [] and r.rejected == [] and len(r.kept) == len(edges)
    assert r.stats["optimised"] and r.stats["cost_after"] <= r.stats["cost_before"]
    assert r.S_to_reference["A"].scale == 1.0 and np.array_equal(r.S_to_reference["A"].R, np.eye(3))
    for a in AGENTS[1:]:
        rot, tr, ls = _err(r.S_to_reference[a], T[a])
        assert rot < 0.3 and tr < 0.05 and ls < 0.004, (a, rot, tr, ls)
    assert set(r.residuals) == {(e.src, e.dst) for e in edges}
    assert all(set(v) == {"rot_deg", "trans", "log_scale"} for v in r.residuals.values())


def test_noise_free_graph_is_exact():
    T = _truth(2)
    edges = [_edge(T, x, y) for x, y in itertools.permutations(AGENTS, 2)]  # both directions of every pair
    r = synchronize_sim3(edges, AGENTS)
    for a in AGENTS[1:]:
        rot, tr, ls = _err(r.S_to_reference[a], T[a])
        assert rot < 1e-5 and tr < 1e-8 and ls < 1e-10


@pytest.mark.parametrize("wrong", [("A", "B"), ("C", "E")])
def test_a_wrong_edge_with_the_highest_weight_is_rejected(wrong):
    T = _truth(3)
    rng = np.random.default_rng(4)
    edges = _all_pairs(T, rng, wrong=wrong, w_wrong=5.0)  # the others weigh 1–3: it is in the max-weight tree
    bad = next(e for e in edges if {e.src, e.dst} == set(wrong))
    r = synchronize_sim3(edges, AGENTS)
    assert r.rejected == [(bad.src, bad.dst)]
    assert (bad.src, bad.dst) not in r.kept and len(r.kept) == len(edges) - 1
    assert r.residuals[(bad.src, bad.dst)]["rot_deg"] > 25
    for a in AGENTS[1:]:
        rot, tr, ls = _err(r.S_to_reference[a], T[a])
        assert rot < 0.3 and tr < 0.05 and ls < 0.004, (a, rot, tr, ls)


def test_the_consensus_is_deterministic_given_the_seed():
    T = _truth(3)
    edges = _all_pairs(T, np.random.default_rng(4), wrong=("B", "D"), w_wrong=5.0)
    r1, r2 = synchronize_sim3(edges, AGENTS), synchronize_sim3(edges, AGENTS)
    assert r1.stats["tree_edges"] == r2.stats["tree_edges"]
    for a in AGENTS:
        assert np.array_equal(r1.S_to_reference[a].matrix(), r2.S_to_reference[a].matrix())


def test_a_chain_returns_exactly_the_composition():
    T = _truth(5)
    rng = np.random.default_rng(6)
    e_ba = _edge(T, "B", "A", rng)
    e_bc = _edge(T, "B", "C", rng)  # walked backwards: C is reached from B through its inverse
    e_dc = _edge(T, "D", "C", rng)
    e_ed = _edge(T, "E", "D", rng)
    r = synchronize_sim3([e_ba, e_bc, e_dc, e_ed], AGENTS)
    assert not r.stats["optimised"] and r.rejected == []
    S_B = e_ba.S_src_to_dst
    S_C = S_B @ e_bc.S_src_to_dst.inverse()
    S_D = S_C @ e_dc.S_src_to_dst
    S_E = S_D @ e_ed.S_src_to_dst
    for a, S in zip("BCDE", (S_B, S_C, S_D, S_E)):
        assert np.allclose(r.S_to_reference[a].matrix(), S.matrix(), rtol=0, atol=1e-12)
    assert all(v["rot_deg"] < 1e-5 and v["trans"] < 1e-9 for v in r.residuals.values())


def test_two_agents_and_one_edge_give_that_edge_exactly():
    S = Sim3(1.3, axis_angle_rotation([0.2, 1, 0.3], 40.0), np.array([1.0, -2.0, 0.5]))
    r = synchronize_sim3([PairwiseSim3("B", "A", S, 0.7)], ["A", "B"])
    assert r.S_to_reference["B"] is S
    assert r.kept == [("B", "A")] and r.rejected == [] and r.unreached == []
    r = synchronize_sim3([PairwiseSim3("A", "B", S.inverse(), 0.7)], ["A", "B"])  # the other direction
    assert np.allclose(r.S_to_reference["B"].matrix(), S.matrix(), rtol=0, atol=1e-12)
    R1 = Sim3(1.0, S.R, S.t)
    r = synchronize_sim3([PairwiseSim3("B", "A", R1)], ["A", "B"], estimate_scale=False)
    assert np.array_equal(r.S_to_reference["B"].matrix(), R1.matrix())


def test_an_agent_without_edges_is_unreached():
    T = _truth(7)
    rng = np.random.default_rng(8)
    edges = [_edge(T, x, y, rng) for x, y in [("B", "A"), ("C", "A"), ("C", "B"), ("E", "D")]]
    r = synchronize_sim3(edges, AGENTS)
    assert r.unreached == ["D", "E"] and set(r.S_to_reference) == {"A", "B", "C"}
    assert r.stats["unused"] == [["E", "D"]] and ("E", "D") not in r.residuals
    r = synchronize_sim3([], ["A", "B"])
    assert r.unreached == ["B"] and set(r.S_to_reference) == {"A"}


def test_scale_stays_one_without_estimate_scale():
    T = _truth(9, scale=False)
    rng = np.random.default_rng(10)
    edges = _all_pairs(T, rng)
    # every edge reports a scale off by up to 5 %: ignored, and not a reason to reject
    edges = [PairwiseSim3(e.src, e.dst, Sim3(1.05, e.S_src_to_dst.R, e.S_src_to_dst.t), e.weight) for e in edges]
    r = synchronize_sim3(edges, AGENTS, estimate_scale=False)
    assert r.rejected == [] and all(S.scale == 1.0 for S in r.S_to_reference.values())
    for a in AGENTS[1:]:
        rot, tr, _ = _err(r.S_to_reference[a], T[a])
        assert rot < 0.3 and tr < 0.05
    assert all(v["log_scale"] == pytest.approx(math.log(1.05)) for v in r.residuals.values())


def test_bad_input_is_refused():
    S = Sim3.identity()
    with pytest.raises(SynchronizationError, match="unknown agent 'Z'"):
        synchronize_sim3([PairwiseSim3("Z", "A", S)], ["A", "B"])
    with pytest.raises(SynchronizationError, match="reference 'A'"):
        synchronize_sim3([PairwiseSim3("C", "B", S)], ["B", "C"])
    for w in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(SynchronizationError, match="weight"):
            synchronize_sim3([PairwiseSim3("B", "A", S, w)], ["A", "B"])
    with pytest.raises(SynchronizationError, match="self-loop"):
        synchronize_sim3([PairwiseSim3("B", "B", S)], ["A", "B"])
    with pytest.raises(SynchronizationError, match="twice"):
        synchronize_sim3([PairwiseSim3("B", "A", S), PairwiseSim3("B", "A", S)], ["A", "B"])
    from coquad.confs import ConfError

    with pytest.raises(ConfError):
        synchronize_sim3([], ["A"], conf={"nope": 1})
