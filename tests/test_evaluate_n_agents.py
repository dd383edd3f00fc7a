"""Scoring scenes of more than two agents (docs/METRICS.md "More than two agents"): per-agent
registration errors, the joint ATE of every agent, the referring settings of every agent, the
per-agent-count split means, missing agents, and the leaderboard's tables per agent count.

Expected values are computed here from the raw files (gt.json, poses*.txt, masks/) with numpy,
scipy and evo, not with coquad's own geometry."""

import copy
import json
import math

import numpy as np
import pytest
from conftest import run_cli
from scipy.spatial.transform import Rotation

from coquad.dataset import Dataset, write_manifest
from coquad.evaluate import EvaluationError, evaluate
from coquad.results import ResultsError, check_results
from coquad.submission import load_submission, validate_submission
from coquad.toyscene import ToyConfig, make_toy_dataset, make_toy_scene, toy_arcs

CFG = dict(frames=5, query_views=2)
#: scene → number of agents of the mixed dataset
MIXED = {"N2": 2, "N3": 3, "N4": 4}


@pytest.fixture(scope="module")
def mixed_root(tmp_path_factory):
    """One split with a 2-, a 3- and a 4-agent toy scene."""
    root = tmp_path_factory.mktemp("nag") / "data"
    root.mkdir()
    for i, (name, n) in enumerate(MIXED.items()):
        make_toy_scene(root, "sim", name, seed=10 + i, config=ToyConfig(**CFG, agents=n))
    write_manifest(root, generator={"name": "test", "seed": 10})
    return root


# --------------------------------------------------------------------------- independent helpers


def _sim3(d):
    """(s, R 3×3, t) of a Sim(3) JSON object."""
    return float(d["scale"]), Rotation.from_quat(d["rotation_xyzw"]).as_matrix(), np.asarray(d["translation"], float)


def _sim3_json(s, R, t):
    return {"scale": float(s), "rotation_xyzw": Rotation.from_matrix(R).as_quat().tolist(), "translation": list(t)}


def _truth(root, key):
    """{agent: (s, R, t)} of T_<X>_to_A = S_W_LA⁻¹ ∘ S_W_LX, composed here from gt.json's S_W_L<X>."""
    gt = json.loads((root / "annotations" / key / "gt.json").read_text())
    agents = sorted(k[len("S_W_L") :] for k in gt if k.startswith("S_W_L"))
    sA, RA, tA = _sim3(gt["S_W_LA"])
    out = {}
    for a in agents:
        sX, RX, tX = _sim3(gt[f"S_W_L{a}"])
        # x_W = sX RX x + tX;  x_A = (x_W − tA) RAᵀ / sA
        out[a] = (sX / sA, RA.T @ RX, RA.T @ (tX - tA) / sA)
    return out


def _rot_deg(Re, Rg):
    return math.degrees(Rotation.from_matrix(Re @ Rg.T).magnitude())


def _dir_deg(te, tg):
    c = np.dot(te, tg) / np.linalg.norm(te) / np.linalg.norm(tg)
    return math.degrees(math.acos(np.clip(c, -1, 1)))


def _umeyama_rmse(p, q):
    """Umeyama Sim(3) estimate p → truth q, then the RMSE (written out, not coquad's)."""
    mp, mq = p.mean(0), q.mean(0)
    P, Q = p - mp, q - mq
    U, D, Vt = np.linalg.svd(Q.T @ P / len(p))
    S = np.diag([1, 1, np.sign(np.linalg.det(U) * np.linalg.det(Vt))])
    R = U @ S @ Vt
    s = np.trace(np.diag(D) @ S) / (P * P).sum(1).mean()
    t = mq - s * R @ mp
    e = (s * (R @ p.T).T + t) - q
    return float(np.sqrt((e * e).sum(1).mean()))


def _centres(root, key, a):
    loc = np.loadtxt(root / key / f"agent_{a}" / "poses.txt")
    wor = np.loadtxt(root / "annotations" / key / f"agent_{a}" / "poses_world.txt")
    return loc, wor


def _masks(root, key):
    ann = root / "annotations" / key
    qids = [q["query_id"] for q in json.loads((root / key / "queries.json").read_text())]
    return {q: json.loads((ann / "masks" / f"{q}.json").read_text())["amodal"] for q in qids}


