"""The stage commands' outputs (leaderboard, export, adapt, run corefgs / baseline, train corefgs,
demo): never over an input, refused before any work when unusable, a folder replaced only when it
is an earlier output of the same kind, written atomically, and bad results.json input is one line.

In-process (`coquad.cli.main`, one stderr line through capsys) wherever a subprocess adds nothing.
"""

import json
import os
import shutil
import sys
from pathlib import Path

import pytest
from conftest import tree_digest

from coquad.cli import main

ROOT = os.geteuid() == 0  # root writes into read-only folders: that case cannot be made


@pytest.fixture(scope="module")
def inputs(toy_root, tmp_path_factory):
    """A submission and its results.json for the toy dataset, built once."""
    from coquad.evaluate import evaluate
    from coquad.sanity import reference_submission

    base = tmp_path_factory.mktemp("inputs")
    reference_submission(toy_root, base / "sub", "perturbed")
    evaluate(toy_root, base / "sub", base / "R")
    return base


@pytest.fixture
def ws(toy_root, inputs, tmp_path):
    """A private workspace: data/ (the toy dataset), sub/ (a submission), R/results.json,
    native/ (a method's output folder), afile (a plain file)."""
    shutil.copytree(toy_root, tmp_path / "data")
    shutil.copytree(inputs / "sub", tmp_path / "sub")
    shutil.copytree(inputs / "R", tmp_path / "R")
    (tmp_path / "native").mkdir()
    (tmp_path / "native" / "estimated_c2w.ckpt").write_bytes(b"not read")
    (tmp_path / "afile").write_text("mine")
    return tmp_path


def refused(capsys, args, *trees, names=()):
    """`coquad ARGS` in-process: exit 2, one stderr line containing each of `names`, no traceback
    (a bug would raise out of main), and no file written or changed under `trees`."""
    before = tree_digest(*trees)
    rc = main([str(a) for a in args])
    cap = capsys.readouterr()
    err = cap.err.strip()
    assert rc == 2, f"exit {rc}: {cap.err[-2000:]}"
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for n in names:
        assert str(n) in err, f"{n!r} not in {err!r}"
    assert tree_digest(*trees) == before, "files were written or changed"
    return err


# --------------------------------------------------------------------------- 1. never over an input

# (arguments with {ws} for the workspace, the path the line must name, what it must say)
OVER_INPUT = {
    "leaderboard --out is its input": (
        "leaderboard {ws}/R/results.json --format md --out {ws}/R/results.json",
        "R/results.json",
        "input",
    ),
    "leaderboard --out is its input by another name": (
        "leaderboard {ws}/R --format md --out {ws}/R/../R/results.json",
        "results.json",
        "input",
    ),
    "leaderboard --out is a hard link to its input": (
        "leaderboard {ws}/R --format csv --out {ws}/link.json",
        "link.json",
        "input",
    ),
    "leaderboard --plots is the results folder": ("leaderboard {ws}/R --format md --plots {ws}/R", "--plots", "input"),
    "leaderboard --plots inside the results folder": (
        "leaderboard {ws}/R --format md --plots {ws}/R/plots",
        "--plots",
        "input",
    ),
    "leaderboard --plots around the results": ("leaderboard {ws}/R --format md --plots {ws}", "--plots", "input"),
    "export into the dataset": (
        "export {ws}/data --scene T0 --agent A --format colmap --out {ws}/data/sim/new",
        "--out",
        "input",
    ),
    "export around the dataset": ("export {ws}/data --scene T0 --agent A --format colmap --out {ws}", "--out", "input"),
    "export onto its --transform": (
        "export {ws}/data --scene T0 --agent A --format colmap --query-views --transform {ws}/sub --out {ws}/sub",
        "--out",
        "input",
    ),
    "run baseline into the dataset": ("run baseline identity {ws}/data --out {ws}/data/sub", "--out", "input"),
    "run baseline onto its --init": ("run baseline icp {ws}/data --init {ws}/sub --out {ws}/sub", "--out", "input"),
    "adapt onto the native output": (
        "adapt reggs {ws}/native --data {ws}/data --scene T0 --out {ws}/native",
        "--out",
        "input",
    ),
    "adapt into the dataset": (
        "adapt reggs {ws}/native --data {ws}/data --scene T0 --out {ws}/data/x",
        "--out",
        "input",
    ),
    "run corefgs onto the dataset": ("run corefgs {ws}/data --out {ws}/data", "--out", "input"),
    "train corefgs into the dataset": ("train corefgs --data {ws}/data --out {ws}/data/weights", "--out", "input"),
}


@pytest.mark.parametrize("case", list(OVER_INPUT))
def test_no_command_writes_over_or_around_its_inputs(ws, capsys, case):
    args, name, what = OVER_INPUT[case]
    os.link(ws / "R" / "results.json", ws / "link.json")
    refused(capsys, args.format(ws=ws).split(), ws, names=[name, what])


