"""Leaderboard tables like the paper's, built from results.json files and the published numbers.

A `Table` is format-free: columns (with group, unit and direction), rows of cells, and sections
("reported in the CoRef-GS paper" vs "reproduced with coquad") that are never mixed: the best
value of each column is marked within each section. `Table.frame()` is its DataFrame, which
`leaderboard.render` turns into each format. Percent cells are 100 x the fractions in
results.json; registration cells are degrees and ATE (metres for coquad, scene units in the paper).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from coquad.results import ResultsError, method_name, num_agents, read_results, results_path, sensor_condition

from .reported_data import LeaderboardError

if TYPE_CHECKING:
    import pandas as pd

REPRODUCED = "reproduced with coquad"
SETTING, MASK = "fused", "amodal"  # the official headline numbers (results.json `official`)
REG_METRICS = [("rot_deg", "Rot."), ("tdir_deg", "T-dir"), ("ate_rmse", "ATE")]
#: The rgb track adds the scale error and the fraction of frames registered (docs/METRICS.md §1.5.1).
RGB_REG_METRICS = [*REG_METRICS, ("scale_err", "Scale"), ("registered_fraction", "Reg.")]
SPLIT_NAMES = {"sim": "Simulation", "real": "Real-world", "scanned": "Scanned"}
BREAKDOWN = [
    ("kind", "local", "Local"),
    ("kind", "cooperative", "Cooperative"),
    ("relation_type", "view-dependent", "View-dep."),
    ("relation_type", "view-independent", "View-indep."),
    ("relation_type", "none", "Attribute-only"),
    ("phrasing", "seen", "Seen phr."),
    ("phrasing", "unseen", "Unseen phr."),
]


DOWN = "↓"


@dataclass
class Column:
    name: str
    group: str = ""
    lower_better: bool | None = False  # None: not ranked (no bold)

    @property
    def header(self) -> str:
        """The column's name, with ↓ where lower is better."""
        return self.name + (f" {DOWN}" if self.lower_better else "")


@dataclass
class Cell:
    value: float | None
    decimals: int = 1
    bold: bool = False

    def text(self) -> str:
        if self.value is None or (isinstance(self.value, float) and math.isnan(self.value)):
            return "–"
        return f"{self.value:.{self.decimals}f}"


@dataclass
class Row:
    labels: list[str]  # the label columns' texts (e.g. method, source)
    cells: list[Cell]


@dataclass
class Section:
    source: str  # "reported in the CoRef-GS paper, Table N" or REPRODUCED
    rows: list[Row] = field(default_factory=list)


@dataclass
class Table:
    key: str
    title: str
    caption: str
    label_names: list[str]
    columns: list[Column]
    sections: list[Section]
    # the labels that are the same for every row of a section, outermost first: LaTeX groups rows by them
    group_labels: tuple[str, ...] = ("Source",)

    def rows(self) -> list[tuple[int, Row]]:
        """Every row with the number of its section, in order."""
        return [(i, r) for i, sec in enumerate(self.sections) for r in sec.rows]

    def _frame(self, cell_value) -> pd.DataFrame:
        import pandas as pd

        rows = self.rows()
        index = pd.MultiIndex.from_tuples([tuple(r.labels) for _, r in rows], names=self.label_names)
        if any(c.group for c in self.columns):
            columns = pd.MultiIndex.from_tuples([(c.group, c.header) for c in self.columns])
        else:
            columns = pd.Index([c.header for c in self.columns])
        return pd.DataFrame([[cell_value(c) for c in r.cells] for _, r in rows], index=index, columns=columns)

    def frame(self) -> pd.DataFrame:
        """The table as one DataFrame: a row per table row, indexed by its labels (a MultiIndex named
        `label_names`, so the source is part of every row's key); a column per value column, a
        MultiIndex (group, header) where the table has groups; NaN where a value is missing."""
        return self._frame(lambda c: math.nan if c.value is None else float(c.value))

    def decimals(self) -> pd.DataFrame:
        """The digits each cell is printed with (the paper's own for published numbers), as `frame()`."""
        return self._frame(lambda c: c.decimals)

    def best(self) -> pd.DataFrame:
        """True where a cell is the best of its column within its section (see `mark_best`), as `frame()`."""
        return self._frame(lambda c: c.bold)

    def mark_best(self) -> Table:
        """Bold the best value of every ranked column, separately within each section."""
        for sec in self.sections:
            for j, col in enumerate(self.columns):
                if col.lower_better is None:
                    continue
                vals = [r.cells[j].value for r in sec.rows if r.cells[j].value is not None]
                if len(vals) < 2:
                    continue
                best = min(vals) if col.lower_better else max(vals)
                for r in sec.rows:
                    c = r.cells[j]
                    c.bold = c.value is not None and round(c.value, c.decimals) == round(best, c.decimals)
        return self

    def nonempty(self) -> bool:
        return any(sec.rows for sec in self.sections)


