"""pipelines.benchmark: many submissions evaluated into one leaderboard."""

import re

from coquad.cli import main as coquad_main


def test_leaderboard_of_several_submissions(toy_root, tmp_path):
    from pipelines.benchmark import leaderboard

    for name in ("identity", "icp"):
        assert coquad_main(["run", "baseline", name, str(toy_root), "--out", str(tmp_path / name), "--quiet"]) == 0
    md = leaderboard(toy_root, [tmp_path / "identity", tmp_path / "icp"], tmp_path / "board", reported=False)
    text = md.read_text()
    # the Method column's header (pandas pads the Markdown columns)
    assert "baseline:identity" in text and "baseline:icp" in text and re.search(r"^\| Method +\|", text, re.M)
    assert (tmp_path / "board" / "results" / "identity" / "results.json").is_file()
    assert (tmp_path / "board" / "results" / "icp" / "results.json").is_file()
    # again: the earlier results are replaced whole (a folder of results folders), same tables
    assert leaderboard(toy_root, [tmp_path / "identity", tmp_path / "icp"], tmp_path / "board", reported=False) == md
    assert md.read_text() == text
