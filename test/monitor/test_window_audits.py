"""The live window audit gives the results it gave before it was made faster: every audit of
a replayed stream (a fast jittered state stream, dropped ticks, a silence, a publisher
restart, a reset) against the outcomes recorded then (``window_replay.py``)."""
from __future__ import annotations

import json
import math
from typing import Any

import pytest

from .window_replay import CASES, GOLDEN, outcomes


def _same(got: Any, want: Any, where: str) -> None:
    """Equal, floats to 1e-9 relative (the core's promise for its scores); a mapping may
    have keys added since (a new report entry), none taken away."""
    if isinstance(want, float) and isinstance(got, (int, float)):
        assert math.isclose(got, want, rel_tol=1e-9, abs_tol=1e-12) or (
            math.isnan(got) and math.isnan(want)), f"{where}: {got!r} != {want!r}"
    elif isinstance(want, dict):
        assert isinstance(got, dict) and set(want) <= set(got), f"{where}: keys missing"
        for k in want:
            _same(got[k], want[k], f"{where}.{k}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), f"{where}: lengths differ"
        for i, (g, w) in enumerate(zip(got, want)):
            _same(g, w, f"{where}[{i}]")
    else:
        assert got == want, f"{where}: {got!r} != {want!r}"


@pytest.mark.parametrize("case", sorted(CASES))
def test_every_audit_of_a_replayed_stream_is_as_recorded(case: str) -> None:
    want = json.loads(GOLDEN.read_text())[case]
    got = outcomes(case)
    assert len(got) == len(want)
    assert sum(w["report"] is not None for w in want) >= 10    # the stream gets audited
    for i, (g, w) in enumerate(zip(got, want)):
        _same(g, w, f"{case} audit {i}")


def test_the_rows_a_window_samples_give_what_every_row_gives() -> None:
    """Sampling a fast stream at the grid from ``rows_read``'s rows: the same values and the
    same coverage, bit for bit, with silences, jitter, grid points outside the stream and
    grid points on a sample."""
    import numpy as np

    from actsync_ros.io.grid import sample_all
    from actsync_ros.monitor.window import rows_read

    rng = np.random.default_rng(3)
    for trial in range(30):
        n = int(rng.integers(50, 3000))
        t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, n)) + float(rng.uniform(0.0, 0.05))
        t[n // 3:] += 0.2 * (trial % 2)                      # a silence in half the trials
        x = rng.normal(size=(n, 3)).cumsum(axis=0)
        times = np.sort(np.r_[np.arange(-0.02, t[-1] + 0.05, 0.02),
                              rng.choice(t, 5, replace=False)])   # some exactly on a sample
        gap = 0.06 if trial % 3 else 0.001
        full, _ = sample_all(times, [(t, x)], gap)
        less, _ = sample_all(times, [rows_read(t, x, times)], gap)
        assert len(rows_read(t, x, times)[0]) < n or n <= 2 * len(times) + 2
        assert np.array_equal(full.covered, less.covered)
        assert full.values is not None and less.values is not None
        assert np.array_equal(full.values, less.values)


def test_an_audit_reports_its_cpu_time_beside_its_wall_time() -> None:
    """``audit_cpu_ms``: the audit thread's CPU time, never more than the wall time (to the
    clocks' read-out order), shown in the session's details beside ``audit_ms``."""
    from .streams import session_monitor
    from .window_replay import replay

    audits = replay(session_monitor(window_s=12.0))
    outcome, status = audits[-1]
    assert outcome.report is not None
    assert 0.0 < outcome.audit_cpu_ms <= outcome.audit_ms + 1.0
    assert float(status.values["audit_cpu_ms"]) == round(outcome.audit_cpu_ms, 2)
