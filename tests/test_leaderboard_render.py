"""The leaderboard as a person sees it: the LaTeX compiles, the HTML page renders in a browser."""

import pytest
from conftest import CHROMIUM, PDFLATEX, chromium_screenshot, compile_latex

from leaderboard import write as write_leaderboard


@pytest.fixture(scope="module")
def results_file(toy_root, tmp_path_factory):
    from coquad.evaluate import evaluate
    from coquad.sanity import reference_submission

    d = tmp_path_factory.mktemp("lb")
    evaluate(toy_root, reference_submission(toy_root, d / "sub", "perturbed"), d / "res")
    return str(d / "res" / "results.json")


@pytest.fixture(scope="module")
def d435i_results_file(results_file, tmp_path_factory):
    """The same results as if scored under another sensor condition (for the robustness table)."""
    import json

    with open(results_file) as f:
        d = json.load(f)
    d["sensor_condition"] = "d435i"
    p = tmp_path_factory.mktemp("lb_d435i") / "results.json"
    p.write_text(json.dumps(d))
    return str(p)


@pytest.mark.skipif(PDFLATEX is None, reason="pdflatex not installed (Debian: texlive-latex-recommended)")
@pytest.mark.parametrize("conditions", [1, 2])
def test_latex_compiles_inside_a_paper(results_file, d435i_results_file, tmp_path, conditions):
    files = [results_file] + ([d435i_results_file] if conditions == 2 else [])
    write_leaderboard(files, True, "latex", str(tmp_path / "tables.tex"))
    assert ("robustness" in (tmp_path / "tables.tex").read_text()) == (conditions == 2)
    r = compile_latex(tmp_path, "tables.tex")
    assert r.returncode == 0, r.stdout[-2000:]
    assert (tmp_path / "paper.pdf").stat().st_size > 1000


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (Debian: chromium)")
def test_html_page_renders_in_headless_chromium(results_file, tmp_path):
    page = tmp_path / "leaderboard.html"
    write_leaderboard([results_file], True, "html", str(page))
    shot = tmp_path / "shot.png"
    r = chromium_screenshot(page, shot, tmp_path / "profile", "1280,2000")
    assert shot.is_file(), r.stderr[-2000:]
    from coquad.io import read_png

    img = read_png(shot).astype(float)
    assert img.std() > 10  # not a blank page
    assert (img.mean(axis=2) < 128).mean() > 0.005  # some dark text / table rules are drawn
