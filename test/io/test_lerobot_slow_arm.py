"""A 30 fps LeRobot v3.0 dataset of a slow arm whose state follows its targets 25 frames late,
past the default range (0.5 s = 15 frames), audited through the real command line: the
search widens itself, finds the lag and is confident; a given range is kept as given."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from actsync_ros.io.lerobot_write import write_lerobot
from test.builders import slow_arm_episodes
from test.conftest import run_cli

NAMES = [f"arm_joint_{i}" for i in range(1, 8)]
DELAY = 25


def _write(root: Path, S: list[np.ndarray], A: list[np.ndarray]) -> Path:
    return write_lerobot(root, S, A, fps=30, version="v3.0", state_names=NAMES,
                         action_names=NAMES)


def _audit(path: Path, *extra: str) -> dict:  # type: ignore[type-arg]
    proc = run_cli("audit", str(path), "--json", "-", *extra)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)  # type: ignore[no-any-return]


def _shifted(S: list[np.ndarray], A: list[np.ndarray], k: int
             ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The label shift k on per-frame arrays: a_t <- a_{t+k}, trimmed."""
    lo = max(0, -k)
    return ([s[lo:len(a) - max(0, k)] for s, a in zip(S, A)],
            [a[lo + k:len(a) - max(0, k) + k] for a in A])


@pytest.fixture(scope="module")
def arm() -> tuple[list[np.ndarray], list[np.ndarray]]:
    return slow_arm_episodes(40, DELAY, seed=3)


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory, arm) -> dict:  # type: ignore[no-untyped-def, type-arg]
    return _audit(_write(tmp_path_factory.mktemp("slow") / "ds", *arm))


def test_the_default_search_widens_and_finds_the_slow_arm(base):
    assert base["search"]["initial_max_shift"] == 15 and base["search"]["widened"]
    assert not base["search"]["at_edge"]
    assert base["max_shift"] == base["search"]["max_shift"] >= 30
    assert base["max_shift_s"] == pytest.approx(base["max_shift"] / 30)
    assert abs(base["shift"] + DELAY) <= 1 and base["action_model"] == "target"
    assert base["confidence"] >= 0.05 and base["decision"] != "abstain"
    assert 0 <= base["confidence_paper"] <= base["confidence"] + 1e-6


@pytest.mark.parametrize("k", [-4, -2, 2, 4])
def test_injected_shifts_move_the_estimate_exactly(tmp_path, arm, base, k):
    assert _audit(_write(tmp_path / "ds", *_shifted(*arm, k)))["shift"] == base["shift"] - k


def test_a_circular_shift_control_abstains(tmp_path, arm):
    S, A = arm
    rng = np.random.default_rng(5)
    rolled = [np.roll(a, int(rng.integers(40, len(a) - 40)), axis=0) for a in A]
    r = _audit(_write(tmp_path / "ds", S, rolled))
    assert r["decision"] == "abstain" and r["search"]["widened"]


def test_a_given_range_is_kept_and_an_edge_estimate_says_to_widen(tmp_path, arm):
    r = _audit(_write(tmp_path / "ds", *arm), "--max-shift-s", "0.5", "--action-model",
               "target")
    assert r["search"] == {"initial_max_shift": 15, "max_shift": 15, "widened": False,
                           "at_edge": True}
    assert r["decision"] == "abstain"   # the estimate, or its peak, reaches -15
    assert "at the search edge: widen with --max-shift-s" in r["reasons"][0]