# ------------------------------------------------------------------ inputs


@dataclass
class Result:
    """One results.json: `name` is the row label (method.name, made unique)."""

    name: str
    path: str
    data: dict
    #: the other results.json files merged into this row (`merge`)
    merged_paths: list = field(default_factory=list)

    def split(self, split: str) -> dict:
        return self.data.get("splits", {}).get(split, {})

    def merge(self, other: Result) -> None:
        """Take in the splits and scenes of another results.json of the same method (other splits)."""
        self.data = dict(self.data)
        for k in ("splits", "scenes"):
            self.data[k] = {**self.data.get(k, {}), **other.data.get(k, {})}
        self.merged_paths.append(other.path)

    def scenes_of(self, split: str) -> list[str]:
        return [k for k in self.data.get("scenes", {}) if _split_of(k) == split]

    def splits(self) -> list[str]:
        return list(self.data.get("splits", {}))

    @property
    def condition(self) -> str:
        """The sensor condition it was scored on (results.json `sensor_condition`)."""
        return sensor_condition(self.data)

    @property
    def track(self) -> str:
        """The submission's track (`rgbd-posed` or `rgb`): rows of different tracks never share
        a table (docs/FORMAT.md §11.2)."""
        return str((self.data.get("method") or {}).get("track") or "rgbd-posed")

    def agent_counts(self) -> list[int]:
        """The numbers of agents of its scenes, ascending."""
        return sorted({num_agents(sc) for sc in self.data.get("scenes", {}).values() if isinstance(sc, dict)})

    def agents_view(self, n: int) -> Result | None:
        """This result restricted to its scenes of `n` agents: those scenes, and per split the
        means over them (`splits.<split>.by_agents.<n>`; a split without `by_agents` whose scenes
        all have n agents is its own mean). None when it has no such scene."""
        scenes = {k: sc for k, sc in self.data.get("scenes", {}).items() if num_agents(sc) == n}
        if not scenes:
            return None
        splits = {}
        for split, sp in self.data.get("splits", {}).items():
            keys = [k for k in self.data.get("scenes", {}) if _split_of(k) == split]
            by = (sp.get("by_agents") or {}) if isinstance(sp, dict) else {}
            if str(n) in by:
                splits[split] = by[str(n)]
            elif not by and keys and all(k in scenes for k in keys):
                splits[split] = sp
        view = Result(self.name, self.path, {**self.data, "scenes": scenes, "splits": splits}, self.merged_paths)
        return view

    def headline(self) -> float:
        vals = [_get(self.split(s), "referring", SETTING, MASK, "mIoU") for s in self.splits()]
        vals = [v for v in vals if v is not None]
        return sum(vals) / len(vals) if vals else -math.inf


def _split_of(scene_key: str) -> str:
    return scene_key.split("/", 1)[0] if "/" in scene_key else ""


def _scene_label(scene_key: str) -> str:
    return scene_key.split("/", 1)[1] if "/" in scene_key else scene_key


def _get(d, *keys):
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d if isinstance(d, (int, float)) and not isinstance(d, bool) else None


def _registration(scene: dict) -> dict:
    reg = scene.get("registration") if isinstance(scene, dict) else None
    return reg if isinstance(reg, dict) else {}


def _pct(v):
    return None if v is None else 100.0 * v


