"""The project as a user installs it: a wheel with the bundled sample, config/, the launch file
and the ament marker, installed with no extras into a fresh venv (pip fetches the pinned
dependencies), whose `actsync audit` reads every offline format, while the commands that need
an extra name it in one line."""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from actsync_ros.core.perturb import label_shift
from actsync_ros.core.synthetic import synthetic_corpus
from actsync_ros.io.lerobot_write import absolute_target_episodes, write_lerobot
from test.conftest import ROOT, write_corpus
from test.io.test_bags import POSE, TWIST, synth, write
from test.io.test_lerobot import _shift

pytestmark = pytest.mark.slow

#: what a wheel is built from (the repository's own files, never a stale build/ folder)
SOURCES = ("setup.py", "setup.cfg", "pyproject.toml", "MANIFEST.in", "package.xml",
           "requirements.txt", "requirements-core.txt", "resource", "config", "launch",
           "actsync_ros")
EXTRAS = {"ros", "sim", "learn", "ray", "dashboard", "test", "all"}


def _pins(path: Path) -> dict[str, str]:
    out = {}
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if "==" in line:
            name, version = line.split("==", 1)
            out[re.sub(r"[-_.]+", "-", name).lower()] = version
    return out


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    for name in SOURCES:
        p = ROOT / name
        if p.is_dir():
            shutil.copytree(p, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            src.mkdir(exist_ok=True)
            shutil.copy2(p, src / name)
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps",
                        "-w", str(tmp / "dist"), str(src)], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    (whl,) = (tmp / "dist").glob("actsync_ros-*.whl")
    return whl


@pytest.fixture(scope="module")
def venv(wheel: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh venv (no system site packages) with the wheel and only its own dependencies."""
    root = tmp_path_factory.mktemp("venv") / "v"
    subprocess.run([sys.executable, "-m", "venv", str(root)], check=True, timeout=300)
    r = subprocess.run([str(root / "bin" / "python"), "-m", "pip", "install", "--quiet",
                        "--disable-pip-version-check", "--no-compile", str(wheel)],
                       capture_output=True, text=True, timeout=900, env=_env())
    assert r.returncode == 0, r.stderr[-3000:]
    return root


def _env() -> dict[str, str]:
    """The user's environment: nothing of this checkout on the import path (where pip would
    also take a source tree's egg-info for the installed project)."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PYTHONWARNINGS"] = "ignore"
    return env


def _actsync(venv: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(venv / "bin" / "actsync"), *args], capture_output=True,
                          text=True, timeout=300, cwd=cwd, env=_env())


