"""methods.corefgs.relation_train: labels of a hand-placed view against relations worked out by
hand, the grounding metric against a hand count, training on ray-cast views beats chance on
views of other layouts, the dataset walk and the entry point on a toy dataset, bad inputs."""

import math

import numpy as np
import pytest
import torch
from torch import nn

from coquad.dataset import Camera, Instance, SceneAnnotations
from coquad.geometry import SE3
from coquad.toyscene import ToyConfig, cast, make_toy_dataset
from methods.corefgs.relation_graph import RelationSample, build_relation_graph, load_relation_gnn, train_relation_gnn
from methods.corefgs.relation_train import (
    COLOUR_EMBED_DIM,
    TRAIN_RELATIONS,
    RelationTrainError,
    collect_relation_samples,
    colour_embed_fn,
    evaluate_grounding,
    main,
    view_sample,
)


def _camera(w=160, h=120, f=100.0):
    return Camera(np.array([[f, 0, w / 2 - 0.5], [0, f, h / 2 - 0.5], [0, 0, 1.0]]), w, h)


# camera at (0, 0, 0.5) looking along world +x: its right is world −y, its down world −z
R_LOOK_X = np.array([[0.0, 0, 1], [-1, 0, 0], [0, -1, 0]])
T_LOOK_X = SE3(R_LOOK_X, np.array([0.0, 0, 0.5]))


def _hand_boxes():
    return [
        Instance(1, "box", {}, (3.0, 1.0, 0.5), (0.4, 0.4, 0.4), 0.0),
        Instance(2, "crate", {}, (3.0, -1.0, 0.5), (0.6, 0.6, 0.6), 0.0),
        Instance(3, "lamp", {}, (5.0, 1.0, 0.8), (0.4, 0.4, 1.6), 0.0),
    ]


def _cast(insts, cam=None, T=T_LOOK_X):
    cam = cam or _camera()
    rgb, depth, ids = cast(cam, T, insts)
    return cam, rgb, depth, ids


