"""methods.corefgs.association: leaf summaries, the paper's affinity and greedy association rule
(§III-D), checked on hand-made maps and against an independent brute-force implementation."""

import itertools
import math

import numpy as np
import pytest

from coquad.geometry import Sim3, axis_angle_rotation, random_rotation
from methods.corefgs.association import (
    AssociationError,
    LeafSummary,
    affinity,
    associate,
    fuse_identities,
    iou3d,
    summarize_leaves,
    transform_box,
)

CHAIR, TABLE, LAMP = np.eye(8)[0], np.eye(8)[1], np.eye(8)[2]


def sample_box(rng, center, size, n=400):
    return np.asarray(center) + (rng.random((n, 3)) - 0.5) * np.asarray(size)


def make_map(rng, objects, S_local_from_world):
    """Gaussian means of `objects` [(leaf_id, center, size, embedding)] in a local frame
    x_local = S(x_world), plus a few floaters per object."""
    means, ids, emb = [], [], {}
    for lid, c, s, e in objects:
        pts = sample_box(rng, c, s)
        pts[:4] += rng.normal(scale=3.0, size=(4, 3))  # floaters: the median and percentiles ignore them
        means.append(S_local_from_world.apply(pts))
        ids.append(np.full(len(pts), lid))
        emb[lid] = e
    return np.concatenate(means), np.concatenate(ids), emb


def test_summaries_are_robust():
    rng = np.random.default_rng(1)
    means, ids, emb = make_map(rng, [(3, [1, 2, 0.5], [0.4, 0.6, 1.0], CHAIR)], Sim3.identity())
    means = np.vstack([means, [[9, 9, 9]]])
    ids = np.append(ids, -1)  # no leaf
    (s,) = summarize_leaves(means, ids, emb)
    assert s.leaf_id == 3 and s.n_gaussians == 400
    np.testing.assert_allclose(s.centroid, [1, 2, 0.5], atol=0.05)
    np.testing.assert_allclose(s.box_min, [1 - 0.18, 2 - 0.27, 0.05], atol=0.05)  # 5 % of the way in
    np.testing.assert_allclose(s.box_max, [1 + 0.18, 2 + 0.27, 0.95], atol=0.05)
    assert summarize_leaves(means, ids, emb, min_gaussians=500) == []
    assert summarize_leaves(means, ids, {}) == []
    with pytest.raises(AssociationError):
        summarize_leaves(means[:5], ids, emb)


def test_transform_box_and_iou():
    S = Sim3(2.0, axis_angle_rotation([0, 0, 1], 90), np.array([1.0, 0, 0]))
    lo, hi = transform_box(S, np.array([0, 0, 0.0]), np.array([1, 2, 3.0]))
    # x' = 2·(−y) + 1, y' = 2·x, z' = 2·z
    np.testing.assert_allclose(lo, [-3, 0, 0], atol=1e-12)
    np.testing.assert_allclose(hi, [1, 2, 6], atol=1e-12)
    S45 = Sim3(1.0, axis_angle_rotation([0, 0, 1], 45), np.zeros(3))
    lo, hi = transform_box(S45, -np.ones(3), np.ones(3))
    np.testing.assert_allclose(hi, [math.sqrt(2), math.sqrt(2), 1], atol=1e-12)
    assert iou3d(np.zeros(3), np.ones(3), np.array([0.5, 0, 0]), np.array([1.5, 1, 1])) == pytest.approx(1 / 3)
    assert iou3d(np.zeros(3), np.ones(3), np.array([2.0, 0, 0]), np.array([3, 1, 1])) == 0.0


