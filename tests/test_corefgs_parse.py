"""methods.corefgs.parse: every seen generator phrasing parses back to its structure (target,
relation, landmark, negation, ordinal); hand-written paraphrases the generator never produces
parse to what a reader means (more in test_corefgs_parse_natural.py)."""

import numpy as np
import pytest

from coquad.relations import RELATIONS, Box
from methods.corefgs.parse import EXTRA_RELATIONS, UNARY_RELATIONS, ParseError, parse_query, singular
from sim_scenes import language as L
from sim_scenes import queries as Q
from sim_scenes.language import CATEGORY_NAMES
from sim_scenes.textures import colour_names

COLOURS = sorted(colour_names())


def _check(p, target, relation, landmark=None, negated=False, ordinal=None, text=""):
    assert p.target_category == target, text
    assert p.relation == relation, text
    assert p.landmark_category == landmark, text
    assert p.negated == negated, text
    if ordinal is not None:
        assert p.ordinal == ordinal, text


def test_every_seen_phrasing_round_trips():
    """The train split's whole phrasing (every seen family, relation and category, without typos)
    parses back to its structure: what a method trained on train can rely on."""
    rng = np.random.default_rng(0)
    n = 0
    cats = list(CATEGORY_NAMES)
    for k in range(3000):
        t, lm = cats[k % len(cats)], cats[(k * 7 + 3) % len(cats)]
        if lm == t:
            continue
        kind = ("attribute", "pairwise", "unary")[k % 3]
        if kind == "attribute":
            col = COLOURS[k % len(COLOURS)]
            w = L.write_query(rng, target=t, relation=None, relation_kind=kind, colour=col)
            if w.typo:
                continue
            p = parse_query(w.text)
            _check(p, t, None, text=w.text)
            assert p.attributes == [col], w.text
        elif kind == "pairwise":
            rel = Q.QUERY_RELATIONS[k % len(Q.QUERY_RELATIONS)]
            neg = rel in L.NEGATABLE and k % 4 == 0
            col = COLOURS[k % len(COLOURS)] if k % 5 == 0 else None
            w = L.write_query(
                rng,
                target=t,
                relation=rel,
                relation_kind=kind,
                landmark=lm,
                landmark_colour=col,
                negated=neg,
                view_dependent=RELATIONS[rel].view_dependent,
                target_on_floor=bool(k % 2),
            )
            if w.typo:
                continue
            p = parse_query(w.text)
            _check(p, t, rel, lm, neg, text=w.text)
            if col:
                assert p.landmark_attributes == [col], w.text
        else:
            rel, ordinal = Q.QUERY_UNARY[k % len(Q.QUERY_UNARY)]
            w = L.write_query(rng, target=t, relation=rel, relation_kind=kind, ordinal=ordinal)
            if w.typo:
                continue
            _check(parse_query(w.text), t, rel, ordinal=ordinal, text=w.text)
        assert w.phrasing == "seen"
        n += 1
    assert n > 2500


def test_generator_candidates_parse_back():
    """Run the generator's own candidate and writing code on a hand-made room and parse what it
    emits, in train (seen) and test (with held-out) phrasing."""
    T = np.eye(4)
    T[:3, :3] = np.column_stack([[0, -1, 0], [0, 0, -1], [1, 0, 0]])  # looks along +x, right = −y
    T[:3, 3] = [0, 0, 0.5]
    boxes = [
        Box(1, "chair", [3, 1.2, 0.45], [0.5, 0.5, 0.9]),
        Box(2, "chair", [3, -1.2, 0.45], [0.5, 0.5, 0.9]),
        Box(3, "sofa", [3.0, 0, 0.4], [0.9, 1.6, 0.8]),
        Box(4, "mug", [4.5, 0.3, 0.55], [0.1, 0.1, 0.1], parent=5),
        Box(5, "table", [4.5, 0.3, 0.25], [0.8, 0.8, 0.5]),
        Box(6, "mug", [3.2, -3.5, 0.05], [0.1, 0.1, 0.1]),
        Box(7, "plant_small", [2.5, 0.9, 0.2], [0.3, 0.3, 0.4]),
        Box(8, "plant_small", [5, -2, 0.2], [0.3, 0.3, 0.4]),
    ]
    attrs = {1: {"colour": "red"}, 2: {"colour": "blue"}, 3: {"colour": "grey"}, 7: {"colour": "green"}}
    qv = Q.QueryView("A", 0, T, np.zeros((4, 4), np.uint16))
    n_kinds = set()
    for seed in range(12):  # different phrasings
        for split in ("train", "sim"):
            cands = Q.generate_candidates(
                boxes,
                attrs,
                [qv],
                {"A": {b.id for b in boxes}, "B": set()},
                lambda v, i: np.ones((30, 30), bool),
                np.random.default_rng(seed),
                image_px=900,
            )
            Q.write_texts(cands, split, np.random.default_rng(seed))
            for c in cands:
                n_kinds.add((c.relation_kind, c.negated))
                if c.parse["typo"]:
                    continue
                p = parse_query(c.text)
                _check(p, c.target_category, c.relation, c.landmark_category, c.negated, c.ordinal, c.text)
                if c.relation is None:
                    assert p.attributes == [c.colour], c.text
    assert {("attribute", False), ("pairwise", False), ("unary", False), ("pairwise", True)} <= n_kinds


