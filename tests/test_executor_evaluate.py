"""`coquad evaluate` over several submissions, one task each, here or on Ray (issue 23): the
results files are the same bytes whatever the executor, and the same as one submission's."""

import json
import shutil
from pathlib import Path

import pytest
from conftest import assert_refused, run_cli, tree_digest

from coquad.evaluate import EvaluationError, evaluation_time, results_name
from coquad.sanity import reference_submission

EPOCH = "1700000000"  # 2023-11-14T22:13:20Z
NAMES = ("oracle", "perturbed1", "perturbed2")


@pytest.fixture(scope="module")
def subs(toy_root, tmp_path_factory) -> dict[str, Path]:
    """Three submissions of the toy dataset: the oracle and two perturbed copies."""
    d = tmp_path_factory.mktemp("subs")
    return {
        "oracle": reference_submission(toy_root, d / "oracle", "oracle"),
        "perturbed1": reference_submission(toy_root, d / "perturbed1", "perturbed", seed=1),
        "perturbed2": reference_submission(toy_root, d / "perturbed2", "perturbed", seed=2),
    }


def _files(root: Path) -> dict[str, bytes]:
    """Every file under `root` (dot-files too), by relative path."""
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _evaluate(toy_root, out, *subs, executor="local"):
    return run_cli(
        "evaluate", "--data", toy_root, "--submission", *subs, "--out", out, "--quiet", "--executor", executor
    )


def test_ray_writes_the_bytes_local_writes_and_each_is_the_single_evaluation(
    toy_root, subs, tmp_path, monkeypatch, on_ray
):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", EPOCH)
    runs = {}
    for ex in ("local", "ray"):
        r = _evaluate(toy_root, tmp_path / ex, *subs.values(), executor=ex)
        assert r.returncode == 0, r.stderr[-2000:]
        runs[ex] = _files(tmp_path / ex)
        # one short line per submission, in the order given, then the summary
        lines = r.stdout.strip().splitlines()
        assert [ln.split(":")[0] for ln in lines[:3]] == list(NAMES) and "3 of 3" in lines[3]
    assert sorted(runs["local"]) == sorted(f"{n}/{f}" for n in NAMES for f in ("per_query.csv", "results.json"))
    assert runs["ray"] == runs["local"]
    # each folder is what evaluating that submission alone writes (one of them on Ray too)
    for name, sub in subs.items():
        r = _evaluate(toy_root, tmp_path / "one" / name, sub)
        assert r.returncode == 0, r.stderr[-2000:]
        assert _files(tmp_path / "one" / name) == _files(tmp_path / "local" / name)
    r = _evaluate(toy_root, tmp_path / "one_ray", subs["perturbed1"], executor="ray")
    assert r.returncode == 0, r.stderr[-2000:]
    assert _files(tmp_path / "one_ray") == _files(tmp_path / "local" / "perturbed1")
    res = json.loads(runs["ray"]["perturbed1/results.json"])
    assert res["evaluated_at"] == "2023-11-14T22:13:20+00:00" and res["dataset"]["root"] == str(toy_root)


def test_source_date_epoch_sets_evaluated_at_and_a_bad_one_is_refused(toy_root, subs, tmp_path, monkeypatch):
    assert evaluation_time({"SOURCE_DATE_EPOCH": "0"}) == "1970-01-01T00:00:00+00:00"
    assert evaluation_time({"SOURCE_DATE_EPOCH": ""}).endswith("+00:00")  # empty: unset, now
    for bad in ("-1", "1.5", " 1", "+1", "1_000", "now", "9" * 30):
        with pytest.raises(EvaluationError, match="SOURCE_DATE_EPOCH"):
            evaluation_time({"SOURCE_DATE_EPOCH": bad})
    monkeypatch.setenv("SOURCE_DATE_EPOCH", EPOCH)
    r = _evaluate(toy_root, tmp_path / "res", subs["oracle"])
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "res" / "results.json").read_text())["evaluated_at"] == "2023-11-14T22:13:20+00:00"
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "yesterday")
    for s in ([subs["oracle"]], list(subs.values())):
        err = assert_refused(
            ["evaluate", "--data", toy_root, "--submission", *s, "--out", tmp_path / "bad"],
            tmp_path / "bad",
            names=["SOURCE_DATE_EPOCH", "'yesterday'"],
        )
        assert err.startswith("coquad evaluate: error: ")


