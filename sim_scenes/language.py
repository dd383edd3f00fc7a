"""The query language: how a query's structure (target, relation, landmark, colour) becomes words.

A query is chosen as structure first (sim_scenes.queries), then written here by a **phrasing
family** (the sentence frame: "the {t} which stands {r} the {l}", a command, a viewpoint clause
…) and lexical choices (a category synonym, a relation phrase, a colour phrasing), with an
optional typo. Families and words come in two sets (docs/GENERATION.md, "Query language"):

- **seen**: the only ones the train split is written with;
- **held-out**: written only into the test splits (sim, scanned), for a share of each scene's
  queries (`UNSEEN_FRACTION`), so a method tuned on the train split's wording meets phrasing it
  never saw. Every query records its family and whether its phrasing is "seen" or "unseen".

Everything is drawn from the caller's generator, so a scene's text is a function of its seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: The share of a test scene's queries written in held-out phrasing (rounded up).
UNSEEN_FRACTION = 0.4
#: The share of queries (any split) that carry one typo in a noun or a relation word.
TYPO_RATE = 0.03


def phrasing_split(split: str) -> str:
    """The phrasing a split is written with: "train" (seen families only) or "test"."""
    return "train" if split == "train" else "test"


# --------------------------------------------------------------------------- words

#: Category → (seen names, held-out names). The only seen name is `coquad.categories.category_word`.
CATEGORY_NAMES: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "table": (("table",), ("coffee table", "side table")),
    "chair": (("chair",), ()),
    "armchair": (("armchair",), ("easy chair", "recliner")),
    "sofa": (("sofa",), ("couch", "settee")),
    "bed": (("bed",), ()),
    "cabinet": (("cabinet",), ("cupboard",)),
    "nightstand": (("nightstand",), ("bedside table", "night table")),
    "wardrobe": (("wardrobe",), ("closet",)),
    "shelf": (("shelf",), ("bookshelf", "bookcase")),
    "desk": (("desk",), ("writing desk",)),
    "tv_stand": (("tv stand",), ("tv unit", "tv cabinet")),
    "floor_lamp": (("floor lamp",), ("standing lamp",)),
    "table_lamp": (("table lamp",), ("desk lamp", "bedside lamp")),
    "plant": (("plant",), ("potted plant", "houseplant")),
    "plant_small": (("small plant",), ("little plant",)),
    "box": (("box",), ("cardboard box", "crate")),
    "bin": (("bin",), ("trash can", "wastebasket", "waste bin")),
    "stool": (("stool",), ("footstool",)),
    "rug": (("rug",), ("carpet",)),
    "picture": (("picture",), ("painting", "framed picture", "poster")),
    "clock": (("clock",), ("wall clock",)),
    "monitor": (("monitor",), ("computer screen", "display")),
    "laptop": (("laptop",), ("notebook computer",)),
    "tv": (("tv",), ("television", "tv set")),
    "mug": (("mug",), ("cup", "coffee mug")),
    "book": (("book",), ("novel",)),
    "vase": (("vase",), ("flower vase",)),
    "bottle": (("bottle",), ("water bottle",)),
    "bowl": (("bowl",), ("dish",)),
    "pillow": (("pillow",), ("cushion",)),
}


def plural(word: str) -> str:
    last = word.split()[-1]
    if last.endswith(("s", "x", "ch", "sh")):
        return word + "es"
    if last.endswith("y") and last[-2:-1] not in "aeiou":
        return word[:-1] + "ies"
    if last == "shelf":
        return word[:-1] + "ves"
    return word + "s"


#: Relation → held-out phrases (the seen ones are `coquad.relations.RELATIONS[name].phrases`).
RELATION_PHRASES_HELD_OUT: dict[str, tuple[str, ...]] = {
    "left_of": ("on the left-hand side of", "to the left side of", "left of"),
    "right_of": ("on the right-hand side of", "to the right side of", "right of"),
    "in_front_of": ("just in front of", "in the front of"),
    "behind": ("at the back of", "back behind"),
    "on": ("sitting on top of", "atop", "upon"),
    "above": ("up above", "higher up over"),
    "beneath": ("down under", "underneath"),
    "inside": ("inside of", "within"),
    "next_to": ("by", "alongside", "up against", "close by"),
    "far_from": ("a long way from", "well away from"),
}

#: Unary relation → (seen phrasings, held-out phrasings); "{t}" is the target noun.
UNARY_PHRASES: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "leftmost": (
        ("the leftmost {t}",),
        ("the {t} on the far left", "the left-most {t}", "the {t} furthest to the left"),
    ),
    "rightmost": (
        ("the rightmost {t}",),
        ("the {t} on the far right", "the right-most {t}", "the {t} farthest to the right"),
    ),
    "nth_from_left": (("the {n} {t} from the left",), ("the {t} {n} from the left",)),
    "nth_from_right": (("the {n} {t} from the right",), ("the {t} {n} from the right",)),
    "closest_to_me": (
        ("the {t} closest to me",),
        ("the {t} nearest to me", "the closest {t} to me", "the {t} nearest you"),
    ),
    "farthest_from_me": (
        ("the {t} farthest from me",),
        ("the {t} furthest away from me", "the most distant {t} from me"),
    ),
    "left_of_me": (("the {t} to my left",), ("the {t} on my left", "the {t} on my left-hand side")),
    "right_of_me": (("the {t} to my right",), ("the {t} on my right", "the {t} on my right-hand side")),
    "biggest": (("the biggest {t}",), ("the largest {t}", "the {t} that is the biggest")),
    "smallest": (("the smallest {t}",), ("the tiniest {t}", "the {t} that is the smallest")),
}
ORDINAL_WORDS = {2: "second", 3: "third"}

#: Colour → its "-ish" form (held-out).
_ISH = {
    "red": "reddish",
    "green": "greenish",
    "blue": "bluish",
    "yellow": "yellowish",
    "white": "whitish",
    "grey": "greyish",
    "brown": "brownish",
    "orange": "orangish",
    "purple": "purplish",
    "pink": "pinkish",
    "beige": "beige-ish",
    "black": "blackish",
}
#: Colour words written differently in held-out phrasing.
COLOUR_VARIANTS = {"grey": ("gray",)}

#: Negated relation phrases ("{r}": the relation phrase); seen, then held-out.
NEGATION_SEEN = ("that is not {r}",)
NEGATION_HELD_OUT = ("which isn't {r}", "not {r}")
#: "nowhere near": a held-out negation of next_to that replaces the phrase.
NEGATABLE = ("on", "next_to", "beneath", "above", "inside")


# --------------------------------------------------------------------------- families


@dataclass(frozen=True)
class Family:
    """One sentence frame. `kind` is what it writes ("pairwise", "attribute", "unary"),
    `held_out` whether it is kept out of the train split; `frames` hold "{np}" (the whole target
    phrase, e.g. "the chair to the left of the sofa"), and for pairwise frames "{t}", "{r}",
    "{l}" (target noun phrase without article, relation phrase, landmark phrase)."""

    name: str
    kind: str
    held_out: bool
    frames: tuple[str, ...]
    doc: str = ""


_SEEN_COMMANDS = ("find", "show me", "locate", "highlight")
_HELD_OUT_COMMANDS = (
    "go to",
    "pick up",
    "bring me",
    "point at",
    "take me to",
    "could you find",
    "can you show me",
    "i'm looking for",
    "please grab",
)
_ADDRESSES = ("hey robot,", "robot,", "okay,", "hey,")
_VIEW_SEEN = ("from here,", "looking from this view,")
_VIEW_HELD_OUT_PREFIX = ("from my side,", "from where i'm standing,", "as i see it,")
_VIEW_HELD_OUT_SUFFIX = (", from where i'm standing", ", as i see it", ", from my point of view")
_TAILS = ("please", "over there", "right there", "thanks", "for me")
_VERBS = ("stands", "sits", "rests", "is kept", "has been put", "you can see")
_PARTICIPLES_SEEN = ("located", "placed", "sitting")
_PARTICIPLES_HELD_OUT = ("standing", "positioned", "hidden", "sitting right")

FAMILIES: dict[str, Family] = {
    f.name: f
    for f in (
        # pairwise, seen
        Family("plain", "pairwise", False, ("the {t} {r} the {l}",), "noun phrase, relation, landmark"),
        Family("copula", "pairwise", False, ("the {t} that is {r} the {l}",), "a 'that is' clause"),
        Family("command", "pairwise", False, ("{cmd} the {t} {r} the {l}",), "an imperative from a short list"),
        Family("participle", "pairwise", False, ("the {t} {part} {r} the {l}",), "located / placed / sitting"),
        Family("viewpoint", "pairwise", False, ("{view} the {t} {r} the {l}",), "a leading viewpoint phrase"),
        # pairwise, held out
        Family("clause_verb", "pairwise", True, ("the {t} which {verb} {r} the {l}",), "a relative clause with a verb"),
        Family(
            "address_command",
            "pairwise",
            True,
            ("{addr} {cmd2} the {t} {r} the {l}", "{cmd2} the {t} {r} the {l}"),
            "an address and a command outside the seen list",
        ),
        Family(
            "viewpoint_clause",
            "pairwise",
            True,
            ("the {t} {r} the {l}{vsuf}", "{vpre} the {t} {r} the {l}"),
            "a speaker-relative viewpoint phrase, leading or trailing after a comma",
        ),
        Family("trailing", "pairwise", True, ("the {t} {r} the {l} {tail}",), "words after the landmark"),
        Family("participle_more", "pairwise", True, ("the {t} {part2} {r} the {l}",), "other participles"),
        Family("possessive", "pairwise", True, ("the {t} {poss}",), "the landmark's side: 'on the bed's left'"),
        Family("filler_first", "pairwise", True, ("the {t} {fill} {r} the {l}",), "a filler location phrase first"),
        Family("contrast", "pairwise", True, ("the {t} {r} the {l}, not the other one",), "a trailing contrast"),
        # attribute-only
        Family("attr_plain", "attribute", False, ("the {c} {t}", "the {t} that is {c}"), "colour before or after"),
        Family("attr_among", "attribute", False, ("the {c} one among the {ts}",), "'one among'"),
        Family(
            "attr_phrase",
            "attribute",
            True,
            ("the {c}-coloured {t}", "the {t} painted {c}", "the {t} which is {c} in colour", "the {t} in {c}"),
            "colour phrasings",
        ),
        Family("attr_ish", "attribute", True, ("the {cish} {t}",), "'-ish' colours"),
        Family("attr_command", "attribute", True, ("{cmd2} the {c} {t}",), "a held-out command"),
        # unary
        Family("unary", "unary", False, ("{np}",), "superlative / ordinal / egocentric, seen wording"),
        Family("unary_more", "unary", True, ("{np}", "{cmd2} {np}"), "other wording of the same relations"),
    )
}
SEEN_FAMILIES = tuple(n for n, f in FAMILIES.items() if not f.held_out)
HELD_OUT_FAMILIES = tuple(n for n, f in FAMILIES.items() if f.held_out)

_POSSESSIVE = {
    "left_of": ("on the {l}'s left", "to the {l}'s left", "on the {l}'s left side"),
    "right_of": ("on the {l}'s right", "to the {l}'s right", "on the {l}'s right side"),
    "next_to": ("at the {l}'s side", "by the {l}'s side"),
}
#: Families whose frame puts a verb before the relation phrase.
_VERB_FAMILIES = ("participle", "participle_more", "clause_verb", "filler_first")
#: Categories that hang on a wall (a "on the wall" filler is true of them).
WALL_HUNG = frozenset({"picture", "clock"})


@dataclass
class Written:
    """A query written out: its text and how it was written."""

    text: str
    family: str
    phrasing: str  # "seen" | "unseen"
    typo: bool
    target_words: str
    relation_words: str | None
    landmark_words: str | None


def _pick(rng: np.random.Generator, xs):
    return xs[int(rng.integers(len(xs)))]


def _name(rng, category: str, unseen: bool) -> str:
    seen, held = CATEGORY_NAMES.get(category, ((category.replace("_", " "),), ()))
    # held-out synonyms appear in half the unseen queries' nouns, the category word otherwise
    if unseen and held and rng.random() < 0.5:
        return _pick(rng, held)
    return _pick(rng, seen)


def _colour(rng, colour: str, unseen: bool) -> str:
    if unseen and colour in COLOUR_VARIANTS and rng.random() < 0.5:
        return _pick(rng, COLOUR_VARIANTS[colour])
    return colour


def _families(kind: str, unseen: bool, usable=None) -> list[str]:
    return [n for n, f in FAMILIES.items() if f.kind == kind and f.held_out == unseen and (usable is None or usable(n))]


def write_query(
    rng: np.random.Generator,
    *,
    target: str,
    relation: str | None,
    relation_kind: str,
    landmark: str | None = None,
    landmark_colour: str | None = None,
    colour: str | None = None,
    ordinal: int | None = None,
    negated: bool = False,
    unseen: bool = False,
    target_on_floor: bool = False,
    view_dependent: bool = False,
) -> Written:
    """Write one query. `relation_kind`: "attribute" (colour only), "pairwise" (with a landmark
    category and optional `landmark_colour` that makes it unique) or "unary". `unseen`: use a
    held-out family (and held-out words with some probability) instead of a seen one."""
    tw = _name(rng, target, unseen)
    if relation_kind == "attribute":
        fam = FAMILIES[_pick(rng, _families("attribute", unseen))]
        frame = _pick(rng, fam.frames)
        c = _colour(rng, colour, unseen)
        text = frame.format(
            c=c, t=tw, ts=plural(tw), cish=_ISH.get(colour, colour + "ish"), cmd2=_pick(rng, _HELD_OUT_COMMANDS)
        )
        return _finish(rng, text, fam.name, unseen, tw, None, None)
    if relation_kind == "unary":
        seen_p, held_p = UNARY_PHRASES[relation]
        fam = FAMILIES["unary_more" if unseen else "unary"]
        np_ = _pick(rng, held_p if unseen else seen_p).format(t=tw, n=ORDINAL_WORDS.get(ordinal or 0, ""))
        text = _pick(rng, fam.frames).format(np=np_, cmd2=_pick(rng, _HELD_OUT_COMMANDS))
        return _finish(rng, text, fam.name, unseen, tw, np_, None)
    # pairwise
    from coquad.relations import RELATIONS

    lw = _name(rng, landmark, unseen)
    if landmark_colour:
        lw = f"{_colour(rng, landmark_colour, unseen)} {lw}"

    def usable(n: str) -> bool:
        if n == "possessive":
            return relation in _POSSESSIVE and not negated
        if n == "viewpoint":
            return view_dependent
        return True

    fam = FAMILIES[_pick(rng, _families("pairwise", unseen, usable))]
    seen_r = RELATIONS[relation].phrases
    pool = seen_r + RELATION_PHRASES_HELD_OUT.get(relation, ()) if unseen else seen_r
    if fam.name in _VERB_FAMILIES:  # no "the pillow sitting resting on …"
        pool = tuple(p for p in pool if not p.split()[0].endswith("ing")) or pool
    r = _pick(rng, pool)
    if negated:
        if unseen and relation == "next_to" and rng.random() < 0.3:
            r = "nowhere near"
        else:
            r = _pick(rng, NEGATION_HELD_OUT if unseen else NEGATION_SEEN).format(r=r)
    # a filler location is only ever true of the target: the wall for hung things, the floor
    # for things standing on it, "over there" for anything
    fill = "on the wall" if target in WALL_HUNG else _pick(rng, ("on the floor", "over there"))
    if target not in WALL_HUNG and not target_on_floor:
        fill = "over there"
    frame = _pick(rng, fam.frames)
    if negated and fam.name in ("copula", "clause_verb", "participle", "participle_more"):
        frame = "the {t} {r} the {l}"  # "the chair that is not next to …": the negation is the clause
    kw = dict(
        t=tw,
        r=r,
        l=lw,
        cmd=_pick(rng, _SEEN_COMMANDS),
        cmd2=_pick(rng, _HELD_OUT_COMMANDS),
        addr=_pick(rng, _ADDRESSES),
        part=_pick(rng, _PARTICIPLES_SEEN),
        part2=_pick(rng, _PARTICIPLES_HELD_OUT),
        view=_pick(rng, _VIEW_SEEN),
        vpre=_pick(rng, _VIEW_HELD_OUT_PREFIX),
        vsuf=_pick(rng, _VIEW_HELD_OUT_SUFFIX),
        verb=_pick(rng, _VERBS),
        tail=_pick(rng, _TAILS),
        fill=fill,
    )
    poss = kw["poss"] = _pick(rng, _POSSESSIVE.get(relation, ("{l}",))).format(l=lw)
    text = frame.format(**kw)
    return _finish(rng, text, fam.name, unseen, tw, poss if fam.name == "possessive" else r, lw)


# --------------------------------------------------------------------------- typos

#: Whole-phrase typos people make (merged or swapped words).
PHRASE_TYPOS = {"on top of": "ontop of", "in front of": "infront of", "next to": "next ot", "beside": "besdie"}


def typo(rng: np.random.Generator, word: str) -> str:
    """One slip in a word of ≥ 4 letters: a letter dropped, doubled, or two swapped."""
    if len(word) < 4 or not word.isalpha():
        return word
    i = int(rng.integers(1, len(word) - 1))
    op = int(rng.integers(3))
    if op == 0:
        return word[:i] + word[i + 1 :]
    if op == 1:
        return word[:i] + word[i] + word[i:]
    return word[:i] + word[i + 1] + word[i] + word[i + 2 :]


def _finish(rng, text: str, family: str, unseen: bool, tw, rw, lw) -> Written:
    had_typo = False
    if rng.random() < TYPO_RATE:
        phrases = [p for p in PHRASE_TYPOS if f" {p} " in f" {text} "]
        if phrases and rng.random() < 0.5:
            p = _pick(rng, phrases)
            text = f" {text} ".replace(f" {p} ", f" {PHRASE_TYPOS[p]} ", 1).strip()
            had_typo = True
        else:
            # a slip in the target noun's last word (the word a parser must map to a category)
            last = tw.split()[-1]
            slipped = typo(rng, last)
            words = text.split(" ")
            k = next((k for k, w in enumerate(words) if w.strip(",").startswith(last)), None)
            if slipped != last and k is not None:
                words[k] = words[k].replace(last, slipped, 1)
                text = " ".join(words)
                had_typo = True
    return Written(text, family, "unseen" if unseen else "seen", had_typo, tw, rw, lw)


def assign_unseen(n: int, split: str, rng: np.random.Generator) -> np.ndarray:
    """Which of `n` queries are written in held-out phrasing: none for the train split,
    ⌈UNSEEN_FRACTION · n⌉ drawn at random otherwise."""
    out = np.zeros(n, bool)
    if phrasing_split(split) == "test" and n:
        out[rng.permutation(n)[: math.ceil(UNSEEN_FRACTION * n)]] = True
    return out
