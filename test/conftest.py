"""Shared fixtures: synthetic corpora written as real RoboMimic HDF5 files; how the suite is
split over pytest-xdist workers (`make test` runs ``-n 2 --dist loadgroup``)."""
from __future__ import annotations

import fcntl
import os
import shutil
import signal
import subprocess
import sys
import warnings
from collections.abc import Callable
from pathlib import Path

import pytest

from actsync_ros.core.synthetic import synthetic_corpus
from actsync_ros.io import demos_from_corpus, write_demos

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
ENV_ARGS = {"env_name": "Lift", "type": 1, "env_kwargs": {"control_freq": 20}}
#: the modules that take longest (measured), started first under xdist so that no worker is
#: left with one of them at the end (the others follow in collection order); the three that
#: read the robosuite `lift_file` are apart, so that one worker records it while the others
#: do other work (`built_once`)
FIRST = ("test/io/test_lerobot.py", "test/cli/test_signals.py", "test/learn/test_validate.py",
         "test/cli/test_cli.py", "test/engine/test_engine.py", "test/cli/test_safety.py",
         "test/learn/test_kinds.py", "test/io/test_bag_messages.py", "test/cli/test_gate.py",
         "test/io/test_named_joints.py", "test/ros/test_monitor_messages.py",
         "test/ros/test_dashboard_readme_pair.py", "test/fuzz/test_fuzz_hdf5.py",
         "test/cli/test_convert.py", "test/io/test_robomimic.py", "test/sim/test_record.py",
         "test/learn/test_rollout.py", "test/test_wheel.py", "test/ros/test_monitor_process.py",
         "test/sim/test_generate.py", "test/sim/test_channel_demos.py",
         "test/io/test_lerobot_signals.py")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Under pytest-xdist each module is one unit of work (its module-scoped data is built on
    one worker, once), a module that uses the Ray runtime joins the one "ray" unit (one Ray
    runtime per run), and the slowest modules go first."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return

    def module(item: pytest.Item) -> str:
        return item.nodeid.split("::", 1)[0]

    ray = {module(i) for i in items if "ray_runtime" in getattr(i, "fixturenames", ())}
    for item in items:
        item.add_marker(pytest.mark.xdist_group("ray" if module(item) in ray
                                                else module(item)))
    rank = {m: i for i, m in enumerate(FIRST)}
    items.sort(key=lambda i: rank.get(module(i), len(FIRST)))   # stable within a module


def run_cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """Run the installed command line as a user would. ``timeout`` only catches a hang: on a
    loaded machine a command takes as long as it takes."""
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    return subprocess.run([sys.executable, "-m", "actsync_ros", *args], capture_output=True,
                          text=True, timeout=timeout, cwd=ROOT, env=env)


def write_corpus(path: Path, corpus) -> Path:  # type: ignore[no-untyped-def]
    write_demos(path, demos_from_corpus(corpus), ENV_ARGS)
    return path


def built_once(tmp_path_factory: pytest.TempPathFactory, name: str,
               build: Callable[[Path], object]) -> Path:
    """The folder ``name``, filled by ``build(folder)`` once per test run: under pytest-xdist
    the first worker that needs it builds it while the others wait on a lock, and all of them
    read the same files (data that takes long to make, like robosuite demos, is made once, not
    once per worker). A build that fails leaves nothing, and the next worker tries again."""
    base = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        base = base.parent  # the run's folder, above each worker's own
    dest = base / f"once-{name}"
    with open(base / f"once-{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not dest.is_dir():
            tmp = base / f".once-{name}.{os.getpid()}.tmp"
            shutil.rmtree(tmp, ignore_errors=True)
            tmp.mkdir()
            try:
                build(tmp)
            except BaseException:
                shutil.rmtree(tmp, ignore_errors=True)
                raise
            tmp.rename(dest)
    return dest


_STOP_SIGNALS = ((signal.SIGINT, signal.default_int_handler), (signal.SIGTERM, signal.SIG_DFL))


def _restore_stop_signals() -> list[str]:
    """Put back the default handling of each stop signal found ignored; their names."""
    found = []
    for sig, default in _STOP_SIGNALS:
        if signal.getsignal(sig) == signal.SIG_IGN:
            signal.signal(sig, default)
            found.append(sig.name)
    return found


@pytest.fixture(scope="session", autouse=True)
def _stop_signals_at_start():
    """A test process may start with SIGINT ignored: a background job of a shell without job
    control (``make test &`` in a script, CI runners) inherits it that way. Handled again
    before the first test, without a warning: it is where the suite runs, not a test."""
    _restore_stop_signals()
    yield


@pytest.fixture(autouse=True)
def _default_stop_signals(_stop_signals_at_start):  # type: ignore[no-untyped-def]
    """Every test starts with Ctrl-C and SIGTERM handled: an ignored signal is inherited by
    every process a test starts (the signal tests' writers and nodes would then never stop).
    A test that leaves one ignored is named in the warnings summary."""
    for name in _restore_stop_signals():
        warnings.warn(f"an earlier test left {name} ignored in the test process; restored",
                      stacklevel=1)
    yield


@pytest.fixture(scope="session")
def clean_corpus():  # type: ignore[no-untyped-def]
    return synthetic_corpus(150, seed=11)


@pytest.fixture(scope="session")
def clean_file(tmp_path_factory, clean_corpus) -> Path:  # type: ignore[no-untyped-def]
    return write_corpus(tmp_path_factory.mktemp("data") / "clean.hdf5", clean_corpus)