def test_hand_made_maps_merge_same_object_and_keep_twins_apart():
    """World: chair 1 at x=1, chair 2 at x=2.5 (same class, same embedding, 1.5 m apart), a table
    and a lamp. A sees chair 1, chair 2, the table; B (its own scaled, rotated frame) sees chair 1,
    the table and the lamp, plus chair 2 in a second case."""
    rng = np.random.default_rng(0)
    chair1 = ([1.0, 0, 0.45], [0.5, 0.5, 0.9])
    chair2 = ([2.5, 0, 0.45], [0.5, 0.5, 0.9])
    table, lamp = ([1.5, 2.0, 0.4], [1.2, 0.8, 0.8]), ([-1.0, 1.0, 0.8], [0.3, 0.3, 1.6])
    S_A = Sim3.identity()
    S_B_from_world = Sim3(0.6, random_rotation(rng), np.array([3.0, -1.0, 0.5]))
    S_B_to_A = S_A @ S_B_from_world.inverse()  # the true T_B→A
    mA, iA, eA = make_map(rng, [(10, *chair1, CHAIR), (11, *chair2, CHAIR), (12, *table, TABLE)], S_A)
    LA = summarize_leaves(mA, iA, eA)

    mB, iB, eB = make_map(rng, [(20, *chair1, CHAIR), (21, *table, TABLE), (22, *lamp, LAMP)], S_B_from_world)
    LB = summarize_leaves(mB, iB, eB)
    m = associate(LA, LB, S_B_to_A)
    assert {(a, b) for a, b, _ in m} == {(10, 20), (12, 21)}
    assert all(s >= 0.45 for *_, s in m)

    # B sees chair 2 only: same embedding as A's chair 1, but 1.5 m away and no overlap
    mB2, iB2, eB2 = make_map(rng, [(30, *chair2, CHAIR), (31, *lamp, LAMP)], S_B_from_world)
    LB2 = summarize_leaves(mB2, iB2, eB2)
    aff = affinity(LA[:1], LB2[:1], S_B_to_A)
    assert aff.score[0, 0] >= 0.45 and aff.distance[0, 0] == pytest.approx(1.5, abs=0.05) and aff.iou[0, 0] == 0
    assert associate(LA[:1], LB2, S_B_to_A) == []  # the gate (distance or IoU) keeps the twins apart
    assert {(a, b) for a, b, _ in associate(LA, LB2, S_B_to_A)} == {(11, 30)}  # it matches its own twin

    fused = fuse_identities(LA, LB, m)
    assert fused.num_global == 4  # chair 1, chair 2, table, lamp
    assert fused.global_A[10] == fused.global_B[20] and fused.global_A[12] == fused.global_B[21]
    assert fused.global_B[22] not in (fused.global_A[10], fused.global_A[11], fused.global_A[12])
    assert sorted(fused.members[fused.global_A[10]]) == [("A", 10), ("B", 20)]
    # nothing averaged: the summaries still hold their own embeddings
    assert np.array_equal(LB[0].embedding, CHAIR)

    # a wrong alignment (B left in its own frame) must not merge the chair with anything
    assert (10, 20) not in {(a, b) for a, b, _ in associate(LA, LB, Sim3.identity())}


def test_weights_used_as_published():
    """One hand-computed pair: λ = (0.45, 0.30, 0.15) with no renormalisation (sum 0.9)."""
    e = np.array([1.0, 0.0])
    a = LeafSummary(0, e, [0, 0, 0], [-0.5, -0.5, -0.5], [0.5, 0.5, 0.5], 10)
    b = LeafSummary(1, np.array([math.cos(0.3), math.sin(0.3)]), [0.2, 0, 0], [-0.3, -0.5, -0.5], [0.7, 0.5, 0.5], 10)
    aff = affinity([a], [b], Sim3.identity())
    want = 0.45 * math.cos(0.3) + 0.30 * math.exp(-0.2 / 0.5) + 0.15 * (0.8 / 1.2)
    assert aff.score[0, 0] == pytest.approx(want, abs=1e-12)
    # identical leaves score 0.9, not 1
    assert affinity([a], [a], Sim3.identity()).score[0, 0] == pytest.approx(0.9)


