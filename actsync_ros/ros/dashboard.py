"""``actsync dashboard``: a ROS 2 node (``actsync_dashboard``) that listens to ``/diagnostics``
and ``/actsync/report`` and serves what it heard as a web page and as ``/status.json``.

The subscription callbacks only file each ``actsync: <session>`` status into a
:class:`StatusStore`; the HTTP server (standard library, its own thread, bound to 127.0.0.1
unless told otherwise) reads snapshots of it. ``/status.json``:

    {"sessions": {NAME: {"level": "OK"|"WARN"|"ERROR"|"STALE", "shift_frames", "shift_s",
     "confidence", "decision", "message", "stamp",
     "history": [{"stamp", "shift_frames", "confidence", "level"}, ...]}}}

plus, for the page, ``latency_ms``, ``shift_subframe``, ``reason``, ``age_s`` per session,
``shift_s`` per history entry and a top-level ``alarms`` list, newest first: each time a
session enters an alarm (ERROR, STALE, or WARN for a confident shift) and when it is back
to OK; a weak estimate or an abstention neither raises nor clears one.
A session the monitor stops reporting turns STALE after ``--stale-after`` seconds.
"""
from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any
from urllib.parse import unquote

from .diagnostics import parse_number

__all__ = ["StatusStore", "make_server", "run", "main", "add_arguments", "NODE_NAME",
           "LEVELS"]

NODE_NAME = "actsync_dashboard"
LEVELS = ("OK", "WARN", "ERROR", "STALE")
PREFIX = "actsync: "


@dataclass
class _Session:
    level: str = "STALE"
    shift_frames: int | None = None
    shift_s: float | None = None
    confidence: float | None = None
    decision: str = "none"
    message: str = ""
    reason: str = ""
    latency_ms: float | None = None
    shift_subframe: float | None = None    # frames, when the audit has a sub-frame estimate
    stamp: float = 0.0
    received: float = 0.0                  # the store's clock when the last status came
    silent: bool = False                   # already reported as silent (STALE) in the alarms
    alarm: str | None = None               # the alarm the session is in (see _alarm)
    history: deque[tuple[float, dict[str, Any]]] = field(default_factory=deque)
    transport: dict[str, float | None] = field(default_factory=dict)


#: the transport health a card shows in one row
TRANSPORT_KEYS = ("state_rate_hz", "command_rate_hz", "stamp_latency_ms",
                  "stamp_latency_p95_ms", "dropped", "gaps")


def _alarm(level: str, decision: str) -> str | None:
    """What an operator is alarmed by: every level but OK. A WARN comes from the evidence
    accumulated over the session (a confident shift, or a persistent problem), never from one
    window, so it is an alarm whatever the decision."""
    return None if level == "OK" else level


