"""How well CoRef-GS's parser reads the benchmark's own queries: target, relation, landmark and
all three right, for seen and unseen phrasing apart, per family and per relation kind.

    python bench/parser_accuracy.py --data data [--scenes sim/S1,...] [--failures 20]

Run `coquad generate --split sim --out data` first. The truth is each query's structured parse in
annotations/…/gt.json (docs/FORMAT.md): the target's and the landmark's categories, the
relation's name, negation and ordinal. A parse is right on

- the target when the parser's category (`target_category`) is the truth's;
- the relation when the name, the negation and (for the n-th from a side) the ordinal agree, or
  both say there is none (attribute-only queries);
- the landmark when the categories agree or both say there is none.

This reads annotations: it is a bench of the parser, not a method.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coquad.clikit import resolve_scenes  # noqa: E402
from coquad.dataset import Dataset  # noqa: E402
from methods.corefgs.parse import parse_query  # noqa: E402

PARTS = ("target", "relation", "landmark", "all")


def judge(parsed, truth) -> dict[str, bool]:
    """Which parts of one parse are right against one query's truth (`QueryTruth`)."""
    p = truth.parse
    rel_ok = parsed.relation == truth.relation and bool(parsed.negated) == bool(p.get("negated"))
    if truth.relation in ("nth_from_left", "nth_from_right"):
        rel_ok = rel_ok and parsed.ordinal == p.get("ordinal")
    out = {
        "target": parsed.target_category == p["target"],
        "relation": rel_ok,
        "landmark": parsed.landmark_category == p.get("landmark"),
    }
    out["all"] = all(out.values())
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--data", required=True, type=Path, help="dataset root (with annotations)")
    ap.add_argument("--scenes", default=None, help="comma-separated scene keys (default: every scene)")
    ap.add_argument("--failures", type=int, default=15, help="print this many failed parses (default 15)")
    args = ap.parse_args(argv)
    ds = Dataset(args.data)
    keys = resolve_scenes(ds.scene_keys, args.scenes, str(args.data))
    tally: dict[tuple, dict[str, int]] = defaultdict(lambda: dict.fromkeys((*PARTS, "n"), 0))
    failures = []
    t0, n_total = time.perf_counter(), 0
    for key in keys:
        sc, ann = ds.scene(key), ds.annotations(key)
        for q in sc.queries():
            truth = ann.truth.queries[q.query_id]
            p = truth.parse
            if "phrasing" not in p:
                raise SystemExit(f"{key}: queries without a phrasing record (regenerate the split)")
            parsed = parse_query(q.text)
            n_total += 1
            ok = judge(parsed, truth)
            kind = "negated" if p.get("negated") else p["relation_kind"]
            for group in (("phrasing", p["phrasing"]), ("family", p["family"]), ("kind", kind), ("all", "all")):
                t = tally[group]
                t["n"] += 1
                for part in PARTS:
                    t[part] += ok[part]
            if not ok["all"]:
                failures.append((key, q.text, parsed, truth, ok))
    dt = (time.perf_counter() - t0) / max(1, n_total)

    def row(label, t):
        n = t["n"]
        cells = " | ".join(f"{100 * t[p] / n:.1f}" for p in PARTS)
        return f"| {label} | {n} | {cells} |"

    print(f"parser accuracy, % of queries ({len(keys)} scenes, {n_total} queries, {1000 * dt:.2f} ms per parse)\n")
    print("| group | queries | target | relation | landmark | all three |")
    print("|:---|---:|---:|---:|---:|---:|")
    for group in ("all", "phrasing", "kind", "family"):
        for (g, v), t in sorted(tally.items(), key=lambda kv: kv[0][1]):
            if g == group:
                print(row(v if group != "all" else "**all**", t))
    for key, text, parsed, truth, ok in failures[: args.failures]:
        wrong = ", ".join(k for k in PARTS[:3] if not ok[k])
        neg = " not" if parsed.negated else ""
        got = f"({parsed.target_category}, {parsed.relation}{neg}, {parsed.landmark_category})"
        want = f"({truth.parse['target']}, {truth.relation}, {truth.parse.get('landmark')})"
        print(f"- {key} [{truth.parse['family']}] {text!r}: {wrong} — got {got}, truth {want}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