def _write(sub, scenes, name="n-agent-test"):
    sub.mkdir(parents=True, exist_ok=True)
    body = {"format": "coquad-submission/1", "method": {"name": name}, "scenes": scenes}
    (sub / "submission.json").write_text(json.dumps(body))
    return sub


def _perfect(root):
    scenes = {}
    for key in Dataset(root).scene_keys:
        T = _truth(root, key)
        m = _masks(root, key)
        scenes[key] = {
            "registration": {f"T_{a}_to_A": _sim3_json(*T[a]) for a in T if a != "A"},
            "referring": {s: dict(m) for s in ["fused", *T]},
        }
    return scenes


def _rz(deg):
    return Rotation.from_euler("z", deg, degrees=True).as_matrix()


#: per agent: (rotation applied before the truth's, scale factor, translation added)
PERTURB = {
    "B": (_rz(2.0), 1.02, np.array([0.1, -0.05, 0.02])),
    # 5° about the unit axis (1, 2, 2) / 3
    "C": (Rotation.from_rotvec(np.radians(5.0) * np.array([1, 2, 2]) / 3).as_matrix(), 0.9, np.array([0, 0.3, 0])),
    "D": (np.eye(3), 1.5, np.array([-0.2, 0.0, 0.4])),
}


# --------------------------------------------------------------------------- the toy scene


def test_toy_arcs_and_config():
    two = toy_arcs(2)
    assert two == {"A": (math.radians(-100), math.radians(0)), "B": (math.radians(80), math.radians(200))}
    for n in (1, 3, 4, 7, 26):
        arcs = toy_arcs(n)
        assert list(arcs) == [chr(ord("A") + k) for k in range(n)]
        starts = sorted((a0 % (2 * math.pi), a1 - a0) for a0, a1 in arcs.values())
        for (s0, w0), (s1, _) in zip(starts, starts[1:] + [(starts[0][0] + 2 * math.pi, 0)]):
            assert s0 + w0 < s1  # neighbouring arcs do not overlap
    with pytest.raises(ValueError):
        toy_arcs(0)
    with pytest.raises(ValueError):
        toy_arcs(27)
    assert "agents" not in ToyConfig().manifest_json()  # two agents: the manifest as before
    assert ToyConfig(agents=3).manifest_json()["agents"] == 3


def test_toy_n_agent_dataset(mixed_root):
    ds = Dataset(mixed_root)
    for name, n in MIXED.items():
        sc = ds.scene(f"sim/{name}")
        assert sc.agents == [chr(ord("A") + k) for k in range(n)]
        gt = json.loads((mixed_root / "annotations" / "sim" / name / "gt.json").read_text())
        assert {k for k in gt if k.startswith("T_")} == {f"T_{a}_to_A" for a in sc.agents if a != "A"}
        assert {q.agent for q in sc.queries()} == set(sc.agents)  # every agent asks
    r = run_cli("check", mixed_root)
    assert r.returncode == 0, r.stdout + r.stderr


# --------------------------------------------------------------------------- registration


