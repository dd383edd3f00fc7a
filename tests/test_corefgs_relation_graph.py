"""methods.corefgs.relation_graph: the paper's node and edge features against hand computation,
the GNN's grounding after a short training on synthetic views, rejection, weights round trip."""

import math

import numpy as np
import pytest
import torch

from methods.corefgs.relation_graph import (
    EDGE_FEATURE_NAMES,
    RelationGNN,
    RelationGraphError,
    RelationSample,
    build_relation_graph,
    contrastive_loss,
    edge_embeddings,
    ground_relation,
    load_relation_gnn,
    node_geometry,
    relation_text,
    save_relation_gnn,
    train_relation_gnn,
)

H, W = 24, 32


def rect(r0, r1, c0, c1, h=H, w=W):
    m = np.zeros((h, w), bool)
    m[r0:r1, c0:c1] = True
    return m


def test_node_and_edge_features_by_hand():
    h, w = 10, 20
    mi = rect(2, 6, 2, 8, h, w)
    mi[2, 2] = False  # not a rectangle: area and centroid differ from the box's
    mj = rect(4, 8, 6, 14, h, w)
    yy, xx = np.mgrid[0:h, 0:w]
    di = 2.0 + 0.1 * xx  # depth varies over the mask
    dj = np.full((h, w), 3.0)
    g = node_geometry(np.stack([mi, mj]), np.stack([di, dj]))
    pi, _pj = np.argwhere(mi), np.argwhere(mj)  # (row, col)
    cxi, cyi = np.mean((pi[:, 1] + 0.5) / w), np.mean((pi[:, 0] + 0.5) / h)
    cxj, cyj = (9.5 + 0.5) / 20, (5.5 + 0.5) / 10
    dbar_i = np.mean([di[r, c] for r, c in pi])
    np.testing.assert_allclose(g[0], [cxi, cyi, dbar_i, 2 / 20, 2 / 10, 8 / 20, 6 / 10], atol=1e-12)
    np.testing.assert_allclose(g[1], [cxj, cyj, 3.0, 6 / 20, 4 / 10, 14 / 20, 8 / 10], atol=1e-12)

    G = build_relation_graph(
        np.stack([mi, mj]), np.stack([di, dj]), np.eye(2), [True, False], [False, True], node_ids=["chair", "sofa"]
    )
    assert G.edges.tolist() == [[0, 1], [1, 0]] and G.query_edges.tolist() == [0]
    r = dict(zip(EDGE_FEATURE_NAMES, G.edge_x[0].astype(np.float64)))
    area_i, area_j, inter = 23, 32, 4  # rows 4–5 × cols 6–7 overlap
    dx, dy = cxi - cxj, cyi - cyj
    want = {
        "dx": dx,
        "dy": dy,
        "dist": math.hypot(dx, dy),
        "d_depth": dbar_i - 3.0,
        "iou": inter / (area_i + area_j - inter),
        "cover_i_by_j": inter / area_i,
        "cover_j_by_i": inter / area_j,
        "sin": dy / math.hypot(dx, dy),
        "cos": dx / math.hypot(dx, dy),
        "mask_area_ratio": area_i / area_j,
        "bbox_area_ratio": (0.3 * 0.4) / (0.4 * 0.4),
    }
    for k, v in want.items():
        assert r[k] == pytest.approx(v, abs=1e-6), k
    assert dx < 0  # the chair is left of the sofa in the image
    back = dict(zip(EDGE_FEATURE_NAMES, G.edge_x[1].astype(np.float64)))  # the reverse edge mirrors it
    assert back["dx"] == pytest.approx(-dx) and back["cover_i_by_j"] == pytest.approx(inter / area_j)
    assert back["mask_area_ratio"] == pytest.approx(area_j / area_i)


def test_invisible_candidates_are_dropped_and_inputs_checked():
    m = np.stack([rect(0, 4, 0, 4), np.zeros((H, W), bool), rect(5, 9, 5, 9)])
    G = build_relation_graph(m, None, np.eye(3), [True, True, False], [False, False, True], node_ids=[7, 8, 9])
    assert G.node_ids == [7, 9] and G.query_edges.tolist() == [G.edge_position(0, 1)]
    with pytest.raises(RelationGraphError):
        build_relation_graph(m, None, np.eye(2), [True] * 3, [True] * 3)
    with pytest.raises(RelationGraphError):
        node_geometry(m)


