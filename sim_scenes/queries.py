"""Referring queries asked from a robot's held-out view, with their truth.

Per query view: attribute-only queries ("the red chair"), relational ones (target, relation,
landmark) whose relations come from `coquad.relations` (view-dependent ones measured in the
querying camera), negated ones ("the chair not next to the table": the target fails the
relation, every same-class distractor holds it by the margin: `unique_negated_referent`), and
unary ones among the same-class objects in the view ("the leftmost chair", "the second box from
the right", "the mug closest to me", "the lamp to my left", "the biggest box":
`unique_unary`, every same-class object either in the view by `MIN_AMODAL_PX` or not in it at
all). Queries are chosen as structure; `write_texts` then writes them (sim_scenes.language,
the phrasing families). A pairwise query is accepted only if

- exactly one instance of the target class **in the whole scene** satisfies it and every
  same-class distractor fails by at least the relation's margin (no borderline distractors);
- the target class has 1–5 distractors (2–6 instances);
- target and landmark are in the query view: amodal area ≥ `MIN_AMODAL_PX` (at 640×480, scaled
  with the image area);
- the landmark is unique by its category, or by colour and category;
- its kind is decided: **local** if target and landmark are in the querying robot's map (`seen`:
  sim_scenes.generate decides it from the mapping frames), **cooperative** if one of them is only
  in other robots' maps (with more than two robots, any of them); queries about objects no robot
  mapped are dropped.

Expressions for the same target and landmark asked from two different robots where the
view-dependent relation flips (left ↔ right, front ↔ behind) are paired (`paired_with` in the
truth) and kept together. A final selection balances the scene towards ≥ 30 % cooperative, ≥ 40 % view-dependent
and ≥ 15 % attribute-only queries.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from coquad.relations import (
    RELATIONS,
    UNARY_RELATIONS,
    Box,
    ViewFrame,
    unique_negated_referent,
    unique_referent,
    unique_unary,
)
from sim_scenes import language
from sim_scenes.language import NEGATABLE

MIN_AMODAL_PX = 400
SEEN_MIN_PX = 400
MAX_PER_VIEW = 8
MIN_DISTRACTORS, MAX_DISTRACTORS = 1, 5
#: The relational vocabulary used in generated queries (a subset of coquad.relations).
QUERY_RELATIONS = ("left_of", "right_of", "in_front_of", "behind", "on", "above", "beneath", "next_to", "far_from")
#: Unary relations asked (coquad.relations.UNARY_RELATIONS), with the ordinals of the ordinal ones.
QUERY_UNARY = (
    ("leftmost", None),
    ("rightmost", None),
    ("nth_from_left", 2),
    ("nth_from_right", 2),
    ("closest_to_me", None),
    ("farthest_from_me", None),
    ("left_of_me", None),
    ("right_of_me", None),
    ("biggest", None),
    ("smallest", None),
)
QUOTAS = {"cooperative": 0.30, "view-dependent": 0.40, "none": 0.15}
#: The balancing never trims a scene below this many queries.
MIN_QUERIES = 60


@dataclass
class QueryView:
    agent: str
    view: int
    T_W_C: np.ndarray  # 4×4 OpenCV camera-to-world
    instance_map: np.ndarray  # visible global ids (uint16)


@dataclass
class Candidate:
    """One acceptable query as structure; `text`, `family` and `parse` are filled in by
    `write_texts` once the scene's queries are chosen."""

    agent: str
    view: int
    target: int
    landmark: int | None
    relation: str | None
    relation_type: str
    kind: str
    num_distractors: int
    amodal_px: int
    visible_px: int
    relation_kind: str = "pairwise"  # attribute | pairwise | unary
    target_category: str = ""
    landmark_category: str | None = None
    colour: str | None = None  # attribute-only queries: the target's colour
    landmark_colour: str | None = None  # the colour that makes the landmark unique, if needed
    ordinal: int | None = None
    negated: bool = False
    target_on_floor: bool = False
    paired_with: tuple | None = None
    key: tuple = field(default=())
    text: str = ""
    family: str = ""
    parse: dict = field(default_factory=dict)


