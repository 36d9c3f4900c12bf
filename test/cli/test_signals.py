"""Ctrl-C, SIGTERM and SIGKILL at moments spread over `repair --force`, `corrupt` and `convert`
of a 200-demo file (over the part of each run after the interpreter started): afterwards the
output is absent or complete and no temporary file is left (SIGKILL cannot be caught: its
`.NAME.*.tmp` may stay, and the next run is not confused by it)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from actsync_ros.core.synthetic import synthetic_corpus
from test.conftest import ROOT, write_corpus

N_DEMOS = 200
COMMANDS = {
    "repair": lambda src, out: ["repair", src, out, "--shift", "-2", "--force"],
    "corrupt": lambda src, out: ["corrupt", src, out, "--shift", "3"],
    "convert": lambda src, out: ["convert", src, "-o", out],
}
#: where in a run (fraction of an uninterrupted run's time after start-up) each signal lands
MOMENTS = {signal.SIGINT: (0.2, 0.85), signal.SIGTERM: (0.5,), signal.SIGKILL: (0.65,)}


def _start(argv: list[object]) -> subprocess.Popen[str]:
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    return subprocess.Popen([sys.executable, "-m", "actsync_ros", *map(str, argv)], cwd=ROOT,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _demos(path: Path) -> int:
    with h5py.File(path, "r") as f:
        return sum(1 for k in f["data"] if k.startswith("demo_"))


@pytest.fixture(scope="module")
def big(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_corpus(tmp_path_factory.mktemp("big") / "big.hdf5",
                        synthetic_corpus(N_DEMOS, seed=5))


@pytest.fixture(scope="module")
def durations(big: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, float]:
    """How long each command runs uninterrupted here, and (``startup``) the interpreter and the
    imports before a command can stop cleanly (only to spread the signals)."""
    d = tmp_path_factory.mktemp("full")
    t0 = time.monotonic()
    assert _start(["repair", "--help"]).wait(timeout=120) == 0
    out = {"startup": time.monotonic() - t0}
    for name, argv in COMMANDS.items():
        t0 = time.monotonic()
        proc = _start(argv(big, d / f"{name}.hdf5"))
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
        out[name] = time.monotonic() - t0
        assert _demos(d / f"{name}.hdf5") == N_DEMOS
    return out


def _moment(durations: dict[str, float], command: str, frac: float) -> float:
    """Seconds after the start at which ``frac`` of the command's own work is done."""
    startup = durations["startup"]
    return startup + frac * max(durations[command] - startup, 0.0)


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


@pytest.mark.parametrize("command", list(COMMANDS))
@pytest.mark.parametrize("signum", list(MOMENTS), ids=lambda s: signal.Signals(s).name)
def test_a_signal_at_any_moment_leaves_nothing_or_the_complete_file(
        big: Path, durations: dict[str, float], tmp_path: Path, command: str,
        signum: int) -> None:
    before = big.stat().st_mtime_ns, big.stat().st_size
    for i, frac in enumerate(MOMENTS[signum]):
        out = tmp_path / f"out{i}.hdf5"
        proc = _start(COMMANDS[command](big, out))
        time.sleep(_moment(durations, command, frac))
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=120)
        if proc.returncode == 0:  # finished before the signal landed
            assert _demos(out) == N_DEMOS
            continue
        if signum == signal.SIGKILL:
            assert proc.returncode == -signal.SIGKILL
            assert not out.exists() or _demos(out) == N_DEMOS
            stale = _leftovers(tmp_path)
            assert all(n.startswith(f".{out.name}.") for n in stale), stale
            # the next run is not confused by what the killed one left
            again = _start(COMMANDS[command](big, out) + (["--overwrite"] if out.exists()
                                                          else []))
            _, err2 = again.communicate(timeout=300)
            assert again.returncode == 0, err2
            assert _demos(out) == N_DEMOS
            assert _leftovers(tmp_path) == stale  # another run's temporary file is not ours
            for n in stale:
                (tmp_path / n).unlink()
            continue
        if proc.returncode == -signum:
            # the default action: the signal landed before any handler existed (interpreter
            # start, nothing written yet) or after the run committed and gave them back
            assert not out.exists() or _demos(out) == N_DEMOS
            assert _leftovers(tmp_path) == []
            continue
        assert proc.returncode == 128 + signum, err
        lines = err.strip().splitlines()
        assert lines == [f"actsync: interrupted ({signal.Signals(signum).name}); nothing "
                         f"half-written was left behind"], err
        assert not out.exists() or _demos(out) == N_DEMOS
        assert _leftovers(tmp_path) == []
    assert (big.stat().st_mtime_ns, big.stat().st_size) == before


def test_an_interrupted_output_keeps_the_previous_file(big: Path, durations: dict[str, float],
                                                       tmp_path: Path) -> None:
    """--overwrite interrupted halfway: the old output is still there, whole."""
    out = tmp_path / "o.hdf5"
    proc = _start(COMMANDS["corrupt"](big, out))
    assert proc.wait(timeout=300) == 0
    old = out.read_bytes()
    proc = _start(["corrupt", big, out, "--shift", "-3", "--overwrite"])
    time.sleep(_moment(durations, "corrupt", 0.5))
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=120)
    if proc.returncode == 130:
        assert out.read_bytes() == old
    else:
        assert proc.returncode == 0
        with h5py.File(out) as f:
            assert np.asarray(f["data/demo_0/actions"]).shape[0] > 0
    assert _leftovers(tmp_path) == []
