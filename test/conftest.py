"""Shared fixtures: synthetic corpora written as real RoboMimic HDF5 files."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from actsync_ros.core.synthetic import synthetic_corpus
from actsync_ros.io import demos_from_corpus, write_demos

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
ENV_ARGS = {"env_name": "Lift", "type": 1, "env_kwargs": {"control_freq": 20}}


def run_cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    """Run the installed command line as a user would."""
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    return subprocess.run([sys.executable, "-m", "actsync_ros", *args], capture_output=True,
                          text=True, timeout=timeout, cwd=ROOT, env=env)


def write_corpus(path: Path, corpus) -> Path:  # type: ignore[no-untyped-def]
    write_demos(path, demos_from_corpus(corpus), ENV_ARGS)
    return path


@pytest.fixture(scope="session")
def clean_corpus():  # type: ignore[no-untyped-def]
    return synthetic_corpus(150, seed=11)


@pytest.fixture(scope="session")
def clean_file(tmp_path_factory, clean_corpus) -> Path:  # type: ignore[no-untyped-def]
    return write_corpus(tmp_path_factory.mktemp("data") / "clean.hdf5", clean_corpus)