def load_results(paths: list[str]) -> list[Result]:
    """Read results.json files (a directory means DIR/results.json) with `coquad.results` (which
    checks every field a table reads), ranked by the headline (fused amodal mIoU averaged over the splits, best
    first; ties keep the given order). Each is named by its method; results of one method on
    different splits (sim and scanned, sim and real: each scored on its own dataset) under one
    sensor condition and track are one row; a name given twice otherwise gets, where the numbers
    of agents of their scenes differ, that number ("CoRef-GS (3 agents)"), then its folder's name,
    then a number."""
    out: list[Result] = []
    for p in paths:
        try:
            data = read_results(p)
        except ResultsError as e:
            raise LeaderboardError(str(e)) from None
        r = Result(method_name(data, p), str(results_path(p)), data)
        same = [
            o
            for o in out
            if (o.name, o.condition, o.track, o.agent_counts()) == (r.name, r.condition, r.track, r.agent_counts())
        ]
        if len(same) == 1 and not set(same[0].splits()) & set(r.splits()):
            same[0].merge(r)
            continue
        out.append(r)
    # a method on scenes of another number of agents (docs/METRICS.md §4) is a row of its own,
    # named by that number: tables per agent count, and the robustness table pairs by name
    counts_of: dict[tuple, set] = {}
    for r in out:
        counts_of.setdefault((r.name, r.condition, r.track), set()).add(tuple(r.agent_counts()))
    for r in out:
        n = tuple(r.agent_counts())
        if len(counts_of[(r.name, r.condition, r.track)]) > 1 and n != (2,):
            r.name = f"{r.name} ({'/'.join(map(str, n))} agents)"
    # names need to be unique within a sensor condition only: conditions never share a table,
    # and the robustness table pairs a method's rows across conditions by its name
    seen: dict[tuple, int] = {}
    for r in out:
        seen[(r.name, r.condition, r.track)] = seen.get((r.name, r.condition, r.track), 0) + 1
    for r in out:  # same method name twice: tell them apart by their folder
        if seen[(r.name, r.condition, r.track)] > 1:
            r.name = f"{r.name} [{Path(r.path).parent.name}]"
    counts: dict[tuple, int] = {}
    for r in out:
        counts[(r.name, r.condition, r.track)] = counts.get((r.name, r.condition, r.track), 0) + 1
    numbered: dict[tuple, int] = {}
    for r in out:  # the same folder name too: a table row needs a unique label
        k = (r.name, r.condition, r.track)
        if counts[k] > 1:
            numbered[k] = numbered.get(k, 0) + 1
            r.name = f"{r.name} ({numbered[k]})"
    return sorted(out, key=lambda r: -r.headline())


def _reported_index(rows):
    idx = {}
    order: dict[str, list[str]] = {}
    for r in rows:
        idx[(r["table"], r["split"], r["method"], r["scene"], r["metric"])] = r
        lst = order.setdefault(r["table"], [])
        if r["method"] not in lst:
            lst.append(r["method"])
    return idx, order


def _rcell(idx, key):
    r = idx.get(key)
    return Cell(None) if r is None else Cell(r["value"], r["decimals"])


# ------------------------------------------------------------------ builders


def registration_table(results: list[Result], reported: list[dict] | None, metrics=REG_METRICS) -> Table:
    splits = []
    if reported:
        splits += [r["split"] for r in reported if r["table"] == "1"]
    for res in results:
        splits += res.splits()
    splits = list(dict.fromkeys(splits))
    cols = [Column(f"{lab}", SPLIT_NAMES.get(s, s), k != "registered_fraction") for s in splits for k, lab in metrics]
    sections = []
    if reported:
        idx, order = _reported_index(reported)
        sec = Section("reported in the CoRef-GS paper, Table 1")
        for m in order.get("1", []):
            sec.rows.append(
                Row([m, sec.source], [_rcell(idx, ("1", s, m, "mean", k)) for s in splits for k, _ in metrics])
            )
        sections.append(sec)
    if results:
        sec = Section(REPRODUCED)
        for res in results:
            sec.rows.append(
                Row(
                    [res.name, REPRODUCED],
                    [Cell(_get(res.split(s), "registration", k, "mean"), 3) for s in splits for k, _ in metrics],
                )
            )
        sections.append(sec)
    return Table(
        "registration",
        "Gaussian map registration",
        "Rot. and T-dir in degrees, ATE RMSE (paper: scene units; coquad: metres); "
        + (
            "Scale = |log(s_e/s_g)|, Reg. = fraction of frames registered (higher is better); "
            if metrics is not REG_METRICS
            else ""
        )
        + "mean over the split's scenes; lower is better. Best per column in bold, "
        "within published and within reproduced rows separately.",
        ["Method", "Source"],
        cols,
        sections,
    ).mark_best()