class StatusStore:
    """Per-session state as the page shows it; callbacks write, HTTP threads read."""

    def __init__(self, history_s: float = 3600.0, stale_after_s: float = 10.0,
                 max_alarms: int = 200, clock: Callable[[], float] = time.monotonic) -> None:
        self.history_s = history_s
        self.stale_after_s = stale_after_s
        self.clock = clock
        self._lock = threading.Lock()
        self._sessions: dict[str, _Session] = {}
        self._alarms: deque[dict[str, Any]] = deque(maxlen=max_alarms)
        self.received = 0
        self.reports: dict[str, dict[str, Any]] = {}

    def add_status(self, name: str, level: int, message: str, values: Mapping[str, str],
                   stamp: float) -> None:
        """File one status of session ``name`` (level as in DiagnosticStatus, 0..3)."""
        lv = LEVELS[level] if 0 <= level < len(LEVELS) else "ERROR"
        shift = parse_number(values.get("shift_frames"))
        now = self.clock()
        with self._lock:
            s = self._sessions.get(name)
            if s is None:
                s = self._sessions[name] = _Session()
            decision = values.get("decision", "none")
            alarm = _alarm(lv, decision)
            # a new alarm is recorded, and so is the return to OK; "cannot tell" clears nothing
            changed = (alarm is not None and alarm != s.alarm) or (
                lv == "OK" and s.alarm is not None)
            if changed:
                s.alarm = alarm
            s.level, s.message, s.stamp, s.received, s.silent = lv, message, stamp, now, False
            s.shift_frames = None if shift is None else int(shift)
            s.shift_s = parse_number(values.get("shift_s"))
            s.confidence = parse_number(values.get("confidence"))
            s.decision = decision
            s.reason = values.get("reason", "")
            lat = parse_number(values.get("latency_ms"))
            s.latency_ms = lat if lat is not None or s.shift_s is None else s.shift_s * 1000
            s.shift_subframe = parse_number(values.get("shift_subframe"))
            s.transport = {k: parse_number(values.get(k)) for k in TRANSPORT_KEYS}
            s.history.append((now, {"stamp": stamp, "shift_frames": s.shift_frames,
                                    "confidence": s.confidence, "level": lv,
                                    "shift_s": s.shift_s}))
            while s.history and s.history[0][0] < now - self.history_s:
                s.history.popleft()
            if changed:
                self._alarms.appendleft({"stamp": stamp, "session": name, "level": lv,
                                         "message": message})
            self.received += 1

    def add_report(self, report: Mapping[str, Any]) -> None:
        """Keep the newest audit report of its session (the page links the numbers to it)."""
        name = report.get("session")
        if isinstance(name, str):
            with self._lock:
                self.reports[name] = dict(report)

    def report(self, name: str) -> dict[str, Any] | None:
        """The newest audit report of session ``name`` (with its ``details``), if any."""
        with self._lock:
            rep = self.reports.get(name)
            return None if rep is None else dict(rep)

    def snapshot(self) -> dict[str, Any]:
        """The ``/status.json`` document."""
        now = self.clock()
        out: dict[str, Any] = {}
        with self._lock:
            for name in sorted(self._sessions):
                s = self._sessions[name]
                age = now - s.received
                level, message = s.level, s.message
                if age > self.stale_after_s:
                    level = "STALE"
                    message = f"no status from the monitor for {age:.0f} s; last: {s.message}"
                    if not s.silent:
                        s.silent, s.alarm = True, "STALE"
                        self._alarms.appendleft({"stamp": s.stamp + age, "session": name,
                                                 "level": "STALE", "message": message})
                out[name] = {
                    "level": level, "shift_frames": s.shift_frames, "shift_s": s.shift_s,
                    "confidence": s.confidence, "decision": s.decision, "message": message,
                    "stamp": s.stamp, "latency_ms": s.latency_ms,
                    "shift_subframe": s.shift_subframe, "reason": s.reason,
                    "age_s": round(age, 1), "history": [h for _, h in s.history],
                    "transport": dict(s.transport),
                }
            alarms = list(self._alarms)
        return {"sessions": out, "alarms": alarms, "stale_after_s": self.stale_after_s,
                "history_s": self.history_s}


# ---- HTTP ------------------------------------------------------------------------------------
class _Server(ThreadingHTTPServer):
    daemon_threads = True

    def handle_error(self, request: Any, client_address: Any) -> None:
        err = sys.exc_info()[1]
        if isinstance(err, ConnectionError):  # a browser tab closed mid-answer: nothing to say
            return
        super().handle_error(request, client_address)


def make_server(host: str, port: int, store: StatusStore) -> ThreadingHTTPServer:
    """Bind (raises ``OSError`` when the address is taken) and return the server, not started.
    ``/`` is the page, ``/status.json`` the data, ``/report/NAME.json`` the newest audit report of
session NAME (from ``/actsync/report``, with its details); everything else is 404."""
    from .dashboard_page import PAGE

    page = PAGE.encode("utf-8")

    class Handler(BaseHTTPRequestHandler):
        server_version = "actsync-dashboard"

        def do_GET(self) -> None:  # noqa: N802 (the standard library's name)
            path = self.path.split("?", 1)[0]
            if path in ("/", "/index.html"):
                self._send(200, "text/html; charset=utf-8", page)
            elif path == "/status.json":
                body = json.dumps(store.snapshot(), allow_nan=False).encode("utf-8")
                self._send(200, "application/json", body)
            elif path.startswith("/report/") and path.endswith(".json"):
                rep = store.report(unquote(path[len("/report/"):-len(".json")]))
                if rep is None:
                    self._send(404, "text/plain; charset=utf-8", b"no report for that session\n")
                else:
                    self._send(200, "application/json", json.dumps(rep).encode("utf-8"))
            else:
                self._send(404, "text/plain; charset=utf-8", b"not found: try / or /status.json\n")

        def _send(self, code: int, ctype: str, body: bytes) -> None:
            self.send_response(code)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, format: str, *args: Any) -> None:  # noqa: A002
            return  # one line per poll would drown the node's log

    return _Server((host, port), Handler)