def _colour(b: Box, attrs: dict[int, dict]) -> str | None:
    return attrs.get(b.id, {}).get("colour")


def _landmark_colour(a: Box, boxes: list[Box], attrs: dict[int, dict]) -> tuple[bool, str | None]:
    """(usable, colour): a landmark is unique by its category (colour None) or by colour and
    category; otherwise not usable."""
    same = [b for b in boxes if b.category == a.category]
    if len(same) == 1:
        return True, None
    col = _colour(a, attrs)
    if col and sum(_colour(b, attrs) == col for b in same) == 1:
        return True, col
    return False, None


def _on_floor(b: Box) -> bool:
    return b.parent is None and b.zmin < 0.03


def generate_candidates(
    boxes: list[Box],
    attrs: dict[int, dict],
    views: list[QueryView],
    seen: dict[str, set[int]],
    amodal: Callable[[QueryView, int], np.ndarray],
    rng: np.random.Generator,
    image_px: int = 640 * 480,
) -> list[Candidate]:
    """Every acceptable query of every view (before balancing), as structure."""
    scale = image_px / (640 * 480)
    min_px = MIN_AMODAL_PX * scale
    by_cat: dict[str, list[Box]] = {}
    for b in boxes:
        by_cat.setdefault(b.category, []).append(b)
    seen_any = set().union(*seen.values())
    out: list[Candidate] = []
    for qv in views:
        view = ViewFrame.from_pose(qv.T_W_C)
        areas: dict[int, tuple[int, int]] = {}
        raw_px: dict[int, int] = {}
        vis_ids, vis_counts = np.unique(qv.instance_map[qv.instance_map > 0], return_counts=True)
        vis = dict(zip(vis_ids.tolist(), vis_counts.tolist()))
        for b in boxes:
            n = int(amodal(qv, b.id).sum())
            raw_px[b.id] = n
            if n >= min_px:
                areas[b.id] = (n, int(vis.get(b.id, 0)))
        in_view = [b for b in boxes if b.id in areas]

        def kind_of(ids: set[int]) -> str | None:
            if ids <= seen[qv.agent]:
                return "local"
            if ids <= seen_any:
                return "cooperative"
            return None

        def cand(t: Box, k: str, nd: int, **kw) -> Candidate:
            c = Candidate(
                qv.agent,
                qv.view,
                t.id,
                kw.pop("landmark", None),
                kw.pop("relation", None),
                kw.pop("relation_type"),
                k,
                nd,
                *areas[t.id],
                target_category=t.category,
                target_on_floor=_on_floor(t),
                **kw,
            )
            c.key = (qv.agent, qv.view, t.id, c.landmark, c.relation, c.negated, c.ordinal)
            return c

        for t in in_view:
            same = by_cat[t.category]
            nd = len(same) - 1
            if not MIN_DISTRACTORS <= nd <= MAX_DISTRACTORS:
                continue
            # attribute-only
            col = _colour(t, attrs)
            if col and sum(_colour(b, attrs) == col for b in same) == 1:
                k = kind_of({t.id})
                if k:
                    out.append(cand(t, k, nd, relation_type="none", relation_kind="attribute", colour=col))
            # relational, and negated where the mirror rule picks the target
            for a in in_view:
                if a.category == t.category:
                    continue
                usable, lcol = _landmark_colour(a, boxes, attrs)
                if not usable:
                    continue
                k = kind_of({t.id, a.id})
                if k is None:
                    continue
                for rname in QUERY_RELATIONS:
                    rel = RELATIONS[rname]
                    common = dict(
                        landmark=a.id,
                        relation=rname,
                        relation_type=rel.relation_type,
                        landmark_category=a.category,
                        landmark_colour=lcol,
                    )
                    if unique_referent(rname, same, a, view) is t:
                        out.append(cand(t, k, nd, **common))
                    if rname in NEGATABLE and unique_negated_referent(rname, same, a, view) is t:
                        out.append(cand(t, k, nd, negated=True, **common))
        # unary: among the same-class objects in the view, none of them borderline in view
        for same in by_cat.values():
            nd = len(same) - 1
            if not MIN_DISTRACTORS <= nd <= MAX_DISTRACTORS:
                continue
            here = [b for b in same if b.id in areas]
            if len(here) < 2 or any(0 < raw_px[b.id] < min_px for b in same):
                continue
            for uname, ordinal in QUERY_UNARY:
                if ordinal is not None and len(here) < ordinal + 1:
                    continue  # "the second from the left" of two is the rightmost: ask that instead
                t = unique_unary(uname, here, view, ordinal)
                if t is None:
                    continue
                k = kind_of({t.id})
                if k:
                    rel = UNARY_RELATIONS[uname]
                    out.append(
                        cand(
                            t,
                            k,
                            nd,
                            relation=uname,
                            relation_type=rel.relation_type,
                            relation_kind="unary",
                            ordinal=ordinal,
                        )
                    )
    _pair(out)
    return out