def referring_tables(results: list[Result], reported: list[dict] | None) -> list[Table]:
    """Per split: mIoU and mAcc per scene with the Mean column (Table 2 layout). Published and
    reproduced rows share one table only when their scene columns are the same."""
    tables = []
    splits = []
    if reported:
        splits += [r["split"] for r in reported if r["table"] == "2"]
    for res in results:
        splits += res.splits()
    for split in dict.fromkeys(splits):
        pub = None
        if reported:
            idx, order = _reported_index(reported)
            scenes = list(
                dict.fromkeys(
                    r["scene"] for r in reported if r["table"] == "2" and r["split"] == split and r["scene"] != "mean"
                )
            )
            if scenes:
                sec = Section("reported in the CoRef-GS paper, Table 2")
                for metric in ("mIoU", "mAcc"):
                    for m in order.get("2", []):
                        if ("2", split, m, "mean", metric) in idx:
                            sec.rows.append(
                                Row(
                                    [m, metric, sec.source],
                                    [_rcell(idx, ("2", split, m, s, metric)) for s in scenes + ["mean"]],
                                )
                            )
                pub = (scenes, sec)
        rep = None
        scenes_r = list(dict.fromkeys(s for res in results for s in res.scenes_of(split)))
        if scenes_r:
            sec = Section(REPRODUCED)
            for metric in ("mIoU", "mAcc"):
                for res in results:
                    if not res.scenes_of(split):
                        continue
                    sc = res.data["scenes"]
                    cells = [Cell(_pct(_get(sc.get(s, {}), "referring", SETTING, MASK, metric))) for s in scenes_r]
                    cells.append(Cell(_pct(_get(res.split(split), "referring", SETTING, MASK, metric))))
                    sec.rows.append(Row([res.name, metric, REPRODUCED], cells))
            rep = ([_scene_label(s) for s in scenes_r], sec)
        name = SPLIT_NAMES.get(split, split)
        cap = (
            f"Referring segmentation per scene, {name.lower()} split: mIoU and mAcc (IoU > 0.25) in %, "
            f"higher is better; Mean = unweighted mean over scenes. coquad rows: {SETTING} setting, "
            f"{MASK} masks. Best per column in bold within each block."
        )
        # bold within each metric block: split sections by metric
        parts = [p for p in (pub, rep) if p]
        if len(parts) == 2 and parts[0][0] == parts[1][0]:
            groups = [(parts[0][0], [parts[0][1], parts[1][1]])]
        else:
            groups = [(sc_, [sec_]) for sc_, sec_ in parts]
        for scenes, secs in groups:
            cols = [Column(s, "", False) for s in scenes] + [Column("Mean", "", False)]
            split_secs = []
            for sec in secs:
                for metric in ("mIoU", "mAcc"):
                    rows = [r for r in sec.rows if r.labels[1] == metric]
                    if rows:
                        split_secs.append(Section(sec.source, rows))
            published = secs[0].source != REPRODUCED
            suffix = "" if len(groups) == 1 else (" (published)" if published else " (reproduced)")
            key = "" if len(groups) == 1 else ("_reported" if published else "_reproduced")
            tables.append(
                Table(
                    f"referring_{split}{key}",
                    f"Referring segmentation, {name}{suffix}",
                    cap,
                    ["Method", "Metric", "Source"],
                    cols,
                    split_secs,
                    ("Source", "Metric"),
                ).mark_best()
            )
    return tables


def cooperation_table(
    results: list[Result], reported: list[dict] | None, agents: tuple[str, ...] = ("A", "B")
) -> Table:
    """Each agent's local map (A, B, …) and the fused (cooperative) map, with the gain
    fused - max(local maps) in points (Table 3b layout). The gain is the last two columns."""
    cols = []
    for g in [f"Local {a}" for a in agents] + ["Fused"]:
        cols += [Column("mIoU", g, False), Column("mAcc", g, False)]
    cols += [Column("mIoU", "Gain", False), Column("mAcc", "Gain", False)]
    sections = []
    local_names = ", ".join(f"Local {a}" for a in agents)

    def row(labels, *maps, dec):
        *local, f = maps
        gains = []
        for k in range(2):
            vals = [m[k] for m in local]
            gains.append(None if None in (*vals, f[k]) else f[k] - max(vals))
        return Row(labels, [Cell(v, dec) for m in maps for v in m] + [Cell(v, dec) for v in gains])

    if reported and tuple(agents) == ("A", "B"):  # the paper's two robots
        idx, _ = _reported_index(reported)
        g = lambda m, k: (idx.get(("3b", "", m, "mean", k)) or {}).get("value")
        if g("Cooperative aligned map", "mIoU") is not None:
            src = "reported in the CoRef-GS paper, Table 3"
            sections.append(
                Section(
                    src,
                    [
                        row(
                            ["CoRef-GS", "–", src],
                            [g("Agent A local map", "mIoU"), g("Agent A local map", "mAcc")],
                            [g("Agent B local map", "mIoU"), g("Agent B local map", "mAcc")],
                            [g("Cooperative aligned map", "mIoU"), g("Cooperative aligned map", "mAcc")],
                            dec=2,
                        )
                    ],
                )
            )
    if results:
        sec = Section(REPRODUCED)
        for res in results:
            for split in res.splits():
                ref = lambda st, k: _pct(_get(res.split(split), "referring", st, MASK, k))
                sec.rows.append(
                    row(
                        [res.name, split, REPRODUCED],
                        *[[ref(a, "mIoU"), ref(a, "mAcc")] for a in agents],
                        [ref(SETTING, "mIoU"), ref(SETTING, "mAcc")],
                        dec=1,
                    )
                )
        sections.append(sec)
    return Table(
        "cooperation",
        "Local maps vs cooperative (fused) map",
        f"mIoU / mAcc in %, higher is better; Gain = Fused - max({local_names}), in points. "
        f"coquad rows: {MASK} masks, split mean over scenes.",
        ["Method", "Split", "Source"],
        cols,
        sections,
    ).mark_best()


