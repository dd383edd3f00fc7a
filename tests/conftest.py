import os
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


def run_cli(*args, cwd=None):
    """Run `python -m coquad ARGS` as a user would; returns the CompletedProcess."""
    env = dict(os.environ)
    env.pop("PYTHONWARNINGS", None)
    return subprocess.run([sys.executable, "-m", "coquad", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=300)
