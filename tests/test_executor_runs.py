"""`coquad run baseline / corefgs / sfm` as one executor task per scene (coquad.executor): the
same files through a (simulated two-node) Ray cluster as in this process, and a scene whose task
fails named in one line, with nothing written."""

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli

from coquad.dataset import Dataset
from coquad.geometry import Sim3, axis_angle_rotation
from coquad.toyscene import ToyConfig, make_toy_dataset


@pytest.fixture(scope="module")
def toy2(tmp_path_factory):
    """Two toy scenes with enough pixels and frames for ICP (160×120, 16 frames), and a submission
    of their true T_B_to_A perturbed by a few degrees and centimetres, for ICP to start from."""
    base = tmp_path_factory.mktemp("runs")
    root = base / "data"
    make_toy_dataset(root, ("T0", "T1"), seed=0, config=ToyConfig(width=160, height=120, frames=16, query_views=2))
    rng = np.random.default_rng(5)
    scenes = {}
    for key in Dataset(root).scene_keys:
        T = Dataset(root).annotations(key).truth.T_to_A("B")
        d = Sim3(1.0, axis_angle_rotation(rng.normal(size=3), 3.0), rng.normal(scale=0.05, size=3))
        scenes[key] = {"registration": {"T_B_to_A": (d @ T).to_json()}}
    init = base / "init"
    init.mkdir()
    sub = {"format": "coquad-submission/1", "method": {"name": "init"}, "scenes": scenes}
    (init / "submission.json").write_text(json.dumps(sub))
    return root, init


def _files(root: Path, skip: tuple[str, ...] = ()) -> dict[str, str]:
    """{relative path: sha256} of every file under `root` but those named in `skip`."""
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name not in skip
    }


def _ok(p):
    assert p.returncode == 0, p.stderr[-3000:]


def test_baseline_on_ray_writes_the_submission_of_this_process(toy2, on_ray, tmp_path):
    root, init = toy2
    args = ("run", "baseline", "icp", root, "--init", init, "--quiet")
    _ok(run_cli(*args, "--out", tmp_path / "local"))
    _ok(run_cli(*args, "--out", tmp_path / "ray", "--executor", "ray"))
    local = (tmp_path / "local" / "submission.json").read_bytes()
    assert (tmp_path / "ray" / "submission.json").read_bytes() == local
    assert set(json.loads(local)["scenes"]) == {"sim/T0", "sim/T1"}


def test_corefgs_on_ray_writes_the_files_of_this_process(tiny_root, on_ray, tmp_path):
    """Byte for byte, the maps too: a Ray worker runs torch with one thread per declared CPU
    (OMP_NUM_THREADS: one here, two in this process on two cores), and CoRef-GS's output does not
    depend on the thread count; only the stats' seconds differ. Stage coarse keeps the test short
    (stage full gave the same bytes too, through Ray and with OMP_NUM_THREADS=1, by hand)."""
    args = ("run", "corefgs", tiny_root, "--fast", "--stage", "coarse", "--quiet")
    _ok(run_cli(*args, "--out", tmp_path / "local", timeout=600))
    ray = run_cli(*args, "--out", tmp_path / "ray", "--executor", "ray", timeout=600)
    _ok(ray)
    local = _files(tmp_path / "local", skip=("corefgs_stats.json",))
    assert "maps/sim/S1/A.npz" in local and "submission.json" in local
    assert _files(tmp_path / "ray", skip=("corefgs_stats.json",)) == local
    stats = json.loads((tmp_path / "ray" / "corefgs_stats.json").read_text())
    assert list(stats) == ["sim/S1"] and "S_B_to_A" in stats["sim/S1"]  # registered, not scored as missing


@pytest.fixture
def broken(toy2, tmp_path):
    """A copy of the two toy scenes whose sim/T1 has an unreadable camera.json: its task raises a
    DatasetError in the body, sim/T0 runs."""
    root, init = toy2
    dst = tmp_path / "data"
    shutil.copytree(root, dst)
    (dst / "sim" / "T1" / "agent_A" / "camera.json").write_text('{"nope": 1}')
    return dst, init


def _assert_failed_alone(p, out: Path, ran: str):
    """Exit 2, the failed scene (sim/T1) in exactly one line of the error, no traceback, `ran`
    (a line of the scene that ran) said, and no --out."""
    assert p.returncode == 2, p.stderr[-3000:]
    assert "Traceback" not in p.stderr
    named = [ln for ln in p.stderr.splitlines() if "sim/T1" in ln]
    assert len(named) == 1 and "1 of 2" in named[0] and "DatasetError" in named[0] and "camera.json" in named[0], named
    assert ran in p.stdout + p.stderr
    assert not out.exists() and not any(x.name.startswith(f".{out.name}.") for x in out.parent.iterdir())


def test_a_failed_scene_writes_nothing_and_the_other_runs_on_ray(broken, on_ray, tmp_path):
    root, init = broken
    out = tmp_path / "sub"
    p = run_cli("run", "baseline", "icp", root, "--init", init, "--out", out, "--executor", "ray")
    _assert_failed_alone(p, out, "sim/T0: B: fitness=")


def test_a_failed_scene_writes_nothing_in_corefgs_and_sfm(broken, tmp_path):
    """In this process; the output folder is built hidden and thrown away whole. sim/T0 (too few
    pixels to register) is scored as missing, and said so, not a failure."""
    root, _ = broken
    out = tmp_path / "cg"
    p = run_cli("run", "corefgs", root, "--fast", "--stage", "coarse", "--quiet", "--out", out)
    _assert_failed_alone(p, out, "sim/T0: no transform submitted")
    out = tmp_path / "sfm"
    p = run_cli("run", "sfm", root, "--agents", "A", "--conf", "fast", "--quiet", "--out", out)
    _assert_failed_alone(p, out, "sim/T0 A: nothing registered")
