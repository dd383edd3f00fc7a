"""A small learned query parser, trained on the train split's queries only, against the rules.

    python bench/parser_learned.py --train TRAIN_ROOT --data TEST_ROOT [--scenes sim/S1,...]

Why: CoRef-GS's parser is rules (`methods.corefgs.parse.parse_query`); the alternative is a small
model trained on the only queries a method may learn from, the train split's (written in seen
phrasing only). This is that model, kept simple and fair, so the choice rests on a measurement
(docs/METHOD.md §3.5):

- **Token tagger** — scikit-learn `LogisticRegression` over `DictVectorizer` features per token
  (the word lowercased, its 2/3/4-letter suffixes, the previous and next two words, the position,
  whether it is a digit). Labels: T (the target's noun words), R (the relation phrase's words, for
  pairwise relations), L (the landmark's noun words, its colour word dropped), O (the rest), taken
  from each train query's truth (`target_words`, `relation_words`, `landmark_words`) found in the
  text; queries with a typo or whose words cannot be found are left out of the tagger's data.
- **Relation classifier** — `LogisticRegression` on a TF-IDF bag of word 1–3-grams of the text,
  with one label for the relation name, the negation and the ordinal ("next_to|neg",
  "nth_from_left|2", "none" for attribute-only queries).
- **Decoding** — the first tagged T span is looked up in a dictionary of the train split's
  surface names (`target_words` → `target` and the landmark's noun words → `landmark`); an
  unknown span falls back to its longest known tail ("green houseplant" → "houseplant"), and
  otherwise gives None. The same for the first L span.

`--train` is a dataset root with "train/…" scenes, `--data` one with "sim/…" scenes (~40 % of
their queries in held-out "unseen" phrasings and synonyms). Both parsers are judged on the same
queries with `bench/parser_accuracy.py`'s `judge`; this reads annotations: it is a bench, not a
method.
"""

from __future__ import annotations

import argparse
import importlib.util
import re
import sys
import time
from collections import Counter, defaultdict
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from coquad.clikit import resolve_scenes  # noqa: E402
from coquad.dataset import Dataset  # noqa: E402
from methods.corefgs.parse import parse_query  # noqa: E402