# (text, target, attributes, relation, landmark, landmark attributes[, second landmark])
PARAPHRASES = [
    ("the mug sitting on top of the desk", "mug", [], "on", "desk", []),
    ("find the lamp that's to the left of the sofa", "lamp", [], "left_of", "sofa", []),
    ("which chair is nearest to the bed?", "chair", [], "closest_to", "bed", []),
    ("red vase beside the tv", "vase", ["red"], "next_to", "tv", []),
    ("Show me the book lying on the small table.", "book", [], "on", "table", ["small"]),
    ("where is the pillow that is on the grey sofa", "pillow", [], "on", "sofa", ["grey"]),
    ("the chair on the left of the desk", "chair", [], "left_of", "desk", []),
    ("the bin on the right-hand side of the wardrobe", "bin", [], "right_of", "wardrobe", []),
    ("Could you find the stool just behind the table?", "stool", [], "behind", "table", []),
    ("the clock hanging above the tv", "clock", [], "above", "tv", []),
    ("the rug underneath the bed", "rug", [], "beneath", "bed", []),
    ("the cat under the blue table", "cat", [], "beneath", "table", ["blue"]),
    ("the box placed in front of the cabinet", "box", [], "in_front_of", "cabinet", []),
    ("a bottle inside the cupboard", "bottle", [], "inside", "cabinet", []),  # synonym → category (issue 21)
    ("the books within the shelf", "book", [], "inside", "shelf", []),
    ("the floor lamp close to the armchair", "floor lamp", [], "next_to", "armchair", []),
    ("the stool right next to the bed", "stool", [], "next_to", "bed", []),
    ("the plant by the window", "plant", [], "next_to", "window", []),
    ("the chair far away from the tv", "chair", [], "far_from", "tv", []),
    ("the vase between the lamp and the red armchair", "vase", [], "between", "lamp", [], ("armchair", ["red"])),
    ("the mug in between the laptop and the monitor", "mug", [], "between", "laptop", [], ("monitor", [])),
    ("the closest chair to the bed", "chair", [], "closest_to", "bed", []),
    ("the stool that is farthest from the door", "stool", [], "farthest_from", "door", []),
    ("which of the pillows is furthest away from the tv?", "pillow", [], "farthest_from", "tv", []),
    ("the picture higher than the clock", "picture", [], "higher_than", "clock", []),
    ("the box larger than the bin", "box", [], "bigger_than", "bin", []),
    ("the small bowl smaller than the vase", "bowl", ["small"], "smaller_than", "vase", []),
    ("the small plant to the left of the green small plant", "small plant", [], "left_of", "small plant", ["green"]),
    ("the big wooden table", "table", ["big", "wooden"], None, None, []),
    ("the chair which is blue", "chair", ["blue"], None, None, []),
    ("the sofa in red", "sofa", ["red"], None, None, []),
    ("the yellow one among the vases", "vase", ["yellow"], None, None, []),
    ("one of the white shelves", "shelf", ["white"], None, None, []),
    ("the light-blue pillow", "pillow", ["light", "blue"], None, None, []),
    ("From my point of view, the laptop on the right of the monitor", "laptop", [], "right_of", "monitor", []),
    ("the bottle to the left of the bowl, from where I stand", "bottle", [], "left_of", "bowl", []),
    ("the tv stand atop the rug", "tv stand", [], "on", "rug", []),
    ("I'm looking for the nightstand adjacent to the bed", "nightstand", [], "next_to", "bed", []),
    ("the mug on the table next to the sofa", "mug", [], "on", "table", []),
    ("the black-colored monitor at the back of the desk", "monitor", ["black"], "behind", "desk", []),
    # no landmark: the unary relations among the same class (issue 21)
    ("the chair on the left", "chair", [], "leftmost", None, []),
    ("the lamp to the right, from here", "lamp", [], "rightmost", None, []),
]


@pytest.mark.parametrize("case", PARAPHRASES, ids=[c[0] for c in PARAPHRASES])
def test_paraphrases(case):
    text, target, attrs, rel, lm, lm_attrs, *second = case
    p = parse_query(text)
    assert (p.target, p.attributes, p.relation, p.landmark, p.landmark_attributes) == (target, attrs, rel, lm, lm_attrs)
    if second:
        assert (p.second_landmark, p.second_landmark_attributes) == (second[0][0], second[0][1])
    else:
        assert p.second_landmark is None
    assert p.raw == text
    assert p.relation is None or p.relation in RELATIONS or p.relation in EXTRA_RELATIONS + UNARY_RELATIONS


def test_paraphrase_list_is_large_and_covers_relations():
    assert len(PARAPHRASES) >= 30
    used = {c[3] for c in PARAPHRASES}
    assert (
        set(EXTRA_RELATIONS) <= used
        and {"left_of", "right_of", "in_front_of", "behind", "on", "above", "beneath", "inside", "next_to", "far_from"}
        <= used
    )


def test_viewpoint_flag_and_phrases():
    assert parse_query("from here, the mug left of the bowl").viewpoint
    assert parse_query("the mug left of the bowl from my perspective").viewpoint
    assert not parse_query("the mug left of the bowl").viewpoint
    p = parse_query("the red vase beside the tv")
    assert p.target_phrase == "red vase" and p.landmark_phrase == "tv" and p.relation_phrase == "beside"


def test_singular():
    for pl, sg in [
        ("chairs", "chair"),
        ("shelves", "shelf"),
        ("boxes", "box"),
        ("boxs", "box"),
        ("glass", "glass"),
        ("bodies", "body"),
        ("benches", "bench"),
        ("tvs", "tv"),
        ("vases", "vase"),
    ]:
        assert singular(pl) == sg


@pytest.mark.parametrize("bad", ["", "   ", None, 3])
def test_bad_input(bad):
    with pytest.raises(ParseError):
        parse_query(bad)