def test_per_agent_errors_scene_means_and_joint_ate(mixed_root, tmp_path):
    from evo.core import metrics, sync
    from evo.core.trajectory import PoseTrajectory3D
    from evo.main_ape import ape

    scenes = _perfect(mixed_root)
    est_T = {}
    for key in scenes:
        T = _truth(mixed_root, key)
        est_T[key] = {}
        for a in T:
            if a == "A":
                continue
            dR, f, dt = PERTURB[a]
            s, R, t = T[a]
            est_T[key][a] = (s * f, dR @ R, t + dt)
            scenes[key]["registration"][f"T_{a}_to_A"] = _sim3_json(*est_T[key][a])
    res = evaluate(mixed_root, _write(tmp_path / "sub", scenes), tmp_path / "res")
    for key in scenes:
        T = _truth(mixed_root, key)
        reg = res["scenes"][key]["registration"]
        assert res["scenes"][key]["num_agents"] == len(T)
        assert sorted(reg["per_agent"]) == sorted(a for a in T if a != "A")
        exp = {}
        for a, (se, Re, te) in est_T[key].items():
            sg, Rg, tg = T[a]
            exp[a] = {"rot_deg": _rot_deg(Re, Rg), "tdir_deg": _dir_deg(te, tg), "scale_err": abs(math.log(se / sg))}
            got = reg["per_agent"][a]
            for m, v in exp[a].items():
                assert got[m] == pytest.approx(v, abs=1e-6), (key, a, m)
            assert got["missing"] is False
        assert reg["per_agent"]["B"]["rot_deg"] == pytest.approx(2.0, abs=1e-6)
        assert reg["per_agent"]["B"]["scale_err"] == pytest.approx(math.log(1.02), abs=1e-9)
        if "C" in exp:
            assert reg["per_agent"]["C"]["rot_deg"] == pytest.approx(5.0, abs=1e-6)
            assert reg["per_agent"]["C"]["scale_err"] == pytest.approx(abs(math.log(0.9)), abs=1e-9)
        for m in ("rot_deg", "tdir_deg", "scale_err"):  # the scene's value: mean over X ≠ A
            assert reg[m] == pytest.approx(np.mean([e[m] for e in exp.values()]), abs=1e-6)
        # the joint ATE: every agent's centres mapped into A by its estimate, one Sim(3) fit
        est, ref, rows_e, rows_r = [], [], [], []
        for k, a in enumerate(sorted(T)):
            loc, wor = _centres(mixed_root, key, a)
            c = loc[:, 1:4]
            if a != "A":
                se, Re, te = est_T[key][a]
                c = se * c @ Re.T + te
            est.append(c)
            ref.append(wor[:, 1:4])
            rows_e.append(np.c_[loc[:, 0] + 1e4 * k, c, loc[:, 4:]])  # stamps apart per agent (evo)
            rows_r.append(np.c_[wor[:, 0] + 1e4 * k, wor[:, 1:]])
        ate = _umeyama_rmse(np.concatenate(est), np.concatenate(ref))
        assert reg["ate_rmse"] == pytest.approx(ate, rel=1e-9)
        assert reg["ate_num_poses"] == sum(len(e) for e in est)

        def traj(rows):
            r = np.concatenate(rows)
            return PoseTrajectory3D(r[:, 1:4], r[:, [7, 4, 5, 6]], r[:, 0])  # evo: quaternions wxyz

        tr_ref, tr_est = sync.associate_trajectories(traj(rows_r), traj(rows_e))
        evo_rmse = ape(
            tr_ref, copy.deepcopy(tr_est), metrics.PoseRelation.translation_part, align=True, correct_scale=True
        ).stats["rmse"]
        assert reg["ate_rmse"] == pytest.approx(evo_rmse, rel=1e-9)
    # split means over every scene, and per number of agents
    sp = res["splits"]["sim"]
    keys = list(scenes)
    for m in ("rot_deg", "tdir_deg", "scale_err", "ate_rmse"):
        vals = [res["scenes"][k]["registration"][m] for k in keys]
        assert sp["registration"][m]["mean"] == pytest.approx(np.mean(vals), abs=1e-12)
        for name, n in MIXED.items():
            g = sp["by_agents"][str(n)]
            assert g["num_scenes"] == 1
            assert g["registration"][m]["mean"] == pytest.approx(res["scenes"][f"sim/{name}"]["registration"][m])
    assert list(sp["by_agents"]) == ["2", "3", "4"]
    pa = sp["by_agents"]["4"]["registration"]["per_agent"]
    assert sorted(pa) == ["B", "C", "D"]
    assert pa["D"]["scale_err"]["mean"] == pytest.approx(math.log(1.5), abs=1e-9)
    assert pa["C"]["rot_deg"]["mean"] == pytest.approx(5.0, abs=1e-6)


