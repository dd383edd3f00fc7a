"""`coquad generate --executor ray` on a simulated two-node Ray cluster: the dataset is
byte-identical to the local run (every file, the manifest included), also when the split is
made in two runs with --resume and a worker is killed in the middle of a scene; a scene that
fails deterministically is reported and the others are finished."""

import hashlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from conftest import SMALL_SIM, run_cli

from coquad.clikit import is_available

if not is_available("mujoco"):
    pytest.skip("needs mujoco (the sim extra)", allow_module_level=True)

C = SMALL_SIM
SIZE = ["--frames", C.frames, "--query-views", C.query_views, "--resolution", f"{C.width}x{C.height}"]
ARGS = ["generate", "--split", "sim", *SIZE, "--motion", "kinematic", "--quiet"]
DATA = Path(__file__).parent / "data" / "habitat_test_scenes"


def digest(root: Path) -> dict[str, str]:
    """{relative path: sha256} of every file under root, dot-names included."""
    return {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def local_ref(tmp_path_factory) -> dict[str, str]:
    """sim/S1 and sim/S2, generated on this machine (--executor local)."""
    out = tmp_path_factory.mktemp("local") / "data"
    r = run_cli(*ARGS, "--scenes", "S1,S2", "--out", out)
    assert r.returncode == 0, r.stderr
    d = digest(out)
    assert any(k.startswith("sim/S2/agent_B/rgb/") for k in d) and "coquad.json" in d
    return d


def test_ray_run_is_byte_identical_to_the_local_run(local_ref, on_ray, tmp_path):
    r = run_cli(*ARGS, "--scenes", "S1,S2", "--out", tmp_path / "data", "--executor", "ray")
    assert r.returncode == 0, r.stderr
    assert digest(tmp_path / "data") == local_ref  # poses, masks, queries, instance maps, manifest


def _workers_of(name: str) -> list[int]:
    """PIDs of the Ray worker processes running the task named `name` (Ray titles them ray::NAME)."""
    pids = []
    for p in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            cmd = p.read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if cmd.startswith(f"ray::{name}"):
            pids.append(int(p.parent.name))
    return pids


def test_resume_with_a_worker_killed_mid_scene_ends_in_the_identical_dataset(local_ref, on_ray, tmp_path):
    out = tmp_path / "data"
    assert run_cli(*ARGS, "--scenes", "S2", "--out", out, "--executor", "ray").returncode == 0
    before = (out / "sim/S2/scene.json").stat().st_mtime_ns
    cmd = [sys.executable, "-m", "coquad", *map(str, ARGS), "--scenes", "S1,S2", "--out", str(out), "--resume"]
    proc = subprocess.Popen([*cmd, "--executor", "ray"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    killed: list[int] = []

    def kill_mid_scene():
        # mid-scene: the scene's partial folder already holds rendered frames, scene.json is not there
        partial = out / "sim" / ".S1.partial"
        deadline = time.time() + 240
        while time.time() < deadline and proc.poll() is None:
            pids = _workers_of("coquad:sim/S1")
            if pids and len(list(partial.glob("agent_*/rgb/*.png"))) >= 3:
                for pid in pids:
                    os.kill(pid, signal.SIGKILL)
                killed.extend(pids)
                return
            time.sleep(0.02)

    t = threading.Thread(target=kill_mid_scene)
    t.start()
    stdout, stderr = proc.communicate(timeout=300)
    t.join()
    assert killed, f"never caught the worker of sim/S1 mid-scene: {stderr[-2000:]}"
    assert proc.returncode == 0, stderr[-3000:]
    assert "1 already done (--resume)" in stdout
    assert (out / "sim/S2/scene.json").stat().st_mtime_ns == before  # skipped, not redone
    assert digest(out) == local_ref  # no half scene, no partial folder, same bytes
    assert not list(out.rglob(".*.partial"))


def test_a_scene_that_fails_fails_once_and_the_others_finish(on_ray, tmp_path):
    from coquad.dataset import check_dataset

    broken = tmp_path / "broken.glb"
    broken.write_bytes(b"glTF" + bytes(range(256)) * 2)  # a damaged scan: right name, unreadable
    lst = tmp_path / "scenes.json"
    lst.write_text(
        json.dumps(
            {
                "scenes": [
                    {"name": "G01", "format": "gltf", "path": str(DATA / "simple_room.glb")},
                    {"name": "G02", "format": "gltf", "path": str(broken)},
                ]
            }
        )
    )
    out = tmp_path / "data"
    args = ["generate", "--split", "scanned", "--scene-list", lst, *SIZE, "--motion", "kinematic", "--quiet"]
    r = run_cli(*args, "--out", out, "--executor", "ray")
    assert r.returncode == 1, r.stderr
    err = [x for x in r.stderr.splitlines() if "coquad generate" in x]
    assert len(err) == 1 and "1 of 2 scene(s) failed" in err[0] and "scanned/G02: ScannedSceneError" in err[0]
    assert "Traceback" not in r.stderr
    rep = check_dataset(out, progress=False)
    assert rep.ok and json.loads((out / "coquad.json").read_text())["scenes"] == ["scanned/G01"]
    assert not list(out.rglob(".*.partial"))  # the failed scene left nothing
