"""Referring queries: uniqueness, kinds, masks, text ↔ truth, and the evaluator's end points."""

import numpy as np
import pytest
from conftest import run_cli

from coquad.dataset import Dataset
from coquad.evaluate import evaluate
from coquad.io import rle_decode
from coquad.relations import (
    RELATIONS,
    UNARY_RELATIONS,
    Box,
    ViewFrame,
    unique_negated_referent,
    unique_referent,
    unique_unary,
)
from coquad.sanity import reference_submission
from sim_scenes.language import COLOUR_VARIANTS, FAMILIES, HELD_OUT_FAMILIES
from sim_scenes.queries import QueryView, generate_candidates


def _world_view_pose(ds, key, agent, view):
    ann = ds.annotations(key)
    return ann.query_view_world_poses(agent).matrices()[int(view[1:])]


def _seen(ds, key, min_px, min_frame_fraction=0.05):
    """Objects in each robot's map, recomputed from its mapping frames' instance maps."""
    sc, ann = ds.scene(key), ds.annotations(key)
    seen = {}
    for a in sc.agents:
        n_frames = sc.info.agents[a].num_frames
        good = {}
        for i in range(n_frames):
            ids, c = np.unique(ann.instance_map(a, i), return_counts=True)
            for k, n in zip(ids.tolist(), c.tolist()):
                if k and n >= min_px:
                    good[k] = good.get(k, 0) + 1
        need = max(1, int(np.ceil(min_frame_fraction * n_frames)))
        seen[a] = {k for k, n in good.items() if n >= need}
    return seen


def test_generated_queries_are_unique_kinds_right_and_masks_sound(sim_root):
    ds = Dataset(sim_root)
    key = "sim/S1"
    sc, ann = ds.scene(key), ds.annotations(key)
    qs = sc.queries()
    assert len(qs) >= 5
    boxes = {i.id: Box.from_instance(i) for i in ann.truth.instances}
    attrs = {i.id: i.attributes for i in ann.truth.instances}
    W, H = sc.info.width, sc.info.height
    seen = _seen(ds, key, 400 * W * H / (640 * 480))
    kinds = set()
    unary_seen = False
    for q in qs:
        t = ann.truth.queries[q.query_id]
        target = boxes[t.target_id]
        same = [b for b in boxes.values() if b.category == target.category]
        assert 1 <= len(same) - 1 <= 5 and t.num_distractors == len(same) - 1
        if t.relation is None:
            col = attrs[t.target_id]["colour"]
            words = {col, *COLOUR_VARIANTS.get(col, ()), col + "ish", col[:-1] + "ish", col[:-1] + "dish"}
            assert any(w in q.text for w in words), q.text
            assert sum(attrs[b.id].get("colour") == col for b in same) == 1
        elif t.relation in UNARY_RELATIONS:
            view = ViewFrame.from_pose(_world_view_pose(ds, key, q.agent, q.view))
            # the generator ranks every same-class object in the view; the visible ones are a
            # subset of those, and removing objects keeps a superlative or a side its answer
            inst = ann.query_view_instance_map(q.agent, q.view)
            here = [b for b in same if b.id == t.target_id or (inst == b.id).any()]
            if UNARY_RELATIONS[t.relation].kind != "ordinal" and len(here) >= 2:
                assert unique_unary(t.relation, here, view) is target, q.text
            assert t.landmark_id is None
            unary_seen = True
        else:
            view = ViewFrame.from_pose(_world_view_pose(ds, key, q.agent, q.view))
            # re-checked against every instance of the class in the scene
            if t.parse.get("negated"):
                assert unique_negated_referent(t.relation, same, boxes[t.landmark_id], view) is target
            else:
                assert unique_referent(t.relation, same, boxes[t.landmark_id], view) is target
            assert t.view_dependent == RELATIONS[t.relation].view_dependent
        ids = {t.target_id} | ({t.landmark_id} if t.landmark_id else set())
        other = set().union(*(seen[b] for b in sc.agents if b != q.agent))
        if t.kind == "local":
            assert ids <= seen[q.agent]
        else:
            assert not ids <= seen[q.agent] and ids <= seen[q.agent] | other
        kinds.add(t.kind)
        m = ann.query_masks_rle(q.query_id)
        am, vis = rle_decode(m["amodal"]), rle_decode(m["visible"])
        assert am.any() and not (vis & ~am).any()
        assert t.visible_fraction == pytest.approx(vis.sum() / am.sum())
        inst = ann.query_view_instance_map(q.agent, q.view)
        assert np.array_equal(vis, inst == t.target_id)
    assert unary_seen