def write_texts(chosen: list[Candidate], split: str, rng: np.random.Generator) -> None:
    """Write each chosen query's text (sim_scenes.language), its family and its parse truth. A
    test split gets ⌈40 %⌉ of its queries in held-out phrasing (`language.assign_unseen`)."""
    order = sorted(chosen, key=lambda c: tuple("" if x is None else str(x) for x in c.key))
    unseen = language.assign_unseen(len(order), split, rng)
    for c, u in zip(order, unseen):
        w = language.write_query(
            rng,
            target=c.target_category,
            relation=c.relation,
            relation_kind=c.relation_kind,
            landmark=c.landmark_category,
            landmark_colour=c.landmark_colour,
            colour=c.colour,
            ordinal=c.ordinal,
            negated=c.negated,
            unseen=bool(u),
            target_on_floor=c.target_on_floor,
            view_dependent=c.relation_type == "view-dependent",
        )
        c.text, c.family = w.text, w.family
        c.parse = {
            "target": c.target_category,
            "target_words": w.target_words,
            "attribute": c.colour,
            "relation": c.relation,
            "relation_kind": c.relation_kind,
            "relation_words": w.relation_words,
            "landmark": c.landmark_category,
            "landmark_words": w.landmark_words,
            "landmark_attribute": c.landmark_colour,
            "negated": c.negated,
            "ordinal": c.ordinal,
            "family": w.family,
            "phrasing": w.phrasing,
            "typo": w.typo,
        }


def _pair(cands: list[Candidate]) -> None:
    """Link view-dependent candidates for the same (target, landmark) from different robots whose
    relations are each other's inverse (the left/right flip)."""
    idx: dict[tuple, list[Candidate]] = {}
    pairable = [
        c for c in cands if c.relation_type == "view-dependent" and c.relation_kind == "pairwise" and not c.negated
    ]
    for c in pairable:
        idx.setdefault((c.agent, c.target, c.landmark, c.relation), []).append(c)
    for c in pairable:
        if c.paired_with is not None:
            continue
        inv = RELATIONS[c.relation].inverse
        for (agent, t, a, r), lst in idx.items():
            if agent != c.agent and t == c.target and a == c.landmark and r == inv:
                partner = next((p for p in lst if p.paired_with is None), None)
                if partner is not None:
                    c.paired_with, partner.paired_with = partner.key, c.key
                    break


