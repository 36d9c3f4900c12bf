"""The live window's finer state grid: with the state sampled faster than the commands, the
window's blocks carry ``substates`` (the state between the control ticks), the same numbers
the bag reader gives, and the live audit searches the latency below one frame."""
from __future__ import annotations

import numpy as np
import pytest

from actsync_ros.io.grid import SUBFRAME_N
from actsync_ros.monitor.window import STATE_KEY, window_corpus

from .streams import PERIOD, ou, session_monitor


def streams(seed: int, seconds: float, latency: float, per_step: int = 10
            ) -> tuple[np.ndarray, ...]:
    """(t_state, x_state, t_cmd, x_cmd): an end effector moved by tanh(1.5 a_j) during
    period j, its pose ``per_step`` times a period; command j stamped ``latency`` periods
    after t_j."""
    rng = np.random.default_rng(seed)
    n = int(round(seconds / PERIOD))
    a = ou(rng, n, 6)
    move = np.repeat(0.02 / per_step * np.tanh(1.5 * a[:, :3]), per_step, axis=0)
    move += rng.normal(0, 5e-5, move.shape)
    x = np.array([0.4, 0.0, 1.0]) + np.vstack([np.zeros(3), np.cumsum(move[:-1], axis=0)])
    t0 = 50.0
    return (t0 + np.arange(n * per_step) * PERIOD / per_step, x,
            t0 + (np.arange(n) + latency) * PERIOD, a)


def test_fast_state_gives_blocks_substates_of_the_interpolated_stream() -> None:
    ts, xs, tc, xc = streams(0, 12.0, 1.3)
    w = window_corpus(ts, xs, tc, xc, period_s=PERIOD, block_steps=40, min_blocks=2)
    plain = window_corpus(ts, xs, tc, xc, period_s=PERIOD, block_steps=40, min_blocks=2,
                          n_sub=1)
    assert w.corpus is not None and w.n_sub == SUBFRAME_N and plain.n_sub == 1
    offsets = np.arange(SUBFRAME_N) * (PERIOD / SUBFRAME_N)
    for ep, flat in zip(w.corpus.episodes, plain.corpus.episodes):
        sub = ep.substates[STATE_KEY]
        assert sub.shape == (ep.n_steps + 1, SUBFRAME_N, 3) and flat.substates is None
        np.testing.assert_array_equal(sub[:, 0], ep.states[STATE_KEY])
        np.testing.assert_array_equal(ep.states[STATE_KEY], flat.states[STATE_KEY])
        grid = np.r_[ep.timestamps, ep.timestamps[-1] + PERIOD]
        fine = grid[:, None] + offsets
        inside = fine <= ts[-1]
        want = np.stack([np.interp(fine, ts, xs[:, i]) for i in range(3)], axis=-1)
        np.testing.assert_allclose(sub[inside], want[inside], rtol=0, atol=1e-12)
        # past the end of the stream: its last sample, never anything invented
        np.testing.assert_array_equal(sub[~inside], np.broadcast_to(xs[-1],
                                                                    sub[~inside].shape))


@pytest.mark.parametrize(("per_step", "n_sub"), [(1, 1), (2, SUBFRAME_N)])
def test_substates_need_two_state_samples_per_command(per_step, n_sub) -> None:
    w = window_corpus(*streams(1, 8.0, 0.0, per_step), period_s=PERIOD, block_steps=40,
                      min_blocks=2)
    assert w.corpus is not None and w.n_sub == n_sub
    assert all((e.substates is not None) is (n_sub > 1) for e in w.corpus.episodes)


def test_a_grid_over_the_row_cap_has_no_substates() -> None:
    ts, xs, tc, xc = streams(2, 8.0, 0.0)
    w = window_corpus(ts, xs, tc, xc, period_s=PERIOD, block_steps=40, min_blocks=2,
                      max_sub_rows=100)
    assert w.corpus is not None and w.n_sub == 1
    assert all(e.substates is None for e in w.corpus.episodes)


# --- end to end: needs the core's sub-frame search (report["shift_subframe"]) --------------

def test_live_audit_reports_a_sub_frame_shift() -> None:
    mon = session_monitor(window_s=30.0, subframe_n=10)   # the fine grid is opt-in live
    ts, xs, tc, xc = streams(3, 30.0, 1.6)
    events = sorted([(t, "state", x) for t, x in zip(ts, xs)]
                    + [(t, "command", x) for t, x in zip(tc, xc)], key=lambda e: e[0])
    for t, role, x in events:
        mon.ingest(role, t, x, 0.0, 0.0)
    report = mon.evaluate(0.0, 0.0).report
    assert report is not None and report["shift"] == 2
    assert report["shift_subframe"] == pytest.approx(1.6, abs=0.15)
