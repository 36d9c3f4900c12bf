"""`hf://datasets/ORG/NAME` inputs: found in LeRobot's root or the hub cache's newest snapshot
on this disk, never on the network; a missing dataset is one line with the download command."""
from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from actsync_ros import load
from actsync_ros.io import ReaderError
from actsync_ros.io.hf_cache import resolve_hf
from actsync_ros.io.lerobot_write import absolute_target_episodes, write_lerobot
from test.conftest import ROOT
from test.io.test_lerobot import NAMES, _shift

LIFT = ROOT / "actsync_ros" / "data" / "lift_sample.hdf5"
URI = "hf://datasets/lab/lift"


def _shifted(k: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The bundled Lift demos as absolute targets, labels shifted by k (a_t <- a_{t+k})."""
    return _shift(*absolute_target_episodes(load(LIFT, state_keys=["robot0_eef_pos",
                                                                   "robot0_gripper_qpos"])), k)


@pytest.fixture(scope="module")
def datasets(tmp_path_factory: pytest.TempPathFactory) -> dict[int, Path]:
    root = tmp_path_factory.mktemp("made")
    out = {}
    for k in (2, -3):
        S, A = _shifted(k)
        out[k] = write_lerobot(root / f"k{k}", S, A, fps=20, version="v3.0",
                               state_names=NAMES, action_names=NAMES)
    return out


def _copy(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


def _audit(uri: str, env: dict[str, str], *extra: str) -> subprocess.CompletedProcess[str]:
    full = {k: v for k, v in os.environ.items()
            if not k.startswith(("HF_", "HUGGINGFACE_", "XDG_CACHE"))}
    full.update(env, PYTHONWARNINGS="ignore")
    return subprocess.run([sys.executable, "-m", "actsync_ros", "audit", uri, *extra],
                          capture_output=True, text=True, timeout=120, cwd=ROOT, env=full)


def test_lerobot_home_is_read_and_the_report_names_the_uri(tmp_path, datasets):
    _copy(datasets[2], tmp_path / "lr" / "lab" / "lift")
    r = _audit(URI, {"HF_LEROBOT_HOME": str(tmp_path / "lr"),
                     "HF_HOME": str(tmp_path / "empty")}, "--json", "-")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["shift"] == -2 and doc["inputs"] == [URI]


def test_lerobot_home_defaults_to_hf_home_lerobot(tmp_path, datasets):
    home = _copy(datasets[2], tmp_path / "hfhome" / "lerobot" / "lab" / "lift")
    assert resolve_hf(URI, {"HF_HOME": str(tmp_path / "hfhome")}) == home
    xdg = _copy(datasets[2], tmp_path / "xdg" / "huggingface" / "lerobot" / "lab" / "lift")
    assert resolve_hf(URI, {"XDG_CACHE_HOME": str(tmp_path / "xdg")}) == xdg


def _hub(root: Path, snaps: dict[str, Path], main: str | None) -> Path:
    repo = root / "datasets--lab--lift"
    for i, (rev, src) in enumerate(snaps.items()):
        snap = _copy(src, repo / "snapshots" / rev)
        os.utime(snap, (1_000_000 + i * 1000, 1_000_000 + i * 1000))  # later ones newer
    if main is not None:
        (repo / "refs").mkdir(parents=True)
        (repo / "refs" / "main").write_text(main)
    return repo


def test_hub_cache_snapshot_named_by_refs_main_wins_over_a_newer_one(tmp_path, datasets):
    repo = _hub(tmp_path / "hub", {"aaa111": datasets[-3], "bbb222": datasets[2]}, "aaa111")
    env = {"HF_HUB_CACHE": str(tmp_path / "hub"), "HF_LEROBOT_HOME": str(tmp_path / "none")}
    assert resolve_hf(URI, env) == repo / "snapshots" / "aaa111"
    r = _audit(URI, env, "--json", "-")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["shift"] == 3


def test_hub_cache_without_refs_takes_the_newest_snapshot(tmp_path, datasets):
    repo = _hub(tmp_path / "hf" / "hub", {"aaa111": datasets[-3], "bbb222": datasets[2]},
                None)
    env = {"HF_HOME": str(tmp_path / "hf")}   # hub cache default: $HF_HOME/hub
    assert resolve_hf(URI, env) == repo / "snapshots" / "bbb222"
    r = _audit(URI, env, "--json", "-")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["shift"] == -2


def test_lerobot_home_comes_before_the_hub_cache(tmp_path, datasets):
    _hub(tmp_path / "hub", {"aaa111": datasets[-3]}, "aaa111")
    home = _copy(datasets[2], tmp_path / "lr" / "lab" / "lift")
    assert resolve_hf(URI, {"HF_HUB_CACHE": str(tmp_path / "hub"),
                            "HF_LEROBOT_HOME": str(tmp_path / "lr")}) == home


def test_missing_dataset_is_one_line_with_the_download_command(tmp_path):
    r = _audit("hf://datasets/lab/absent", {"HF_HOME": str(tmp_path)})
    assert r.returncode == 2 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr
    assert "hf download lab/absent --repo-type dataset" in lines[0]
    assert str(tmp_path / "lerobot" / "lab" / "absent") in lines[0]
    assert str(tmp_path / "hub" / "datasets--lab--absent") in lines[0]


@pytest.mark.parametrize("uri", ["hf://models/lab/lift", "hf://datasets/lab",
                                 "hf://datasets/lab/lift/extra", "hf://datasets/../lift"])
def test_other_forms_are_refused_in_one_line(uri):
    with pytest.raises(ReaderError, match=r"expected hf://datasets/ORG/NAME"):
        resolve_hf(uri, {})
    r = _audit(uri, {})
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_an_output_inside_the_cached_dataset_is_refused(tmp_path, datasets):
    home = _copy(datasets[2], tmp_path / "lr" / "lab" / "lift")
    r = _audit(URI, {"HF_LEROBOT_HOME": str(tmp_path / "lr")}, "--json",
               str(home / "report.json"))
    assert r.returncode == 2 and "inside the input directory" in r.stderr
    assert not (home / "report.json").exists()


def test_resolving_and_reading_opens_no_socket(tmp_path, datasets, monkeypatch):
    _hub(tmp_path / "hub", {"aaa111": datasets[2]}, "aaa111")
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path / "hub"))
    monkeypatch.setenv("HF_LEROBOT_HOME", str(tmp_path / "none"))

    def refuse(*args: object, **kw: object) -> None:
        raise AssertionError("a network connection was attempted")

    monkeypatch.setattr(socket.socket, "connect", refuse)
    monkeypatch.setattr(socket, "create_connection", refuse)
    corpus = load(URI)
    assert corpus.n_episodes == 25 and corpus.period_s == pytest.approx(0.05)


def test_repair_takes_the_uri_and_writes_a_dataset_beside_it(tmp_path, datasets):
    env = {"HF_LEROBOT_HOME": str(tmp_path / "lr")}
    _copy(datasets[2], tmp_path / "lr" / "lab" / "lift")
    full = {k: v for k, v in os.environ.items() if not k.startswith("HF_")}
    full.update(env, PYTHONWARNINGS="ignore")
    out = tmp_path / "fixed"
    r = subprocess.run([sys.executable, "-m", "actsync_ros", "repair", URI, str(out),
                        "--shift", "-2", "--force"], capture_output=True, text=True,
                       timeout=120, cwd=ROOT, env=full)
    assert r.returncode == 0, r.stderr
    assert json.loads(_audit(str(out), env, "--json", "-").stdout)["shift"] == 0
