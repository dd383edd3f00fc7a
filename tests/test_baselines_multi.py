"""The registration baselines on scenes of more than two agents: every pair registered, pairs of
too little fitness dropped, the rest synchronised (coquad.synchronization) into T_X_to_A. The
per-pair registration is replaced by known transforms, so the glue is tested without depth."""

from types import SimpleNamespace

import numpy as np
import pytest

from baselines import registry
from baselines.registry import BaselineError, get
from coquad.geometry import Sim3, axis_angle_rotation, random_rotation, rotation_angle_deg

WRONG = Sim3(1.0, axis_angle_rotation([1, 0, 1], 30.0), np.array([3.0, -2.0, 1.0]))


def _truth(agents, seed=0):
    rng = np.random.default_rng(seed)
    return {a: Sim3.identity() if a == "A" else Sim3(1.0, random_rotation(rng), rng.normal(size=3) * 3) for a in agents}


def _fake_icp(monkeypatch, truth, fitness, wrong=()):
    """`_icp_pair` returning the true T_src_to_dst (WRONG ∘ it for the pairs in `wrong`) with the
    given fitness per "src->dst"; records the initial transform of every call."""
    calls = {}

    def pair(clouds, src, dst, T0, given, conf, key):
        calls[f"{src}->{dst}"] = (T0, given)
        T = truth[dst].inverse() @ truth[src]
        if f"{src}->{dst}" in wrong:
            T = WRONG @ T
        w = fitness[f"{src}->{dst}"]
        return T, w, {"fitness": w, "init": "given" if given else "identity"}

    monkeypatch.setattr(registry, "_clouds", lambda scene, conf: {})
    monkeypatch.setattr(registry, "_icp_pair", pair)
    return calls


def _close(S, G):
    return rotation_angle_deg(S.R, G.R) < 1e-4 and np.allclose(S.t, G.t, atol=1e-8) and abs(S.scale - G.scale) < 1e-9


def test_every_pair_is_registered_a_wrong_pair_rejected_a_weak_one_dropped(monkeypatch):
    agents = ["A", "B", "C", "D"]
    truth = _truth(agents)
    fit = {"B->A": 0.8, "C->A": 0.1, "D->A": 0.7, "C->B": 0.6, "D->B": 0.95, "D->C": 0.5}
    calls = _fake_icp(monkeypatch, truth, fit, wrong={"D->B"})  # the wrong pair has the best fitness
    init = {"B": Sim3(1.0, np.eye(3), np.array([0.1, 0.0, 0.0])), "C": truth["C"]}
    b = get("icp")
    out = b.run(SimpleNamespace(key="sim/F0", agents=agents), b.conf(None), init)
    assert sorted(calls) == sorted(fit)  # each pair once
    assert calls["B->A"] == (init["B"], True) and calls["C->A"] == (init["C"], True)
    assert calls["D->A"][1] is False and all(calls[p][1] is False for p in ("C->B", "D->B", "D->C"))
    assert np.array_equal(calls["C->B"][0].matrix(), np.eye(4))  # not a pair with A: identity
    assert set(out.transforms) == {"B", "C", "D"}
    for a in ("B", "C", "D"):
        assert _close(out.transforms[a], truth[a]), a
    s = out.info["sync"]
    assert s["rejected"] == ["D->B"] and s["dropped"] == ["C->A"] and s["unreached"] == []
    assert sorted(s["kept"]) == ["B->A", "C->B", "D->A", "D->C"]
    assert out.info["pairs"]["C->A"]["used"] is False and out.info["pairs"]["D->B"]["weight"] == 0.95
    assert s["residuals"]["D->B"]["rot_deg"] > 25
    assert "T_D_to_A" in out.to_json()["registration"]


def test_an_agent_without_a_usable_pair_is_left_out(monkeypatch):
    agents = ["A", "B", "C"]
    truth = _truth(agents, 1)
    _fake_icp(monkeypatch, truth, {"B->A": 0.9, "C->A": 0.05, "C->B": 0.2})
    b = get("icp")
    out = b.run(SimpleNamespace(key="sim/F1", agents=agents), b.conf(None), {})
    assert set(out.transforms) == {"B"} and _close(out.transforms["B"], truth["B"])
    assert out.info["sync"]["unreached"] == ["C"] and out.info["sync"]["dropped"] == ["C->A", "C->B"]
    assert set(out.to_json()["registration"]) == {"T_B_to_A"}


def test_two_agents_keep_the_pairwise_result_itself(monkeypatch):
    truth = _truth(["A", "B"], 2)
    _fake_icp(monkeypatch, truth, {"B->A": 0.01})  # even a weak pair: two agents are not synchronised
    b = get("icp")
    out = b.run(SimpleNamespace(key="sim/F2", agents=["A", "B"]), b.conf(None), {})
    assert _close(out.transforms["B"], truth["B"])
    assert out.info == {"B": {"fitness": 0.01, "init": "identity"}}  # as before: no pairs, no sync


def test_fpfh_ransac_synchronises_its_pairs(monkeypatch):
    agents = ["A", "B", "C"]
    truth = _truth(agents, 3)

    def pair(clouds, prep, src, dst, conf):
        return truth[dst].inverse() @ truth[src], 0.8, {"fitness": 0.8}

    monkeypatch.setattr(registry, "_clouds", lambda scene, conf: {})
    monkeypatch.setattr(registry, "_fpfh_prepare", lambda clouds, conf, key: {})
    monkeypatch.setattr(registry, "_fpfh_pair", pair)
    b = get("fpfh-ransac")
    out = b.run(SimpleNamespace(key="sim/F3", agents=agents), b.conf(None), {})
    assert all(_close(out.transforms[a], truth[a]) for a in ("B", "C"))
    assert sorted(out.info["sync"]["kept"]) == ["B->A", "C->A", "C->B"] and out.info["sync"]["optimised"]


def test_referring_baselines_on_more_than_two_agents_need_some_transform():
    b = get("semantic-only")
    with pytest.raises(BaselineError, match=r"sim/F4: .*T_<X>_to_A of some agent of B, C: pass --init"):
        b.run(SimpleNamespace(key="sim/F4", agents=["A", "B", "C"]), b.conf(None), {})
