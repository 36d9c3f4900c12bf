"""One session's logic without DDS: blocks on the command grid, validation, verdicts."""
from __future__ import annotations

import numpy as np
import pytest

from actsync_ros.monitor.session import ERROR, STALE, WARN, SessionMonitor
from actsync_ros.monitor.window import window_corpus

from .streams import session_monitor, teleop


def _feed(mon: SessionMonitor, events: list, wall: float = 0.0, offset: float = 0.0) -> None:
    for e in events:
        mon.ingest(e.role, e.stamp + offset, e.value, e.stamp + offset, wall)


def _arrays(events: list) -> tuple[np.ndarray, ...]:
    st = [e for e in events if e.role == "state"]
    cm = [e for e in events if e.role == "command"]
    return (np.array([e.stamp for e in st]), np.array([e.value for e in st]),
            np.array([e.stamp for e in cm]), np.array([e.value for e in cm]))


def test_window_is_cut_into_blocks_on_the_command_grid() -> None:
    w = window_corpus(*_arrays(teleop(0, 10.0)), period_s=0.05, block_steps=40, min_blocks=2)
    assert w.corpus is not None and w.n_blocks == 4
    ep = w.corpus.episodes[0]
    assert ep.actions.shape == (40, 6) and ep.states["state"].shape == (41, 3)
    assert np.allclose(np.diff(ep.timestamps), 0.05)


def test_a_silence_splits_the_window() -> None:
    ev = [e for e in teleop(0, 12.0) if not 5.0 <= e.stamp < 7.0]
    w = window_corpus(*_arrays(ev), period_s=0.05, block_steps=40, min_blocks=2)
    assert w.n_blocks == 4  # 100 + 100 steps around the gap, no block straddles it
    assert all(np.diff(e.timestamps).max() < 0.06 for e in w.corpus.episodes)


def test_too_little_data_says_so() -> None:
    w = window_corpus(*_arrays(teleop(0, 3.0)), period_s=0.05, block_steps=40, min_blocks=4)
    assert w.corpus is None and w.reason == "collecting data: 1 of 4 blocks of 40 steps"


def test_a_confirmed_change_of_shift_is_an_error() -> None:
    mon = session_monitor()
    ev = teleop(0, 40.0, lead=[(0.0, 0), (20.0, 4)])
    results = []
    for hi in np.arange(0.5, 40.01, 0.5):          # one audit per 0.5 s of stream
        _feed(mon, [e for e in ev if hi - 0.5 <= e.stamp < hi], wall=hi)
        results.append((hi, mon.evaluate(hi, 0.0)))
    before = [r for t, r in results if t < 20.0]
    assert all(r.level != ERROR for r in before)
    assert before[-1].values["last_confident_shift"] == "0"
    assert before[-1].values["last_confident_final"] == "True"
    errors = [(t, r) for t, r in results if r.level == ERROR]
    assert errors, "the change was not reported"
    t_err, first = errors[0]
    assert 20.0 < t_err < 20.0 + 2 * mon.config.window_s
    assert first.message.startswith("shift changed from +0 to -4; now: ")
    assert first.report is not None and first.report["shift"] == -4
    # the ERROR holds for one window (change_hold_s), then the new shift stands
    assert all(r.level == ERROR for t, r in results if t_err <= t < t_err + mon.config.hold_s)
    assert results[-1][1].level == WARN and results[-1][1].values["shift_frames"] == "-4"


def test_a_change_inside_the_window_raises_the_same_alarm_naming_the_segments() -> None:
    # 16-step blocks: a 30 s window holds 37, enough for the audit to split it into runs
    mon = session_monitor(window_s=30.0, block_steps=16, max_shift=4)
    ev = teleop(0, 44.0, lead=[(0.0, 0), (16.0, 3)])
    results = []
    for hi in np.arange(2.0, 44.01, 2.0):
        _feed(mon, [e for e in ev if hi - 2.0 <= e.stamp < hi], wall=hi)
        results.append((hi, mon.evaluate(hi, 0.0)))
    assert all(r.level != ERROR for t, r in results if t <= 16.0)
    errors = [(t, r) for t, r in results if r.level == ERROR]
    assert errors, "the change inside the window was not reported"
    t_err, first = errors[0]
    assert 16.0 < t_err < 16.0 + mon.config.window_s
    assert first.message.startswith(
        "shift changed from +0 to -3 within the window (segments +0, -3); now: latency "
        "changes within the window: shift +0 then -3 frames")
    assert first.values["segment_shifts"] == "+0 -3" and first.report is not None
    assert len(first.report["segments"]) == 2
    # one alarm, held (not raised again while the change stays in the window)
    assert {r.message.split(";")[0] for _, r in errors} == {
        "shift changed from +0 to -3 within the window (segments +0, -3)"}
    assert all(r.level == ERROR for t, r in results if t >= t_err)
    assert results[-1][1].values["last_confident_shift"] == "-3"
    assert results[-1][1].values["segments"] == "1"      # the old latency slid out


def test_bad_messages_are_counted_and_skipped() -> None:
    mon = session_monitor()
    assert mon.ingest("state", 1.0, np.array([1.0, 2.0, 3.0]), 0.0, 0.0)
    assert not mon.ingest("state", 1.1, np.array([np.nan, 2.0, 3.0]), 0.0, 0.0)
    assert not mon.ingest("state", 1.2, np.zeros(0), 0.0, 0.0)
    assert not mon.ingest("state", 1.3, np.zeros(4), 0.0, 0.0)
    assert not mon.ingest("state", 0.9, np.zeros(3), 0.0, 0.0)   # slightly late: skipped
    c = mon.counts["state"]
    assert (c.received, c.accepted, c.non_finite, c.empty, c.wrong_length, c.out_of_order) == (
        5, 1, 1, 1, 1, 1)
    assert mon.ingest("state", -5.0, np.zeros(3), 0.0, 0.0) and mon.resets == 1  # jump back


def test_silence_is_stale_then_recovers() -> None:
    mon = session_monitor(stale_after_s=2.0)
    assert mon.evaluate(0.0, 0.0).level == STALE
    _feed(mon, teleop(0, 10.0, lead=2), wall=1.0)
    assert mon.evaluate(2.0, 0.0).level == WARN
    stale = mon.evaluate(3.5, 0.0)
    assert stale.level == STALE and stale.message.startswith("no messages on /s, /c for 2.5 s")
    _feed(mon, teleop(1, 1.0, lead=2), wall=4.0, offset=10.0)
    assert mon.evaluate(4.5, 0.0).level == WARN


@pytest.mark.parametrize("lead", [1, -2])
def test_sign_of_the_message(lead: int) -> None:
    mon = session_monitor()
    _feed(mon, teleop(3, 10.0, lead=lead))
    msg = mon.evaluate(0.0, 0.0).message
    assert msg.startswith(f"commands {'lead' if lead > 0 else 'lag'} the state by {abs(lead)} "
                          f"frame")


def test_short_runs_between_pauses_are_blocks_of_their_own() -> None:
    ev = [e for e in teleop(0, 16.0) if (e.stamp % 4.0) < 3.0]  # 60-step runs, 1 s pauses
    w = window_corpus(*_arrays(ev), period_s=0.05, block_steps=100, min_blocks=4,
                      min_run_steps=30)
    assert w.n_blocks == 4 and all(e.n_steps == 59 or e.n_steps == 60
                                   for e in w.corpus.episodes)
