"""The monitor node in-process over real DDS: one run, many sessions, one behaviour per test.

Streams are published at twice real time (header stamps drive the window; STALE uses the wall
clock). Window 8 s, audits every 0.5 s (one per second of stream), STALE after 3 s of silence
(the pause of "flaky" is 5 s). On a loaded machine one audit of all sessions can take more than
a second, so the publisher of the header-stamped streams waits at each second of stream for a
status the node published since the previous one: the change detector, which counts audits,
sees as many as on an idle machine. The last statuses are awaited after the end.
"""
from __future__ import annotations

import json
import re
import threading
from typing import Any

import numpy as np
import pytest

from .conftest import (Collector, Stream, await_condition, publish_paced, running_monitor,
                       settle)
from ..monitor.streams import PERIOD, Event, teleop

rclpy = pytest.importorskip("rclpy")

POSE, TWIST, ARRAY = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TwistStamped",
                      "std_msgs/msg/Float64MultiArray")
SECONDS = 28.0
SPEED = 2.0
#: stream seconds the publisher may run ahead of the node's latest status
AUDIT_EVERY_S = 1.0
OK, WARN, ERROR, STALE = 0, 1, 2, 3


def _malformed(events: list[Event]) -> list[Event]:
    """Valid stream plus junk: NaN rows, empty commands, wrong-length states."""
    out = []
    for i, e in enumerate(events):
        out.append(e)
        if e.role == "state" and i % 9 == 0:
            out.append(e._replace(value=np.full(3, np.nan)))
        if e.role == "state" and i % 17 == 0:
            out.append(e._replace(value=np.ones(4)))
        if e.role == "command" and i % 13 == 0:
            out.append(e._replace(value=np.zeros(0)))
    return out


def _looped(events: list[Event], at: float) -> list[Event]:
    """Header stamps jump back by ``at`` seconds half way (a bag replay that loops)."""
    return [e if e.stamp < at else e._replace(stamp=e.stamp - at, at=e.stamp) for e in events]


SESSIONS: dict[str, dict[str, Any]] = {
    "lead3": dict(events=teleop(1, SECONDS, lead=3)),
    "zero": dict(events=teleop(2, SECONDS, lead=0)),
    "noise": dict(events=teleop(3, SECONDS, noise=True)),
    "change": dict(events=teleop(4, SECONDS, lead=[(0.0, 0), (10.0, 3)])),
    "flaky": dict(events=teleop(5, SECONDS, lead=2), pause=(6.0, 16.0)),
    "junk": dict(events=_malformed(teleop(6, SECONDS, lead=2)), types=(ARRAY, ARRAY),
                 header=False, period=0.0),
    "left": dict(events=teleop(7, SECONDS, lead=1), robot="dual"),
    "right": dict(events=teleop(8, SECONDS, lead=3), robot="dual"),
    "loop": dict(events=_looped(teleop(9, SECONDS, lead=2), 8.0)),
}


@pytest.fixture(scope="module")
def run() -> Collector:
    from rclpy.parameter import Parameter

    params = [Parameter("sessions", value=list(SESSIONS)),
              Parameter("window_s", value=8.0), Parameter("audit_period_s", value=0.5),
              Parameter("stale_after_s", value=3.0), Parameter("max_shift", value=8),
              Parameter("change_settle_s", value=2.0)]
    streams = []
    for name, spec in SESSIONS.items():
        st_type, cmd_type = spec.get("types", (POSE, TWIST))
        params += [Parameter(f"{name}.state_topic", value=f"/t/{name}/state"),
                   Parameter(f"{name}.state_type", value=st_type),
                   Parameter(f"{name}.command_topic", value=f"/t/{name}/cmd"),
                   Parameter(f"{name}.command_type", value=cmd_type),
                   Parameter(f"{name}.control_period_s", value=spec.get("period", PERIOD))]
        if "robot" in spec:
            params.append(Parameter(f"{name}.robot", value=spec["robot"]))
        streams.append(Stream(f"/t/{name}/state", st_type, f"/t/{name}/cmd", cmd_type,
                              spec["events"], spec.get("header", True), spec.get("pause")))
    with running_monitor(params, "test_publisher") as r:
        # a receive-stamped stream cannot wait for the audits (a wait is a gap in its stamps):
        # it keeps its own schedule, in a thread of its own
        free = [st for st in streams if not st.header]
        counts: list[int] = []
        side = threading.Thread(target=lambda: counts.append(
            publish_paced(r.helper, free, SPEED)))
        side.start()
        stamped = [st for st in streams if st.header]
        published = publish_paced(r.helper, stamped, SPEED, _audits_keep_up(r.collector))
        side.join()
        settle(r, published + sum(counts))
    return r.collector


def _audits_keep_up(col: Collector) -> Any:
    """A publish gate: at every ``AUDIT_EVERY_S`` of stream, wait until the node has published
    a status since the previous mark (its audits are wall-clock driven; a loaded machine runs
    them late, never fewer of them per second of stream than this)."""
    first = next(iter(SESSIONS))
    mark = {"at": AUDIT_EVERY_S, "seen": len(col.history(first))}

    def gate(at: float) -> None:
        if at < mark["at"]:
            return
        mark["at"] = at + AUDIT_EVERY_S
        seen = mark["seen"]
        await_condition(lambda: len(col.history(first)) > seen,
                        f"a status of the node after {at:.0f} s of stream", 120.0)
        mark["seen"] = len(col.history(first))

    return gate


