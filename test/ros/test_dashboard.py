"""`actsync dashboard`: what it keeps per session, and the process as users start it, fed
real DiagnosticArrays over DDS and read over HTTP (the page itself: test_dashboard_browser)."""
from __future__ import annotations

import json
import re
import signal
import socket
import subprocess
import time
from typing import Any

import pytest

from actsync_ros.ros.dashboard import LEVELS, StatusStore

from .conftest import await_condition
from .dashboard_proc import BIN, Dashboard, StatusPublisher, result

rclpy = pytest.importorskip("rclpy")

NUMBER = (int, float)


def check_status_schema(doc: Any) -> None:
    """/status.json as the contract fixes it (extra keys are allowed, these must be there)."""
    assert isinstance(doc, dict) and isinstance(doc["sessions"], dict)
    for name, s in doc["sessions"].items():
        assert isinstance(name, str) and name
        assert s["level"] in LEVELS
        assert s["shift_frames"] is None or type(s["shift_frames"]) is int
        for key in ("shift_s", "confidence"):
            assert s[key] is None or isinstance(s[key], NUMBER)
        assert isinstance(s["decision"], str) and isinstance(s["message"], str)
        assert isinstance(s["stamp"], NUMBER)
        assert isinstance(s["history"], list)
        for h in s["history"]:
            assert {"stamp", "shift_frames", "confidence", "level"} <= set(h)
            assert isinstance(h["stamp"], NUMBER) and h["level"] in LEVELS
            assert h["shift_frames"] is None or type(h["shift_frames"]) is int
            assert h["confidence"] is None or isinstance(h["confidence"], NUMBER)


class Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def _values(shift: int | None, conf: float | None, decision: str) -> dict[str, str]:
    from actsync_ros.ros.diagnostics import status_values

    return status_values(result("arm", 1, shift, conf, decision, "").values)


def test_store_keeps_the_contract_fields_and_an_hour_of_history() -> None:
    clock = Clock()
    store = StatusStore(history_s=3600.0, stale_after_s=10.0, clock=clock)
    for i in range(5):
        clock.t += 1800.0 if i == 3 else 2.0     # the fourth status comes half an hour later
        store.add_status("arm", 1, f"status {i}", _values(-2, 0.5123, "inspect"), 50.0 + i)
    doc = store.snapshot()
    check_status_schema(doc)
    arm = doc["sessions"]["arm"]
    assert (arm["level"], arm["shift_frames"], arm["shift_s"], arm["confidence"]) == (
        "WARN", -2, -0.1, 0.512)
    assert (arm["decision"], arm["message"], arm["stamp"], arm["latency_ms"]) == (
        "inspect", "status 4", 54.0, -100.0)
    assert [h["stamp"] for h in arm["history"]] == [50.0, 51.0, 52.0, 53.0, 54.0]
    clock.t += 1800.0 - 2.0 + 1.0                 # the first three are now over an hour old
    store.add_status("arm", 1, "status 5", _values(-2, 0.5, "inspect"), 55.0)
    assert [h["stamp"] for h in store.snapshot()["sessions"]["arm"]["history"]] == [
        53.0, 54.0, 55.0]


def test_store_carries_the_sub_frame_shift_and_the_latency_from_it() -> None:
    from actsync_ros.ros.diagnostics import status_values

    store = StatusStore(clock=Clock())
    res = result("arm", 1, -2, 0.5, "inspect", "")
    store.add_status("arm", 1, "", status_values(dict(res.values, shift_subframe="-1.7341")), 1.0)
    store.add_status("hand", 1, "", _values(-2, 0.5, "inspect"), 1.0)
    doc = store.snapshot()
    check_status_schema(doc)
    arm, hand = doc["sessions"]["arm"], doc["sessions"]["hand"]
    assert (arm["shift_subframe"], arm["latency_ms"]) == (-1.73, -86.7)
    assert (hand["shift_subframe"], hand["latency_ms"]) == (None, -100.0)


def test_store_marks_a_silent_session_stale_once_and_recovers() -> None:
    clock = Clock()
    store = StatusStore(stale_after_s=10.0, clock=clock)
    store.add_status("arm", 0, "aligned", _values(0, 0.3, "clean"), 1.0)
    assert store.snapshot()["sessions"]["arm"]["level"] == "OK"
    assert store.snapshot()["alarms"] == []           # a first OK is no alarm
    clock.t += 10.5
    doc = store.snapshot()
    arm = doc["sessions"]["arm"]
    assert arm["level"] == "STALE"
    assert arm["message"] == "no status from the monitor for 10 s; last: aligned"
    store.snapshot()
    assert [a["level"] for a in store.snapshot()["alarms"]] == ["STALE"]   # recorded once
    store.add_status("arm", 0, "aligned", _values(0, 0.3, "clean"), 12.0)
    assert store.snapshot()["sessions"]["arm"]["level"] == "OK"
    assert [a["level"] for a in store.snapshot()["alarms"]] == ["OK", "STALE"]