def test_leaderboard_never_overwrites_the_published_numbers(ws, capsys):
    from leaderboard.reported_data import REPORTED_CSV

    os.link(REPORTED_CSV, ws / "paper.csv")  # the shipped file under another name: same inode
    refused(
        capsys,
        ["leaderboard", "--reported", "--format", "csv", "--out", ws / "paper.csv"],
        ws,
        REPORTED_CSV,
        names=["paper.csv", "input"],
    )


# --------------------------------------------------------------------------- 2. unusable output paths

# the commands whose output is a folder, with {out} for it
FOLDER_OUTPUTS = {
    "export": "export {ws}/data --scene T0 --agent A --format colmap --out {out}",
    "adapt": "adapt reggs {ws}/native --data {ws}/data --scene T0 --out {out}",
    "run baseline": "run baseline identity {ws}/data --out {out}",
    "run corefgs": "run corefgs {ws}/data --out {out}",
    "train corefgs": "train corefgs --data {ws}/data --out {out}",
    "demo": "demo --fast --out {out}",
    "leaderboard --plots": "leaderboard {ws}/R --format md --plots {out}",
}
# (the output path, what the line must say): an output folder that is a file, lies under a file, or
# cannot be made in a read-only folder; then the same for an output file
FOLDER_BAD = {
    "is a file": ("{ws}/afile", "not a folder"),
    "parent is a file": ("{ws}/afile/out", "not a folder"),
    "read-only parent": ("{ws}/ro/out", "not writable"),
}
FILE_BAD = {
    "is a folder": ("{ws}/native", "is a folder"),
    "parent is a file": ("{ws}/afile/lb.md", "not a folder"),
    "read-only parent": ("{ws}/ro/lb.md", "not writable"),
}
UNUSABLE = [(c, k) for c in FOLDER_OUTPUTS for k in FOLDER_BAD] + [("leaderboard --out", k) for k in FILE_BAD]
UNUSABLE += [("run baseline", "submission.json is a folder"), ("adapt", "submission.json is a folder")]


@pytest.mark.parametrize("command, kind", UNUSABLE)
def test_an_unusable_output_path_is_one_line_before_any_work(ws, capsys, command, kind):
    if kind == "read-only parent" and ROOT:
        pytest.skip("root writes into read-only folders")
    (ws / "ro").mkdir()
    (ws / "ro").chmod(0o555)
    if command == "leaderboard --out":
        out, what = FILE_BAD[kind]
        args = "leaderboard {ws}/R --format md --out {out}"
    elif kind == "submission.json is a folder":
        (ws / "old" / "submission.json").mkdir(parents=True)
        out, what, args = "{ws}/old", "is a folder", FOLDER_OUTPUTS[command]
    else:
        out, what = FOLDER_BAD[kind]
        args = FOLDER_OUTPUTS[command]
    out = out.format(ws=ws)
    try:
        refused(
            capsys,
            args.format(ws=ws, out=out).split(),
            ws,
            names=["--out" if "plots" not in command else "--plots", what],
        )
    finally:
        (ws / "ro").chmod(0o755)


# --------------------------------------------------------------------------- 3. a folder replaced only if it is ours


def _no_mujoco(monkeypatch):
    # the demo on the toy scene (as without the sim extra): seconds, not minutes
    monkeypatch.setitem(sys.modules, "mujoco", None)


def test_a_folder_is_replaced_only_when_it_is_an_earlier_output_of_its_kind(ws, capsys, monkeypatch):
    _no_mujoco(monkeypatch)
    (ws / "mine").mkdir()
    (ws / "mine" / "precious.txt").write_text("x")
    # the demo replaces a folder as a whole: never a dataset, a folder of the user's, or a demo added to
    refused(capsys, ["demo", "--fast", "--out", ws / "data"], ws, names=["data", "not an earlier `coquad demo`"])
    refused(capsys, ["demo", "--fast", "--out", ws / "mine"], ws, names=["mine", "not an earlier `coquad demo`"])
    (ws / "old_demo" / "data").mkdir(parents=True)
    (ws / "old_demo" / "demo.json").write_text(json.dumps({"format": "coquad-demo/1"}))
    (ws / "old_demo" / "notes.txt").write_text("added by hand")
    refused(capsys, ["demo", "--fast", "--out", ws / "old_demo"], ws, names=["old_demo", "notes.txt"])
    # run corefgs puts its folder in place whole: a folder with anything in it is not replaced
    refused(capsys, ["run", "corefgs", ws / "data", "--out", ws / "mine"], ws, names=["mine", "not empty"])
    refused(capsys, ["run", "corefgs", ws / "data", "--out", ws / "sub"], ws, names=["sub", "submission.json"])
    # an earlier demo is replaced whole, and the new one is marked as the demo's
    (ws / "old_demo" / "notes.txt").unlink()
    assert main(["demo", "--fast", "--out", str(ws / "old_demo")]) == 0
    capsys.readouterr()
    assert json.loads((ws / "old_demo" / "demo.json").read_text())["format"] == "coquad-demo/1"
    assert (ws / "old_demo" / "report.html").is_file() and (ws / "old_demo" / "data" / "coquad.json").is_file()
    assert not [p for p in ws.iterdir() if p.name.startswith(".")]  # no temporary folder left
    rec = json.loads((ws / "old_demo" / "results" / "oracle" / "results.json").read_text())
    assert rec["dataset"]["root"] == str(ws / "old_demo" / "data")  # where it is, not where it was built


