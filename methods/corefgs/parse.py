"""Rule-based referring-expression parser: text → (target, relation, landmark) (CoRef-GS §III-C).

The paper parses a query into a spatial triplet (T, R, O) with a DistilBERT spatial-role parser
trained on SpRL-2012. Neither those weights nor SpRL ship offline, so this is a deterministic
stand-in (docs/METHOD.md §4.9): a relation lexicon matched longest-first over the tokens, with the
noun phrase before it the target and the one after it the landmark.

Relation names are coquad.relations' predicate names (`RELATIONS`: left_of, right_of,
in_front_of, behind, on, above, beneath, inside, next_to, far_from, higher_than, lower_than,
bigger_than, smaller_than), plus three that need more than two objects and so are not
predicates there (`EXTRA_RELATIONS`): ``between`` (two landmarks), ``closest_to`` and
``farthest_from`` (superlatives over the target class). Every phrase of `RELATIONS[*].phrases`
(the generator's phrasings) is in the lexicon by construction, and so are common paraphrases.

A noun phrase splits into a head (the object class, e.g. "floor lamp") and attributes (colour,
material, size words before the head, or "that is red" / "in red" after it); "the red one among
the chairs" gives head "chair", attributes ["red"]. A head that starts with an attribute word
and is a known compound (`COMPOUND_NOUNS`, e.g. the generator's "small plant") is kept whole.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from coquad.errors import CoquadError
from coquad.relations import RELATIONS


class ParseError(CoquadError):
    """A query that is not a non-empty string."""


#: Relations beyond coquad.relations' pairwise predicates.
EXTRA_RELATIONS = ("between", "closest_to", "farthest_from")

#: Paraphrases mapped onto relation names, in addition to every `RELATIONS[name].phrases`.
EXTRA_PHRASES: dict[str, tuple[str, ...]] = {
    "left_of": (
        "on the left of",
        "to the left side of",
        "on the left hand side of",
        "to the left hand side of",
        "left hand side of",
        "at the left of",
        "on the lefthand side of",
        "leftward of",
        "on the left",
        "to the left",
        "on the left side",
    ),
    "right_of": (
        "on the right of",
        "to the right side of",
        "on the right hand side of",
        "to the right hand side of",
        "right hand side of",
        "at the right of",
        "on the righthand side of",
        "rightward of",
        "on the right",
        "to the right",
        "on the right side",
    ),
    "in_front_of": ("in the front of", "at the front of", "ahead of", "in front"),
    "behind": ("at the back of", "in the back of", "beyond", "back behind"),
    "on": ("on the top of", "atop", "upon", "onto", "on to", "on top"),
    "above": ("up above", "hanging above", "hanging over", "higher up above"),
    "beneath": ("under neath", "down below", "lower down below"),
    "inside": ("inside of", "within", "in the inside of", "contained in", "stored in"),
    "next_to": (
        "by",
        "alongside",
        "adjacent to",
        "near to",
        "nearby",
        "besides",
        "at the side of",
        "by the side of",
        "close by",
        "closely to",
        "right by",
        "neighbouring",
        "neighboring",
    ),
    "far_from": ("distant from", "a long way from", "away from", "far off from"),
    "higher_than": ("placed higher than",),
    "lower_than": ("placed lower than",),
    "bigger_than": ("greater than", "huger than"),
    "smaller_than": ("tinier than", "littler than"),
    "between": ("between", "in between", "in the middle between"),
    "closest_to": (
        "closest to",
        "nearest to",
        "closest",
        "nearest",
        "the closest to",
        "the nearest to",
        "most near to",
        "nearest the",
        "closest by",
    ),
    "farthest_from": (
        "farthest from",
        "furthest from",
        "farthest away from",
        "furthest away from",
        "most distant from",
        "farthest",
        "furthest",
    ),
}


def _build_lexicon() -> dict[tuple[str, ...], str]:
    lex: dict[tuple[str, ...], str] = {}
    for name, rel in RELATIONS.items():
        for p in rel.phrases:
            lex[tuple(p.split())] = name
    for name, phrases in EXTRA_PHRASES.items():
        for p in phrases:
            lex.setdefault(tuple(p.split()), name)
    return lex


#: token tuple → relation name.
LEXICON: dict[tuple[str, ...], str] = _build_lexicon()
_MAX_PHRASE = max(len(k) for k in LEXICON)

#: Words that describe an object rather than name its class.
COLOURS = frozenset(
    "red green blue yellow white black grey gray brown orange purple pink beige cream navy teal tan "
    "golden gold silver dark light violet turquoise maroon".split()
)
ATTRIBUTE_WORDS = COLOURS | frozenset(
    "wooden wood metal metallic glass plastic leather fabric ceramic marble stone velvet steel big large "
    "small little tiny tall short huge long wide narrow round square rectangular striped patterned plain "
    "open closed empty old new modern bright pale colourful colorful".split()
)
#: Class names that begin with an attribute word and must stay whole (the generator's "small plant").
COMPOUND_NOUNS = frozenset({"small plant"})

_DETERMINERS = frozenset("the a an this that these those some any my your its their".split())
#: Words between a target and its relation phrase ("the mug that is sitting right on …").
_FILLERS = frozenset(
    "that which who is are was be being it located sitting standing placed positioned situated lying "
    "resting hanging kept stored found set put seated mounted there here directly just immediately right "
    "exactly somewhere currently the a an".split()
)
_IRREGULAR_PLURALS = {
    "shelves": "shelf",
    "knives": "knife",
    "leaves": "leaf",
    "people": "person",
    "mice": "mouse",
    "children": "child",
    "wolves": "wolf",
}

_VIEW = (
    r"(?:looking |as seen |seen |viewed )?(?:from|in) (?:here|this view|this viewpoint|my view|my viewpoint|"
    r"my point of view|my perspective|your view|your perspective|the current view|this angle|this position|"
    r"this camera|the camera|where i stand|where i am|where you are|where you stand|this side|"
    r"the robot's view|the robots view|this image|the image|this picture|view)"
)
_VIEW_PREFIX = re.compile(r"^\s*" + _VIEW + r"\s*,?\s*")
_VIEW_CLAUSE = re.compile(r"(?:^|,)\s*" + _VIEW + r"\s*(?:,|$)")
_VIEW_SUFFIX = re.compile(r"\s*,?\s*" + _VIEW + r"\s*$")
_COMMAND = re.compile(
    r"^(?:please |ok |okay |hey )*(?:(?:can|could|would|will) you (?:please )?)?"
    r"(?:find|show|locate|highlight|segment|select|detect|identify|mark|get|give|pick|grab|fetch|"
    r"point to|point at|point out|look for|search for|ground|where is|where are|where's|"
    r"i am looking for|i'm looking for|i want|i need|i mean|which one of|which of|which one|which|"
    r"what is|what's|what|is there|there is|it is|it's)(?: me| us)?(?: please)?\b\s*,?\s*"
)


@dataclass
class ParsedQuery:
    """One parsed referring expression.

    `target`/`landmark`/`second_landmark` are class phrases ("" when the query names no class,
    e.g. "the one left of the sofa"); the attribute lists hold colour/material/size words.
    `relation` is a coquad.relations name or one of `EXTRA_RELATIONS`, None for attribute-only
    queries; `relation_phrase` the words that matched. `viewpoint` is True when the query says it
    is asked from the current view ("from here, …").
    """

    target: str
    attributes: list[str] = field(default_factory=list)
    relation: str | None = None
    landmark: str | None = None
    landmark_attributes: list[str] = field(default_factory=list)
    second_landmark: str | None = None
    second_landmark_attributes: list[str] = field(default_factory=list)
    raw: str = ""
    relation_phrase: str | None = None
    viewpoint: bool = False

    @property
    def target_phrase(self) -> str:
        """Attributes and class as one phrase ("red vase"), for the text encoder."""
        return " ".join([*self.attributes, self.target]).strip()

    @property
    def landmark_phrase(self) -> str | None:
        if self.landmark is None:
            return None
        return " ".join([*self.landmark_attributes, self.landmark]).strip()

    @property
    def second_landmark_phrase(self) -> str | None:
        if self.second_landmark is None:
            return None
        return " ".join([*self.second_landmark_attributes, self.second_landmark]).strip()


def singular(word: str) -> str:
    """A plural noun's singular by suffix rules ("shelves" → "shelf", "boxes" → "box", "chairs" →
    "chair", also the generator's "boxs"); other words unchanged."""
    if word in _IRREGULAR_PLURALS:
        return _IRREGULAR_PLURALS[word]
    if len(word) <= 2 or not word.endswith("s") or word.endswith(("ss", "us", "is")):
        return word
    if word.endswith("ies") and len(word) > 4:
        return word[:-3] + "y"
    if word.endswith(("xes", "ches", "shes", "sses", "zes")):
        return word[:-2]
    return word[:-1]


