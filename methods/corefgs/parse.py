"""Rule-based referring-expression parser: text → (target, relation, landmark) (CoRef-GS §III-C).

The paper parses a query into a spatial triplet (T, R, O) with a DistilBERT spatial-role parser
trained on SpRL-2012. Neither those weights nor SpRL ship offline, and there is no labelled free
text to train a replacement on, so this is a deterministic rule-based stand-in (docs/METHOD.md
§4.9): the same query always gives the same parse, in well under a millisecond, and every rule
can be read and tested. The vocabulary is in `methods.corefgs.lexicon` (plain English tables).

Pipeline, in order:

1. **Normalise** — lower case; contractions ("isn't" → "is not"); glued relation words ("ontop",
   "infront", "nextto", "next ot"); possessive relations ("on the table's left" → "to the left of
   the table", "at the desk's side" → "next to the desk"); speaker sides ("to my left" → "left of
   me"); colour phrasings ("white colored", "painted green", "grey in colour", "pink-ish" → the
   colour word).
2. **Viewpoint clauses** ("from here", "from where I'm standing", "from my side", …) are cut out
   and set `viewpoint`; **contrast clauses** (", not the one on the bed", "rather than …") are
   dropped — they are not negation.
3. **Typos** — a word of ≥ 4 letters that is in none of the word lists is matched with
   `rapidfuzz` (optimal-string-alignment distance ≤ 1, ≤ 2 from 7 letters, same first letter)
   against the content vocabulary (object words, relation words, colours); known words and short
   function words are never changed.
4. **Leading commands** — a comma-separated opening that names no object ("hey robot,") and any
   words before the first determiner that name no object and no relation ("go to", "pick up",
   "can you tell me where") are dropped.
5. **Unary relations** over the same-class instances: superlatives and ordinals ("the leftmost
   chair", "the chair on the far right", "the second lamp from the left", "the biggest box") and,
   from pairwise matches whose landmark is the speaker ("closest to me", "nearest the camera",
   "left of me") or missing ("the chair on the left", "the nearest chair").
6. **Pairwise relations** — the lexicon (`LEXICON`: `coquad.relations.RELATIONS[*].phrases` plus
   paraphrases) is matched longest-first, left to right (an overlapping longer match wins:
   "resting on top of" is "on top of"). The first candidate whose landmark is an object is the
   relation; a candidate whose landmark is scene filler (floor, wall, there, room, side, me, it,
   …) is skipped, and filler never becomes a landmark: when only filler relations exist the first
   one stays with no landmark ("the picture on the wall": on, None). A superlative or ordinal
   before an object relation yields to it and stays an attribute ("the leftmost chair next to
   the table": next_to table, attributes ["leftmost"]). "not"/"never"/"nowhere" between the
   target and the relation sets `negated` (the relation stays the positive one).
7. **Noun phrases** — the target is the noun phrase before the relation, the landmark the one
   after it; each stops at a relative clause ("that/which/with …"), a verb or adverb ("stands",
   "hidden", "up"), a comma, politeness or filler. The head is mapped to a benchmark category by
   the synonym tables (longest phrase first: "bedside table" → nightstand, "coffee table" →
   table, "couch" → sofa); `target` is then the category word ("tv stand", "small plant") and
   `target_category` its id; an unmapped head stays as written. Colours are normalised to the 12
   benchmark names; "the red one among the chairs" gives chair + ["red"], "the one left of the
   sofa" target "".
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass, field

from rapidfuzz import distance, process

from coquad.errors import CoquadError
from coquad.relations import RELATIONS
from coquad.relations import UNARY_RELATIONS as UNARY
from methods.corefgs import lexicon as L


class ParseError(CoquadError):
    """A query that is not a non-empty string."""


#: Relations beyond coquad.relations' pairwise predicates.
EXTRA_RELATIONS = ("between", "closest_to", "farthest_from")
#: Relations with no landmark, among the same-class instances in the querying view (coquad.relations).
UNARY_RELATIONS = tuple(UNARY)
EXTRA_PHRASES = L.EXTRA_PHRASES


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
_LEX_FIRST: dict[str, list[tuple[int, tuple[str, ...]]]] = {}
for _k in LEXICON:
    _LEX_FIRST.setdefault(_k[0], []).append((len(_k), _k))
for _v in _LEX_FIRST.values():
    _v.sort(reverse=True)

#: Words that name a colour (any spelling the parser normalises).
COLOURS = frozenset(L.COLOUR_MAP) | frozenset(L.COLOUR_ISH)
ATTRIBUTE_WORDS = COLOURS | L.COLOUR_SHADES | L.OTHER_ATTRIBUTES
#: Class names that begin with an attribute word and must stay whole.
COMPOUND_NOUNS = frozenset(k for k in L.SYNONYMS if " " in k and k.split()[0] in ATTRIBUTE_WORDS)

_IRREGULAR_PLURALS = {
    "shelves": "shelf",
    "knives": "knife",
    "leaves": "leaf",
    "people": "person",
    "mice": "mouse",
    "children": "child",
    "wolves": "wolf",
    "canvas": "canvas",
    "cacti": "cactus",
    "cactuses": "cactus",
    "series": "series",
}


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


# ---------------------------------------------------------------------------------------------
# word classes

_PREPOSITIONS = frozenset(
    "on in at by to from with without of for near under over above below behind beside besides "
    "next into onto upon within inside outside between among amongst amid across against along "
    "around round beyond toward towards through via off underneath beneath atop like than "
    "close far away opposite facing across i we he she they someone somebody".split()
)
#: Tokens that end a noun phrase.
_STOP = (
    L.RELATIVE
    | L.AUXILIARIES
    | L.NEGATORS
    | L.POLITENESS
    | L.CONJUNCTIONS
    | L.ADVERBS
    | _PREPOSITIONS
    | frozenset({",", "left", "right", "front", "top"})
    | frozenset({"closest", "nearest", "farthest", "furthest", "\x00"})
)
#: Superlatives: attributes inside a noun phrase ("on the leftmost table").
_SUPER = frozenset({"leftmost", "rightmost"}) | frozenset(L.SIZE_SUPERLATIVES)
_VERBISH = L.VERBS
_ANAPHORA = frozenset({"one", "ones", "thing", "things", "object", "objects", "item", "items", "stuff"})
_ANAPHORA_LINK = frozenset({"among", "amongst", "of", "from", "out"})
_NUMBER_WORDS = frozenset("two three four five six both several many few couple pair".split())
_LEAD_SKIP = L.DETERMINERS | frozenset({"of", "to", "all", "both", "just", "only", "exactly"})
#: Words with an attribute sense that name a thing when alone ("the light").
_NOUN_ATTRS = frozenset({"light", "glass", "metal", "wood", "stone", "paper", "plant", "mat"})

_OBJECT_WORDS = frozenset(w for k in L.SYNONYMS for w in k.split()) - ATTRIBUTE_WORDS - {"of"}
#: Words that end an object name ("table" of "coffee table"): they make a phrase name an object.
_HEAD_WORDS = frozenset(k.split()[-1] for k in L.SYNONYMS) | frozenset({"lamp", "light"})
_REL_WORDS = frozenset(w for k in LEXICON for w in k)
#: The words the typo corrector may produce.
_VOCAB = sorted(
    {
        w
        for w in _OBJECT_WORDS
        | _REL_WORDS
        | COLOURS
        | L.OTHER_ATTRIBUTES
        | frozenset(L.SIZE_SUPERLATIVES)
        | frozenset(L.ORDINALS)
        | L.FILLER_NOUNS
        | frozenset(
            "leftmost rightmost lamp lamps that which there with from between behind beside underneath camera".split()
        )
        if len(w) >= 3 and w.isalpha()
    }
)
_VOCAB_BY_LETTER: dict[str, tuple[str, ...]] = {}
for _w in _VOCAB:
    _VOCAB_BY_LETTER.setdefault(_w[0], ())
    _VOCAB_BY_LETTER[_w[0]] += (_w,)
#: Words the corrector leaves alone.
_KNOWN = (
    frozenset(_VOCAB)
    | L.DETERMINERS
    | L.RELATIVE
    | L.AUXILIARIES
    | L.NEGATORS
    | L.POLITENESS
    | L.CONJUNCTIONS
    | L.ADVERBS
    | L.VERBS
    | L.COMMAND_WORDS
    | L.COMMON_WORDS
    | L.SPEAKER_WORDS
    | _PREPOSITIONS
    | _ANAPHORA
    | frozenset(
        "view viewpoint perspective angle position standpoint vantage point seen viewed looking "
        "side most hand colour color colours colors coloured colored shade tone hue ish "
        "along middle close closer closest near nearer nearest far farther further farthest "
        "furthest very extreme last other others these those them they this their".split()
    )
)


def _inflected_known(word: str) -> bool:
    """A regular inflection of a known word ("finding", "pushed", "sitting", "lamps")."""
    stems = []
    for suf in ("ing", "ed", "es", "s", "er", "ly"):
        if word.endswith(suf) and len(word) - len(suf) >= 3:
            st = word[: -len(suf)]
            stems += [st, st + "e"]
            if len(st) >= 2 and st[-1] == st[-2]:
                stems.append(st[:-1])  # "sitting" → "sit"
    return any(st in _KNOWN for st in stems)


@functools.lru_cache(maxsize=4096)
def _correct(word: str) -> str:
    """The vocabulary word a misspelt word most likely means, else the word itself."""
    if len(word) < 4 or not word.isalpha() or word in _KNOWN or singular(word) in _KNOWN or _inflected_known(word):
        return word
    choices = _VOCAB_BY_LETTER.get(word[0], ())
    cutoff = 1 if len(word) <= 8 else 2
    for w in (word, singular(word)):
        hit = process.extractOne(w, choices, scorer=distance.OSA.distance, processor=None, score_cutoff=cutoff)
        if hit is not None:
            return hit[0]
    return word


# ---------------------------------------------------------------------------------------------
# normalisation (string level)

_COLOUR_ALT = "|".join(sorted(COLOURS, key=len, reverse=True))
_SHADE_ALT = "|".join(sorted(L.COLOUR_SHADES))
_COL = rf"(?:(?:{_SHADE_ALT}) )?(?:{_COLOUR_ALT})"
_DET = r"(?:the|a|an|that|this|my|your)"
_REWRITES: list[tuple[re.Pattern[str], str]] = [
    (re.compile(p), r)
    for p, r in [
        # contractions
        (r"\bcan't\b|\bcannot\b", "can not"),
        (r"\bwon't\b", "will not"),
        (r"n't\b", " not"),
        (r"\b(it|that|what|where|which|who|there|here|how)'s\b", r"\1 is"),
        (r"\bi'm\b", "i am"),
        (r"'re\b", " are"),
        (r"'ve\b", " have"),
        (r"'ll\b", " will"),
        (r"'d\b", " would"),
        # hyphenated and glued forms
        (r"\b(left|right)[ -]most\b", r"\1most"),
        (r"-(ish|y)\b", r"\1"),
        (r"-(colou?red|toned|tinted|hued|shaded)\b", ""),
        (r"-", " "),
        (r"\bontop\b", "on top"),
        (r"\binfront\b", "in front"),
        (r"\bin font of\b", "in front of"),
        (r"\bnext ?(?:ot|t|to)\b", "next to"),
        (r"\bnex to\b|\bnxt to\b|\bnext too\b", "next to"),
        (r"\bclose ?(?:ot|too)\b|\bcloseto\b", "close to"),
        (r"\bnear ?to\b", "near to"),
        (r"\b(left|right|front|top) (?:fo|od)\b", r"\1 of"),
        (r"\b(left|right)of\b", r"\1 of"),
        (r"\binbetween\b", "in between"),
        (r"\bunder neath\b", "underneath"),
        (r"\b(?:teh|hte|th)\b", "the"),
        # possessive relations: "on the table's left (side)", "at the desk's side"
        (
            rf"\b(?:on|to|at|by|in) {_DET} ((?:[a-z]+ ){{0,2}}?[a-z]+)'s? (left|right)(?: hand)?(?: side)?\b",
            r"to the \2 of the \1",
        ),
        (rf"\b(?:on|to|at|by) {_DET} ((?:[a-z]+ ){{0,2}}?[a-z]+)'s? (?:side|end|edge)\b", r"next to the \1"),
        (rf"\b(?:in|at|on) {_DET} ((?:[a-z]+ ){{0,2}}?[a-z]+)'s? front\b", r"in front of the \1"),
        (rf"\b(?:at|in|on|behind) {_DET} ((?:[a-z]+ ){{0,2}}?[a-z]+)'s? back\b", r"behind the \1"),
        (rf"\b(?:on|at) {_DET} ((?:[a-z]+ ){{0,2}}?[a-z]+)'s? top\b", r"on the \1"),
        (rf"\b(?:under|beneath|below) {_DET} ((?:[a-z]+ ){{0,2}}?[a-z]+)'s? bottom\b", r"under the \1"),
        # the speaker's sides: "to my left", "on your right hand side"
        (r"\b(?:to|on|at|by|towards) (?:my|your|our) (left|right)(?: hand)?(?: side)?\b", r"\1 of me"),
        # colour phrasings
        (rf"\b(?:colou?red|painted|tinted|toned|done) (?:in )?(?:a |the )?({_COL})\b", r"\1"),
        (rf"\b({_COL}) (?:in )?(?:colou?red|colou?r|toned|tinted|hued|shade|tone)\b", r"\1"),
        (rf"\bin (?:a |the )?({_COL}) (?:colou?r|shade|tone|hue)\b", r"in \1"),
        (rf"\bof (?:a |the )?({_COL}) (?:colou?r|shade|tone|hue)\b", r"\1"),
    ]
]

_VIEW_OBJ = (
    r"(?:view|viewpoint|point of view|perspective|side|angle|position|vantage point|pov|standpoint|"
    r"spot|place|location|seat|eyes|camera|image|picture|direction|end)"
)
_VIEW = (
    r"(?:(?:when |as )?(?:looking|seen|viewed|looked at|observed)(?: at it)? )?"
    r"(?:from|in) (?:here|view|this " + _VIEW_OBJ + r"|"
    r"(?:my|your|our|the robot's|the robots|the robot|the camera's|the cameras|the viewer's|the current) "
    + _VIEW_OBJ
    + r"|the (?:view|viewpoint|point of view|perspective|camera|image|vantage point)"
    r"|where (?:i|you|we|the robot|the camera) (?:am |are |is )?"
    r"(?:standing|stand|stands|sit|sitting|looking|look|positioned|located|am|are|is)(?: right now| now)?)"
    r"|as (?:i|you|we) (?:see|look at|view) (?:it|them|this)"
)
_VIEW_RE = re.compile(r"(?:^|(?<=[\s,]))" + _VIEW + r"(?=$|[\s,])")
_CONTRAST_RE = re.compile(
    r",\s*(?:and |but |i mean |so )?(?:not|rather than|instead of|as opposed to) "
    r"(?:the|that|this|a|an|those|these|one|any)\b[^,]*"
    r"|\b(?:but |and )?(?:not|rather than|instead of) (?:the|that|this) (?:other )?ones?\b[^,]*"
)


def _normalise(text: str) -> tuple[str, bool]:
    t = text.lower().strip()
    t = t.replace("\u2019", "'").replace("\u2018", "'").replace("`", "'")
    t = re.sub(r"[.;:!?]+(?=\s|$)", " , ", t)
    for pat, rep in _REWRITES:
        t = pat.sub(rep, t)
    t, n_view = _VIEW_RE.subn(" , ", t)
    t = _CONTRAST_RE.sub(" , ", t)
    t = re.sub(r"'s\b|s'(?=\s|$)", "", t)
    t = re.sub(r"[^a-z0-9,\s]", " ", t)
    return t, n_view > 0


def _tokens(t: str) -> list[str]:
    toks = re.findall(r"[a-z0-9]+|,", t)
    out: list[str] = []
    for w in toks:
        if w == "," and (not out or out[-1] == ","):
            continue
        out.append(_correct(w))
    while out and out[-1] == ",":
        out.pop()
    return out


# ---------------------------------------------------------------------------------------------
# relation matching


def _match_at(tokens: list[str], i: int) -> tuple[int, str] | None:
    for n, key in _LEX_FIRST.get(tokens[i], ()):
        if tuple(tokens[i : i + n]) == key:
            return n, LEXICON[key]
    return None


def _matches(tokens: list[str]) -> list[tuple[int, int, str]]:
    """Non-overlapping (position, length, name), longest first, left to right."""
    out = []
    i = 0
    while i < len(tokens):
        m = _match_at(tokens, i)
        if m is None:
            i += 1
            continue
        # an overlapping longer match wins ("resting on top of": "on top of", not "resting on")
        k = next((k for k in range(i + 1, i + m[0]) if (mk := _match_at(tokens, k)) and k + mk[0] > i + m[0]), None)
        if k is not None:
            i = k
            continue
        out.append((i, m[0], m[1]))
        i += m[0]
    return out


def _is_object_token(w: str) -> bool:
    return w in _HEAD_WORDS or singular(w) in _HEAD_WORDS


def _strip_lead(tokens: list[str]) -> list[str]:
    """Drop an opening command or address that names no object."""
    commandish = L.COMMAND_WORDS | L.VERBS | L.POLITENESS | L.AUXILIARIES | L.ADVERBS | L.SPEAKER_WORDS
    # comma-separated openings: "hey robot, …", "ok so, …"
    while "," in tokens:
        k = tokens.index(",")
        seg = tokens[:k]
        if not seg or (
            not any(_is_object_token(w) or w in ATTRIBUTE_WORDS or w in _ANAPHORA for w in seg)
            and not _matches(seg)
            and not any(w in L.DETERMINERS for w in seg)
        ):
            tokens = tokens[k + 1 :]
            continue
        if all(w in commandish for w in seg):
            tokens = tokens[k + 1 :]
            continue
        break
    # words before the first determiner: "go to the …", "can you tell me where the …"
    d = next((k for k, w in enumerate(tokens) if w in L.DETERMINERS and w not in {"that", "this"}), None)
    if d is None:
        d = next((k for k, w in enumerate(tokens) if w in L.DETERMINERS), None)
    if d:
        pre = tokens[:d]
        keep = ATTRIBUTE_WORDS | _SUPER | frozenset(L.ORDINALS) | {"last"}
        if not any(_is_object_token(w) or w in keep for w in pre) and (
            not _matches(pre) or all(w in commandish for w in pre)
        ):
            tokens = tokens[d:]
    # single leading question / command words: "which chair …", "find chair …"
    lead = L.COMMAND_WORDS - {"one"}
    while len(tokens) > 1 and tokens[0] in lead and tokens[0] not in L.DETERMINERS and not _match_at(tokens, 0):
        tokens = tokens[1:]
    return tokens


# ---------------------------------------------------------------------------------------------
# unary (superlative / ordinal) spans

_SIDES = {"left": "left", "right": "right"}


def _side_tail(tokens: list[str], j: int) -> tuple[str, int] | None:
    """At j: "[from|on|to|at|in] [the] left|right [hand] [side|end]" → (side, end index)."""
    k = j
    if k < len(tokens) and tokens[k] in {"from", "on", "to", "at", "in", "towards"}:
        k += 1
    if k < len(tokens) and tokens[k] in {"the", "your", "my"}:
        k += 1
    if k >= len(tokens) or tokens[k] not in _SIDES:
        return None
    side = tokens[k]
    k += 1
    if k < len(tokens) and tokens[k] == "hand":
        k += 1
    if k < len(tokens) and tokens[k] in {"side", "end"}:
        k += 1
    if k < len(tokens) and tokens[k] == "of":  # "… left of the room" is fine, "… left of the desk" is not
        rest = [w for w in tokens[k + 1 : k + 4] if w not in L.DETERMINERS]
        if not rest or rest[0] not in L.FILLER_NOUNS:
            return None
        k += 1 + next(i for i, w in enumerate(tokens[k + 1 :]) if w not in L.DETERMINERS) + 1
    return side, k


def _unary(tokens: list[str]) -> tuple[str, int | None, tuple[int, int, int]] | None:
    """The first superlative / ordinal: (name, ordinal, (start, j, end)); the span's words are
    tokens[start] (or [start:j] when j == end) and tokens[j:end] — the words between stay (the
    noun of "the second chair from the left")."""
    for i, w in enumerate(tokens):
        if w in L.ORDINALS or w == "last":
            n = L.ORDINALS.get(w, 0)
            # "second chair from the left", "chair second from the right", "third one on the left"
            for j in range(i + 1, min(i + 6, len(tokens))):
                if tokens[j] in _STOP and tokens[j] not in {"from", "on", "to", "at", "in", "towards", "left", "right"}:
                    break
                if tokens[j] in {"leftmost", "rightmost"} and j == i + 1:
                    side = tokens[j][:-4]
                    return _ordinal_name(side, n), (n if n > 1 else None), (i, j + 1, j + 1)
                tail = _side_tail(tokens, j)
                if tail is not None:
                    side, end = tail
                    mask = (i, j, end)
                    if n == 0:  # "the last one from the left" is the rightmost
                        return ("rightmost" if side == "left" else "leftmost"), None, mask
                    return _ordinal_name(side, n), (n if n > 1 else None), mask
        if w in {"leftmost", "rightmost"}:
            return w, None, (i, i + 1, i + 1)
        if w in {"far", "furthest", "farthest", "most", "very", "extreme", "outermost", "all"}:
            j = i + 1
            if w == "all" and tokens[j : j + 3] in (["the", "way", "to"], ["the", "way", "on"]):
                j += 2
            if j < len(tokens) and tokens[j] in {"to", "on", "at", "towards"}:
                j += 1
                if j < len(tokens) and tokens[j] == "the":
                    j += 1
            if j < len(tokens) and tokens[j] in _SIDES:
                tail = _side_tail(tokens, j)
                if tail is not None:
                    side, end = tail
                    start = i
                    while start > 0 and tokens[start - 1] in {"on", "at", "to", "the", "in", "towards"}:
                        start -= 1
                    return side + "most", None, (start, end, end)
    return None


def _ordinal_name(side: str, n: int) -> str:
    if n <= 1:
        return side + "most"
    return "nth_from_" + side


def _size_or_side_adj(tokens: list[str], stop: int) -> tuple[str, int] | None:
    """A size superlative or a "the left/right X" adjective before position `stop`."""
    for i, w in enumerate(tokens[:stop]):
        if w in L.SIZE_SUPERLATIVES:
            return L.SIZE_SUPERLATIVES[w], i
        if (
            w in _SIDES
            and i > 0
            and tokens[i - 1] in L.DETERMINERS
            and i + 1 < len(tokens)
            and tokens[i + 1] not in _STOP
            and tokens[i + 1] not in {"hand", "side", "of", "end"}
        ):
            return w + "most", i
    return None


# ---------------------------------------------------------------------------------------------
# noun phrases


@dataclass
class _NP:
    head: str
    category: str | None
    attrs: list[str]
    end: int  # index (in the given span) after the phrase's last word


def _norm_attr(w: str) -> str:
    return L.COLOUR_ISH.get(w) or L.COLOUR_MAP.get(w) or w


def _is_attr(w: str) -> bool:
    return w in ATTRIBUTE_WORDS or w in _SUPER


def _head_of(run: list[str]) -> tuple[str, str | None, list[str]]:
    """(head phrase, category, attributes) of a run of noun-phrase words."""
    if not run:
        return "", None, []
    # a colour after the noun ("the standing lamp painted blue" → "standing lamp blue")
    trail: list[str] = []
    while len(run) > 1 and run[-1] in COLOURS and any(not _is_attr(w) for w in run[:-1]):
        trail.insert(0, run[-1])
        run = run[:-1]
    if trail:
        head, cat, attrs = _head_of(run)
        return head, cat, _dedupe(attrs + [_norm_attr(w) for w in trail])
    last = run[-1]
    forms = [run[:-1] + [singular(last)], run] if singular(last) != last else [run]
    for s in range(len(run)):
        for f in forms:
            phrase = " ".join(f[s:])
            cat = L.SYNONYMS.get(phrase)
            if cat is not None:
                attrs = [_norm_attr(w) for w in run[:s] if _is_attr(w) or w in L.ORDINALS]
                return L.category_word(cat), cat, attrs
    attrs = [_norm_attr(w) for w in run if _is_attr(w)]
    head = [w for w in run if not _is_attr(w) and w not in L.ORDINALS]
    if head and head[-1] in _ANAPHORA:
        head = []
    elif any(w in _ANAPHORA for w in head):
        head = [w for w in head if w not in _ANAPHORA]
    if not head and run[-1] in _NOUN_ATTRS and run[-1] not in COLOURS and not (run[-1] == "light" and len(run) > 1):
        head, attrs = [run[-1]], attrs[:-1]
    if head:
        head[-1] = singular(head[-1])
        cat = L.SYNONYMS.get(head[-1])
        if cat is not None and len(head) > 1:  # "kitchen table" → table
            return L.category_word(cat), cat, attrs
        if cat is not None:
            return L.category_word(cat), cat, attrs
    return " ".join(head), None, attrs


def _noun_phrase(span: list[str]) -> _NP:
    i = 0
    while i < len(span) and span[i] in _LEAD_SKIP:
        i += 1
    run: list[str] = []
    j = i
    while j < len(span):
        w = span[j]
        if run and (f"{run[-1]} {w}" in L.SYNONYMS or f"{run[-1]} {singular(w)}" in L.SYNONYMS):
            run.append(w)  # "tv stand", "trash can", "standing lamp"
            j += 1
            continue
        if w in _NUMBER_WORDS and not run:  # "the two lamps"
            j += 1
            continue
        if w == "\x00":  # a masked superlative / ordinal word
            if run:
                break
            j += 1
            continue
        if w in _STOP or w.isdigit():
            if w.isdigit() and not run:
                j += 1
                continue
            # "chest of drawers"
            if w == "of" and run and " ".join(run[-1:] + span[j : j + 2]) in L.SYNONYMS:
                run += span[j : j + 2]
                j += 2
                continue
            break
        if w in L.DETERMINERS:
            if run:
                break
            j += 1
            continue
        has_head = any(not _is_attr(x) for x in run)
        if has_head and (w in _VERBISH or (len(w) > 5 and w.endswith(("ing", "ed")) and not _is_object_token(w))):
            break
        run.append(w)
        j += 1
    # anaphora: "the red one among the chairs", "one of the boxes"
    if run and run[-1] in _ANAPHORA and j < len(span) and span[j] in _ANAPHORA_LINK:
        k = j + 1
        if span[j] == "out" and k < len(span) and span[k] == "of":
            k += 1
        inner = _noun_phrase(span[k:])
        pre = [_norm_attr(w) for w in run if _is_attr(w)]
        post = _post_colours(span[k + inner.end :])
        return _NP(inner.head, inner.category, _dedupe(pre + inner.attrs + post), k + inner.end)
    head, cat, attrs = _head_of(run)
    return _NP(head, cat, attrs, j)


def _post_colours(span: list[str]) -> list[str]:
    return [_norm_attr(w) for w in span if w in COLOURS]


def _dedupe(xs: list[str]) -> list[str]:
    out: list[str] = []
    for x in xs:
        if x not in out:
            out.append(x)
    return out


_LM_CLAUSE_OK = frozenset("that which is are was in with a the of colour color painted its it".split())


def _landmark(span: list[str]) -> _NP:
    np_ = _noun_phrase(span)
    rest = span[np_.end :]
    if "," in rest:
        rest = rest[: rest.index(",")]
    if rest and any(w in COLOURS for w in rest) and all(w in _LM_CLAUSE_OK or _is_attr(w) for w in rest):
        np_.attrs = _dedupe(np_.attrs + _post_colours(rest))
    return np_


# ---------------------------------------------------------------------------------------------


@dataclass
class ParsedQuery:
    """One parsed referring expression.

    `target`/`landmark`/`second_landmark` are class phrases — the benchmark category word when a
    synonym maps ("couch" → "sofa", "bedside table" → "nightstand"), the head phrase otherwise,
    "" when the query names no class ("the one left of the sofa"); `target_category` /
    `landmark_category` are the category ids (None when unmapped). The attribute lists hold
    colour (normalised to the 12 benchmark colours) / material / size words. `relation` is a
    coquad.relations name, one of `EXTRA_RELATIONS` or `UNARY_RELATIONS` (no landmark), None for
    attribute-only queries; `ordinal` the n of nth_from_left / nth_from_right; `negated` True for
    "not next to", "that isn't on"; `relation_phrase` the words that matched. `viewpoint` is True
    when the query says it is asked from the current view ("from here, …").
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
    target_category: str | None = None
    landmark_category: str | None = None
    second_landmark_category: str | None = None
    ordinal: int | None = None
    negated: bool = False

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