def test_perfect_submission_scores_zero_and_iou_one(mixed_root, tmp_path):
    res = evaluate(mixed_root, _write(tmp_path / "sub", _perfect(mixed_root)), tmp_path / "res")
    for name, n in MIXED.items():
        sc = res["scenes"][f"sim/{name}"]
        reg = sc["registration"]
        assert reg["rot_deg"] < 1e-5 and reg["tdir_deg"] < 1e-5 and reg["scale_err"] < 1e-9
        assert reg["ate_rmse"] < 1e-6
        for a, pa in reg["per_agent"].items():
            assert pa["rot_deg"] < 1e-5 and pa["tdir_deg"] < 1e-5 and pa["registration_induced_rmse"] < 1e-6, a
        settings = ["fused"] + [chr(ord("A") + k) for k in range(n)]
        assert sorted(sc["referring"]) == sorted(settings)
        nq = len(_masks(mixed_root, f"sim/{name}"))
        for s in settings:
            e = sc["referring"][s]["amodal"]
            assert e["mIoU"] == 1.0 and e["mAcc"] == 1.0 and e["num_queries"] == nq and e["num_missing"] == 0
    sp = res["splits"]["sim"]
    assert sp["referring"]["C"]["amodal"]["num_scenes"] == 2  # the 3- and the 4-agent scene
    assert sp["referring"]["D"]["amodal"]["num_scenes"] == 1
    assert sorted(sp["by_agents"]["2"]["referring"]) == ["A", "B", "fused"]
    assert sorted(sp["by_agents"]["3"]["referring"]) == ["A", "B", "C", "fused"]
    assert res["missing"]["transforms"] == [] and res["missing"]["predictions"] == {}


def test_missing_agent_is_counted_and_scored_as_identity(mixed_root, tmp_path):
    scenes = _perfect(mixed_root)
    del scenes["sim/N3"]["registration"]["T_C_to_A"]
    del scenes["sim/N3"]["referring"]["C"]
    del scenes["sim/N4"]["registration"]["T_D_to_A"]
    sub = _write(tmp_path / "sub", scenes)
    nq = len(_masks(mixed_root, "sim/N3"))
    with load_submission(sub) as s:
        rep = validate_submission(s, Dataset(mixed_root))
    assert rep.ok, rep.problems
    assert rep.missing_transforms == ["sim/N3:C", "sim/N4:D"]
    assert rep.missing_settings == ["sim/N3:C"]
    assert rep.missing_predictions == {"C": nq}
    text = rep.missing_summary()
    assert "sim/N3:C" in text and "sim/N4:D" in text and f"C {nq}" in text
    r = run_cli("validate-submission", "--data", mixed_root, sub)
    assert r.returncode == 0 and "2 transform(s) missing" in r.stdout, r.stdout + r.stderr
    assert "sim/N3:C" in r.stdout and "sim/N4:D" in r.stdout  # named, not only counted
    # scored: the identity for the missing transforms, 0 for the missing predictions
    out = tmp_path / "res"
    r = run_cli("evaluate", "--data", mixed_root, "--submission", sub, "--out", out)
    assert r.returncode == 0, r.stderr
    assert "sim/N3:C, sim/N4:D" in r.stdout and "3 agents" in r.stdout  # the printed table names them
    res = json.loads((out / "results.json").read_text())
    assert res["missing"]["transforms"] == ["sim/N3:C", "sim/N4:D"]
    assert res["missing"]["predictions"] == {"C": nq}
    reg = res["scenes"]["sim/N3"]["registration"]
    sg, Rg, tg = _truth(mixed_root, "sim/N3")["C"]
    pc = reg["per_agent"]["C"]
    assert pc["missing"] is True and reg["missing"] is True
    assert pc["rot_deg"] == pytest.approx(math.degrees(Rotation.from_matrix(Rg).magnitude()), abs=1e-6)
    assert pc["tdir_deg"] == 180.0 and pc["scale_err"] == pytest.approx(abs(math.log(sg)), abs=1e-12)
    assert reg["per_agent"]["B"]["missing"] is False and reg["per_agent"]["B"]["rot_deg"] < 1e-5
    assert reg["rot_deg"] == pytest.approx((pc["rot_deg"] + reg["per_agent"]["B"]["rot_deg"]) / 2)
    # the ATE with C's centres left in its own frame
    est, ref = [], []
    for a in ("A", "B", "C"):
        loc, wor = _centres(mixed_root, "sim/N3", a)
        c = loc[:, 1:4]
        if a == "B":
            s, R, t = _truth(mixed_root, "sim/N3")["B"]
            c = s * c @ R.T + t
        est.append(c)
        ref.append(wor[:, 1:4])
    assert reg["ate_rmse"] == pytest.approx(_umeyama_rmse(np.concatenate(est), np.concatenate(ref)), rel=1e-9)
    e = res["scenes"]["sim/N3"]["referring"]["C"]["amodal"]
    assert e["mIoU"] == 0.0 and e["num_missing"] == e["num_queries"] == nq
    assert res["scenes"]["sim/N3"]["referring"]["B"]["amodal"]["mIoU"] == 1.0
    assert res["splits"]["sim"]["by_agents"]["4"]["registration"]["per_agent"]["D"]["tdir_deg"]["mean"] == 180.0


