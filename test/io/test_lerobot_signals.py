"""Ctrl-C, SIGTERM and SIGKILL at moments spread over `repair --force` of a large LeRobot
dataset (one parquet file per episode): afterwards OUT_DIR is absent or a complete dataset, and
no hidden build directory is left (SIGKILL cannot be caught: its `.OUT.PID.build.tmp` may
stay, and the next run is not confused by it)."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from actsync_ros.io.lerobot import read_lerobot
from actsync_ros.io.lerobot_write import write_lerobot
from test.conftest import ROOT

N_EPISODES = 200
NAMES = ["j0", "j1", "j2", "j3"]
#: where in a run (fraction of an uninterrupted run's duration) each signal lands
MOMENTS = ((signal.SIGINT, 0.3), (signal.SIGINT, 0.8), (signal.SIGTERM, 0.55),
           (signal.SIGKILL, 0.65))


def _repair(src: Path, out: Path, *extra: str) -> subprocess.Popen[str]:
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    return subprocess.Popen([sys.executable, "-m", "actsync_ros", "repair", str(src), str(out),
                             "--shift", "-2", "--force", *extra], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _complete(out: Path) -> bool:
    return read_lerobot(out).n_episodes == N_EPISODES


def _hidden(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


@pytest.fixture(scope="module")
def big(tmp_path_factory: pytest.TempPathFactory) -> Path:
    rng = np.random.default_rng(3)
    states, actions = [], []
    for _ in range(N_EPISODES):
        s = np.cumsum(rng.normal(size=(80, 4)), axis=0)
        states.append(s)
        actions.append(np.vstack([s[1:], s[-1:]]))  # absolute targets: the next position
    return write_lerobot(tmp_path_factory.mktemp("big") / "ds", states, actions, fps=20,
                         version="v2.1", state_names=NAMES, action_names=NAMES)


def test_a_signal_at_any_moment_leaves_no_dataset_or_a_complete_one(big: Path,
                                                                    tmp_path: Path) -> None:
    before = {p: p.stat().st_mtime_ns for p in big.rglob("*")}
    t0 = time.monotonic()  # the interpreter and imports, before the command can stop cleanly
    subprocess.run([sys.executable, "-m", "actsync_ros", "repair", "--help"], cwd=ROOT,
                   capture_output=True, check=True)
    startup = time.monotonic() - t0
    t0 = time.monotonic()
    full = _repair(big, tmp_path / "full")
    _, err = full.communicate(timeout=300)
    assert full.returncode == 0, err
    duration = time.monotonic() - t0
    assert _complete(tmp_path / "full")
    shutil.rmtree(tmp_path / "full")
    for i, (signum, frac) in enumerate(MOMENTS):
        out = tmp_path / f"out{i}"
        proc = _repair(big, out)
        time.sleep(startup + frac * max(duration - startup, 0.0))
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=120)
        if proc.returncode == 0:  # finished before the signal landed
            assert _complete(out)
            continue
        if signum == signal.SIGKILL:
            assert proc.returncode == -signal.SIGKILL
            assert not out.exists() or _complete(out)
            stale = _hidden(tmp_path)
            assert all(n.startswith(f".{out.name}.") for n in stale), stale
            again = _repair(big, out, *(["--overwrite"] if out.exists() else []))
            _, err2 = again.communicate(timeout=300)
            assert again.returncode == 0, err2
            assert _complete(out)
            assert _hidden(tmp_path) == stale  # the killed run's build directory is not ours
            for n in stale:
                shutil.rmtree(tmp_path / n)
            continue
        if proc.returncode == -signum:
            # the default action: on a loaded machine the signal can land while the interpreter
            # still starts, before any handler exists (nothing written yet), or after the run
            # committed and gave the handlers back (the dataset is complete)
            assert not out.exists() or _complete(out)
            assert _hidden(tmp_path) == []
            continue
        assert proc.returncode == 128 + signum, err
        assert err.strip().splitlines() == [
            f"actsync: interrupted ({signal.Signals(signum).name}); nothing half-written was "
            f"left behind"], err
        assert not out.exists() or _complete(out)
        assert _hidden(tmp_path) == []
    assert {p: p.stat().st_mtime_ns for p in big.rglob("*")} == before
