"""`coquad generate` over an existing dataset, with small --frames / --query-views, and with an
unusable --out: refused before any work (one line, exit 2, nothing written) or a valid dataset."""

import os
import shutil

import numpy as np
import pytest
from conftest import assert_refused, run_cli, tree_digest

from coquad.clikit import is_available
from sim_scenes.generate import GenerateConfig, GenerateError, max_query_views, query_view_samples

# find_spec, not importorskip: importing mujoco here would bind it to no GL backend before
# sim_scenes.render chooses one (it must come first)
needs_mujoco = pytest.mark.skipif(not is_available("mujoco"), reason="needs mujoco (the sim extra)")

TINY = ("--resolution", "64x48", "--motion", "kinematic", "--quiet")


def _generate(out, *args):
    return ("generate", "--split", "sim", "--scenes", "S1", "--out", out, *TINY, *args)


@needs_mujoco
def test_a_finished_scene_is_replaced_only_when_asked(sim_root, tmp_path):
    root = tmp_path / "data"
    shutil.copytree(sim_root, root)
    # work done on the dataset since it was generated (e.g. imported annotations)
    note = root / "annotations/sim/S1/imported.json"
    note.write_text("{}")
    args = _generate(root, "--frames", "4", "--query-views", "2")
    assert_refused(args, root, names=["sim/S1", "--resume", "--overwrite"])
    assert_refused((*args, "--resume", "--overwrite"), root, names=["--resume", "--overwrite"])

    scene = tree_digest(root / "sim/S1", root / "annotations/sim/S1")
    r = run_cli(*args, "--resume")
    assert r.returncode == 0, r.stderr
    assert "1 already done (--resume)" in r.stdout
    assert tree_digest(root / "sim/S1", root / "annotations/sim/S1") == scene

    r = run_cli(*args, "--overwrite")
    assert r.returncode == 0, r.stderr
    assert "1 finished scene(s) replaced (--overwrite)" in r.stdout
    assert not note.exists()  # regenerated as a whole: the scene is the new one only
    assert '"frames": 4' in (root / "sim/S1/scene.json").read_text()
    assert run_cli("check", root, "--quiet").returncode == 0


def test_every_small_frames_and_query_views_is_a_config_or_one_refusal():
    """The rule (one query view per gap between mapping frames) for --frames 1–12 and
    --query-views 0–12, and the placement it promises on walks as long as a real one."""
    rng = np.random.default_rng(0)
    for frames in range(1, 13):
        for views in range(13):
            if frames < 2 or not 1 <= views <= max_query_views(frames):
                with pytest.raises(GenerateError):
                    GenerateConfig(frames=frames, query_views=views)
                continue
            GenerateConfig(frames=frames, query_views=views)
            idx = np.round(np.linspace(0, 299, frames)).astype(int)  # a 10 s walk at 30 Hz
            pick = query_view_samples(idx, views, rng)
            assert len(set(pick)) == views and not np.isin(pick, idx).any()
    # a walk with barely more samples than frames has gaps without a middle: one clear error
    with pytest.raises(GenerateError, match="3 gaps for 4 query views"):
        query_view_samples(np.array([0, 1, 3, 5, 7, 8]), 4, rng)


@needs_mujoco
@pytest.mark.parametrize(
    ("frames", "views", "names"),
    [
        (1, 1, ["--frames"]),
        (2, 0, ["--query-views"]),
        (2, 2, ["--frames 2", "--query-views 1"]),
        (8, None, ["--frames 8", "--query-views 7"]),  # the default 10 query views
        (12, 12, ["--frames 12", "--query-views 11"]),
    ],
)
def test_too_few_frames_for_the_query_views_are_refused_up_front(tmp_path, frames, views, names):
    more = () if views is None else ("--query-views", views)
    err = assert_refused(_generate(tmp_path / "data", "--frames", frames, *more), tmp_path, names=names)
    assert "generating" not in err


@needs_mujoco
def test_the_largest_query_views_for_few_frames_is_a_valid_dataset(tmp_path):
    root = tmp_path / "data"
    r = run_cli(*_generate(root, "--frames", "8", "--query-views", "7"))
    assert r.returncode == 0, r.stderr
    assert run_cli("check", root, "--quiet").returncode == 0


@needs_mujoco
def test_an_out_that_cannot_be_a_folder_is_refused(tmp_path):
    f = tmp_path / "file"
    f.write_text("not a dataset")
    assert_refused(_generate(f), tmp_path, names=["--out", f])
    assert_refused(_generate(f / "data"), tmp_path, names=["--out", f / "data"])
    if os.geteuid() != 0:  # root may write anywhere
        ro = tmp_path / "ro"
        ro.mkdir(0o555)
        assert_refused(_generate(ro / "data"), tmp_path, names=["--out", "not writable"])


_ADOPT = """
import os, socket, subprocess, sys
from sim_scenes import render
probes = []
real_run = subprocess.run
def run(cmd, *a, **k):
    if render._PROBE in cmd:
        probes.append(cmd)
    return real_run(cmd, *a, **k)
subprocess.run = run
render.adopt_gl_backend((sys.argv[1], sys.argv[2]))
print(render.select_gl_backend(), len(probes), os.environ.get("MUJOCO_GL"))
"""


@needs_mujoco
@pytest.mark.parametrize("same_host", [True, False])
def test_a_worker_on_the_drivers_host_takes_its_gl_backend_without_a_probe(same_host):
    import socket
    import subprocess
    import sys

    from sim_scenes.render import select_gl_backend

    backend = select_gl_backend()  # what the driver probed
    host = socket.gethostname() if same_host else "another-node"
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    r = subprocess.run([sys.executable, "-c", _ADOPT, host, backend], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    chosen, n_probes, env_gl = r.stdout.split()
    assert (chosen, env_gl) == (backend, backend)
    # on another host the worker probes for itself (its GL may differ)
    assert int(n_probes) == (0 if same_host else 1)
