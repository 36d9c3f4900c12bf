"""Change points between runs of constant shift: a shift that is invalid inside a prefix has
no defined rest, and no numpy warning reaches the user for it."""
from __future__ import annotations

import warnings

import numpy as np

from actsync_ros.core import audit
from actsync_ros.core.segments import best_split
from actsync_ros.core.synthetic import synthetic_corpus


def test_best_split_with_invalid_shifts_warns_nothing_and_skips_undefined_rests():
    cost = np.ones((10, 3))
    cost[2, 0] = np.inf  # shift -1 invalid on one episode: its rest after step 2 is undefined
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = best_split(cost, np.array([-1, 0, 1]), 0, 10, 2)
    # after step 2 the rest of shift -1 is undefined (inf - inf): only the split at 2 counts
    assert got is not None and got[0] == 2
    cost = np.ones((10, 3))
    cost[:5, 0] = 0.0  # shift -1 fits the first five episodes, +1 the rest
    cost[5:, 2] = 0.0
    cost[7, 1] = np.inf  # and shift 0 is invalid on episode 7
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = best_split(cost, np.array([-1, 0, 1]), 0, 10, 2)
    assert got == (5, -1, 1, 5.0)


def test_twelve_step_demos_audit_without_a_runtime_warning():
    c = synthetic_corpus(25, seed=1)
    c = c.with_episodes([e.cut(0, 11, e.actions[:12]) for e in c.episodes])
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        report = audit(c)
    assert report.decision in ("clean", "repair", "inspect", "warn", "abstain")