def _load_judge():
    spec = importlib.util.spec_from_file_location("parser_accuracy", Path(__file__).with_name("parser_accuracy.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.judge, mod.PARTS


judge, PARTS = _load_judge()

_TOKEN = re.compile(r"[a-z0-9]+(?:'[a-z]+)?|[^\sa-z0-9]")


def tokens(text: str) -> list[str]:
    return _TOKEN.findall(text.lower())


def _same(tok: str, word: str) -> bool:
    """A token is the word or its plural ("the red one among the chairs")."""
    return tok == word or tok in (word + "s", word + "es") or (word.endswith("y") and tok == word[:-1] + "ies")


def _find(toks: list[str], words: list[str], taken: list[str]) -> int | None:
    """Start of the first free occurrence of `words` in `toks` (the last one may be plural)."""
    n = len(words)
    for i in range(len(toks) - n + 1):
        free = all(t == "O" for t in taken[i : i + n])
        if free and toks[i : i + n - 1] == words[:-1] and _same(toks[i + n - 1], words[-1]):
            return i
    return None


def _noun_words(words: str | None, attribute: str | None) -> list[str]:
    w = tokens(words or "")
    if attribute and w[:1] == tokens(attribute)[:1] and len(w) > 1:
        w = w[1:]
    return w


def tag_labels(toks: list[str], p: dict) -> list[str] | None:
    """T/R/L/O per token from one truth parse, or None where its words are not in the text."""
    labels = ["O"] * len(toks)
    spans = [("T", _noun_words(p.get("target_words"), p.get("attribute")))]
    if p.get("relation_kind") == "pairwise" and p.get("relation_words"):
        spans.append(("R", tokens(p["relation_words"])))
    if p.get("landmark_words"):
        spans.append(("L", _noun_words(p["landmark_words"], p.get("landmark_attribute"))))
    for lab, words in spans:
        if not words:
            return None
        i = _find(toks, words, labels)
        if i is None:
            return None
        labels[i : i + len(words)] = [lab] * len(words)
    return labels


def token_features(toks: list[str], i: int) -> dict:
    w = toks[i]
    f = {"w=" + w: 1, "pos": i / max(1, len(toks) - 1), "first": i == 0, "last": i == len(toks) - 1}
    f["digit"] = w.isdigit()
    for k in (2, 3, 4):
        if len(w) > k:
            f[f"suf{k}=" + w[-k:]] = 1
    for d in (-2, -1, 1, 2):
        j = i + d
        f[f"w{d:+d}=" + (toks[j] if 0 <= j < len(toks) else "<pad>")] = 1
    f["w-1,w=" + (toks[i - 1] if i else "<pad>") + "," + w] = 1
    for b in set(toks[:i]):  # every word before this one (is there a relation before it?)
        f["before=" + b] = 1
    return f


def relation_label(relation: str | None, p: dict) -> str:
    lab = relation or "none"
    if p.get("negated"):
        lab += "|neg"
    if relation in ("nth_from_left", "nth_from_right") and p.get("ordinal") is not None:
        lab += f"|{p['ordinal']}"
    return lab


def parse_label(lab: str) -> tuple[str | None, bool, int | None]:
    parts = lab.split("|")
    rel = None if parts[0] == "none" else parts[0]
    neg = "neg" in parts[1:]
    ords = [int(x) for x in parts[1:] if x.isdigit()]
    return rel, neg, (ords[0] if ords else None)


@dataclass
class LearnedParse:
    target_category: str | None
    relation: str | None
    negated: bool
    ordinal: int | None
    landmark_category: str | None


class LearnedParser:
    """Tagger + relation classifier + surface-name dictionary, fitted on (text, truth) pairs."""

    def __init__(self):
        from sklearn.feature_extraction import DictVectorizer
        from sklearn.feature_extraction.text import TfidfVectorizer
        from sklearn.linear_model import LogisticRegression

        self.tag_vec = DictVectorizer()
        self.tagger = LogisticRegression(max_iter=2000, C=5.0)
        self.rel_vec = TfidfVectorizer(ngram_range=(1, 3), token_pattern=r"[a-z0-9]+(?:'[a-z]+)?", sublinear_tf=True)
        self.rel_clf = LogisticRegression(max_iter=2000, C=20.0)
        self.names: dict[tuple[str, ...], str] = {}
        self.n_tagged = 0

    def fit(self, items: list[tuple[str, str | None, dict]]) -> LearnedParser:
        feats, labels, texts, rel_labels = [], [], [], []
        votes: dict[tuple[str, ...], Counter] = defaultdict(Counter)
        for text, relation, p in items:
            texts.append(text)
            rel_labels.append(relation_label(relation, p))
            if p.get("typo"):
                continue
            votes[tuple(_noun_words(p.get("target_words"), p.get("attribute")))][p["target"]] += 1
            if p.get("landmark") and p.get("landmark_words"):
                votes[tuple(_noun_words(p["landmark_words"], p.get("landmark_attribute")))][p["landmark"]] += 1
            toks = tokens(text)
            labs = tag_labels(toks, p)
            if labs is None:
                continue
            self.n_tagged += 1
            for lab, cat in (("T", p["target"]), ("L", p.get("landmark"))):
                if cat and lab in labs:  # the surface name as written here (plurals)
                    votes[tuple(t for t, x in zip(toks, labs, strict=True) if x == lab)][cat] += 1
            feats += [token_features(toks, i) for i in range(len(toks))]
            labels += labs
        self.names = {k: c.most_common(1)[0][0] for k, c in votes.items() if k}
        self.tagger.fit(self.tag_vec.fit_transform(feats), labels)
        self.rel_clf.fit(self.rel_vec.fit_transform(texts), rel_labels)
        return self

    def _category(self, span: list[str]) -> str | None:
        for i in range(len(span)):  # the whole span first, then ever shorter tails
            cat = self.names.get(tuple(span[i:]))
            if cat is not None:
                return cat
        return None

    def parse(self, text: str) -> LearnedParse:
        toks = tokens(text)
        tags = self.tagger.predict(self.tag_vec.transform([token_features(toks, i) for i in range(len(toks))]))
        spans: dict[str, list[str]] = {}
        for lab in ("T", "L"):
            idx = [i for i, t in enumerate(tags) if t == lab]
            if idx:  # the first contiguous run
                j = idx[0]
                while j + 1 < len(toks) and tags[j + 1] == lab:
                    j += 1
                spans[lab] = toks[idx[0] : j + 1]
        rel, neg, ordinal = parse_label(self.rel_clf.predict(self.rel_vec.transform([text]))[0])
        target = self._category(spans["T"]) if "T" in spans else None
        landmark = self._category(spans["L"]) if "L" in spans else None
        return LearnedParse(target, rel, neg, ordinal, landmark)


def load(root: Path, prefix: str, scenes: str | None = None) -> tuple[list[str], list[tuple]]:
    """The scene keys under `prefix` and their queries as (text, relation, parse, truth)."""
    ds = Dataset(root)
    keys = [k for k in resolve_scenes(ds.scene_keys, scenes, str(root)) if k.startswith(prefix)]
    if not keys:
        raise SystemExit(f"{root}: no scene keys starting with {prefix!r}")
    out = []
    for key in keys:
        sc, ann = ds.scene(key), ds.annotations(key)
        for q in sc.queries():
            truth = ann.truth.queries[q.query_id]
            if "phrasing" not in truth.parse:
                raise SystemExit(f"{key}: queries without a phrasing record (regenerate the split)")
            out.append((q.text, truth.relation, truth.parse, truth))
    return keys, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--train", required=True, type=Path, help="train dataset root (scene keys train/…)")
    ap.add_argument("--data", required=True, type=Path, help="test dataset root (scene keys sim/…)")
    ap.add_argument("--scenes", default=None, help="comma-separated test scene keys (default: every sim scene)")
    args = ap.parse_args(argv)
    try:
        import sklearn  # noqa: F401
    except ImportError:
        raise SystemExit("parser_learned: scikit-learn is missing (pip install scikit-learn)") from None

    train_keys, train = load(args.train, "train/")
    test_keys, test = load(args.data, "sim/", args.scenes)
    phr = Counter(p["phrasing"] for _, _, p, _ in train)
    t0 = time.perf_counter()
    model = LearnedParser().fit([(text, rel, p) for text, rel, p, _ in train])
    t_train = time.perf_counter() - t0

    tallies = {name: defaultdict(lambda: dict.fromkeys((*PARTS, "n"), 0)) for name in ("learned", "rules")}
    times = {"learned": 0.0, "rules": 0.0}
    for text, _, p, truth in test:
        for name, fn in (("learned", model.parse), ("rules", parse_query)):
            t0 = time.perf_counter()
            parsed = fn(text)
            times[name] += time.perf_counter() - t0
            ok = judge(parsed, truth)
            for g in (p["phrasing"], "all"):
                t = tallies[name][g]
                t["n"] += 1
                for part in PARTS:
                    t[part] += ok[part]

    print(
        f"train: {len(train_keys)} scenes ({', '.join(train_keys)}), {len(train)} queries "
        f"({dict(phr)}), {model.n_tagged} tagged, {len(model.names)} surface names; "
        f"{t_train:.2f} s to train"
    )
    print(f"test: {len(test_keys)} scenes ({', '.join(test_keys)}), {len(test)} queries\n")
    print("| parser | phrasing | queries | target | relation | landmark | all three | ms / query |")
    print("|:---|:---|---:|---:|---:|---:|---:|---:|")
    for name in ("learned", "rules"):
        ms = 1000 * times[name] / max(1, len(test))
        for g in ("seen", "unseen", "all"):
            t = tallies[name][g]
            if not t["n"]:
                continue
            cells = " | ".join(f"{100 * t[part] / t['n']:.1f}" for part in PARTS)
            label = f"**{g}**" if g == "all" else g
            print(f"| {name} | {label} | {t['n']} | {cells} | {ms:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