def select(cands: list[Candidate], rng: np.random.Generator, max_per_view: int = MAX_PER_VIEW) -> list[Candidate]:
    """A balanced subset: at most `max_per_view` per view and one query per (view, target);
    cooperative, view-dependent and attribute-only queries drawn first up to their quotas, pairs
    kept together where both halves fit."""
    order = list(rng.permutation(len(cands)))
    chosen: list[Candidate] = []
    per_view: dict[tuple, int] = {}
    used: set[tuple] = set()
    keys = {c.key: c for c in cands}

    def can(c: Candidate) -> bool:
        v = (c.agent, c.view)
        return per_view.get(v, 0) < max_per_view and (c.agent, c.view, c.target) not in used

    def take(c: Candidate) -> None:
        chosen.append(c)
        per_view[(c.agent, c.view)] = per_view.get((c.agent, c.view), 0) + 1
        used.add((c.agent, c.view, c.target))

    # passes, each with its own per-view allowance so that no group crowds out the others:
    # A/B pairs, negated (rare), cooperative, unary, attribute-only, view-dependent, then anything left
    passes = [
        (lambda c: c.paired_with is not None, 2),
        (lambda c: c.negated, 1),
        (lambda c: c.kind == "cooperative", 3),
        (lambda c: c.relation_kind == "unary", 1),
        (lambda c: c.relation_type == "none", 2),
        (lambda c: c.relation_type == "view-dependent", 3),
        (lambda c: True, max_per_view),
    ]
    for p, allowance in passes:
        taken_here: dict[tuple, int] = {}
        for i in order:
            c = cands[i]
            v = (c.agent, c.view)
            if not p(c) or c in chosen or not can(c) or taken_here.get(v, 0) >= allowance:
                continue
            take(c)
            taken_here[v] = taken_here.get(v, 0) + 1
            if c.paired_with is not None:
                partner = keys.get(c.paired_with)
                if partner is not None and partner not in chosen and can(partner):
                    take(partner)
    return _trim_to_quotas(chosen)


def _trim_to_quotas(chosen: list[Candidate], min_queries: int = MIN_QUERIES) -> list[Candidate]:
    """Drop local queries (unpaired, not negated, not unary; view-independent first, then
    attribute-only, then view-dependent) while the cooperative share is under its quota, as long as the scene keeps
    `min_queries` and the other two quotas still hold."""
    out = list(chosen)

    def frac(lst, f):
        return sum(f(c) for c in lst) / max(1, len(lst))

    order = [
        lambda c: c.relation_type == "view-independent",
        lambda c: c.relation_type == "none",
        lambda c: c.relation_type == "view-dependent",
    ]
    while frac(out, lambda c: c.kind == "cooperative") < QUOTAS["cooperative"] and len(out) > min_queries:
        removed = False
        for pref in order:
            for c in reversed(out):
                # pairs, negations and unary queries are rare: never trimmed for the quota
                if c.kind != "local" or c.paired_with is not None or c.negated or c.relation_kind == "unary":
                    continue
                if not pref(c):
                    continue
                rest = [x for x in out if x is not c]
                ok = True
                for g in ("view-dependent", "none"):
                    before = frac(out, lambda x: x.relation_type == g)
                    # never push another quota below its floor (or lower, if it is already below)
                    if frac(rest, lambda x: x.relation_type == g) < min(QUOTAS[g], before):
                        ok = False
                if ok:
                    out = rest
                    removed = True
                    break
            if removed:
                break
        if not removed:
            break
    return out


def balance_report(chosen: list[Candidate]) -> dict:
    n = len(chosen)
    if n == 0:
        return {"num_queries": 0}
    return {
        "num_queries": n,
        "cooperative": sum(c.kind == "cooperative" for c in chosen),
        "view_dependent": sum(c.relation_type == "view-dependent" for c in chosen),
        "view_independent": sum(c.relation_type == "view-independent" for c in chosen),
        "attribute_only": sum(c.relation_type == "none" for c in chosen),
        "paired": sum(c.paired_with is not None for c in chosen),
        "unary": sum(c.relation_kind == "unary" for c in chosen),
        "negated": sum(c.negated for c in chosen),
        "unseen_phrasing": sum(c.parse.get("phrasing") == "unseen" for c in chosen),
        "typos": sum(bool(c.parse.get("typo")) for c in chosen),
        "fraction_cooperative": sum(c.kind == "cooperative" for c in chosen) / n,
        "fraction_view_dependent": sum(c.relation_type == "view-dependent" for c in chosen) / n,
        "fraction_attribute_only": sum(c.relation_type == "none" for c in chosen) / n,
        "fraction_unseen_phrasing": sum(c.parse.get("phrasing") == "unseen" for c in chosen) / n,
    }