# --------------------------------------------------------------------------- synthetic training

PREDS = ("left_of", "right_of", "in_front_of", "behind")
TEXT_DIM, EMB_DIM = 16, 6


def _text_embeddings():
    q, _ = np.linalg.qr(np.random.default_rng(5).normal(size=(TEXT_DIM, len(PREDS))))
    return {p: q[:, k] for k, p in enumerate(PREDS)}


def _labels(g, a, b):
    """Hand-made view relations: left/right by image-interval separation, front/behind by depth
    with horizontal overlap."""
    out = []
    if g[a, 5] < g[b, 3]:
        out.append("left_of")
    if g[a, 3] > g[b, 5]:
        out.append("right_of")
    overlap = min(g[a, 5], g[b, 5]) - max(g[a, 3], g[b, 3]) > 0
    if overlap and g[a, 2] < g[b, 2] - 0.5:
        out.append("in_front_of")
    if overlap and g[a, 2] > g[b, 2] + 0.5:
        out.append("behind")
    return out


def _random_view(rng, n):
    masks, depths = [], []
    for _ in range(n):
        w, hgt = rng.integers(3, 10), rng.integers(3, 10)
        c0, r0 = rng.integers(0, W - w), rng.integers(0, H - hgt)
        masks.append(rect(r0, r0 + hgt, c0, c0 + w))
        depths.append(np.full((H, W), rng.uniform(1.0, 5.0)))
    emb = np.eye(EMB_DIM)[rng.integers(0, EMB_DIM, size=n)] + 0.1 * rng.normal(size=(n, EMB_DIM))
    flags = rng.random(n) < 0.5
    flags[0], flags[-1] = True, False
    G = build_relation_graph(np.stack(masks), np.stack(depths), emb, flags, ~flags)
    pos = {(a, b): _labels(G.geometry, a, b) for a in range(G.num_nodes) for b in range(G.num_nodes) if a != b}
    return RelationSample(G, {k: v for k, v in pos.items() if v})


@pytest.fixture(scope="module")
def trained():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # tiny graphs: one thread is fastest on a shared CPU
    rng = np.random.default_rng(0)
    samples = [_random_view(rng, int(rng.integers(3, 7))) for _ in range(64)]
    model, hist = train_relation_gnn(
        samples, _text_embeddings(), hidden=32, layers=2, epochs=25, lr=3e-3, batch_graphs=32, seed=0
    )
    yield model, hist
    torch.set_num_threads(threads)


def _hand_view():
    """A sofa in the middle; chair A on its left, chair B on its right, B nearer the camera."""
    masks = np.stack([rect(10, 18, 12, 21), rect(8, 16, 2, 8), rect(9, 17, 25, 31)])
    depths = np.stack([np.full((H, W), d) for d in (3.0, 3.2, 2.0)])
    emb = np.stack([np.eye(EMB_DIM)[0], np.eye(EMB_DIM)[1], np.eye(EMB_DIM)[1]])
    return build_relation_graph(
        masks, depths, emb, [False, True, True], [True, False, False], node_ids=["sofa", "chair A", "chair B"]
    )


def test_training_lowers_the_loss(trained):
    _, hist = trained
    assert hist[-1] < 0.5 * hist[0]


def test_gnn_picks_the_left_and_right_candidates(trained):
    model, _ = trained
    G = _hand_view()
    phi = _text_embeddings()
    left = ground_relation(model, G, phi["left_of"])
    right = ground_relation(model, G, phi["right_of"])
    assert (left.target_id, left.landmark_id) == ("chair A", "sofa") and not left.rejected
    assert (right.target_id, right.landmark_id) == ("chair B", "sofa") and not right.rejected
    assert left.score >= 0.05 and len(left.edge_scores) == 2


def test_gnn_generalises_to_fresh_views(trained):
    model, _ = trained
    rng = np.random.default_rng(123)
    phi = _text_embeddings()
    hits = tried = 0
    for _ in range(60):
        s = _random_view(rng, int(rng.integers(3, 7)))
        G = s.graph
        for p in ("left_of", "right_of"):
            holders = {
                k
                for k, v in s.positives.items()
                if p in v and G.is_target[G.node_ids.index(k[0])] and G.is_landmark[G.node_ids.index(k[1])]
            }
            if not holders:
                continue
            got = ground_relation(model, G, phi[p], tau_R=-1.0)
            tried += 1
            hits += (got.target_id, got.landmark_id) in holders
    assert tried > 40 and hits / tried >= 0.85