# ---- the node --------------------------------------------------------------------------------
def _make_node(store: StatusStore) -> Any:
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from std_msgs.msg import String

    class DashboardNode(Node):  # type: ignore[misc]
        def __init__(self) -> None:
            super().__init__(NODE_NAME)
            qos = QoSProfile(depth=200)          # reliable, like the monitor's outputs
            self.create_subscription(DiagnosticArray, "/diagnostics", self._diag, qos)
            self.create_subscription(String, "/actsync/report", self._report, qos)

        def _diag(self, msg: Any) -> None:
            stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            for st in msg.status:
                if not st.name.startswith(PREFIX):
                    continue
                level = st.level[0] if isinstance(st.level, bytes) else int(st.level)
                store.add_status(st.hardware_id or st.name[len(PREFIX):], level, st.message,
                                 {kv.key: kv.value for kv in st.values}, stamp)

        def _report(self, msg: Any) -> None:
            try:
                doc = json.loads(msg.data)
            except ValueError:
                return  # not ours to judge: the page shows /diagnostics, reports are extra
            if isinstance(doc, dict):
                store.add_report(doc)

    return DashboardNode()


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--port", type=int, default=8080, help="TCP port (default 8080; 0 = any free)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1: this machine only; 0.0.0.0 "
                        "serves every network this machine is on)")
    p.add_argument("--stale-after", type=float, default=10.0, metavar="S",
                   help="a session with no status for S seconds shows STALE (default 10)")
    p.add_argument("--history", type=float, default=3600.0, metavar="S",
                   help="seconds of history kept and plotted (default 3600)")


def _fail(message: str) -> int:
    print(f"actsync dashboard: error: {message}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace, ros_args: Sequence[str] = ()) -> int:
    """Serve until Ctrl-C / SIGTERM (exit 0); 2 with one line when the port cannot be bound."""
    if not 0 <= args.port <= 65535:
        return _fail(f"--port must be 0..65535, got {args.port}")
    if args.stale_after <= 0 or args.history <= 0:
        return _fail("--stale-after and --history must be > 0 seconds")
    store = StatusStore(history_s=args.history, stale_after_s=args.stale_after)
    try:
        server = make_server(args.host, args.port, store)
    except OSError as err:
        return _fail(f"cannot listen on {args.host}:{args.port} ({err.strerror or err}); "
                     f"choose another --port or --host")
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from .shutdown import stop_quietly

    # Ctrl-C and SIGTERM are how a server stops, with exit 0: they go to rclpy (which ends the
    # spin) and to Python's own SIGINT handler, not to a caller's interrupt guard, which
    # would turn them into an interrupted run (exit 130/143) after a clean stop.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        rclpy.init(args=["dashboard", *ros_args])
    except RuntimeError as err:  # rcl's RCLError / UnknownROSArgsError for bad ROS arguments
        server.server_close()
        return _fail(f"could not start ROS: {(str(err).splitlines() or [''])[0]}")
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.2},
                              name="actsync-dashboard-http", daemon=True)
    node = executor = None
    try:
        with stop_quietly():  # Ctrl-C may land anywhere, even while the node is being built
            node = _make_node(store)
            executor = SingleThreadedExecutor()
            executor.add_node(node)
            thread.start()
            host, port = server.server_address[:2]
            print(f"actsync dashboard: serving http://{host}:{port}/ (data: /status.json), "
                  f"sessions from /diagnostics; Ctrl-C stops", flush=True)
            executor.spin()
    finally:
        if thread.is_alive():
            server.shutdown()
        server.server_close()
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry (``dashboard [--port P] [--host H] [--ros-args ...]``)."""
    from .shutdown import split_ros_args

    ours, ros = split_ros_args(argv)
    p = argparse.ArgumentParser(prog="dashboard", description=__doc__.splitlines()[0])
    add_arguments(p)
    return run(p.parse_args(ours), ros)


if __name__ == "__main__":
    sys.exit(main())