AGENT_REG_METRICS = [("rot_deg", "Rot."), ("tdir_deg", "T-dir"), ("scale_err", "Scale")]


def per_agent_registration_table(results: list[Result]) -> Table:
    """Scenes of more than two agents: each agent X ≠ A's registration errors (of `T_<X>_to_A`),
    mean over the split's scenes (`splits.<split>.by_agents.<N>.registration.per_agent`, given
    here as views of N agents, `Result.agents_view`). A row per method and agent; one section
    per agent, so the best of a column is marked among the methods for that agent."""
    splits = list(dict.fromkeys(s for res in results for s in res.splits()))
    agents = sorted(
        {
            a
            for res in results
            for s in res.splits()
            for a in (res.split(s).get("registration") or {}).get("per_agent", {})
        }
    )
    cols = [Column(lab, SPLIT_NAMES.get(s, s), True) for s in splits for _, lab in AGENT_REG_METRICS]
    sections = []
    for a in agents:
        sec = Section(REPRODUCED)
        for res in results:
            cells = [
                Cell(_get(res.split(s), "registration", "per_agent", a, k, "mean"), 3)
                for s in splits
                for k, _ in AGENT_REG_METRICS
            ]
            if any(c.value is not None for c in cells):
                sec.rows.append(Row([res.name, a, REPRODUCED], cells))
        if sec.rows:
            sections.append(sec)
    return Table(
        "registration_per_agent",
        "Registration per agent",
        "Errors of each agent's T_<X>_to_A: Rot. and T-dir in degrees, Scale = |log(s_e/s_g)|; mean over "
        "the split's scenes; lower is better. A scene's value in the registration table is the mean "
        "over its agents X ≠ A. Best per column in bold, per agent.",
        ["Method", "Agent", "Source"],
        cols,
        sections,
        ("Source", "Agent"),
    ).mark_best()


def breakdown_table(results: list[Result]) -> Table:
    """coquad's breakdowns: local vs cooperative queries; view-dependent vs view-independent
    relations vs attribute-only (no relation); seen vs unseen phrasing. Split means, fused setting, amodal masks."""
    cols = [Column(lab, metric, False) for metric in ("mIoU", "mAcc") for _, _, lab in BREAKDOWN]
    sec = Section(REPRODUCED)
    for res in results:
        for split in res.splits():
            bd = (res.split(split).get("referring", {}).get(SETTING, {}).get(MASK, {}) or {}).get("breakdown", {})
            sec.rows.append(
                Row(
                    [res.name, split, REPRODUCED],
                    [
                        Cell(_pct(_get(bd, grp, val, metric)))
                        for metric in ("mIoU", "mAcc")
                        for grp, val, _ in BREAKDOWN
                    ],
                )
            )
    return Table(
        "breakdown",
        "Breakdown by query kind, relation type and phrasing",
        "mIoU / mAcc in %, higher is better; mean over the scenes that have such queries "
        f"({SETTING} setting, {MASK} masks). Attribute-only = no spatial relation. Seen / unseen "
        "phr. = queries in a phrasing family the train split is / is not written with. "
        "'–': no such query in the split.",
        ["Method", "Split", "Source"],
        cols,
        [sec] if results else [],
    ).mark_best()


def ablation_tables(reported: list[dict]) -> list[Table]:
    """The published ablations (Tables 4a and 4b), for completeness."""
    idx, order = _reported_index(reported)
    out = []
    src = "reported in the CoRef-GS paper, Table 4"
    rows = [
        Row([m, src], [_rcell(idx, ("4a", "sim", m, "mean", k)) for k, _ in REG_METRICS]) for m in order.get("4a", [])
    ]
    if rows:
        out.append(
            Table(
                "ablation_po",
                "Ablation: photometric optimisation (simulation)",
                "Rot./T-dir in degrees, ATE in scene units; lower is better.",
                ["Setting", "Source"],
                [Column(lab, "", True) for _, lab in REG_METRICS],
                [Section(src, rows)],
            ).mark_best()
        )
    rows = [
        Row([m, src], [_rcell(idx, ("4b", "", m, "mean", k)) for k in ("mIoU", "mAcc")]) for m in order.get("4b", [])
    ]
    if rows:
        out.append(
            Table(
                "ablation_fusion",
                "Ablation: instance fusion",
                "mIoU / mAcc in %, higher is better.",
                ["Setting", "Source"],
                [Column("mIoU"), Column("mAcc")],
                [Section(src, rows)],
            ).mark_best()
        )
    return out


