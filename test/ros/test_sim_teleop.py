"""sim_teleop's label shift pairs step t with a_{t+K} and trims, like `actsync corrupt`."""
from __future__ import annotations

import numpy as np
import pytest

from actsync_ros.ros.sim_teleop import shifted_steps


@pytest.mark.parametrize("k", [0, 2, -3])
def test_label_shift_pairs_each_state_with_the_shifted_action(k: int) -> None:
    steps = [{"t": t, "action": np.array([float(t)])} for t in range(10)]
    pairs = list(shifted_steps(iter(steps), k))
    assert len(pairs) == 10 - abs(k)
    assert all(lab[0] == s["t"] + k for s, lab in pairs)