def test_a_scene_left_out_counts_every_agent_missing(mixed_root, tmp_path):
    scenes = _perfect(mixed_root)
    del scenes["sim/N4"]
    sub = _write(tmp_path / "sub", scenes)
    with load_submission(sub) as s:
        rep = validate_submission(s, Dataset(mixed_root))
    assert rep.ok and rep.missing_transforms == ["sim/N4:B", "sim/N4:C", "sim/N4:D"]
    assert rep.missing_settings == [f"sim/N4:{s}" for s in ("fused", "A", "B", "C", "D")]


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda s: s["sim/N3"]["registration"].update(T_D_to_A=s["sim/N4"]["registration"]["T_D_to_A"]), "T_D_to_A"),
        (lambda s: s["sim/N3"]["referring"].update(D={}), "referring.D: unknown map setting"),
        (lambda s: s["sim/N2"]["referring"].update(C={}), "referring.C: unknown map setting"),
    ],
)
def test_an_agent_not_in_the_scene_is_an_error(mixed_root, tmp_path, edit, message):
    scenes = _perfect(mixed_root)
    edit(scenes)
    sub = _write(tmp_path / "sub", scenes)
    with load_submission(sub) as s:
        rep = validate_submission(s, Dataset(mixed_root))
    assert len(rep.problems) == 1 and message in rep.problems[0], rep.problems
    with pytest.raises(EvaluationError, match=message.split(":")[0]):
        evaluate(mixed_root, sub, tmp_path / "res")
    r = run_cli("validate-submission", "--data", mixed_root, sub)
    assert r.returncode != 0 and message in r.stdout and "Traceback" not in r.stderr


# --------------------------------------------------------------------------- two agents unchanged


def test_two_agent_results_have_no_agent_count_fields(toy_root, tmp_path):
    res = evaluate(toy_root, _write(tmp_path / "sub", _perfect(toy_root)), tmp_path / "res")
    assert all("num_agents" not in sc for sc in res["scenes"].values())
    assert all("by_agents" not in sp for sp in res["splits"].values())
    assert "2 agents" not in (tmp_path / "res" / "results.json").read_text()


def test_one_agent_scene(tmp_path):
    root = make_toy_dataset(tmp_path / "data", ("S",), seed=1, config=ToyConfig(**CFG, agents=1))
    res = evaluate(root, _write(tmp_path / "sub", _perfect(root)), tmp_path / "res")
    reg = res["scenes"]["sim/S"]["registration"]
    assert reg["rot_deg"] is None and "no agent other than" in reg["undefined"]["rot_deg"]
    assert reg["ate_rmse"] < 1e-6 and res["scenes"]["sim/S"]["num_agents"] == 1
    assert res["splits"]["sim"]["by_agents"]["1"]["registration"]["rot_deg"]["num_undefined"] == 1


# --------------------------------------------------------------------------- results.json and the leaderboard


def test_results_check_of_the_agent_fields(mixed_root, tmp_path):
    res = evaluate(mixed_root, _write(tmp_path / "sub", _perfect(mixed_root)), tmp_path / "res")
    check_results(res, "r.json")
    bad = copy.deepcopy(res)
    bad["scenes"]["sim/N3"]["num_agents"] = "3"
    with pytest.raises(ResultsError, match="num_agents"):
        check_results(bad, "r.json")
    bad = copy.deepcopy(res)
    bad["splits"]["sim"]["by_agents"]["3"]["registration"]["per_agent"]["C"]["rot_deg"]["mean"] = "x"
    with pytest.raises(ResultsError, match=r"by_agents\.3\.registration\.per_agent\.C"):
        check_results(bad, "r.json")
    bad = copy.deepcopy(res)
    bad["splits"]["sim"]["by_agents"]["three"] = bad["splits"]["sim"]["by_agents"].pop("3")
    with pytest.raises(ResultsError, match="number of agents"):
        check_results(bad, "r.json")