def test_store_alarms_are_new_alarms_and_returns_to_ok_newest_first() -> None:
    # a WARN comes from the session's accumulated evidence, never from one window: every WARN
    # is an alarm, whatever the latest window decided; staying in it is still one alarm
    store = StatusStore(clock=Clock())
    steps = [(0, "clean", "a"), (1, "warn", "weak coupling"), (0, "clean", "a"),
             (1, "repair", "w"), (1, "repair", "w"), (1, "warn", "w"),  # still one alarm
             (2, "repair", "e"), (0, "clean", "ok"), (0, "abstain", "cannot tell yet")]
    for i, (level, decision, msg) in enumerate(steps):
        store.add_status("arm", level, msg, _values(0, 0.3, decision), float(i))
    assert [(a["level"], a["message"], a["stamp"]) for a in store.snapshot()["alarms"]] == [
        ("OK", "ok", 7.0), ("ERROR", "e", 6.0), ("WARN", "w", 3.0), ("OK", "a", 2.0),
        ("WARN", "weak coupling", 1.0)]


@pytest.fixture()
def publisher() -> Any:
    pub = StatusPublisher()
    yield pub
    pub.close()


def test_dashboard_process_serves_what_the_monitor_publishes(publisher: StatusPublisher
                                                             ) -> None:
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    dash = Dashboard()
    try:
        url = dash.wait_url()
        assert url.startswith("http://127.0.0.1:")          # localhost unless told otherwise
        assert dash.status()["sessions"] == {}
        publisher.wait_for_subscriber()
        now = time.time()
        msg = "commands lead the state by 2 frames (100 ms), confidence 0.51"
        for i in range(3):
            publisher.publish([result("arm", 1, -2, 0.51234, "inspect", msg)], now + i)
        other = DiagnosticArray(status=[DiagnosticStatus(name="motor: left", hardware_id="m")])
        publisher.diag.publish(other)                        # not ours: not shown
        await_condition(lambda: len(dash.status()["sessions"].get("arm", {}).get(
            "history", [])) >= 3, "three statuses of arm on the dashboard")
        doc = dash.status()
        check_status_schema(doc)
        assert set(doc["sessions"]) == {"arm"}
        arm = doc["sessions"]["arm"]
        assert (arm["level"], arm["shift_frames"], arm["shift_s"], arm["confidence"],
                arm["decision"], arm["message"]) == ("WARN", -2, -0.1, 0.512, "inspect", msg)
        assert arm["stamp"] == pytest.approx(now + 2, abs=1e-6)
        assert [h["shift_frames"] for h in arm["history"]] == [-2, -2, -2]
        code, ctype, page = dash.get("/")
        assert code == 200 and ctype.startswith("text/html")
        text = page.decode()
        assert "<title>actsync live monitor</title>" in text
        # self-contained: no script, style or image from anywhere else
        assert not re.search(r"<(script|img|link|iframe)[^>]*\s(src|href)=", text)
        assert re.findall(r"https?://[^\"' ]+", text) == ["http://www.w3.org/2000/svg"]
        assert dash.get("/nothing")[0] == 404
        # the newest audit report of a session, details included, as the monitor sent it
        from std_msgs.msg import String

        assert dash.get("/report/arm.json")[0] == 404
        report = {"schema": "actsync.audit/1", "session": "arm", "shift": -2,
                  "details": {"state_non_finite": 3}}
        publisher.report.publish(String(data=json.dumps(report)))
        publisher.report.publish(String(data="not json"))        # ignored, not a crash
        await_condition(lambda: dash.get("/report/arm.json")[0] == 200,
                        "the report of arm on the dashboard")
        code, ctype, body = dash.get("/report/arm.json")
        assert (code, ctype, json.loads(body)) == (200, "application/json", report)
    finally:
        rc, out = dash.stop()
    assert rc == 0 and "Traceback" not in out, out[-3000:]


def test_dashboard_stops_on_sigterm_with_exit_0() -> None:
    dash = Dashboard()
    dash.wait_url()
    rc, out = dash.stop(signal.SIGTERM)
    assert rc == 0 and "Traceback" not in out, out[-3000:]


def test_a_taken_port_is_one_line_and_exit_2() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        res = subprocess.run([str(BIN / "actsync"), "dashboard", "--port", str(port)],
                             capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert res.stderr.strip() == (f"actsync dashboard: error: cannot listen on "
                                  f"127.0.0.1:{port} (Address already in use); choose another "
                                  f"--port or --host")


def test_a_bad_port_is_one_line_and_exit_2() -> None:
    res = subprocess.run([str(BIN / "actsync"), "dashboard", "--port", "70000"],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert res.stderr.strip() == "actsync dashboard: error: --port must be 0..65535, got 70000"



@pytest.mark.parametrize("after_s", [0.0, 0.5, 2.0])
def test_ctrl_c_while_serving_stops_quietly(after_s: float) -> None:
    """Ctrl-C right after it starts serving, or later: no traceback, exit 0."""
    dash = Dashboard()
    dash.wait_url()
    time.sleep(after_s)
    rc, out = dash.stop()
    assert rc == 0 and "Traceback" not in out, out[-3000:]