# --------------------------------------------------------------------------- 4. written atomically


def test_a_failure_mid_way_leaves_every_output_as_it_was(ws, capsys, monkeypatch):
    from coquad.errors import CoquadError

    def boom(*a, **k):
        raise CoquadError("simulated failure")

    # leaderboard: the table is rendered, then a plot fails: neither --out nor --plots is written
    monkeypatch.setattr("leaderboard.plots._png", boom)
    refused(
        capsys,
        ["leaderboard", ws / "R", "--format", "md", "--out", ws / "lb.md", "--plots", ws / "plots"],
        ws,
        names=["simulated failure"],
    )

    # run corefgs: the run writes part of its folder, then fails: no folder, no temporary one
    def half_run(dataset, out, *a, **k):
        (Path(out) / "maps").mkdir()
        (Path(out) / "maps" / "A.npz").write_bytes(b"half")
        boom()

    monkeypatch.setattr("methods.corefgs.run.main", half_run)
    refused(capsys, ["run", "corefgs", ws / "data", "--out", ws / "run"], ws, names=["simulated failure"])

    # demo: an earlier demo stays whole when the new one fails in its last stage
    _no_mujoco(monkeypatch)
    (ws / "old_demo").mkdir()
    (ws / "old_demo" / "demo.json").write_text(json.dumps({"format": "coquad-demo/1"}))
    (ws / "old_demo" / "report.html").write_text("old")
    monkeypatch.setattr("pipelines.report.write_report", boom)
    refused(capsys, ["demo", "--fast", "--out", ws / "old_demo"], ws, names=["simulated failure"])


# --------------------------------------------------------------------------- 5. bad results.json


def _set(path, value):
    """An edit of results.json: the field at `path` set to `value` (KeyError: removed); the file's text."""

    def edit(rec):
        d = rec
        *head, last = path
        for k in head:
            d = d[k]
        if value is KeyError:
            del d[last]
        else:
            d[last] = value
        return json.dumps(rec)

    return edit


def _infinite(rec):
    # Python's json reads 1e999 as infinity (no NaN/Infinity literal needed): refused when parsed
    rec["splits"]["sim"]["referring"]["fused"]["amodal"]["mIoU"] = 12345.0
    return json.dumps(rec).replace("12345.0", "1e999")


AMODAL = ["splits", "sim", "referring", "fused", "amodal"]
BAD_RESULTS = {
    "scenes is a number": (_set(["scenes"], 3), "scenes"),
    "method missing": (_set(["method"], KeyError), "method"),
    "method is a string": (_set(["method"], "mine"), "method"),
    "method name is a list": (_set(["method", "name"], ["x"]), "method.name"),
    "a metric is a string": (_set([*AMODAL, "mIoU"], "high"), "splits.sim.referring.fused.amodal.mIoU"),
    "a metric is a list": (
        _set(["scenes", "sim/T0", "referring", "fused", "amodal", "mAcc"], [0.5]),
        "scenes.sim/T0.referring.fused.amodal.mAcc",
    ),
    "a metric is a boolean": (_set([*AMODAL, "mIoU"], True), "splits.sim.referring.fused.amodal.mIoU"),
    "a metric is not a fraction": (_set([*AMODAL, "mAcc"], 75.0), "splits.sim.referring.fused.amodal.mAcc"),
    "a metric is infinite": (_infinite, "1e999 is beyond the range of a double"),
    "a registration mean is a string": (
        _set(["splits", "sim", "registration", "rot_deg", "mean"], "2"),
        "splits.sim.registration.rot_deg.mean",
    ),
    "a registration metric is a number, not an object": (
        _set(["splits", "sim", "registration", "ate_rmse"], 0.1),
        "splits.sim.registration.ate_rmse",
    ),
    "a scene is a list": (_set(["scenes", "sim/T0"], []), "scenes.sim/T0"),
    "a setting is a string": (_set(["splits", "sim", "referring", "fused"], "x"), "splits.sim.referring.fused"),
    "a breakdown is a list": (_set([*AMODAL, "breakdown"], [1]), "splits.sim.referring.fused.amodal.breakdown"),
    "a breakdown value is a string": (
        _set([*AMODAL, "breakdown", "kind", "local", "mIoU"], "x"),
        "breakdown.kind.local.mIoU",
    ),
}


@pytest.mark.parametrize("case", list(BAD_RESULTS))
@pytest.mark.parametrize("fmt", ["md", "csv"])
def test_a_wrong_type_in_results_json_is_one_line_naming_the_file_and_field(ws, capsys, case, fmt):
    edit, field = BAD_RESULTS[case]
    bad = ws / "bad" / "results.json"
    bad.parent.mkdir()
    bad.write_text(edit(json.loads((ws / "R" / "results.json").read_text())))
    refused(
        capsys,
        ["leaderboard", ws / "R", bad, "--format", fmt, "--out", ws / "lb.txt", "--plots", ws / "plots"],
        ws,
        names=[bad, field],
    )