def test_labels_of_a_hand_placed_view():
    insts = _hand_boxes()
    cam, rgb, depth, ids = _cast(insts)
    depth = depth.copy()
    r, c = np.argwhere(ids == 1)[0]
    depth[r, c] = np.nan  # an invalid depth pixel inside box 1
    s = view_sample(rgb, depth, ids, cam.K, T_LOOK_X.matrix(), {i.id: i for i in insts}, colour_embed_fn, min_pixels=20)
    assert s.graph.node_ids == [1, 2, 3]
    assert s.graph.is_target.all() and s.graph.is_landmark.all() and len(s.graph.query_edges) == 6
    # By hand (camera right r = −y, forward f = +x): r-intervals box1 [−1.2, −0.8], crate [0.7, 1.3],
    # lamp [−1.2, −0.8], lateral margin 0.05 m; f-intervals [2.8, 3.2], [2.7, 3.3], [4.8, 5.2].
    # Footprint gaps 1–2 1.5 m, 1–3 1.6 m, 2–3 √(1.5² + 1.5²) = 2.12 m (far, ≥ 2 m; nothing within
    # 0.5 m, no footprint overlap: no on/above/beneath/inside/next_to). Centre heights 0.5, 0.5, 0.8
    # (margin 0.1). Volumes 0.064, 0.216, 0.256 m³: ratios 3.4, 4.0, 1.19 (threshold 1.5).
    want = {
        (1, 2): {"left_of", "smaller_than"},
        (2, 1): {"right_of", "bigger_than"},
        (1, 3): {"in_front_of", "lower_than", "smaller_than"},
        (3, 1): {"behind", "higher_than", "bigger_than"},
        (2, 3): {"right_of", "far_from", "lower_than"},
        (3, 2): {"left_of", "far_from", "higher_than"},
    }
    assert {k: set(v) for k, v in s.positives.items()} == want
    # the node's mean depth is the frame depth over the mask's valid pixels
    for k, i in enumerate(s.graph.node_ids):
        assert s.graph.geometry[k, 2] == pytest.approx(float(np.nanmean(depth[ids == i])), rel=1e-6)
    assert s.graph.node_x.shape[1] == COLOUR_EMBED_DIM + 7
    # a graph at half scale (as the query side's reduced-resolution candidates): same labels and
    # embeddings, the same mean depths, image geometry within a pixel of the small image
    sh = view_sample(
        rgb, depth, ids, cam.K, T_LOOK_X, {i.id: i for i in insts}, colour_embed_fn, min_pixels=20, graph_scale=0.5
    )
    assert sh.graph.node_ids == s.graph.node_ids and sh.positives == s.positives
    np.testing.assert_allclose(sh.graph.node_x[:, :-7], s.graph.node_x[:, :-7])
    np.testing.assert_allclose(sh.graph.geometry[:, 2], s.graph.geometry[:, 2])
    np.testing.assert_allclose(sh.graph.geometry[:, [0, 3, 5]], s.graph.geometry[:, [0, 3, 5]], atol=2 / 80)
    np.testing.assert_allclose(sh.graph.geometry[:, [1, 4, 6]], s.graph.geometry[:, [1, 4, 6]], atol=2 / 60)
    # a subset of relations labels only those
    s2 = view_sample(
        rgb, depth, ids, cam.K, T_LOOK_X, {i.id: i for i in insts}, min_pixels=20, relations=("left_of", "far_from")
    )
    assert {k: set(v) for k, v in s2.positives.items()} == {
        k: v & {"left_of", "far_from"} for k, v in want.items() if v & {"left_of", "far_from"}
    }
    # seen from the other side (camera looking −x from x = 8), left and right swap
    T_back = SE3(np.array([[0.0, 0, -1], [1, 0, 0], [0, -1, 0]]), np.array([8.0, 0, 0.5]))
    cam, rgb, depth, ids = _cast(insts, T=T_back)
    s3 = view_sample(rgb, depth, ids, cam.K, T_back, {i.id: i for i in insts}, min_pixels=20)
    assert "right_of" in s3.positives[(1, 2)] and "left_of" in s3.positives[(2, 1)]
    assert "behind" in s3.positives[(1, 3)] and "in_front_of" in s3.positives[(3, 1)]


def test_fewer_than_two_visible_instances_give_none():
    insts = _hand_boxes()
    cam, rgb, depth, ids = _cast(insts[:1])
    assert view_sample(rgb, depth, ids, cam.K, T_LOOK_X, {i.id: i for i in insts}, min_pixels=20) is None
    cam, rgb, depth, ids = _cast(insts)
    area = {i: int((ids == i).sum()) for i in (1, 2, 3)}
    # only the largest clears min_pixels
    big = sorted(area.values())
    assert view_sample(rgb, depth, ids, cam.K, T_LOOK_X, {i.id: i for i in insts}, min_pixels=big[1] + 1) is None
    s = view_sample(rgb, depth, ids, cam.K, T_LOOK_X, {i.id: i for i in insts}, min_pixels=big[1])
    assert len(s.graph.node_ids) == 2
    # ids not in the instance table are ignored
    assert view_sample(rgb, depth, ids, cam.K, T_LOOK_X, {1: insts[0]}, min_pixels=20) is None