def test_text_carries_the_stored_words_and_phrasing(sim_root):
    """Each query's text holds the words its truth says it was written with (the target's noun
    up to a typo, the relation and landmark phrases), its family is one the phrasing allows, and a
    test split has ≥ 30 % of its queries in held-out families."""
    ds = Dataset(sim_root)
    for key in ds.scene_keys:
        sc, ann = ds.scene(key), ds.annotations(key)
        cats = {i.id: i.category for i in ann.truth.instances}
        families = sc.info.query_stats["phrasing"]["families"]
        unseen = 0
        for q in sc.queries():
            t = ann.truth.queries[q.query_id]
            p = t.parse
            assert p["target"] == cats[t.target_id] and families[q.query_id] == p["family"]
            assert FAMILIES[p["family"]].held_out == (p["phrasing"] == "unseen")
            unseen += p["phrasing"] == "unseen"
            if not p["typo"]:
                assert p["target_words"].split()[-1] in q.text, q.text
                if p["relation_words"] and p["relation_kind"] == "pairwise" and p["family"] != "possessive":
                    assert p["relation_words"] in q.text or "nowhere near" in q.text, q.text
            if t.landmark_id is not None:
                assert p["landmark"] == cats[t.landmark_id] and p["landmark_words"] in q.text
        assert unseen >= 0.3 * len(sc.queries())