def _normalise(text: str) -> str:
    t = text.lower().strip()
    t = t.replace("’", "'").replace("`", "'")
    t = re.sub(r"\b(that|it|what|where|which|who|there)'s\b", r"\1 is", t)
    t = re.sub(r"\bi'm\b", "i am", t)
    t = re.sub(r"-(colou?red|toned)\b", "", t)
    t = t.replace("-", " ")
    t = re.sub(r"[^a-z0-9',\s]", " ", t)  # keep commas: they end a leading "from here,"
    t = re.sub(r"\s+", " ", t).strip(" ,")
    return t


def _strip_ends(tokens: list[str], lead: frozenset[str], trail: frozenset[str]) -> list[str]:
    i, j = 0, len(tokens)
    while i < j and tokens[i] in lead:
        i += 1
    while j > i and tokens[j - 1] in trail:
        j -= 1
    return tokens[i:j]


def _split_head(tokens: list[str]) -> tuple[str, list[str]]:
    """(head, attributes) of a noun phrase (determiners and fillers already stripped)."""
    attrs: list[str] = []
    toks = list(tokens)
    # postposed attributes: "chair that is red", "chair in red", "chair coloured red"
    for k in range(len(toks) - 1, 0, -1):
        tail = toks[k:]
        if (
            toks[k - 1] in {"that", "which", "is", "in", "colored", "coloured", "of"}
            and tail
            and all(w in ATTRIBUTE_WORDS or w in {"colour", "color"} for w in tail)
        ):
            attrs = [w for w in tail if w in ATTRIBUTE_WORDS]
            toks = _strip_ends(toks[: k - 1], frozenset(), _FILLERS | {"colored", "coloured", "of", "in"})
            break
    # "red one among the chairs", "one of the chairs"
    for k, w in enumerate(toks):
        if w == "one" and k + 1 < len(toks) and toks[k + 1] in {"among", "of", "from", "out"}:
            rest = _strip_ends(toks[k + 2 :], _DETERMINERS | {"of"}, frozenset())
            head, more = _split_head(rest) if rest else ("", [])
            pre = [x for x in toks[:k] if x in ATTRIBUTE_WORDS]
            return head, pre + more + attrs
    lead: list[str] = []
    i = 0
    while (
        i < len(toks)
        and toks[i] in ATTRIBUTE_WORDS
        and " ".join(toks[i:-1] + [singular(toks[-1])]) not in COMPOUND_NOUNS
    ):
        lead.append(toks[i])
        i += 1
    head_toks = [w for w in toks[i:] if w not in {"one", "ones", "thing", "things"} or len(toks[i:]) > 1]
    if head_toks and head_toks[-1] in {"one", "ones"}:
        head_toks = head_toks[:-1]
    if head_toks:
        head_toks[-1] = singular(head_toks[-1])
    return " ".join(head_toks), lead + attrs