def test_wheel_holds_the_sample_config_launch_file_and_ament_marker(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    share = "actsync_ros-0.1.0.data/data/share/"
    for want in ("actsync_ros/data/lift_sample.hdf5",
                 share + "ament_index/resource_index/packages/actsync_ros",
                 share + "actsync_ros/package.xml",
                 share + "actsync_ros/launch/monitor.launch.py",
                 *(share + "actsync_ros/config/" + p.name
                   for p in (ROOT / "config").iterdir())):
        assert want in names, want
    assert not any("/test/" in n or n.startswith(("test/", "benchmarks/")) for n in names)


def test_wheel_declares_the_readers_and_each_extra_with_the_pins_of_requirements(wheel):
    meta = zipfile.ZipFile(wheel).read("actsync_ros-0.1.0.dist-info/METADATA").decode()
    pins = _pins(ROOT / "requirements.txt")
    core = _pins(ROOT / "requirements-core.txt")
    assert all(pins.get(k) == v for k, v in core.items()), "requirements-core.txt disagrees"
    extras = set(re.findall(r"^Provides-Extra: (\S+)$", meta, re.M))
    assert extras == EXTRAS
    reqs = re.findall(r"^Requires-Dist: ([A-Za-z0-9_.-]+)==(\S+?)(?:;|$)(.*)$", meta, re.M)
    base = {re.sub(r"[-_.]+", "-", n).lower(): v for n, v, rest in reqs if "extra" not in rest}
    for name in ("numpy", "scipy", "scikit-learn", "h5py", "pyyaml", "rosbags", "mcap",
                 "pyarrow", "tqdm", "threadpoolctl", "lz4", "zstandard", "apsw"):
        assert base.get(name) == pins[name], name
        assert core.get(name) == pins[name], name          # make demo installs them too
    for n, v, _ in reqs:
        assert pins[re.sub(r"[-_.]+", "-", n).lower()] == v, n
    heavy = {"torch", "robosuite", "mujoco", "ray", "ros-jazzy-rclpy", "matplotlib"}
    assert not heavy & set(base) and not heavy & set(core)
    # the guard's table names extras the wheel has, for commands the CLI has
    from actsync_ros.cli.extras import COMMAND_EXTRAS, EXTRA_MODULES
    from actsync_ros.cli.main import build_parser

    commands = build_parser()._subparsers._group_actions[0].choices  # type: ignore[union-attr]
    assert set(COMMAND_EXTRAS) <= set(commands)
    assert {x for v in COMMAND_EXTRAS.values() for x in v} <= set(EXTRA_MODULES) <= extras


def test_fresh_venv_without_extras_audits_every_offline_format(venv, tmp_path):
    py = str(venv / "bin" / "python")
    where = subprocess.run([py, "-c", "import importlib.util as u, actsync_ros; "
                            "print(actsync_ros.__file__); "
                            "print([m for m in ('torch', 'rclpy', 'robosuite', 'ray') "
                            "if u.find_spec(m)])"],
                           capture_output=True, text=True, cwd=tmp_path, env=_env())
    assert where.returncode == 0, where.stderr
    module, heavy = where.stdout.splitlines()
    assert module.startswith(str(venv)) and heavy == "[]"
    sample = subprocess.run([py, "-c", "from actsync_ros.data import sample_path; "
                             "print(sample_path())"], capture_output=True, text=True,
                            cwd=tmp_path, env=_env()).stdout.strip()
    assert sample.startswith(str(venv))

    # absolute targets from 120 synthetic demos: their clean estimate is 0 at any version of
    # the audit (the 25-demo sample's own target estimate is -7, too weak a reference)
    S, A = absolute_target_episodes(synthetic_corpus(120, seed=7))
    inputs = {
        "bundled sample": (sample, 0),
        "robomimic": (str(write_corpus(tmp_path / "s.hdf5",
                                       label_shift(synthetic_corpus(120, seed=7), 3))), -3),
        **{f"lerobot {v}": (str(write_lerobot(tmp_path / f"lr{v}", *_shift(S, A, 2), fps=20,
                                              version=v)), -2) for v in ("v2.1", "v3.0")},
    }
    st, cm = synth(seed=1, latency_s=0.15)
    for container, name in (("mcap", "ros2-mcap"), ("bare-mcap", "b.mcap"),
                            ("sqlite3", "ros2-sqlite3"), ("ros1", "b.bag")):
        bag = write(tmp_path / name, container,
                    {"/arm/eef_pose": (POSE, st, True), "/arm/cmd": (TWIST, cm, True)})
        inputs[container] = (str(bag), 3)
    for what, (path, want) in inputs.items():
        r = _actsync(venv, tmp_path, "audit", path, "--json", "-")
        assert r.returncode == 0, f"{what}: {r.stderr[-2000:]}"
        assert json.loads(r.stdout)["shift"] == want, what
    html = tmp_path / "report.html"
    r = _actsync(venv, tmp_path, "audit", inputs["mcap"][0], "--html", str(html))
    assert r.returncode == 0, r.stderr
    assert html.read_text().lstrip().lower().startswith("<!doctype html")


@pytest.mark.parametrize("argv, extra", [
    (["validate", "--dataset", "d.hdf5", "--shift", "3", "-o", "val"], "learn and sim extras"),
    (["monitor"], "ros extra"),
    (["monitor", "--ros-args", "-p", "window_s:=5.0"], "ros extra"),
    (["dashboard", "--port", "0"], "dashboard extra"),
    (["sim-teleop", "--help"], "ros and sim extras"),
    (["generate", "--task", "Lift", "--demos", "1", "-o", "g.hdf5"], "sim extra"),
    (["audit", "x.hdf5", "--engine", "ray"], "ray extra"),
    # the ROS executables (ros2 run actsync_ros ...)
    (["/monitor", "--ros-args", "-p", "window_s:=5.0"], "ros extra"),
    (["/dashboard", "--port", "0"], "dashboard extra"),
    (["/sim_teleop"], "ros and sim extras"),
])
def test_a_missing_extra_is_one_line_naming_it(venv, tmp_path, argv, extra):
    if argv[0].startswith("/"):
        r = subprocess.run([str(venv / "bin" / argv[0][1:]), *argv[1:]], capture_output=True,
                           text=True, timeout=300, cwd=tmp_path, env=_env())
    else:
        r = _actsync(venv, tmp_path, *argv)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and f"needs the {extra}: pip install 'actsync_ros[" in lines[0]
    assert not any(tmp_path.iterdir())  # nothing written