def _brute_force(LA, LB, S, lam=(0.45, 0.30, 0.15), sigma=0.5, ts=0.45, tc=0.75, tb=0.01):
    """Independent: per-pair loops, explicit corner enumeration, and greedy as "repeatedly take
    the best admissible pair among free leaves"."""

    def score(a, b):
        cb = S.scale * S.R @ b.centroid + S.t
        d = float(np.linalg.norm(a.centroid - cb))
        corners = np.array(
            [
                [(b.box_min, b.box_max)[k][ax] for ax, k in enumerate(bits)]
                for bits in itertools.product((0, 1), repeat=3)
            ]
        )
        moved = np.array([S.scale * S.R @ p + S.t for p in corners])
        blo, bhi = moved.min(0), moved.max(0)
        ov = np.prod([max(0.0, min(a.box_max[k], bhi[k]) - max(a.box_min[k], blo[k])) for k in range(3)])
        union = np.prod(a.box_max - a.box_min) + np.prod(bhi - blo) - ov
        iou = ov / union
        cos = float(a.embedding @ b.embedding / np.linalg.norm(a.embedding) / np.linalg.norm(b.embedding))
        return lam[0] * cos + lam[1] * math.exp(-d / sigma) + lam[2] * iou, d, iou

    table = {(i, j): score(a, b) for (i, a), (j, b) in itertools.product(enumerate(LA), enumerate(LB))}
    freeA, freeB, out = set(range(len(LA))), set(range(len(LB))), []
    while True:
        adm = [
            (s, -i, -j)
            for (i, j), (s, d, iou) in table.items()
            if i in freeA and j in freeB and s >= ts and (d <= tc or iou >= tb)
        ]
        if not adm:
            return out
        s, i, j = max(adm)
        out.append((LA[-i].leaf_id, LB[-j].leaf_id, s))
        freeA.discard(-i)
        freeB.discard(-j)


def test_greedy_matches_brute_force_on_random_inputs():
    rng = np.random.default_rng(7)
    total = 0
    for trial in range(40):
        nA, nB = rng.integers(1, 9, size=2)
        D = 4
        protos = rng.normal(size=(3, D))  # few classes: many same-class candidates

        def leaf(lid, c, half, e):
            return LeafSummary(lid, e, c, c - half, c + half, 50)

        S = Sim3(rng.uniform(0.5, 2.0), random_rotation(rng), rng.normal(size=3)) if trial % 2 else Sim3.identity()
        S_inv = S.inverse()
        LA = [
            leaf(
                k,
                rng.uniform(-2, 2, size=3),
                rng.uniform(0.1, 0.8, size=3),
                protos[rng.integers(3)] + 0.3 * rng.normal(size=D),
            )
            for k in range(nA)
        ]
        LB = []
        for k in range(nB):
            if rng.random() < 0.6:  # a noisy copy of one of A's leaves, expressed in B's frame
                src = LA[rng.integers(nA)]
                c = src.centroid + rng.normal(scale=0.4, size=3)
                half = (src.box_max - src.box_min) / 2 * rng.uniform(0.7, 1.3, size=3)
                e = src.embedding + 0.3 * rng.normal(size=D)
            else:
                c, half, e = rng.uniform(-2, 2, size=3), rng.uniform(0.1, 0.8, size=3), protos[rng.integers(3)]
            # B's leaf in B's frame: its centroid mapped by S⁻¹, an axis-aligned box of the same volume
            LB.append(leaf(100 + k, S_inv.apply(c), half / S.scale, e))
        got = associate(LA, LB, S)
        want = _brute_force(LA, LB, S)
        assert [(a, b) for a, b, _ in got] == [(a, b) for a, b, _ in want]
        np.testing.assert_allclose([s for *_, s in got], [s for *_, s in want], atol=1e-9)
        total += len(got)
    assert total > 60  # the random cases do produce matches (and conflicts between them)


def test_fuse_identities_checks():
    a = LeafSummary(0, [1.0], [0, 0, 0], [0, 0, 0], [1, 1, 1], 1)
    b = LeafSummary(5, [1.0], [0, 0, 0], [0, 0, 0], [1, 1, 1], 1)
    f = fuse_identities([a], [b], [])
    assert f.num_global == 2 and f.global_A[0] != f.global_B[5]
    with pytest.raises(AssociationError):
        fuse_identities([a], [b], [(0, 5, 0.9), (0, 5, 0.9)])
    with pytest.raises(AssociationError):
        fuse_identities([a], [b], [(1, 5, 0.9)])
    with pytest.raises(AssociationError):
        LeafSummary(0, [1.0], [0, 0], [0, 0, 0], [1, 1, 1], 1)
