"""One session's logic without DDS: blocks on the command grid, validation, verdicts."""
from __future__ import annotations

import numpy as np
import pytest

from actsync_ros.ros.session import ERROR, OK, STALE, WARN, SessionMonitor
from actsync_ros.ros.window import window_corpus

from .streams import session_monitor, teleop


def _feed(mon: SessionMonitor, events: list, wall: float = 0.0, offset: float = 0.0) -> None:
    for e in events:
        mon.ingest(e.role, e.stamp + offset, e.value, 0.0, wall)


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
    ev = teleop(0, 26.0, lead=[(0.0, 0), (15.0, 4)])

    def upto(lo: float, hi: float, wall: float) -> object:
        _feed(mon, [e for e in ev if lo <= e.stamp < hi], wall=wall)
        return mon.evaluate(wall, 0.0)

    first = upto(0.0, 10.0, 0.0)
    assert (first.level, first.values["shift_frames"]) == (OK, "0")
    assert upto(10.0, 10.5, 0.1).values["last_confident_shift"] == "0"  # seen twice: confirmed
    once = upto(10.5, 25.0, 0.2)
    assert (once.level, once.values["shift_frames"]) == (WARN, "-4")    # seen once: not yet
    res = upto(25.0, 25.5, 0.3)
    assert res.level == ERROR and res.message.startswith("shift changed from +0 to -4; now: "
                                                         "commands lead the state by 4 frames")
    assert res.report is not None and res.report["shift"] == -4
    later = upto(25.5, 26.0, 0.3 + mon.config.hold_s + 0.1)
    assert later.level == WARN  # the ERROR holds for one window, then the new shift stands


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