def test_rejection_below_tau(trained):
    model, _ = trained
    G = _hand_view()
    z = edge_embeddings(model, G)[G.query_edges].astype(np.float64)
    v = np.random.default_rng(1).normal(size=TEXT_DIM)
    q, _ = np.linalg.qr(z.T)
    phi = v - q @ (q.T @ v)  # orthogonal to both query edges: every score is 0 < τ_R
    g = ground_relation(model, G, phi)
    assert g.rejected and g.target is None and abs(g.score) < 1e-6
    assert not ground_relation(model, G, phi, tau_R=-0.1).rejected


def test_scores_do_not_depend_on_node_order(trained):
    model, _ = trained
    G = _hand_view()
    perm = [2, 0, 1]
    masks = np.stack([rect(10, 18, 12, 21), rect(8, 16, 2, 8), rect(9, 17, 25, 31)])[perm]
    depths = np.stack([np.full((H, W), d) for d in (3.0, 3.2, 2.0)])[perm]
    emb = np.stack([np.eye(EMB_DIM)[0], np.eye(EMB_DIM)[1], np.eye(EMB_DIM)[1]])[perm]
    G2 = build_relation_graph(
        masks,
        depths,
        emb,
        np.array([False, True, True])[perm],
        np.array([True, False, False])[perm],
        node_ids=list(np.array(G.node_ids)[perm]),
    )
    z1, z2 = edge_embeddings(model, G), edge_embeddings(model, G2)
    for a, b in [(0, 1), (1, 0), (2, 0), (1, 2)]:
        ia, ib = G2.node_ids.index(G.node_ids[a]), G2.node_ids.index(G.node_ids[b])
        np.testing.assert_allclose(z1[G.edge_position(a, b)], z2[G2.edge_position(ia, ib)], atol=1e-5)


def test_weights_round_trip(trained, tmp_path):
    model, _ = trained
    p = tmp_path / "gnn.pt"
    save_relation_gnn(model, p, meta={"text_encoder": "test-orthonormal"})
    loaded, meta = load_relation_gnn(p)
    G = _hand_view()
    assert np.array_equal(edge_embeddings(model, G), edge_embeddings(loaded, G))
    assert meta == {"text_encoder": "test-orthonormal"} and loaded.config == model.config
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(RelationGraphError):
        load_relation_gnn(tmp_path / "junk.pt")


def _loss_by_loops(z, phi, Y, T, idx):
    """The documented loss written per positive, with the same sampled negative edges."""
    total, n = 0.0, 0
    for k, (e, r) in enumerate(zip(*np.nonzero(Y))):
        s = lambda a, b: float(z[a] @ phi[b]) / T  # noqa: E731
        terms = [s(e, r)] + [s(e, q) for q in range(Y.shape[1]) if not Y[e, q]]
        terms += [s(x, r) for x in idx[k]]
        total += -s(e, r) + math.log(sum(math.exp(t) for t in terms))
        n += 1
    return total / n


def test_contrastive_loss_matches_its_definition():
    rng = np.random.default_rng(2)
    z = rng.normal(size=(10, 5))
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    phi = rng.normal(size=(3, 5))
    phi /= np.linalg.norm(phi, axis=1, keepdims=True)
    Y = rng.random((10, 3)) < 0.35
    Y[0] = [True, True, False]  # a multi-positive edge
    gen = torch.Generator().manual_seed(4)
    got = float(
        contrastive_loss(
            torch.tensor(z), torch.tensor(phi), torch.tensor(Y), negatives=32, temperature=0.07, generator=gen
        )
    )
    # replay the sampler: the same generator state draws the same negative edges
    gen = torch.Generator().manual_seed(4)
    pe, pr = np.nonzero(Y)
    w = torch.tensor(~Y[:, pr].T).float()
    idx = torch.multinomial(w, 32, replacement=True, generator=gen).numpy()
    assert all(not Y[x, r] for k, r in enumerate(pr) for x in idx[k])
    assert got == pytest.approx(_loss_by_loops(z, phi, Y, 0.07, idx), rel=1e-9)


def test_relation_text():
    assert relation_text("left_of") == "left of"
    with pytest.raises(RelationGraphError):
        relation_text("sideways")
    with pytest.raises(RelationGraphError):
        RelationGNN(4, 4, layers=0)
