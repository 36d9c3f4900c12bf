"""The dashboard as users start it (`actsync dashboard` in its own process) and a publisher
of real monitor statuses over DDS, for the dashboard tests and the screenshot script."""
from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import threading
import urllib.error
import urllib.request
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..waiting import poll_until

BIN = Path(sys.executable).parent
URL = re.compile(r"serving (http://[0-9.]+:[0-9]+/)")


class Dashboard:
    """`actsync dashboard --port 0 ...` with its output collected; ``url`` once it serves."""

    def __init__(self, *extra: str, env: Mapping[str, str] | None = None) -> None:
        self.proc = subprocess.Popen([str(BIN / "actsync"), "dashboard", "--port", "0", *extra],
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, env=None if env is None else dict(env))
        self.lines: list[str] = []
        self.url: str | None = None
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line)
            m = URL.search(line)
            if m and self.url is None:
                self.url = m.group(1)

    @property
    def output(self) -> str:
        return "".join(self.lines)

    def wait_url(self, timeout: float = 30.0) -> str:
        poll_until(lambda: self.url is not None or self.proc.poll() is not None, timeout)
        if self.url is None:
            raise AssertionError(f"the dashboard did not start: {self.output[-2000:]}")
        return self.url

    def get(self, path: str, timeout: float = 5.0) -> tuple[int, str, bytes]:
        opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))
        try:
            with opener.open(self.wait_url() + path.lstrip("/"), timeout=timeout) as r:
                return r.status, r.headers.get("Content-Type", ""), r.read()
        except urllib.error.HTTPError as err:
            return err.code, err.headers.get("Content-Type", ""), err.read()

    def status(self) -> dict[str, Any]:
        code, ctype, body = self.get("status.json")
        assert code == 200 and ctype == "application/json", (code, ctype)
        doc: dict[str, Any] = json.loads(body)
        return doc

    def stop(self, sig: int = signal.SIGINT) -> tuple[int, str]:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            self.proc.wait(15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)
        self._reader.join(5)
        return self.proc.returncode, self.output


class StatusPublisher:
    """A node in its own context publishing DiagnosticArrays made by the monitor's own
    conversion (``actsync_ros.ros.diagnostics.to_array``) and /actsync/report strings."""

    def __init__(self, name: str = "dashboard_test_publisher", depth: int = 100) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import QoSProfile
        from std_msgs.msg import String

        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node(name, context=self.ctx)
        self.diag = self.node.create_publisher(DiagnosticArray, "/diagnostics",
                                               QoSProfile(depth=depth))
        self.report = self.node.create_publisher(String, "/actsync/report",
                                                 QoSProfile(depth=depth))

    def subscribers(self) -> int:
        return int(self.diag.get_subscription_count())

    def wait_for_subscriber(self, timeout: float = 20.0) -> None:
        assert poll_until(lambda: self.subscribers() > 0, timeout), \
            "no subscriber on /diagnostics"

    def publish(self, results: list[Any], stamp: float) -> None:
        from builtin_interfaces.msg import Time

        from actsync_ros.ros.diagnostics import report_message, to_array

        t = Time(sec=int(stamp), nanosec=int(round((stamp - int(stamp)) * 1e9)) % 10**9)
        self.diag.publish(to_array(results, t))
        for r in results:
            if r.report is not None:
                self.report.publish(report_message(r))

    def close(self) -> None:
        import rclpy

        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def result(name: str, level: int, shift: int | None, confidence: float | None,
           decision: str, message: str, period: float = 0.05) -> Any:
    """A SessionResult as the monitor makes it, with the values the session computes."""
    from actsync_ros.monitor.session import SessionResult

    values = {
        "shift_frames": "n/a" if shift is None else str(shift),
        "shift_s": "n/a" if shift is None else str(shift * period),
        "confidence": "n/a" if confidence is None else str(confidence),
        "decision": decision, "window_samples": "600", "blocks": "8",
        "audit_ms": "9.87654321", "last_confident_shift": "none" if shift is None else str(shift),
        "last_confident_final": "True", "resets": "0", "state_topic": "/arm/eef_pose",
        "command_topic": "/arm/cmd", "buffer_drops": "0", "period_s": str(period),
        "window_span_s": "29.949999809265137", "state_received": "1200",
        "state_accepted": "1198", "command_received": "600", "command_accepted": "600",
        "level": ("OK", "WARN", "ERROR", "STALE")[level],
    }
    if decision in ("warn", "abstain"):
        values["reason"] = "low confidence"
    return SessionResult(name, level, message, values, None)