def test_bad_inputs_are_one_line_errors():
    insts = _hand_boxes()
    cam, rgb, depth, ids = _cast(insts)
    table = {i.id: i for i in insts}
    bad = [
        dict(rgb=rgb.astype(np.float32)),
        dict(depth_m=depth[:-1]),
        dict(instance_ids=ids.astype(np.float32)),
        dict(K=np.eye(2)),
        dict(T_W_C=np.diag([1.0, 1.0, 2.0, 1.0])),
        dict(instances=list(insts)),
        dict(instances={5: insts[0]}),
        dict(min_pixels=0),
        dict(graph_scale=0.0),
        dict(graph_scale=2.0),
        dict(relations=("left_of", "sideways")),
        dict(relations=("between",)),
        dict(embed_fn=lambda rgb, m, d, K: np.zeros((1, 4))),
    ]
    for kw in bad:
        args = dict(
            rgb=rgb,
            depth_m=depth,
            instance_ids=ids,
            K=cam.K,
            T_W_C=T_LOOK_X,
            instances=table,
            embed_fn=colour_embed_fn,
            min_pixels=20,
        )
        args.update(kw)
        with pytest.raises(RelationTrainError) as e:
            view_sample(**args)
        assert "\n" not in str(e.value) and str(e.value), kw
    # a camera looking straight down has no ground frame: no view-dependent labels, so no sample
    T_down = SE3(np.array([[1.0, 0, 0], [0, -1, 0], [0, 0, -1]]), np.array([3.0, 0, 4.0]))
    cam, rgb, depth, ids = _cast(insts, T=T_down)
    assert view_sample(rgb, depth, ids, cam.K, T_down, table, min_pixels=5) is None
    s = view_sample(rgb, depth, ids, cam.K, T_down, table, min_pixels=5, relations=("far_from",))
    assert {k: list(v) for k, v in s.positives.items()} == {(2, 3): ["far_from"], (3, 2): ["far_from"]}


# --------------------------------------------------------------------------- the metric


class _FixedEdges(nn.Module):
    """A stand-in model returning given edge embeddings."""

    def __init__(self, z):
        super().__init__()
        self.z = torch.as_tensor(z, dtype=torch.float32)
        self.config = {"text_dim": self.z.shape[1]}

    def forward(self, node_x, edges, edge_x):
        return self.z


def test_evaluate_grounding_by_hand():
    m = np.zeros((3, 8, 8), bool)
    m[0, :2, :2] = m[1, 3:5, 3:5] = m[2, 6:, 6:] = True
    G = build_relation_graph(m, None, np.eye(3), [True] * 3, [True] * 3, node_ids=[10, 20, 30])
    e = {tuple(G.edges[k]): k for k in range(len(G.edges))}
    phi = {"left_of": np.array([1.0, 0.0]), "on": np.array([0.0, 1.0])}
    z = np.zeros((len(G.edges), 2))
    # landmark 30: left_of holds for 10 only, the model prefers 20 → wrong (chance 1/2)
    z[e[(0, 2)]], z[e[(1, 2)]] = [0.2, 0], [0.9, 0]
    # landmark 10: left_of holds for 20 and 30, the model prefers 30 → right (chance 1)… excluded:
    # every candidate holds, so it is no case. "on" holds for 20 only, the model prefers 20 → right (chance 1/2)
    z[e[(1, 0)]], z[e[(2, 0)]] = [0.5, 0.8], [0.7, 0.1]
    # landmark 20: "on" holds for 30, not 10; the model prefers 30 → right (chance 1/2)
    z[e[(0, 1)]], z[e[(2, 1)]] = [0, -0.3], [0, 0.4]
    pos = {(10, 30): ["left_of"], (20, 10): ["left_of", "on"], (30, 10): ["left_of"], (30, 20): ["on"]}
    r = evaluate_grounding(_FixedEdges(z), [RelationSample(G, pos)], phi)
    assert r["per_relation"]["left_of"] == {"n": 1, "top1": 0.0, "chance": 0.5}
    assert r["per_relation"]["on"] == {"n": 2, "top1": 1.0, "chance": 0.5}
    assert r["overall"]["n"] == 3 and r["overall"]["top1"] == pytest.approx(2 / 3)
    assert r["macro"]["top1"] == pytest.approx(0.5)
    assert r["view_dependent"]["n"] == 1 and r["view_independent"]["n"] == 2


# --------------------------------------------------------------------------- learning


def _look_at(eye, target):
    f = np.asarray(target, float) - eye
    f /= np.linalg.norm(f)
    r = np.cross(f, [0.0, 0, 1])
    r /= np.linalg.norm(r)
    return SE3(np.stack([r, np.cross(f, r), f], axis=1), np.asarray(eye, float))