@pytest.mark.parametrize("executor", ["local", "ray"])
def test_a_broken_submission_is_named_and_the_others_are_written(
    toy_root, subs, tmp_path, monkeypatch, executor, request
):
    if executor == "ray":
        request.getfixturevalue("on_ray")
    broken = tmp_path / "broken"
    shutil.copytree(subs["perturbed1"], broken)
    (broken / "submission.json").write_text('{"format": "coquad-submission/0"}')
    out = tmp_path / "res"
    r = _evaluate(toy_root, out, subs["oracle"], broken, subs["perturbed2"], executor=executor)
    assert r.returncode == 1, r.stderr[-2000:]
    assert "Traceback" not in r.stderr
    err = [ln for ln in r.stderr.splitlines() if ln.startswith("coquad evaluate:")]
    assert len(err) == 1 and err[0].startswith("coquad evaluate: error: broken: SubmissionError: ")
    assert "coquad-submission/0" in err[0]
    assert sorted(p.name for p in out.iterdir()) == ["oracle", "perturbed2"]
    assert "2 of 3" in r.stdout
    # the same failure alone: today's one line, exit 2, nothing written
    assert_refused(
        ["evaluate", "--data", toy_root, "--submission", broken, "--out", tmp_path / "alone", "--executor", executor],
        tmp_path / "alone",
        names=["coquad-submission/0"],
    )


def test_unusable_names_and_outputs_are_refused_before_any_work(toy_root, subs, tmp_path):
    out = tmp_path / "res"
    twin = tmp_path / "other" / "oracle"  # another folder of the same name
    shutil.copytree(subs["oracle"], twin)
    trees = (out, *subs.values(), twin)
    args = ["evaluate", "--data", toy_root, "--out", out, "--submission"]
    err = assert_refused([*args, subs["oracle"], subs["perturbed1"], twin], *trees, names=[twin, "'oracle'"])
    assert str(subs["oracle"]) in err
    # by case too, and a submission.json names its folder
    upper = tmp_path / "ORACLE"
    shutil.copytree(subs["oracle"], upper)
    assert_refused([*args, subs["oracle"] / "submission.json", upper], *trees, upper, names=["ORACLE"])
    hidden = tmp_path / ".hidden"
    shutil.copytree(subs["oracle"], hidden)
    assert_refused([*args, subs["oracle"], hidden], *trees, hidden, names=[".hidden"])
    assert_refused([*args, subs["oracle"], tmp_path / "typo"], *trees, names=["typo", "not found"])
    # --out: an earlier single results folder, or a folder with a file that is not a results folder
    single = tmp_path / "single"
    assert _evaluate(toy_root, single, subs["oracle"]).returncode == 0
    onto_single = ["evaluate", "--data", toy_root, "--out", single, "--submission", *subs.values()]
    assert_refused(onto_single, *trees, single, names=["results folder of one submission"])
    (out / "oracle").mkdir(parents=True)
    (out / "notes.txt").write_text("mine")
    assert_refused([*args, *subs.values()], *trees, names=["notes.txt"])
    inside = ["evaluate", "--data", toy_root, "--out", subs["oracle"] / "res", "--submission", *subs.values()]
    assert_refused(inside, *trees, names=["overlaps the input"])


def test_an_earlier_collection_is_replaced_whole(toy_root, subs, tmp_path):
    out = tmp_path / "res"
    assert _evaluate(toy_root, out, subs["oracle"], subs["perturbed1"]).returncode == 0
    r = _evaluate(toy_root, out, subs["perturbed1"] / "submission.json", subs["perturbed2"])
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["perturbed1", "perturbed2"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary folder left
    # every submission failing writes nothing: the earlier collection stays as it was
    before = tree_digest(out)
    bad = [tmp_path / "bad1", tmp_path / "bad2"]
    for b in bad:
        b.mkdir()
        (b / "submission.json").write_text("{")
    r = _evaluate(toy_root, out, *bad)
    assert r.returncode == 1 and "not written" in r.stderr and tree_digest(out) == before


def test_results_names(tmp_path):
    (tmp_path / "a.zip").write_bytes(b"")
    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "submission.json").write_text("{}")
    assert results_name(tmp_path / "a.zip") == "a"
    assert results_name(tmp_path / "s" / "submission.json") == "s"
    assert results_name(tmp_path / "s") == "s"
    assert results_name(tmp_path / "s" / ".") == "s"
