"""Unary relations (leftmost, n-th from the left, closest to me, to my left, biggest) and negation:
their truth, margins and uniqueness, against hand-placed boxes."""

import math

import numpy as np
import pytest

from coquad.relations import (
    RANK_LATERAL_MARGIN_M,
    RANK_SIZE_RATIO,
    UNARY_RELATIONS,
    Box,
    RelationError,
    ViewFrame,
    unique_negated_referent,
    unique_referent,
    unique_unary,
)

# a camera at (0, -5, 1.2) looking along +y: its right is +x
VIEW = ViewFrame.from_forward([0.0, 1.0], [0.0, -5.0, 1.2])


def chair(i, x, y=0.0, s=0.5):
    return Box(i, "chair", np.array([x, y, s / 2]), np.array([s, s, s]))


def test_leftmost_and_rightmost_pick_the_extremes_along_the_camera_right():
    chairs = [chair(1, -1.0), chair(2, 0.2), chair(3, 1.5)]
    assert unique_unary("leftmost", chairs, VIEW) is chairs[0]
    assert unique_unary("rightmost", chairs, VIEW) is chairs[2]
    # the same chairs seen from the other side: left and right swap
    back = ViewFrame.from_forward([0.0, -1.0], [0.0, 5.0, 1.2])
    assert unique_unary("leftmost", chairs, back) is chairs[2]


def test_a_ranked_answer_needs_its_margin_to_the_next_one():
    near = RANK_LATERAL_MARGIN_M - 0.01
    assert unique_unary("leftmost", [chair(1, 0.0), chair(2, near)], VIEW) is None
    far = RANK_LATERAL_MARGIN_M + 0.01
    got = unique_unary("leftmost", [chair(1, 0.0), chair(2, far)], VIEW)
    assert got is not None and got.id == 1
    assert unique_unary("leftmost", [chair(1, 0.0)], VIEW) is None  # one object is no ranking


def test_ordinal_counts_from_its_side_and_checks_both_neighbours():
    chairs = [chair(1, -2.0), chair(2, -1.0), chair(3, 0.0), chair(4, 1.0)]
    assert unique_unary("nth_from_left", chairs, VIEW, ordinal=2).id == 2
    assert unique_unary("nth_from_right", chairs, VIEW, ordinal=2).id == 3
    assert unique_unary("nth_from_left", chairs, VIEW, ordinal=3).id == 3
    # the 2nd from the left is too close to the 3rd: ambiguous
    close = [chair(1, -2.0), chair(2, -1.0), chair(3, -1.0 + RANK_LATERAL_MARGIN_M / 2)]
    assert unique_unary("nth_from_left", close, VIEW, ordinal=2) is None
    assert unique_unary("nth_from_left", chairs[:1] + chairs[1:2], VIEW, ordinal=3) is None
    with pytest.raises(RelationError):
        unique_unary("nth_from_left", chairs, VIEW)


def test_closest_and_farthest_from_me_use_the_ground_distance_to_the_camera():
    chairs = [chair(1, 0.0, -3.0), chair(2, 0.5, -1.0), chair(3, -0.5, 2.0)]
    assert unique_unary("closest_to_me", chairs, VIEW).id == 1
    assert unique_unary("farthest_from_me", chairs, VIEW).id == 3
    # distances 2.0 and 2.2: within the 0.4 m margin
    assert unique_unary("closest_to_me", [chair(1, 0.0, -3.0), chair(2, 0.0, -2.8)], VIEW) is None
    with pytest.raises(RelationError):
        unique_unary("closest_to_me", chairs, ViewFrame.from_forward([0.0, 1.0]))


def test_to_my_left_is_one_side_of_the_optical_axis_with_every_other_clearly_across():
    left, right = chair(1, -1.0), chair(2, 1.0)
    assert unique_unary("left_of_me", [left, right], VIEW) is left
    assert unique_unary("right_of_me", [left, right], VIEW) is right
    # two chairs left of the axis: not unique
    assert unique_unary("left_of_me", [left, chair(3, -2.0), right], VIEW) is None
    # a distractor straddling the axis only a little to the right is borderline
    straddle = chair(4, 0.25 + 0.05 + 0.05, s=0.5)  # its left edge 0.1 m right of the axis…
    assert unique_unary("left_of_me", [left, straddle], VIEW) is left
    assert unique_unary("left_of_me", [left, chair(5, 0.0)], VIEW) is None  # …one on the axis is not


def test_biggest_and_smallest_by_volume_ratio():
    small, big = chair(1, 0.0, s=0.4), chair(2, 1.0, s=0.4 * RANK_SIZE_RATIO ** (1 / 3) * 1.05)
    assert unique_unary("biggest", [small, big], VIEW) is big
    assert unique_unary("smallest", [small, big], VIEW) is small
    alike = chair(3, 2.0, s=0.4 * 1.1 ** (1 / 3))
    assert unique_unary("biggest", [small, alike], VIEW) is None
    assert not UNARY_RELATIONS["biggest"].view_dependent and UNARY_RELATIONS["leftmost"].view_dependent
    assert math.isclose(UNARY_RELATIONS["biggest"].margin, math.log(RANK_SIZE_RATIO))


def test_negation_is_the_mirror_of_uniqueness():
    table = Box(10, "table", np.array([0.0, 0.0, 0.4]), np.array([1.2, 0.8, 0.8]))
    by1, by2 = chair(1, 0.9), chair(2, -0.9)
    away = chair(3, 3.0)
    # "the chair not next to the table": the only one away from it
    assert unique_negated_referent("next_to", [by1, by2, away], table) is away
    # the positive reading has two answers, so it is not a query
    assert unique_referent("next_to", [by1, by2, away], table) is None
    # two chairs away: negation is ambiguous
    assert unique_negated_referent("next_to", [by1, away, chair(4, -3.0)], table) is None
    # a chair that holds next_to only barely (0.5 m gap limit) makes it borderline
    barely = chair(5, 0.6 + 0.25 + 0.45)  # gap 0.45 m: holds by 0.05 < the 0.15 m margin
    assert unique_negated_referent("next_to", [barely, away], table) is None
    assert unique_negated_referent("next_to", [away], table) is None  # nothing to contrast with