def _random_layout(rng):
    """3–5 boxes on the floor, one sometimes standing on another, each of a random colour."""
    insts, n = [], int(rng.integers(3, 6))
    colours = ["red", "green", "blue", "yellow"]
    while len(insts) < n:
        s = rng.uniform(0.25, 0.9, 3)
        c = (*rng.uniform(-1.6, 1.6, 2), s[2] / 2)
        colour = colours[int(rng.integers(4))]
        cand = Instance(len(insts) + 1, "obj", {"colour": colour}, c, tuple(s), rng.uniform(0, np.pi))
        if all(np.hypot(c[0] - o.center[0], c[1] - o.center[1]) > 0.75 for o in insts):
            insts.append(cand)
    if rng.random() < 0.5:  # a small box on the first one
        b = insts[0]
        h = rng.uniform(0.15, 0.3)
        insts.append(
            Instance(
                len(insts) + 1,
                "obj",
                {"colour": "blue"},
                (b.center[0], b.center[1], b.size[2] + h / 2),
                (0.2, 0.2, h),
                0.0,
                support_parent=b.id,
            )
        )
    return insts


def _random_views(rng, layouts, views_per_layout, cam):
    out = []
    for _ in range(layouts):
        insts = _random_layout(rng)
        table = {i.id: i for i in insts}
        for _ in range(views_per_layout):
            a = rng.uniform(0, 2 * np.pi)
            eye = np.array([4.2 * math.cos(a), 4.2 * math.sin(a), rng.uniform(0.8, 1.6)])
            T = _look_at(eye, np.array([*rng.normal(0, 0.2, 2), 0.3]))
            rgb, depth, ids = cast(cam, T, insts)
            s = view_sample(rgb, depth, ids, cam.K, T, table, colour_embed_fn, min_pixels=12)
            if s is not None:
                out.append(s)
    return out


@pytest.fixture(scope="module")
def toy_phi():
    q, _ = np.linalg.qr(np.random.default_rng(3).normal(size=(24, len(TRAIN_RELATIONS))))
    return {n: q[:, k] for k, n in enumerate(TRAIN_RELATIONS)}


def test_training_on_ray_cast_views_beats_chance_on_other_layouts(toy_phi):
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        cam = _camera(96, 72, 60.0)
        rng = np.random.default_rng(0)
        train = _random_views(rng, 24, 4, cam)
        held = _random_views(rng, 10, 3, cam)  # different layouts
        model, hist = train_relation_gnn(train, toy_phi, hidden=32, layers=2, epochs=40, lr=3e-3, batch_graphs=16)
        r = evaluate_grounding(model, held, toy_phi)
    finally:
        torch.set_num_threads(threads)
    assert hist[-1] < 0.6 * hist[0]
    assert r["overall"]["n"] > 100
    # measured over four seeds: ≈ 94 % against a chance of ≈ 43 %
    for grp in ("overall", "view_dependent", "view_independent"):
        assert r[grp]["top1"] > r[grp]["chance"] + 0.3, (grp, r[grp])
    for name in ("left_of", "right_of", "higher_than"):
        p = r["per_relation"][name]
        assert p["n"] >= 20 and p["top1"] > p["chance"] + 0.2, (name, p)


# --------------------------------------------------------------------------- the dataset walk and main


@pytest.fixture(scope="module")
def toy_root(tmp_path_factory):
    cfg = ToyConfig(width=96, height=72, frames=6, query_views=2)
    return make_toy_dataset(tmp_path_factory.mktemp("toy"), scenes=("T0", "T1", "T2"), split="train", config=cfg)


def test_collect_reads_the_annotated_frames(toy_root):
    samples = collect_relation_samples(toy_root, "train", ["T1"], frame_step=2, min_pixels=10)
    ann = SceneAnnotations(toy_root, "train", "T1")
    want = []  # independently: the visible ids of frames 0, 2, 4 of each agent
    for a in ("A", "B"):
        for i in (0, 2, 4):
            u, c = np.unique(ann.instance_map(a, i), return_counts=True)
            vis = [int(x) for x, n in zip(u, c) if x and n >= 10]
            if len(vis) >= 2:
                want.append(vis)
    assert [s.graph.node_ids for s in samples] == want
    # the view-independent labels need no camera: check "on" against the support graph (box 4 on table 3)
    both = [s for s in samples if {3, 4} <= set(s.graph.node_ids)]
    assert both and all("on" in s.positives[(4, 3)] for s in both)
    assert {k for s in samples for k, v in s.positives.items() if "on" in v} == {(4, 3)}
    with pytest.raises(RelationTrainError, match="query_views/instance"):  # the toy scenes have no query-view maps
        collect_relation_samples(toy_root, "train", ["T1"], frame_step=2, min_pixels=10, use_query_views=True)
    with pytest.raises(RelationTrainError):
        collect_relation_samples(toy_root, "train", ["T9"])
    with pytest.raises(RelationTrainError):
        collect_relation_samples(toy_root, "train", frame_step=0)