_SPEAKER_MAP = {
    "left_of": "left_of_me",
    "right_of": "right_of_me",
    "closest_to": "closest_to_me",
    "next_to": "closest_to_me",
    "farthest_from": "farthest_from_me",
    "far_from": "farthest_from_me",
}
_NO_LANDMARK_MAP = {
    "left_of": "leftmost",
    "right_of": "rightmost",
    "closest_to": "closest_to_me",
    "farthest_from": "farthest_from_me",
}
_GAP = L.RELATIVE | L.AUXILIARIES | L.NEGATORS | L.ADVERBS | L.VERBS | frozenset({",", "and", "but", "also", "even"})


@dataclass
class _Cand:
    pos: int
    n: int
    name: str
    lm: _NP | None
    span: list[str]
    kind: str  # "object", "speaker", "empty", "filler", "attribute"


def _candidates(tokens: list[str]) -> list[_Cand]:
    ms = _matches(tokens)
    out = []
    for k, (i, n, name) in enumerate(ms):
        end = ms[k + 1][0] if k + 1 < len(ms) and name != "between" else len(tokens)
        span = tokens[i + n : end]
        lm = _landmark(span)
        last = lm.head.split()[-1] if lm.head else ""
        if name == "between" and "and" not in span and tokens[i : i + 2] == ["in", "the"]:
            name, kind = "inside", "filler"  # "in the middle of the room"
        elif lm.head and last in L.SPEAKER_WORDS and name in _SPEAKER_MAP:
            kind = "speaker"
        elif lm.head and (last in L.FILLER_NOUNS or last in L.SPEAKER_WORDS):
            kind = "filler"
        elif lm.head:
            kind = "object"
        elif not lm.attrs and name not in _NO_LANDMARK_MAP and name not in ("in_front_of", "behind") and not span:
            kind = "stranded"  # "the table that the laptop is on"
        elif (
            lm.attrs
            and name == "inside"
            and all(a in _post_colours(lm.attrs) or a in L.COLOUR_SHADES for a in lm.attrs)
        ):
            kind = "attribute"  # "the sofa in red"
        elif lm.attrs:
            kind = "object"  # "the chair left of the red one"
        else:
            kind = "empty"
        out.append(_Cand(i, n, name, lm, span, kind))
    return out