def test_the_train_split_is_written_in_seen_phrasing_only():
    from sim_scenes.language import UNARY_PHRASES, write_query
    from sim_scenes.queries import Candidate, write_texts

    cands = []
    for k in range(300):
        kind = ("attribute", "pairwise", "unary")[k % 3]
        rel = {"attribute": None, "pairwise": "next_to", "unary": "leftmost"}[kind]
        c = Candidate("A", k // 8, k, 7 if kind == "pairwise" else None, rel, "none", "local", 1, 500, 400)
        c.relation_kind, c.target_category, c.colour = kind, "sofa", "grey"
        c.landmark_category = "table" if kind == "pairwise" else None
        c.key = ("A", k // 8, k)
        cands.append(c)
    write_texts(cands, "train", np.random.default_rng(0))
    assert all(not FAMILIES[c.family].held_out for c in cands)
    assert not any(w in c.text for c in cands for w in ("couch", "settee", "gray", "far left"))
    write_texts(cands, "sim", np.random.default_rng(0))
    fams = {c.family for c in cands}
    assert sum(c.parse["phrasing"] == "unseen" for c in cands) == int(np.ceil(0.4 * len(cands)))
    assert fams & set(HELD_OUT_FAMILIES) and fams - set(HELD_OUT_FAMILIES)
    assert any(w in c.text for c in cands for w in ("couch", "settee"))
    # typos are rare (3 %) and recorded
    n_typo = sum(c.parse["typo"] for c in cands)
    assert 0 < n_typo < 0.1 * len(cands)
    # a held-out unary phrasing never appears in seen writing
    held = {p.split("{t}")[0] for p in UNARY_PHRASES["leftmost"][1]}
    rng = np.random.default_rng(3)
    for _ in range(50):
        w = write_query(rng, target="chair", relation="leftmost", relation_kind="unary")
        assert w.family == "unary" and not any(w.text.startswith(h) and h != "the " for h in held)


def test_uniqueness_rejects_a_borderline_distractor():
    """Two chairs left of the table: one by a lot, one by a hair; the query must be dropped, and
    accepted once the second chair is clearly on the right."""
    T = np.eye(4)
    T[:3, :3] = np.array([[0, 0, 1.0], [-1, 0, 0], [0, -1, 0]])  # OpenCV camera looking along +x
    T[:3, 3] = [-4, 0, 0.3]
    table = Box(1, "sofa", np.array([0, 0, 0.4]), np.array([1.0, 1.0, 0.8]), 0.0)
    far_left = Box(2, "chair", np.array([0, 2.0, 0.4]), np.array([0.5, 0.5, 0.8]), 0.0)

    def run(y_second: float):
        second = Box(3, "chair", np.array([0, y_second, 0.4]), np.array([0.5, 0.5, 0.8]), 0.0)
        boxes = [table, far_left, second]
        attrs = {1: {"colour": "red"}, 2: {"colour": "blue"}, 3: {"colour": "blue"}}
        qv = QueryView("A", 0, T, np.ones((48, 64), np.uint16))
        full = np.ones((48, 64), bool)
        cands = generate_candidates(
            boxes,
            attrs,
            [qv],
            {"A": {1, 2, 3}, "B": set()},
            lambda v, i: full,
            np.random.default_rng(0),
            image_px=64 * 48,
        )
        return [c for c in cands if c.relation == "left_of" and c.landmark == 1]

    view = ViewFrame.from_pose(T)
    # camera right is −y: "left of the sofa" means larger y. The second chair holds by only 2 cm
    border = table.size[1] / 2 + 0.25 + max(0.05, 0.1 * 0.75) + 0.02
    assert RELATIONS["left_of"].test(
        Box(3, "chair", np.array([0, border, 0.4]), np.array([0.5, 0.5, 0.8])), table, view
    )
    assert run(border) == []
    accepted = run(-2.0)
    assert [c.target for c in accepted] == [2]


def test_evaluator_end_points_on_generated_queries(sim_root, tmp_path):
    res = evaluate(sim_root, reference_submission(sim_root, tmp_path / "o", "oracle"), tmp_path / "ro")
    f = res["splits"]["sim"]["referring"]["fused"]["amodal"]
    assert f["mIoU"] == 1.0 and f["mAcc"] == 1.0
    res = evaluate(sim_root, reference_submission(sim_root, tmp_path / "e", "empty"), tmp_path / "re")
    f = res["splits"]["sim"]["referring"]["fused"]["amodal"]
    assert f["mIoU"] == 0.0 and f["mAcc"] == 0.0


def test_show_writes_a_query_image_and_a_gallery(sim_root, tmp_path):
    ds = Dataset(sim_root)
    q = ds.scene("sim/S1").queries()[0]
    r = run_cli("show", sim_root, "--scene", "sim/S1", "--query", q.query_id, "--out", tmp_path / "q.png")
    assert r.returncode == 0, r.stderr
    from coquad.io import read_png

    img = read_png(tmp_path / "q.png")
    assert img.shape[0] > ds.scene("sim/S1").info.height  # the view plus the text bar
    r = run_cli("show", sim_root, "--scene", "sim/S1", "--out", tmp_path / "gallery")
    assert r.returncode == 0, r.stderr
    page = (tmp_path / "gallery" / "index.html").read_text()
    assert page.count("<figure") == len(ds.scene("sim/S1").queries()) and "data:image/jpeg;base64" in page
    r = run_cli("show", sim_root, "--scene", "sim/S1", "--query", "nope", "--out", tmp_path / "x.png")
    assert r.returncode == 2 and "no query" in r.stderr


def test_selection_meets_the_balance_quotas_when_candidates_allow():
    from sim_scenes.queries import MIN_QUERIES, QUOTAS, Candidate, balance_report, select

    rng = np.random.default_rng(0)
    cands = []
    for v in range(20):
        for k in range(10):
            kind = "cooperative" if rng.random() < 0.15 else "local"  # scarce, as in open rooms
            rt = ["view-dependent", "view-independent", "none"][int(rng.integers(3))]
            a = "AB"[v % 2]
            c = Candidate(a, v, k, None, None, rt, kind, 1, 100, 50, key=(a, v, k))
            c.relation_kind = "attribute" if rt == "none" else "pairwise"
            cands.append(c)
    rep = balance_report(select(cands, rng))
    assert rep["num_queries"] >= MIN_QUERIES
    assert rep["fraction_cooperative"] >= QUOTAS["cooperative"] - 1e-9
    assert rep["fraction_view_dependent"] >= QUOTAS["view-dependent"]
    assert rep["fraction_attribute_only"] >= QUOTAS["none"]
    # one query per (view, target) and at most 8 per view
    chosen = select(cands, np.random.default_rng(1))
    assert len({(c.agent, c.view, c.target) for c in chosen}) == len(chosen)
    assert max(sum(c.view == v for c in chosen) for v in range(20)) <= 8