def agent_counts(results: list[Result]) -> list[int]:
    """The numbers of agents of the results' scenes, ascending."""
    return sorted({n for r in results for n in r.agent_counts()})


def _tables_of(results: list[Result], reported: list[dict] | None, track: str, agents: tuple[str, ...]) -> list[Table]:
    tables = [
        registration_table(results, reported, RGB_REG_METRICS if track == "rgb" else REG_METRICS),
        *referring_tables(results, reported),
        cooperation_table(results, reported, agents),
    ]
    if len(agents) > 2 and results:
        tables.append(per_agent_registration_table(results))
    if results:
        tables.append(breakdown_table(results))
    return tables


def _condition_tables(results: list[Result], reported: list[dict] | None, track: str = "rgbd-posed") -> list[Table]:
    """The tables of one track and sensor condition. Results whose scenes all have two agents:
    one set. Scenes of other numbers of agents (docs/METRICS.md "More than two agents"): a set per
    number of agents N, keys `…-<N>-agents`, titles `… (N agents)`, from the means over those
    scenes (`by_agents`), with a per-agent registration table where N > 2; where the counts are
    mixed, first the set over all scenes (titles `… (all scenes)`). The published numbers are
    of two robots: they go with the two-agent set (alone, as with no results, when there is none)."""
    counts = agent_counts(results)
    if set(counts) <= {2}:
        tables = _tables_of(results, reported, track, ("A", "B"))
    else:
        tables = []
        if len(counts) > 1:
            part = _tables_of(results, None, track, ("A", "B"))
            for t in part:
                t.key += "-all-scenes"
                t.title += " (all scenes)"
            tables += part
        if reported and 2 not in counts:
            tables += _tables_of([], reported, track, ("A", "B"))
        for n in counts:
            views = [v for r in results if (v := r.agents_view(n)) is not None]
            letters = {
                a for v in views for sc in v.data["scenes"].values() for a in _registration(sc).get("per_agent", {})
            }
            part = _tables_of(views, reported if n == 2 else None, track, tuple(sorted(letters | {"A"})))
            for t in part:
                t.key += f"-{n}-agents"
                t.title += f" ({n} agent{'s' if n != 1 else ''})"
            tables += part
    if reported:
        tables += ablation_tables(reported)
    return tables


def _slug(condition: str) -> str:
    return "".join(ch if ch.isalnum() else "-" for ch in condition.lower())


def conditions_of(results: list[Result]) -> dict[str, list[Result]]:
    """The results grouped by sensor condition, `ideal` first, then in the order given."""
    groups: dict[str, list[Result]] = {}
    for r in sorted(results, key=lambda r: r.condition != "ideal"):
        groups.setdefault(r.condition, []).append(r)
    return groups


def robustness_table(groups: dict[str, list[Result]]) -> Table:
    """Each method under the reference condition (ideal when present) and each other sensor
    condition, side by side: registration means (Rot., T-dir, ATE) with the ratio condition /
    reference, and fused amodal mIoU / mAcc with the change in points. A method is matched across
    conditions by its row name; a split is a row of its own."""
    conds = list(groups)
    ref, others = conds[0], conds[1:]
    metrics = [(k, lab, "reg") for k, lab in REG_METRICS] + [("mIoU", "mIoU", "ref"), ("mAcc", "mAcc", "ref")]
    cols = []
    for _, lab, kind in metrics:
        cols.append(Column(ref, lab, kind == "reg"))
        for c in others:
            cols += [Column(c, lab, kind == "reg"), Column("×" if kind == "reg" else "Δ", lab, None)]
    by_name = {c: {r.name: r for r in groups[c]} for c in conds}
    names = list(dict.fromkeys(r.name for c in conds for r in groups[c]))
    splits = list(dict.fromkeys(s for c in conds for r in groups[c] for s in r.splits()))

    def value(res: Result | None, split: str, key: str, kind: str):
        if res is None:
            return None
        if kind == "reg":
            return _get(res.split(split), "registration", key, "mean")
        return _pct(_get(res.split(split), "referring", SETTING, MASK, key))

    sec = Section(REPRODUCED)
    for split in splits:
        for name in names:
            if sum(name in by_name[c] and split in by_name[c][name].splits() for c in conds) < 2:
                continue  # a method (on this split) under one condition has nothing to compare
            cells = []
            for key, _, kind in metrics:
                d = 3 if kind == "reg" else 1
                base = value(by_name[ref].get(name), split, key, kind)
                cells.append(Cell(base, d))
                for c in others:
                    v = value(by_name[c].get(name), split, key, kind)
                    cells.append(Cell(v, d))
                    if base is None or v is None:
                        cells.append(Cell(None))
                    elif kind == "reg":
                        cells.append(Cell(v / base if base > 0 else None, 2))
                    else:
                        cells.append(Cell(v - base, 1))
            sec.rows.append(Row([name, SPLIT_NAMES.get(split, split)], cells))
    return Table(
        "robustness",
        "Robustness to the sensor: " + " vs ".join(conds),
        f"Each method scored on the same scenes under the sensor conditions {', '.join(conds)} "
        f'(docs/GENERATION.md, "Sensor models"). Rot. and T-dir in degrees, ATE in metres: split '
        f"means, lower is better, × = {'/'.join(others)} ÷ {ref}; mIoU and mAcc in %, {SETTING} "
        f"setting, {MASK} masks, Δ = change in points. Best per column in bold.",
        ["Method", "Split"],
        cols,
        [sec],
        (),
    ).mark_best()


