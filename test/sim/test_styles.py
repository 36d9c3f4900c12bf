"""Operator styles: a task's own ranges bound the values drawn, field by field."""
from __future__ import annotations

import numpy as np
import pytest

from actsync_ros.sim.env import SimError
from actsync_ros.sim.experts import CanExpert, LiftExpert, Style


def test_task_ranges_bound_the_style_and_keep_the_stream() -> None:
    ranges = {"min_speed": (0.75, 0.95), "grasp_offset_z": (-0.02, -0.01)}
    a, b = np.random.default_rng(3), np.random.default_rng(3)
    plain, own = Style.draw(a), Style.draw(b, ranges)
    assert 0.75 <= own.min_speed <= 0.95 and -0.02 <= own.grasp_offset[2] <= -0.01
    assert own.min_speed != plain.min_speed
    # the fields without their own range are the same draws, and so is what follows
    assert own.cruise == plain.cruise and own.release_height == plain.release_height
    assert a.random() == b.random()
    assert Style.draw(np.random.default_rng(3), {"dwell": (1, 2)}).dwell == 1


def test_unknown_style_field_is_refused() -> None:
    with pytest.raises(SimError, match="unknown style field.*speed"):
        Style.draw(np.random.default_rng(0), {"speed": (0.0, 1.0)})


def test_can_operator_comes_down_at_speed() -> None:
    for seed in range(20):
        can = CanExpert(np.random.default_rng([seed, 1])).style
        lift = LiftExpert(np.random.default_rng([seed, 1])).style
        assert 0.75 <= can.min_speed <= 0.95 and can.dwell == 1
        assert 0.4 <= lift.min_speed <= 0.65 and 1 <= lift.dwell <= 3
