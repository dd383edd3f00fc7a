"""Referring queries asked from a robot's held-out view, with their truth.

Per query view: attribute-only queries ("the red chair") and relational ones (target, relation,
landmark) whose relations come from `coquad.relations` (view-dependent ones measured in the
querying camera). A query is accepted only if

- exactly one instance of the target class **in the whole scene** satisfies it and every
  same-class distractor fails by at least the relation's margin (no borderline distractors);
- the target class has 1–5 distractors (2–6 instances);
- target and landmark are in the query view: amodal area ≥ `MIN_AMODAL_PX` (at 640×480, scaled
  with the image area);
- the landmark is unique by its category, or by colour and category;
- its kind is decided: **local** if target and landmark were seen (≥ `SEEN_MIN_PX` visible
  pixels in at least one mapping frame) by the querying robot, **cooperative** if one of them was
  seen only by the other robot; queries about objects no robot mapped are dropped.

Expressions for the same target and landmark asked from A and from B where the view-dependent
relation flips (left ↔ right, front ↔ behind) are paired (`paired_with` in the truth) and kept
together. A final selection balances the scene towards ≥ 30 % cooperative, ≥ 40 % view-dependent
and ≥ 15 % attribute-only queries.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from coquad.relations import RELATIONS, Box, ViewFrame, unique_referent

MIN_AMODAL_PX = 400
SEEN_MIN_PX = 400
MAX_PER_VIEW = 8
MIN_DISTRACTORS, MAX_DISTRACTORS = 1, 5
#: The relational vocabulary used in generated queries (a subset of coquad.relations).
QUERY_RELATIONS = ("left_of", "right_of", "in_front_of", "behind", "on", "above", "beneath", "next_to", "far_from")
QUOTAS = {"cooperative": 0.30, "view-dependent": 0.40, "none": 0.15}
#: The balancing never trims a scene below this many queries.
MIN_QUERIES = 60

TEMPLATES_REL = (
    "the {t} {r} the {a}",
    "the {t} that is {r} the {a}",
    "find the {t} {r} the {a}",
    "the {t} located {r} the {a}",
)
TEMPLATES_REL_VIEW = ("from here, the {t} {r} the {a}", "looking from this view, the {t} {r} the {a}")
TEMPLATES_ATTR = ("the {c} {t}", "the {t} that is {c}", "the {c} one among the {t}s")

CATEGORY_WORDS = {
    "floor_lamp": "floor lamp",
    "table_lamp": "table lamp",
    "plant_small": "small plant",
    "tv_stand": "tv stand",
    "tv": "tv",
}


def category_word(c: str) -> str:
    return CATEGORY_WORDS.get(c, c.replace("_", " "))


@dataclass
class QueryView:
    agent: str
    view: int
    T_W_C: np.ndarray  # 4×4 OpenCV camera-to-world
    instance_map: np.ndarray  # visible global ids (uint16)


@dataclass
class Candidate:
    agent: str
    view: int
    target: int
    landmark: int | None
    relation: str | None
    relation_type: str
    kind: str
    text: str
    template: str
    parse: dict
    num_distractors: int
    amodal_px: int
    visible_px: int
    paired_with: tuple | None = None
    key: tuple = field(default=())


def _colour(b: Box, attrs: dict[int, dict]) -> str | None:
    return attrs.get(b.id, {}).get("colour")


def _landmark_phrase(a: Box, boxes: list[Box], attrs: dict[int, dict]) -> str | None:
    same = [b for b in boxes if b.category == a.category]
    if len(same) == 1:
        return category_word(a.category)
    col = _colour(a, attrs)
    if col and sum(_colour(b, attrs) == col for b in same) == 1:
        return f"{col} {category_word(a.category)}"
    return None


def generate_candidates(
    boxes: list[Box],
    attrs: dict[int, dict],
    views: list[QueryView],
    seen: dict[str, set[int]],
    amodal: Callable[[QueryView, int], np.ndarray],
    rng: np.random.Generator,
    image_px: int = 640 * 480,
) -> list[Candidate]:
    """Every acceptable query of every view (before balancing)."""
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
        vis_ids, vis_counts = np.unique(qv.instance_map[qv.instance_map > 0], return_counts=True)
        vis = dict(zip(vis_ids.tolist(), vis_counts.tolist()))
        for b in boxes:
            am = amodal(qv, b.id)
            n = int(am.sum())
            if n >= min_px:
                areas[b.id] = (n, int(vis.get(b.id, 0)))
        in_view = [b for b in boxes if b.id in areas]

        def kind_of(ids: set[int]) -> str | None:
            if ids <= seen[qv.agent]:
                return "local"
            if ids <= seen_any:
                return "cooperative"
            return None

        for t in in_view:
            same = by_cat[t.category]
            nd = len(same) - 1
            if not MIN_DISTRACTORS <= nd <= MAX_DISTRACTORS:
                continue
            tw = category_word(t.category)
            # attribute-only
            col = _colour(t, attrs)
            if col and sum(_colour(b, attrs) == col for b in same) == 1:
                k = kind_of({t.id})
                if k:
                    tpl = TEMPLATES_ATTR[int(rng.integers(len(TEMPLATES_ATTR)))]
                    out.append(
                        Candidate(
                            qv.agent,
                            qv.view,
                            t.id,
                            None,
                            None,
                            "none",
                            k,
                            tpl.format(c=col, t=tw),
                            tpl,
                            {"target": tw, "attribute": col, "relation": None, "landmark": None},
                            nd,
                            *areas[t.id],
                            key=(qv.agent, qv.view, t.id, None, None),
                        )
                    )
            # relational
            for a in in_view:
                if a.category == t.category:
                    continue
                lp = _landmark_phrase(a, boxes, attrs)
                if lp is None:
                    continue
                k = kind_of({t.id, a.id})
                if k is None:
                    continue
                for rname in QUERY_RELATIONS:
                    rel = RELATIONS[rname]
                    if unique_referent(rname, same, a, view) is not t:
                        continue
                    phrase = rel.phrases[int(rng.integers(len(rel.phrases)))]
                    pool = TEMPLATES_REL + (TEMPLATES_REL_VIEW if rel.view_dependent else ())
                    tpl = pool[int(rng.integers(len(pool)))]
                    out.append(
                        Candidate(
                            qv.agent,
                            qv.view,
                            t.id,
                            a.id,
                            rname,
                            "view-dependent" if rel.view_dependent else "view-independent",
                            k,
                            tpl.format(t=tw, r=phrase, a=lp),
                            tpl,
                            {"target": tw, "relation": phrase, "landmark": lp, "attribute": None},
                            nd,
                            *areas[t.id],
                            key=(qv.agent, qv.view, t.id, a.id, rname),
                        )
                    )
    _pair(out)
    return out


def _pair(cands: list[Candidate]) -> None:
    """Link view-dependent candidates for the same (target, landmark) from different robots whose
    relations are each other's inverse (the left/right flip)."""
    idx: dict[tuple, list[Candidate]] = {}
    for c in cands:
        if c.relation_type == "view-dependent":
            idx.setdefault((c.agent, c.target, c.landmark, c.relation), []).append(c)
    for c in cands:
        if c.relation_type != "view-dependent" or c.paired_with is not None:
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
    # A/B pairs, cooperative, attribute-only, view-dependent, then anything left
    passes = [
        (lambda c: c.paired_with is not None, 2),
        (lambda c: c.kind == "cooperative", 3),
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
    """Drop local queries (unpaired; view-independent first, then attribute-only, then
    view-dependent) while the cooperative share is under its quota, as long as the scene keeps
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
                if c.kind != "local" or c.paired_with is not None or not pref(c):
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
        "fraction_cooperative": sum(c.kind == "cooperative" for c in chosen) / n,
        "fraction_view_dependent": sum(c.relation_type == "view-dependent" for c in chosen) / n,
        "fraction_attribute_only": sum(c.relation_type == "none" for c in chosen) / n,
    }