def build_tables(results: list[Result], reported: list[dict] | None) -> list[Table]:
    """All tables for the given inputs, in the paper's order; empty tables are left out.

    Results of different tracks never share a table: the rgbd-posed results' tables come first,
    then the rgb track's, whose keys and titles say so (the published numbers go with rgbd-posed,
    the paper's registration setting being compared on given maps). Within a track, results of
    different sensor conditions never share a table either (`_track_tables`)."""
    tracks: dict[str, list[Result]] = {}
    for r in sorted(results, key=lambda r: r.track != "rgbd-posed"):
        tracks.setdefault(r.track, []).append(r)
    if not tracks:
        return _track_tables([], reported)
    out = []
    for track, rs in tracks.items():
        part = _track_tables(rs, reported if track == "rgbd-posed" else None, track)
        if track != "rgbd-posed":
            for t in part:
                t.key += f"-{_slug(track)}-track"
                t.title += f" ({track} track)"
        out += part
    return out


def _track_tables(results: list[Result], reported: list[dict] | None, track: str = "rgbd-posed") -> list[Table]:
    """The tables of one track: each sensor condition its own set (keys and titles name the
    condition; the published numbers go with `ideal`), then the robustness table that sets
    them side by side."""
    groups = conditions_of(results)
    if len(groups) <= 1:
        cond = next(iter(groups), "ideal")
        tables = _condition_tables(results, reported, track)
        if cond != "ideal":
            for t in tables:
                t.title += f" (sensor {cond})"
    else:
        tables = []
        for cond, rs in groups.items():
            part = _condition_tables(rs, reported if cond == "ideal" else None, track)
            for t in part:
                t.key += f"-{_slug(cond)}"
                t.title += f" (sensor {cond})"
            tables += part
        tables.append(robustness_table(groups))
    return [t for t in tables if t.nonempty()]


# ------------------------------------------------------------------ map compatibility (Table 3a)

#: The figures file of bench/map_compatibility.py (`coquad leaderboard --map-compatibility FILE`).
MAP_COMPAT_FORMAT = "coquad-map-compatibility/1"
#: Its settings (the keys of each method's `mean`), with their column names.
MAP_COMPAT_SETTINGS = [
    ("own", "B"),
    ("other_decoder", "B→A, A's decoder"),
    ("coordinates_only", "B→A, B's decoder"),
]
#: The paper's Table 3a rows (reported `method` names): row label → {setting or relative change: name}.
MAP_COMPAT_REPORTED = {
    "ReferSplat": {
        "own": "ReferSplat B",
        "other_decoder": "ReferSplat B->A with A's net",
        "coordinates_only": "ReferSplat B->A with B's net (coordinates only)",
        "relative:other_decoder": "ReferSplat change full",
        "relative:coordinates_only": "ReferSplat change coordinates only",
    },
    "CoRef-GS": {
        "own": "CoRef-GS B",
        "other_decoder": "CoRef-GS B->A with A's net",
        "coordinates_only": "CoRef-GS B->A coordinates only",
    },
}