def _noun_phrase(tokens: list[str]) -> tuple[str, list[str]]:
    toks = _strip_ends(tokens, _DETERMINERS | {"of", "to"}, _FILLERS | _DETERMINERS)
    return _split_head(toks)


def _find_relation(tokens: list[str], start: int) -> tuple[int, int, str] | None:
    """(position, length, name) of the first, longest lexicon phrase at or after `start`."""
    for i in range(start, len(tokens)):
        for n in range(min(_MAX_PHRASE, len(tokens) - i), 0, -1):
            name = LEXICON.get(tuple(tokens[i : i + n]))
            if name is not None:
                return i, n, name
    return None


def parse_query(text: str) -> ParsedQuery:
    """Parse a referring expression into target, relation and landmark(s) (see the module doc)."""
    if not isinstance(text, str) or not text.strip():
        raise ParseError(f"a query must be a non-empty string, got {text!r}")
    t = _normalise(text)
    t, n_view = _VIEW_CLAUSE.subn(" , ", t)
    t = t.strip(" ,")
    viewpoint = n_view > 0
    for _ in range(3):  # commands and view clauses may come in either order
        m = _VIEW_PREFIX.match(t) or _COMMAND.match(t)
        if m and m.end() > 0:
            viewpoint |= bool(_VIEW_PREFIX.match(t))
            t = t[m.end() :]
    m = _VIEW_SUFFIX.search(t)
    if m:
        viewpoint, t = True, t[: m.start()]
    tokens = re.findall(r"[a-z0-9']+", t)  # commas go here
    tokens = [w for w in tokens if w not in {"'", "'s"}]
    out = ParsedQuery(target="", raw=text, viewpoint=viewpoint)

    # a relation phrase opens the query only as a superlative ("closest chair to the bed")
    found = _find_relation(tokens, 0)
    if found is not None and found[0] == 0 and found[2] not in ("closest_to", "farthest_from"):
        found = _find_relation(tokens, 1)
    if found is None:
        out.target, out.attributes = _noun_phrase(tokens)
        return out
    i, n, name = found
    before = _strip_ends(tokens[:i], _DETERMINERS, _FILLERS | _DETERMINERS)
    after = tokens[i + n :]
    if not before and name in ("closest_to", "farthest_from"):
        # "the nearest chair to the bed": the target sits between the superlative and to/from
        k = next((k for k, w in enumerate(after) if w in {"to", "from"}), None)
        if k is not None:
            before, after = after[:k], after[k + 1 :]
    # the landmark ends where another relation phrase starts ("on the table next to the sofa")
    nxt = _find_relation(after, 1)
    if nxt is not None and name != "between":
        after = after[: nxt[0]]
    out.target, out.attributes = _noun_phrase(before)
    out.relation, out.relation_phrase = name, " ".join(tokens[i : i + n])
    if name == "between" and "and" in after:
        k = after.index("and")
        first, second = after[:k], after[k + 1 :]
        nxt2 = _find_relation(second, 1)
        if nxt2 is not None:
            second = second[: nxt2[0]]
        out.landmark, out.landmark_attributes = _noun_phrase(first)
        out.second_landmark, out.second_landmark_attributes = _noun_phrase(second)
    else:
        lm, lm_attrs = _noun_phrase(after)
        if lm or lm_attrs:
            if not lm and name == "inside":
                # "the chair in red": an attribute, not a landmark
                out.attributes += lm_attrs
                out.relation = out.relation_phrase = None
            else:
                out.landmark, out.landmark_attributes = lm, lm_attrs
    return out


__all__ = [
    "ATTRIBUTE_WORDS",
    "COLOURS",
    "COMPOUND_NOUNS",
    "EXTRA_RELATIONS",
    "LEXICON",
    "ParseError",
    "ParsedQuery",
    "parse_query",
    "singular",
]
