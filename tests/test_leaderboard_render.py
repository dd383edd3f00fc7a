"""The leaderboard as a person sees it: the LaTeX compiles, the HTML page renders in a browser."""

import shutil
import subprocess

import pytest
from conftest import CHROMIUM, chromium_screenshot

from leaderboard import write as write_leaderboard

PDFLATEX = shutil.which("pdflatex")


@pytest.fixture(scope="module")
def results_file(toy_root, tmp_path_factory):
    from coquad.evaluate import evaluate
    from coquad.sanity import reference_submission

    d = tmp_path_factory.mktemp("lb")
    evaluate(toy_root, reference_submission(toy_root, d / "sub", "perturbed"), d / "res")
    return str(d / "res" / "results.json")


@pytest.mark.skipif(PDFLATEX is None, reason="pdflatex not installed (Debian: texlive-latex-recommended)")
def test_latex_compiles_inside_a_paper(results_file, tmp_path):
    write_leaderboard([results_file], True, "latex", str(tmp_path / "tables.tex"))
    (tmp_path / "paper.tex").write_text(
        "\\documentclass{article}\\usepackage{booktabs}\\usepackage{graphicx}\\usepackage{amssymb}"
        "\\begin{document}\\input{tables.tex}\\end{document}\n"
    )
    r = subprocess.run(
        [PDFLATEX, "-interaction=nonstopmode", "-halt-on-error", "paper.tex"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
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