def load_map_compatibility(path: str | Path) -> dict:
    """The figures of bench/map_compatibility.py (format coquad-map-compatibility/1), checked:
    `methods.<name>` with a `label` and `mean.<setting>.mIoU|mAcc`, fractions 0–1 (or null).
    Raises LeaderboardError naming the file and the field."""
    from coquad.io import IOFormatError, read_json

    p = Path(path)
    if not p.is_file():
        raise LeaderboardError(f"map-compatibility figures not found: {path} (run bench/map_compatibility.py)")
    try:
        data = read_json(p)
    except IOFormatError as e:
        raise LeaderboardError(str(e)) from None
    if not isinstance(data, dict) or data.get("format") != MAP_COMPAT_FORMAT:
        raise LeaderboardError(f"{p}: not map-compatibility figures (format must be {MAP_COMPAT_FORMAT!r})")
    methods = data.get("methods")
    if not isinstance(methods, dict) or not methods:
        raise LeaderboardError(f"{p}: methods: expected an object keyed by method, got {type(methods).__name__}")
    for name, m in methods.items():
        where = f"{p}: methods.{name}"
        if not isinstance(m, dict) or not isinstance(m.get("label"), str) or not isinstance(m.get("mean"), dict):
            raise LeaderboardError(f"{where}: expected an object with a text `label` and a `mean` object")
        for s, _ in MAP_COMPAT_SETTINGS:
            for k in ("mIoU", "mAcc"):
                v = _get(m["mean"], s, k)
                ok = v is None or (
                    isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and 0 <= v <= 1
                )
                if not ok:
                    raise LeaderboardError(f"{where}.mean.{s}.{k}: expected a fraction 0-1 or null, got {v!r}")
    return data


def _relative(v: float | None, base: float | None) -> float | None:
    return None if v is None or base is None or base == 0 else 100.0 * (v - base) / base


def map_compatibility_table(data: dict | None, reported: list[dict] | None) -> Table:
    """Table 3a: B's queries on B's map in its own frame with its own decoder (B), moved into A's
    frame by the estimated S_B_to_A and read with A's decoder, and moved with B's own decoder
    (coordinates only); mIoU with the relative change against B, and mAcc. Rows of the bench's
    figures (`load_map_compatibility`) and, with `reported`, the paper's."""
    cols = [Column(lab, "mIoU") for _, lab in MAP_COMPAT_SETTINGS]
    cols += [Column(lab, "Relative change (%)", None) for _, lab in MAP_COMPAT_SETTINGS[1:]]
    cols += [Column(lab, "mAcc") for _, lab in MAP_COMPAT_SETTINGS]
    sections = []
    if reported:
        idx, _ = _reported_index(reported)
        src = "reported in the CoRef-GS paper, Table 3a"
        rows = []
        for label, names in MAP_COMPAT_REPORTED.items():

            def cell(key: str, metric: str) -> Cell:
                return _rcell(idx, ("3a", "", names[key], "mean", metric)) if key in names else Cell(None)

            cells = [cell(s, "mIoU") for s, _ in MAP_COMPAT_SETTINGS]
            cells += [cell(f"relative:{s}", "relative_percent") for s, _ in MAP_COMPAT_SETTINGS[1:]]
            cells += [Cell(None) for _ in MAP_COMPAT_SETTINGS]  # the paper gives mIoU only
            if any(c.value is not None for c in cells):
                rows.append(Row([label, src], cells))
        if rows:
            sections.append(Section(src, rows))
    if data is not None:
        rows = []
        for m in data["methods"].values():
            miou = [_pct(_get(m["mean"], s, "mIoU")) for s, _ in MAP_COMPAT_SETTINGS]
            cells = [Cell(v, 1) for v in miou]
            cells += [Cell(_relative(v, miou[0]), 1) for v in miou[1:]]
            cells += [Cell(_pct(_get(m["mean"], s, "mAcc")), 1) for s, _ in MAP_COMPAT_SETTINGS]
            rows.append(Row([m["label"], REPRODUCED], cells))
        sections.append(Section(REPRODUCED, rows))
    scenes = ", ".join(data.get("scenes", [])) if data is not None else ""
    return Table(
        "map_compatibility",
        "Map compatibility: B's map queried through another map's decoder",
        "mIoU / mAcc in %, higher is better, on agent B's queries (amodal masks). B: B's map in its "
        "own frame and semantic space; B→A, A's decoder: moved into A's frame by the estimated "
        "S_B_to_A and read through A's decoder; B→A, B's decoder: moved, read through its own "
        "(coordinates only). Relative change = (setting − B) / B. A per-map space (ReferSplat-style) "
        "has a decoder per map; CoRef-GS's shared space has none (docs/METHOD.md §4.12)."
        + (f" Scenes: {scenes}." if scenes else ""),
        ["Method", "Source"],
        cols,
        sections,
    ).mark_best()
