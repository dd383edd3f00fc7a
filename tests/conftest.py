import os

# before anything imports torch: its OpenMP threads otherwise spin-wait and, on two shared cores,
# slow small ops ~1000× (methods/corefgs/__init__.py sets the same for the method itself)
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from coquad.toyscene import ToyConfig, make_toy_dataset


@pytest.fixture(scope="session")
def toy_root(tmp_path_factory) -> Path:
    """A two-scene toy dataset (ray-cast boxes, no renderer), built once; tests must not edit it."""
    root = tmp_path_factory.mktemp("toy") / "data"
    make_toy_dataset(root, ("T0", "T1"), seed=3, config=ToyConfig(frames=6, query_views=3))
    return root


@pytest.fixture
def toy_copy(toy_root, tmp_path) -> Path:
    """A private copy of the toy dataset that a test may damage."""
    dst = tmp_path / "data"
    shutil.copytree(toy_root, dst)
    return dst


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def chromium_screenshot(page: Path, shot: Path, profile: Path, size: str = "1280,2000") -> subprocess.CompletedProcess:
    """Render a local HTML page with headless Chromium (Debian's `chromium`) to a PNG screenshot."""
    return subprocess.run(
        [
            CHROMIUM,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            f"--user-data-dir={profile}",
            f"--window-size={size}",
            f"--screenshot={shot}",
            page.as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )


PDFLATEX = shutil.which("pdflatex")


def compile_latex(folder: Path, tables: str, packages=("booktabs", "graphicx", "amssymb"), timeout: int = 120):
    """Compile `folder/<tables>` \\input into a minimal article with `packages` (a name, or
    `[options]{name}`) by pdflatex, halting on the first error: the completed process; the PDF is
    `folder/paper.pdf`."""
    (folder / "paper.tex").write_text(
        "\\documentclass{article}"
        + "".join(f"\\usepackage{pk}" if "{" in pk else f"\\usepackage{{{pk}}}" for pk in packages)
        + f"\\begin{{document}}\\input{{{tables}}}\\end{{document}}\n"
    )
    return subprocess.run(
        [PDFLATEX, "-interaction=nonstopmode", "-halt-on-error", "paper.tex"],
        cwd=folder,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def run_cli(*args, cwd=None, timeout=300):
    """Run `python -m coquad ARGS` as a user would; returns the CompletedProcess."""
    env = dict(os.environ)
    env.pop("PYTHONWARNINGS", None)
    return subprocess.run(
        [sys.executable, "-m", "coquad", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=timeout,
    )


def tree_digest(*roots) -> dict:
    """{path: sha256} of every file (dot-names included) under each root, plus the folders, so
    that a test can say "nothing written, nothing changed" of a dataset or an output folder."""
    import hashlib

    out = {}
    for root in map(Path, roots):
        if not root.exists():
            out[str(root)] = None
            continue
        if root.is_file():
            out[str(root)] = hashlib.sha256(root.read_bytes()).hexdigest()
            continue
        for p in sorted(root.rglob("*")):
            out[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
    return out


def assert_refused(args, *trees, names=None, cwd=None, code=2):
    """Run the CLI; assert exit 2, exactly one line on stderr (containing each of `names`, e.g.
    the file and the field), no traceback, and no file written or changed under `trees`.
    Returns the stderr line."""
    before = tree_digest(*trees)
    r = run_cli(*args, cwd=cwd)
    err = r.stderr.strip()
    assert r.returncode == code, f"exit {r.returncode}, stderr: {r.stderr[-2000:]}"
    assert "Traceback" not in r.stderr, r.stderr[-2000:]
    assert len(err.splitlines()) == 1, f"expected one line on stderr, got: {r.stderr[-2000:]}"
    for n in names or ():
        assert str(n) in err, f"{n!r} not in {err!r}"
    assert tree_digest(*trees) == before, "files were written or changed"
    return err


def look_at(eye, target):
    """`T_W_C` (4×4) of an OpenCV camera at `eye` looking at `target`, world z up."""
    import numpy as np

    f = np.asarray(target, float) - eye
    f /= np.linalg.norm(f)
    r = np.cross(f, [0, 0, 1.0])
    r /= np.linalg.norm(r)
    T = np.eye(4)
    T[:3, :3] = np.stack([r, np.cross(f, r), f], axis=1)
    T[:3, 3] = eye
    return T


def box_gaussians(center, size, rng, n=600):
    """Points on the faces of an axis-aligned box (n, 3), for hand-made Gaussian maps."""
    import numpy as np

    c, s = np.asarray(center, float), np.asarray(size, float)
    face = rng.integers(6, size=n)
    p = rng.uniform(-0.5, 0.5, size=(n, 3))
    p[np.arange(n), face % 3] = np.where(face < 3, -0.5, 0.5)
    return c + p * s


def box_semantic_map(objects, encoder, rng, agent="B", n=600):
    """A CoRef-GS SemanticMap of boxes `objects` = [(phrase, center, size, rgb)] in frame
    local_<agent>: small isotropic splats on each box's faces, one leaf and one one-hot instance
    feature per box, leaf embeddings the phrase's text embedding."""
    import numpy as np

    from methods.corefgs.gaussians import GaussianMap
    from methods.corefgs.referring import SemanticMap, _summary

    pts, cols, leaf, feats = [], [], [], []
    for k, (_, c, s, col) in enumerate(objects):
        p = box_gaussians(c, s, rng, n)
        pts.append(p)
        cols.append(np.tile(col, (len(p), 1)))
        leaf.append(np.full(len(p), k))
        f = np.zeros(6)
        f[k % 6] = 1.0
        feats.append(np.tile(f, (len(p), 1)))
    P = np.concatenate(pts)
    gm = GaussianMap.from_arrays(
        P,
        log_scales=np.full((len(P), 3), np.log(0.03)),
        opacity_logits=np.full(len(P), 3.0),
        colors=np.concatenate(cols),
        frame=f"local_{agent}",
    )
    gm.instance_feats = np.concatenate(feats).astype(np.float32)
    gm.leaf_ids = np.concatenate(leaf).astype(np.int32)
    emb = encoder.encode([o[0] for o in objects])
    inst = [
        _summary(f"{agent}:{k}", [(agent, k)], np.nonzero(gm.leaf_ids == k)[0], gm, emb[k]) for k in range(len(objects))
    ]
    return SemanticMap(gm, inst)


def amodal_covers_visible(rend, poses) -> int:
    """For each pose, every visible instance's amodal mask contains its visible pixels (both
    renderers' check); returns how many instances were checked."""
    import numpy as np

    n = 0
    for T in poses:
        rend.set_pose(T)
        ids = rend.instances()
        for i in np.unique(ids[ids > 0]):
            am = rend.amodal(int(i))
            assert not (ids == i)[~am].any()
            n += 1
    return n


# a small generated MuJoCo scene, shared by the simulation and query tests
def _small_sim_config():
    from sim_scenes.generate import GenerateConfig

    return GenerateConfig(frames=10, query_views=4, width=200, height=150, motion="kinematic", shadows=False)


try:
    SMALL_SIM = _small_sim_config()
except ImportError:  # the sim extra is not installed
    SMALL_SIM = None


@pytest.fixture(scope="session")
def sim_root(tmp_path_factory) -> Path:
    from coquad.dataset import write_manifest
    from sim_scenes.generate import generate_scene
    from sim_scenes.splits import SceneDef

    root = tmp_path_factory.mktemp("sim") / "data"
    generate_scene(root, SceneDef("sim", "S1", "living", 1000), SMALL_SIM, progress=False)
    write_manifest(root)
    return root


@pytest.fixture(scope="session")
def tiny_root(tmp_path_factory) -> Path:
    """sim/S1 at 320×240, 40 frames per robot (kinematic walk): SIFT still finds cross-agent pairs."""
    from coquad.dataset import write_manifest
    from sim_scenes.generate import GenerateConfig, generate_scene
    from sim_scenes.splits import SceneDef

    root = tmp_path_factory.mktemp("tiny") / "data"
    cfg = GenerateConfig(frames=40, query_views=2, width=320, height=240, motion="kinematic", shadows=False)
    generate_scene(root, SceneDef("sim", "S1", "living", 1000), cfg, progress=False)
    write_manifest(root)
    return root


@pytest.fixture(scope="module")
def ray_cluster():
    """A simulated two-node Ray cluster on this machine (`ray.cluster_utils.Cluster`, 1 CPU per
    node, small object stores): its address, for `RAY_ADDRESS`. Skips without the ray extra.
    Per module: an idle cluster's processes would otherwise slow every later test."""
    from coquad.clikit import is_available

    if not is_available("ray"):
        pytest.skip('needs Ray: pip install "coquad[ray]"')
    from ray.cluster_utils import Cluster

    store = 80 << 20
    cluster = Cluster(
        initialize_head=True,
        head_node_args={"num_cpus": 1, "object_store_memory": store, "include_dashboard": False},
    )
    cluster.add_node(num_cpus=1, object_store_memory=store)
    cluster.wait_for_nodes()
    yield cluster.address
    import ray

    if ray.is_initialized():
        ray.shutdown()
    cluster.shutdown()


@pytest.fixture
def on_ray(ray_cluster, monkeypatch):
    """`--executor ray` in this test reaches the two-node cluster (RAY_ADDRESS)."""
    monkeypatch.setenv("RAY_ADDRESS", ray_cluster)
    return ray_cluster
