"""What an operator reads: one line and a short, fixed, rounded set of keys per session on
/diagnostics; the session's full detail on /actsync/report."""
from __future__ import annotations

import json
import re

import pytest

from actsync_ros.ros.diagnostics import (OPTIONAL_KEYS, STATUS_KEYS, details, report_message,
                                         status_values, to_array, to_status)
from actsync_ros.monitor.session import WARN, SessionMonitor, SessionResult

from ..monitor.streams import session_monitor, teleop

CONTRACT = ("shift_frames", "shift_s", "confidence", "decision", "window_samples")


def _audited(lead: int = 2) -> tuple[SessionMonitor, SessionResult]:
    mon = session_monitor()
    for e in teleop(3, 12.0, lead=lead):
        mon.ingest(e.role, e.stamp, e.value, e.stamp + 0.003, e.stamp)  # received 3 ms late
    res = mon.evaluate(12.0, 12.0)
    assert res.report is not None          # a fresh audit
    return mon, res


def test_a_status_has_the_fixed_keys_in_order_and_one_line() -> None:
    _, res = _audited()
    st = to_status(res)
    keys = [kv.key for kv in st.values]
    assert keys == list(STATUS_KEYS) + list(OPTIONAL_KEYS)   # no channels in this session
    assert set(CONTRACT) <= set(keys)
    assert len(keys) <= 24 < len(res.values)            # the rest is detail, not status
    assert "\n" not in st.message
    assert (st.name, st.hardware_id, st.level) == ("actsync: arm", "arm", bytes([WARN]))
    vals = {kv.key: kv.value for kv in st.values}
    assert st.message.startswith("commands lead the state by 2 frames (100 ms), held-out loss ")
    assert (vals["shift_frames"], vals["shift_s"], vals["decision"]) == ("-2", "-0.1", "repair")
    assert vals["window_shift_frames"] == "-2" and float(vals["evidence_s"]) > 4
    # transport health: 40 Hz state, 20 Hz commands, each message 3 ms after its header stamp
    assert (vals["state_rate_hz"], vals["command_rate_hz"]) == ("40", "20")
    assert (vals["stamp_latency_ms"], vals["stamp_latency_p95_ms"]) == ("3", "3")
    assert (vals["dropped"], vals["gaps"]) == ("0", "0")
    # the latency is the sub-frame shift's: within 0.6 frame of the integer one
    assert re.fullmatch(r"-?\d+(\.\d{1,2})?", vals["shift_subframe"])
    assert abs(float(vals["shift_subframe"]) + 2) < 0.6
    assert re.fullmatch(r"-?\d+(\.\d)?", vals["latency_ms"])
    assert float(vals["latency_ms"]) == pytest.approx(float(vals["shift_subframe"]) * 50, abs=0.5)
    assert re.fullmatch(r"0\.\d{1,3}", vals["confidence"])
    assert re.fullmatch(r"\d+(\.\d)?", vals["window_s"]) and re.fullmatch(
        r"\d+(\.\d)?", vals["audit_ms"])
    assert (vals["state_dropped"], vals["command_dropped"], vals["resets"]) == ("0", "0", "0")


def test_values_are_rounded_to_what_they_can_mean() -> None:
    raw = {"shift_frames": "-3", "shift_s": "-0.15000000000000002", "confidence": "0.512345",
           "decision": "inspect", "window_samples": "1188",
           "window_span_s": "59.39999985694885", "audit_ms": "9.876543",
           "state_received": "1205", "state_accepted": "1190", "command_received": "600",
           "command_accepted": "598", "resets": "1", "last_confident_shift": "-3"}
    assert status_values(raw) == {
        "shift_frames": "-3", "shift_s": "-0.15", "latency_ms": "-150", "confidence": "0.512",
        "decision": "inspect", "window_samples": "1188", "window_s": "59.4", "reason": "",
        "last_confident_shift": "-3", "audit_ms": "9.9", "state_dropped": "15",
        "command_dropped": "2", "resets": "1", "window_shift_frames": "n/a",
        "evidence_s": "n/a", "state_rate_hz": "n/a", "command_rate_hz": "n/a",
        "stamp_latency_ms": "n/a", "stamp_latency_p95_ms": "n/a", "dropped": "0", "gaps": "0"}


def test_no_audit_yet_reads_n_a_not_a_number() -> None:
    vals = status_values({"shift_frames": "n/a", "shift_s": "n/a", "confidence": "n/a",
                          "decision": "none", "window_samples": "0"})
    assert [vals[k] for k in ("shift_frames", "shift_s", "latency_ms", "confidence",
                              "window_s", "state_dropped")] == ["n/a"] * 6


def test_a_sub_frame_estimate_sets_the_latency_and_is_shown() -> None:
    vals = status_values({"shift_frames": "-2", "shift_s": "-0.1", "period_s": "0.05",
                          "shift_subframe": "-1.73219", "confidence": "0.4"})
    assert (vals["shift_subframe"], vals["latency_ms"]) == ("-1.73", "-86.6")


def test_channel_values_follow_the_fixed_keys_rounded_in_report_order() -> None:
    vals = status_values({"shift_frames": "0", "shift_s": "0", "period_s": "0.05",
                          "shift_subframe": "0.0213", "channel.arm.shift": "0",
                          "channel.gripper.shift": "-3",
                          "channel.gripper.shift_subframe": "-2.634",
                          "channel.gripper.confidence": "0.51234",
                          "channel.gripper.decision": "inspect"})
    assert list(vals.items())[len(STATUS_KEYS):] == [
        ("shift_subframe", "0.02"), ("channel.arm.shift", "0"),
        ("channel.arm.latency_ms", "0"), ("channel.gripper.shift", "-3"),
        ("channel.gripper.shift_subframe", "-2.63"), ("channel.gripper.latency_ms", "-131.7"),
        ("channel.gripper.confidence", "0.512"), ("channel.gripper.decision", "inspect")]
    assert vals["latency_ms"] == "1.1"


def test_details_go_to_the_report_typed_and_rounded() -> None:
    _, res = _audited()
    rep = json.loads(report_message(res).data)
    assert rep["schema"] == "actsync.audit/1" and rep["session"] == "arm"
    d = rep["details"]
    assert d["state_non_finite"] == 0 and d["command_stamp_source"] == "header"
    assert d["last_confident_final"] in (True, False)
    assert isinstance(d["window_span_s"], float) and len(repr(d["window_span_s"])) <= 8
    assert details({"x": "59.39999985694885", "y": "0.050000001", "z": "1797157521.44",
                    "n": "12", "b": "False", "s": "header", "nan": "nan"}) == {
        "x": 59.4, "y": 0.05, "z": 1797157521.0, "n": 12, "b": False, "s": "header",
        "nan": "nan"}


@pytest.mark.parametrize("n", [1, 3])
def test_an_array_carries_one_status_per_session(n: int) -> None:
    _, res = _audited()
    arr = to_array([res._replace(name=f"s{i}") for i in range(n)], _stamp())
    assert [s.name for s in arr.status] == [f"actsync: s{i}" for i in range(n)]


def _stamp() -> object:
    from builtin_interfaces.msg import Time

    return Time(sec=5, nanosec=0)