def _last(run: Collector, name: str) -> tuple[int, str, dict[str, str]]:
    hist = run.history(name)
    assert hist, f"no status for {name}"
    return hist[-1]


def test_known_shift_is_found_with_warn_level(run: Collector) -> None:
    level, message, values = _last(run, "lead3")
    details = [json.loads(r) for r in run.reports if '"session": "lead3"' in r][-1]["details"]
    assert (level, values["shift_frames"], values["decision"]) == (WARN, "-3", "repair"), (
        message, {k: details.get(k) for k in ("evidence_s", "window_samples", "window_span_s",
                                              "window_decision", "period_s", "blocks")})
    assert values["window_shift_frames"] == "-3"
    assert "commands lead the state by 3 frames (150 ms)" in message
    assert float(values["shift_s"]) == pytest.approx(-0.15)
    # the state (40 Hz) is faster than the commands (20 Hz): a sub-frame estimate, and the
    # latency from it, both rounded to what they can mean
    sub, ms = values["shift_subframe"], values["latency_ms"]
    assert re.fullmatch(r"-?\d+(\.\d{1,2})?", sub) and abs(float(sub) + 3) < 0.6
    assert re.fullmatch(r"-?\d+(\.\d)?", ms)
    assert float(ms) == pytest.approx(float(sub) * PERIOD * 1000, abs=0.5)
    lo, hi = map(float, values["shift_interval"].split(".."))
    assert lo <= hi and 0 <= float(values["stability"]) <= 1
    audited = [h for h in run.history("lead3") if h[2]["decision"] != "none"]
    assert all(h[2]["shift_frames"] == "-3" for h in audited[2:])  # found within a few audits


def test_zero_shift_is_ok(run: Collector) -> None:
    level, message, values = _last(run, "zero")
    assert (level, values["shift_frames"], values["decision"]) == (OK, "0", "clean")
    assert message.startswith("aligned")


def test_white_noise_commands_are_a_weak_coupling_warn(run: Collector) -> None:
    # commands that do not drive the state: a persistent problem of the accumulated evidence,
    # not one abstaining window
    level, message, values = _last(run, "noise")
    assert (level, values["decision"]) == (WARN, "warn")
    details = [json.loads(r) for r in run.reports if '"session": "noise"' in r][-1]["details"]
    assert details["window_decision"] == "abstain"
    assert message.startswith("weak action-state coupling: the commands do not drive the state")


def test_mid_run_change_raises_error(run: Collector) -> None:
    hist = run.history("change")
    assert any(h[0] == OK and h[2]["shift_frames"] == "0" for h in hist)
    errors = [h for h in hist if h[0] == ERROR]
    assert errors and "shift changed from +0 to -3" in errors[-1][1]
    assert hist[-1][2]["last_confident_shift"] == "-3"


def test_silent_session_goes_stale_and_recovers(run: Collector) -> None:
    hist = run.history("flaky")
    levels = [h[0] for h in hist]
    first_stale = levels.index(STALE, next(i for i, lv in enumerate(levels) if lv != STALE))
    assert "no messages on /t/flaky/state, /t/flaky/cmd for" in hist[first_stale][1]
    assert levels[-1] == WARN and hist[-1][2]["shift_frames"] == "-2"


def test_malformed_messages_are_counted_and_skipped(run: Collector) -> None:
    # published on its own schedule, this stream may end before the others (and then go
    # STALE): its last report is the audit of all of it, with that audit's status
    last = [json.loads(r) for r in run.reports if '"session": "junk"' in r][-1]
    details = last["details"]
    assert (last["level"], details["shift_frames"]) == ("WARN", -2)
    _, _, values = _last(run, "junk")
    assert int(values["state_dropped"]) > 0 and int(values["command_dropped"]) > 0
    # the counters by cause are details: on /actsync/report, not on /diagnostics
    assert details["state_non_finite"] > 0 and details["state_wrong_length"] > 0
    assert details["command_empty"] > 0
    # no header: the receive time was used, and said so
    assert details["state_stamp_source"] == details["command_stamp_source"] == "receive"


def test_sessions_each_get_their_own_status(run: Collector) -> None:
    assert set(run.statuses) == set(SESSIONS)
    st = run.statuses["lead3"][-1]
    assert (st.name, st.hardware_id) == ("actsync: lead3", "lead3")


def test_sessions_of_one_robot_that_disagree_raise_error(run: Collector) -> None:
    for name in ("left", "right"):
        level, message, _ = _last(run, name)
        assert level == ERROR and "sessions of robot dual disagree (left -1, right -3)" in message


def test_time_going_backwards_resets_the_window(run: Collector) -> None:
    level, _, values = _last(run, "loop")
    assert int(values["resets"]) == 1
    assert (level, values["shift_frames"]) == (WARN, "-2")


def test_reports_carry_session_and_stamp(run: Collector) -> None:
    reports = [json.loads(r) for r in run.reports]
    mine = [r for r in reports if r["session"] == "lead3"]
    assert mine and mine[-1]["schema"] == "actsync.audit/1" and mine[-1]["shift"] == -3
    assert isinstance(mine[-1]["stamp"], float)