def _negated(tokens: list[str], pos: int) -> bool:
    k = pos - 1
    seen = 0
    while k >= 0 and tokens[k] in _GAP and seen < 6:
        if tokens[k] in L.NEGATORS:
            return True
        k -= 1
        seen += 1
    return False


def parse_query(text: str) -> ParsedQuery:
    """Parse a referring expression into target, relation and landmark(s) (see the module doc)."""
    if not isinstance(text, str) or not text.strip():
        raise ParseError(f"a query must be a non-empty string, got {text!r}")
    t, viewpoint = _normalise(text)
    tokens = _strip_lead(_tokens(t))
    out = ParsedQuery(target="", raw=text, viewpoint=viewpoint)
    if not tokens:
        return out

    # unary spans (superlatives / ordinals): masked while looking for a pairwise relation
    found = _unary(tokens)
    un: tuple[str, int | None, list[int], int, int] | None = None
    masked = tokens
    if found is not None:
        name, ordinal, (s0, j0, e0) = found
        pos = list(range(s0, e0)) if j0 == e0 else [s0, *range(j0, e0)]
        un = (name, ordinal, pos, s0, e0)
        masked = ["\x00" if k in pos else w for k, w in enumerate(tokens)]
    cands = _candidates(masked)
    chosen = next((c for c in cands if c.kind in ("object", "speaker")), None)
    # a front superlative: "the closest chair to the bed", "the nearest lamp"
    if chosen is not None and chosen.name in ("closest_to", "farthest_from"):
        pre = _noun_phrase(masked[: chosen.pos])
        if not pre.head and not pre.attrs and chosen.kind != "speaker":
            chosen = None
    front = None
    for c in cands:
        if c.name in ("closest_to", "farthest_from") and (chosen is None or c.pos < chosen.pos):
            pre = _noun_phrase(masked[: c.pos])
            if not pre.head and not pre.attrs and not any(w in _ANAPHORA for w in masked[: c.pos]):
                front = c
                break
    if un is not None and chosen is not None and un[3] > chosen.pos:
        un = None  # the span is inside the landmark ("on the leftmost table"): no unary relation
        masked = tokens
        cands = _candidates(masked)
        chosen = next((c for c in cands if c.kind in ("object", "speaker")), None)

    if front is not None and un is None:
        after = masked[front.pos + front.n :]
        k = next((k for k, w in enumerate(after) if w in {"to", "from"}), None)
        if k is not None:
            tgt = _noun_phrase(after[:k])
            lm = _landmark(after[k + 1 :])
            last = lm.head.split()[-1] if lm.head else ""
            if lm.head and last in L.SPEAKER_WORDS:
                out.relation, lm = front.name + "_me", None
            elif lm.head and last not in L.FILLER_NOUNS:
                out.relation = front.name
            else:
                out.relation, lm = front.name + "_me", None
        else:
            tgt, lm = _noun_phrase(after), None
            out.relation = front.name + "_me"
        out.relation_phrase = " ".join(masked[front.pos : front.pos + front.n])
        _set_target(out, tgt, after)
        if lm is not None:
            _set_landmark(out, lm)
        out.negated = _negated(masked, front.pos)
        return out

    if chosen is None and un is None:
        # only filler / empty / attribute candidates
        first = next((c for c in cands if c.kind in ("empty", "filler", "speaker")), None)
        stop = first.pos if first is not None else len(masked)
        adj = _size_or_side_adj(masked, stop)
        if adj is not None:
            name, i = adj
            un = (name, None, [i], i, i + 1)
            masked = tokens[:i] + ["\x00"] + tokens[i + 1 :]
            cands = _candidates(masked)
        elif first is not None:
            out.relation_phrase = " ".join(masked[first.pos : first.pos + first.n])
            out.relation = _NO_LANDMARK_MAP.get(first.name, first.name)
            out.negated = _negated(masked, first.pos)
            _set_target(out, _noun_phrase(masked[: first.pos]), masked[: first.pos], cands)
            return out
        else:  # attribute-only: "the chair that is red", "the sofa in red"
            _set_target(out, _noun_phrase(masked), masked, cands)
            return out

    if chosen is not None:
        rel = chosen.name
        if chosen.kind == "speaker":
            rel = _SPEAKER_MAP[rel]
        out.relation = rel
        out.relation_phrase = " ".join(masked[chosen.pos : chosen.pos + chosen.n])
        out.negated = _negated(masked, chosen.pos)
        region = masked[: chosen.pos]
        span = chosen.span
        if "," in span and not any(w not in L.DETERMINERS and w != "\x00" for w in region):
            # inverted: "on the bed's left side, the pillow"
            region = span[span.index(",") + 1 :]
            span = span[: span.index(",")]
            chosen.lm = _landmark(span)
        _set_target(out, _noun_phrase(region), region, cands if region is masked[: chosen.pos] else None)
        if un is not None:  # "the leftmost chair next to the table": the pairwise relation wins
            words = [tokens[k] for k in un[2]]
            out.attributes = _dedupe(out.attributes + [w for w in words if w not in _PREPOSITIONS | L.DETERMINERS])
        if chosen.kind == "object":
            if rel == "between" and "and" in span:
                k = span.index("and")
                first_lm = _landmark(span[:k])
                rest = span[k + 1 :]
                nxt = _matches(rest)
                if nxt:
                    rest = rest[: nxt[0][0]]
                second = _landmark(rest)
                _set_landmark(out, first_lm)
                out.second_landmark, out.second_landmark_attributes = second.head, second.attrs
                out.second_landmark_category = second.category
            else:
                _set_landmark(out, chosen.lm)
        return out

    # a unary relation only
    assert un is not None
    name, ordinal, pos, s, e = un
    out.relation, out.ordinal = name, ordinal
    out.relation_phrase = " ".join(tokens[k] for k in pos)
    out.negated = _negated(tokens, s)
    first = next((c for c in cands if c.pos > e), None)
    region = [w for w in masked[: first.pos if first is not None else len(masked)] if w != "\x00"]
    _set_target(out, _noun_phrase(region), region, cands)
    return out


def _set_target(out: ParsedQuery, np_: _NP, region: list[str], cands: list[_Cand] | None = None) -> None:
    out.target, out.target_category = np_.head, np_.category
    # colours after the head: "the chair that is red", "the box with the red cover", "the sofa in red"
    stop = len(region)
    for c in cands or ():
        if c.kind == "filler" and c.pos < stop:
            stop = c.pos
    post = [w for w in region[np_.end : stop] if w != "\x00"]
    out.attributes = _dedupe(np_.attrs + _post_colours(post))


def _set_landmark(out: ParsedQuery, np_: _NP | None) -> None:
    if np_ is None:
        return
    out.landmark, out.landmark_attributes, out.landmark_category = np_.head, np_.attrs, np_.category


__all__ = [
    "ATTRIBUTE_WORDS",
    "COLOURS",
    "COMPOUND_NOUNS",
    "EXTRA_RELATIONS",
    "LEXICON",
    "UNARY_RELATIONS",
    "ParseError",
    "ParsedQuery",
    "parse_query",
    "singular",
]