class _FakeEncoder:
    name = "fake-encoder"

    def __init__(self, phi):
        self.phi = phi

    def encode(self, texts):
        from methods.corefgs.relation_graph import RELATION_TEXT

        back = {v: k for k, v in RELATION_TEXT.items()}
        return np.stack([self.phi[back[t]] for t in texts]).astype(np.float32)


def test_main_trains_saves_and_reports(toy_root, tmp_path, toy_phi):
    out = tmp_path / "w" / "relation_gnn.pt"
    conf = {"epochs": 3, "frame_step": 2, "min_pixels": 10, "hidden": 16, "val_scenes": ["T2"], "refit_all": True}
    s = main(toy_root, out, conf, encoder=_FakeEncoder(toy_phi), progress=False)
    assert s["train_scenes"] == ["T0", "T1"] and s["val_scenes"] == ["T2"]
    assert s["num_samples"]["train"] > 0 and s["num_samples"]["val"] > 0 and len(s["loss"]) == 3
    assert s["val_metrics"]["overall"]["n"] > 0 and s["weights_trained_on"] == ["T0", "T1", "T2"]
    model, meta = load_relation_gnn(out)
    assert model.config == {"embed_dim": COLOUR_EMBED_DIM, "text_dim": 24, "hidden": 16, "layers": 2}
    assert meta["dataset"]["generator"]["name"] == "coquad.toyscene" and meta["text_encoder"] == "fake-encoder"
    assert meta["embedder"] == "colour_embed_fn" and meta["relations"] == list(TRAIN_RELATIONS)
    assert meta["val_metrics"]["overall"]["n"] == s["val_metrics"]["overall"]["n"]
    with pytest.raises(RelationTrainError):
        main(toy_root, out, "nope", encoder=_FakeEncoder(toy_phi), progress=False)
    with pytest.raises(RelationTrainError):
        main(toy_root, out, {"val_scenes": 3}, encoder=_FakeEncoder(toy_phi), progress=False)
    with pytest.raises(RelationTrainError):
        main(toy_root, out, {"epochz": 3}, encoder=_FakeEncoder(toy_phi), progress=False)


def test_bad_input_is_one_line_and_exit_2(toy_root, tmp_path, capsys):
    """The library's error, through the guard every `coquad` command runs in (`coquad train
    corefgs` is the command; relation_train has no CLI of its own)."""
    from coquad.clikit import guarded

    out = tmp_path / "never.pt"
    assert (
        guarded(
            "coquad train corefgs", lambda: main(toy_root, out, embed_fn=colour_embed_fn, scenes=["T9"], progress=False)
        )
        == 2
    )
    err = capsys.readouterr().err.strip()
    assert "T9" in err and "\n" not in err and not out.exists()


def test_train_relations_are_the_phrased_coquad_relations():
    from coquad.relations import RELATIONS
    from methods.corefgs.relation_graph import RELATION_TEXT

    assert set(TRAIN_RELATIONS) == {
        "left_of",
        "right_of",
        "in_front_of",
        "behind",
        "on",
        "above",
        "beneath",
        "inside",
        "next_to",
        "far_from",
        "higher_than",
        "lower_than",
        "bigger_than",
        "smaller_than",
    }
    assert set(TRAIN_RELATIONS) <= set(RELATIONS) and set(TRAIN_RELATIONS) <= set(RELATION_TEXT)
