"""When the monitor calls a shift confirmed, and when a new one is a change (ERROR).

Replays the bundled robosuite Lift demonstrations as sim_teleop's live streams (20 Hz, 1 s
pauses between ~3 s episodes) into the session logic: on such short windows single audits go
between the true shift and its neighbour for an audit or two, which must not raise "shift
changed", while a real latency change must.
"""
from __future__ import annotations

import numpy as np
import pytest

from actsync_ros.data import sample_path
from actsync_ros.eval.monitor_replay import (change_alarms, load_episodes, monitor_params,
                                             replay, teleop_stream)
from actsync_ros.monitor.session import ERROR

from .streams import session_monitor, teleop


@pytest.fixture(scope="module")
def episodes() -> list:
    return load_episodes(sample_path())


def _order(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.concatenate([rng.permutation(25), rng.permutation(25)])  # ~200 s of stream


@pytest.mark.parametrize("seed", [0, 1])
def test_a_steady_shift_raises_no_change_alarm(episodes: list, seed: int) -> None:
    events, _ = teleop_stream(episodes, _order(seed), lambda t: 2)
    rows = replay(events, monitor_params())
    assert change_alarms(rows) == []
    assert rows[-1]["last_confident_shift"] == "-2" and rows[-1]["last_confident_final"] == "True"
    # the per-audit estimate did wander: the votes, not luck, kept the alarm quiet
    confident = {r["window_shift_frames"] for r in rows
                 if r["window_decision"] in ("repair", "inspect")}
    assert "-2" in confident and len(confident) > 1


def test_a_latency_change_half_way_is_reported_once(episodes: list) -> None:
    order = _order(0)
    _, starts = teleop_stream(episodes, order, lambda t: 2)
    switch = starts[25]
    events, _ = teleop_stream(episodes, order, lambda t: 2 if t < switch else 4)
    rows = replay(events, monitor_params())
    alarms = change_alarms(rows)
    assert [m for _, m in alarms] == ["shift changed from -2 to -4"]
    assert switch < alarms[0][0] < switch + 2 * 30.0   # within two windows of the change
    assert rows[-1]["last_confident_shift"] == "-4"


def test_an_early_estimate_that_settles_as_the_window_fills_is_not_a_change(
        episodes: list) -> None:
    # in this order the first ~20 s of data say -3; a full window says -2, the true shift
    events, _ = teleop_stream(episodes, np.random.default_rng(1).permutation(25),
                              lambda t: 2)
    rows = replay(events, monitor_params())
    early = next(r for r in rows if r["last_confident_shift"] != "none")
    assert (early["last_confident_shift"], early["last_confident_final"]) == ("-3", "False")
    assert all(r["level"] != ERROR for r in rows)
    last = rows[-1]
    assert (last["last_confident_shift"], last["last_confident_final"]) == ("-2", "True")
    assert last["last_confident_note"] == "moved from -3 to -2 with more data"


def test_stamps_jumping_back_make_the_confirmed_shift_provisional_again() -> None:
    mon = session_monitor()
    events = teleop(0, 20.0, lead=2)
    for hi in np.arange(10.0, 20.01, 0.5):
        for e in [e for e in events if hi - (10.0 if hi == 10.0 else 0.5) <= e.stamp < hi]:
            mon.ingest(e.role, e.stamp, e.value, 0.0, hi)
        res = mon.evaluate(hi, hi)
    assert (res.values["last_confident_shift"], res.values["last_confident_final"]) == (
        "-2", "True")
    mon.ingest("command", 1.0, events[1].value, 0.0, 21.0)       # a bag replay loops
    after = mon.evaluate(21.0, 21.0).values
    assert (after["resets"], after["last_confident_final"]) == ("1", "False")
    assert after["last_confident_shift"] == "-2"                  # kept, as the last word