def test_leaderboard_tables_per_agent_count(mixed_root, toy_root, tmp_path):
    from leaderboard import build_tables, load_results, render

    scenes = _perfect(mixed_root)
    for key in scenes:  # a second method: C's transform rotated by 5°
        if "T_C_to_A" in scenes[key]["registration"]:
            s, R, t = _sim3(scenes[key]["registration"]["T_C_to_A"])
            scenes[key]["registration"]["T_C_to_A"] = _sim3_json(s, PERTURB["C"][0] @ R, t)
    evaluate(mixed_root, _write(tmp_path / "perfect", _perfect(mixed_root), "perfect"), tmp_path / "r1")
    evaluate(mixed_root, _write(tmp_path / "off", scenes, "off"), tmp_path / "r2")
    res = load_results([str(tmp_path / "r1"), str(tmp_path / "r2")])
    tables = {t.key: t for t in build_tables(res, None)}
    for n in (2, 3, 4):
        assert f"registration-{n}-agents" in tables and f"referring_sim-{n}-agents" in tables
    assert "registration-all-scenes" in tables and "registration" not in tables
    assert "registration_per_agent-2-agents" not in tables
    coop = tables["cooperation-4-agents"]
    assert [c.group for c in coop.columns][::2] == ["Local A", "Local B", "Local C", "Local D", "Fused", "Gain"]
    pa = tables["registration_per_agent-3-agents"]
    rows = {(r.labels[0], r.labels[1]): r for _, r in pa.rows()}
    assert set(rows) == {("perfect", "B"), ("perfect", "C"), ("off", "B"), ("off", "C")}
    assert rows[("off", "C")].cells[0].value == pytest.approx(5.0, abs=1e-6)
    assert rows[("off", "B")].cells[0].value < 1e-5
    ref3 = tables["referring_sim-3-agents"]
    assert [c.name for c in ref3.columns] == ["N3", "Mean"]
    reg3 = tables["registration-3-agents"].frame()
    assert reg3.iloc[:, 0].max() == pytest.approx(2.5, abs=1e-6)  # the off method: (0 + 5°) / 2
    for fmt in ("md", "latex", "csv", "html"):
        text = render([str(tmp_path / "r1"), str(tmp_path / "r2")], False, fmt)
        assert "3 agents" in text or "agents=3" in text, fmt
    csv_text = render([str(tmp_path / "r2")], False, "csv")
    assert "agents=3;agent=C" in csv_text
    # two-agent results alone: the tables as they always were (no agent-count keys)
    evaluate(toy_root, _write(tmp_path / "two", _perfect(toy_root)), tmp_path / "r3")
    keys = [t.key for t in build_tables(load_results([str(tmp_path / "r3")]), None)]
    assert keys == ["registration", "referring_sim", "cooperation", "breakdown"]


def test_one_method_on_two_and_three_agent_datasets_is_two_rows_named_by_the_count(toy_root, tmp_path):
    """As the demo scores CoRef-GS on the two-robot scene and on the three-robot one: one method
    name, two datasets of the same split; two rows, never one results file hiding the other."""
    from leaderboard import build_tables, load_results

    three = tmp_path / "three"
    three.mkdir()
    make_toy_scene(three, "sim", "N3", seed=3, config=ToyConfig(**CFG, agents=3))
    write_manifest(three, generator={"name": "test", "seed": 3})
    evaluate(toy_root, _write(tmp_path / "two_sub", _perfect(toy_root), "same"), tmp_path / "r2")
    evaluate(three, _write(tmp_path / "three_sub", _perfect(three), "same"), tmp_path / "r3")
    res = load_results([str(tmp_path / "r2"), str(tmp_path / "r3")])
    assert sorted(r.name for r in res) == ["same", "same (3 agents)"]
    tables = {t.key: t for t in build_tables(res, None)}
    rows2 = [r.labels[0] for _, r in tables["registration-2-agents"].rows()]
    rows3 = [r.labels[0] for _, r in tables["registration-3-agents"].rows()]
    assert rows2 == ["same"] and rows3 == ["same (3 agents)"]
