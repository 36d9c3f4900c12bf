"""The live monitor node ``actsync_monitor`` (executable ``monitor``, also ``actsync monitor``).

Subscription callbacks only validate a message and append it to its session's preallocated
ring buffer; for the fixed-layout types (poses, twists, odometry, multi-arrays) they only keep
the serialized bytes, which an ingest thread decodes in batches every ``INGEST_PERIOD_S``
(``monitor/rawingest.py``: deserializing each message in Python was the node's limit at
4 x 1 kHz). An audit thread wakes every ``audit_period_s`` (wall clock), copies each session's
window out of its buffers and has a worker process (``monitor/worker.py``) grid and audit them,
then feeds the outcomes to each session's change detector and publishes one
``DiagnosticStatus`` per session on ``/diagnostics`` and the JSON report on
``/actsync/report``. The executor thread never waits for an audit, and an audit never competes
with the callbacks for this interpreter. The logic itself is rclpy-free (``actsync_ros.monitor``).
"""
from __future__ import annotations

import sys
import threading
import time
from collections.abc import Sequence
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.exceptions import InvalidHandle
from rclpy.node import Node
from rclpy.utilities import remove_ros_args
from std_msgs.msg import String

from ..core import ConfigError
from ..io.msgtypes import TF_MESSAGE
from ..monitor.config import GLOBAL_DEFAULTS, SESSION_DEFAULTS, MonitorConfig, parse_parameters
from ..monitor.rawingest import RawStream, drain_all, takes_raw
from ..monitor.session import SessionMonitor, cross_check, run_audit
from ..monitor.worker import AuditWorker
from .diagnostics import report_message, to_array
from .messages import (PointQueue, fallback_reader, has_points, header_stamp, message_class,
                       names_reader, rows_extractor)
from .qos import OUTPUT_QOS, input_qos
from .shutdown import stop_quietly
from .tf_session import tf_subscriptions

__all__ = ["main", "MonitorNode", "NODE_NAME"]

NODE_NAME = "actsync_monitor"
#: how often the ingest thread decodes the serialized messages that arrived (s)
INGEST_PERIOD_S = 0.05
#: most messages a raw subscription takes in one executor turn (then the others get theirs)
TAKE_BURST = 256
USAGE = """usage: actsync monitor [--ros-args --params-file PARAMS.yaml [-p NAME:=VALUE ...]]
       ros2 run actsync_ros monitor [--ros-args ...]

The actsync live monitor (ROS 2 node actsync_monitor). For every session, a pair of one state
topic and one command topic, it audits a sliding window for a time shift between the commands
and the state, and publishes diagnostic_msgs/DiagnosticArray on /diagnostics (one status
"actsync: SESSION", its level from the evidence accumulated over evidence_horizon_s: OK aligned
or not yet enough evidence, WARN confident non-zero shift or a persistent problem (commands do
not drive the state, rate off, stamp clock ahead), ERROR sessions of one robot disagree or the
shift changed, STALE no data; with the transport health: rates, header-stamp latency, dropped,
gaps) and the JSON audit report on /actsync/report.

ROS parameters (example: config/monitor.yaml, installed under share/actsync_ros/config):
  sessions                 list of session names, e.g. ["arm"]
  NAME.state_topic         state topic of session NAME, e.g. /arm/eef_pose, or a TF
                           chain /tf:BASE->TIP (tf2_msgs/msg/TFMessage: /tf and /tf_static
                           composed; /tf:BASE->TIP:orientation or :pose for more)
  NAME.state_type          geometry_msgs/msg/PoseStamped | sensor_msgs/msg/JointState |
                           std_msgs/msg/Float64MultiArray | nav_msgs/msg/Odometry |
                           control_msgs/msg/JointTrajectoryControllerState |
                           tf2_msgs/msg/TFMessage
  NAME.command_topic       command topic, e.g. /arm/cmd (may be the state topic for a
                           controller state: feedback is the state, reference the commands)
  NAME.command_type        geometry_msgs/msg/TwistStamped | std_msgs/msg/Float64MultiArray |
                           sensor_msgs/msg/JointState | geometry_msgs/msg/Twist (receive
                           time) | trajectory_msgs/msg/JointTrajectory (every point)
  NAME.control_period_s    control period in seconds (0 = infer from the command stream)
  NAME.state_field, NAME.command_field, NAME.state_qos, NAME.command_qos, NAME.robot
                           optional (see config/monitor.yaml)
  window_s (30.0)          seconds of data audited per session
  audit_period_s (2.0)     how often each window is audited
  max_shift (10)           shifts searched: -max_shift..max_shift control steps
  tau (0.10)               confidence needed for a confident verdict
  change_drift (0.2), change_threshold (5.0)
                           the CUSUM that confirms a change of shift (ERROR); measured to
                           give no false alarm in 20+ h of replayed 20 Hz teleoperation
  evidence_horizon_s (120.0)
                           stream time the level weighs the audits' score curves over
  audit_worker (true)      audit in a worker process, off the callbacks' interpreter
  subframe_n (1)           10: with state at least twice the command rate, search the
                           latency on a 0.1-frame grid (each audit costs about 10 fits)
Unknown or malformed parameters stop the node at start with one line (exit 2).

example: actsync monitor --ros-args --params-file config/monitor.yaml
"""


class MonitorNode(Node):  # type: ignore[misc]
    """Parameters are read once into a frozen :class:`MonitorConfig`."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, automatically_declare_parameters_from_overrides=True,
                         **kwargs)
        given = {name: p.value for name, p in self.get_parameters_by_prefix("").items()}
        self.config: MonitorConfig = parse_parameters(given)
        self._declare_defaults(given)
        self.monitors = [SessionMonitor(s, self.config) for s in self.config.sessions]
        self._subs = []
        # one session is fed by the executor (message by message) and the ingest thread
        # (batches): never both at once
        self._ingest_lock = threading.Lock()
        self.raw_streams: list[RawStream] = []
        for mon in self.monitors:
            s = mon.session
            if s.state_type == TF_MESSAGE:   # a pose composed from /tf and /tf_static
                self._subs += tf_subscriptions(self, mon, self.config.qos_depth,
                                                self._ingest_lock)
            for role, topic, mtype, fld, qos in (
                    ("state", s.state_topic, s.state_type, s.state_field, s.state_qos),
                    ("command", s.command_topic, s.command_type, s.command_field,
                     s.command_qos)):
                if mtype == TF_MESSAGE:
                    continue
                raw = takes_raw(mtype, fld, role)
                bind: Any = None
                if raw:
                    self.raw_streams.append(RawStream(mon, role, mtype, fld))
                    callback, bind = self._raw_callback(self.raw_streams[-1])
                else:
                    callback = self._callback(
                        mon, role, rows_extractor(mtype, fld, role), names_reader(mtype),
                        fallback_reader(mtype, fld, role),
                        PointQueue() if has_points(mtype) else None)
                self._subs.append(self.create_subscription(
                    message_class(mtype), topic, callback,
                    input_qos(qos, self.config.qos_depth), raw=raw))
                if bind is not None:
                    bind(self._subs[-1])
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", OUTPUT_QOS)
        self.report_pub = self.create_publisher(String, "/actsync/report", OUTPUT_QOS)
        self._stop = threading.Event()
        self._worker = threading.Thread(target=self._run, name="actsync-audit", daemon=True)
        self._ingester = threading.Thread(target=self._ingest, name="actsync-ingest",
                                          daemon=True)
        self.audit_worker = AuditWorker() if self.config.audit_worker else None
        self._last_logged: dict[str, tuple[int, str, str]] = {}
        self._last_confirmed: dict[str, tuple[str, str]] = {}
        self.failed: str = ""
        for mon in self.monitors:
            s = mon.session
            self.get_logger().info(
                f"session {s.name}: state {s.state_topic} ({s.state_type}), commands "
                f"{s.command_topic} ({s.command_type}); window {self.config.window_s:g} s, "
                f"audit every {self.config.audit_period_s:g} s")

    def _declare_defaults(self, given: dict[str, Any]) -> None:
        """Declare the parameters the file left out, so ``ros2 param list`` shows them."""
        for k, v in GLOBAL_DEFAULTS.items():
            if k not in given:
                self.declare_parameter(k, v)
        for s in self.config.sessions:
            for k, v in SESSION_DEFAULTS.items():
                if f"{s.name}.{k}" not in given:
                    self.declare_parameter(f"{s.name}.{k}", v)

    def _callback(self, mon: SessionMonitor, role: str, rows: Any, names: Any,
                  fallback: Any, points: PointQueue | None = None) -> Any:
        clock = self.get_clock()
        restarted = _restart_check()

        def on_message(msg: Any, info: Any) -> None:
            if restarted(info):
                with self._ingest_lock:
                    mon.publisher_restarted(role)
            stamp = header_stamp(msg)
            # the node's clock: the stamp of an unstamped message, else the receive time the
            # header-stamp latency is measured against (sim time under use_sim_time)
            recv = clock.now().nanoseconds * 1e-9
            if stamp is None and recv <= 0.0:  # use_sim_time before the first /clock message
                with self._ingest_lock:
                    mon.unclocked(role)
                return
            nm, fb = names(msg), fallback(msg)
            start = recv if stamp is None else stamp
            final = [(start + off, None if stamp is None else stamp + off, recv + off, x, nm, fb)
                     for off, x in rows(msg)]
            if points is not None:   # a trajectory: its points once the next one is in
                final = points.push(start, final)
            with self._ingest_lock:
                for _, st, r, x, n, f in final:
                    mon.ingest(role, st, x, r, time.monotonic(), n, f)

        return on_message

    def _raw_callback(self, stream: RawStream) -> tuple[Any, Any]:
        """(callback, bind): the serialized message kept with its receive time (the node's
        clock: system time, or sim time under ``use_sim_time``), decoded later in a batch; and
        every other message already queued on the subscription (``bind`` it) taken in the same
        turn of the executor, which costs more per turn than the rest of the node per
        message."""
        clock = self.get_clock()
        restarted = _restart_check()
        bound: list[Any] = []

        def keep(data: bytes, info: Any) -> None:
            recv = clock.now().nanoseconds * 1e-9 if clock.ros_time_is_active else time.time()
            # the order across topics: when the middleware received it (a subscription's
            # queue is taken in bursts, so the take order is not the arrival order)
            got = info.get("received_timestamp") if isinstance(info, dict) else None
            got = got if isinstance(got, int) and got > 0 else time.time_ns()
            stream.push(data, recv, time.monotonic(), restarted(info), got)

        def on_raw(data: bytes, info: Any) -> None:
            keep(data, info)
            if not bound:
                return
            sub = bound[0]
            try:
                for _ in range(TAKE_BURST):
                    with sub.handle:
                        taken = sub.handle.take_message(sub.msg_type, True)
                    if taken is None:
                        return
                    keep(*taken)
            except InvalidHandle:     # the subscription is being destroyed (shutdown)
                return

        return on_raw, bound.append

    def drain(self) -> None:
        """Decode and ingest every serialized message that arrived."""
        with self._ingest_lock:
            drain_all(self.raw_streams)

    def _ingest(self) -> None:
        try:
            while not self._stop.wait(INGEST_PERIOD_S):
                self.drain()
        except Exception as err:  # as the audit thread: a bug stops the node loudly
            if not self.context.ok():
                return
            self.failed = f"{type(err).__name__}: {err}"
            self.get_logger().fatal(f"ingest thread failed: {self.failed}; stopping")
            rclpy.try_shutdown(context=self.context)

    # ---- the audit thread ------------------------------------------------------------
    def start(self) -> None:
        self._worker.start()
        if self.raw_streams:
            self._ingester.start()

    def stop(self) -> None:
        self._stop.set()
        for thread in (self._worker, self._ingester):
            if thread.is_alive():
                thread.join(timeout=30)
        if self.audit_worker is not None:
            self.audit_worker.close()

    def _run(self) -> None:
        try:
            while not self._stop.wait(self.config.audit_period_s):
                self.audit_once()
        except Exception as err:  # a bug must stop the node loudly, never a silent thread
            if not self.context.ok():  # SIGINT/SIGTERM shut ROS down mid-publish: not a bug
                return
            self.failed = f"{type(err).__name__}: {err}"
            self.get_logger().fatal(f"audit thread failed: {self.failed}; stopping")
            rclpy.try_shutdown(context=self.context)

    def audit_once(self) -> None:
        self.drain()
        jobs = [(m, m.snapshot()) for m in self.monitors]
        todo = [(m, j) for m, j in jobs if j is not None]
        t0 = time.perf_counter()
        if self.audit_worker is not None:
            outcomes = self.audit_worker.run([j for _, j in todo]) if todo else []
        else:
            outcomes = [run_audit(j) for _, j in todo]
        wait_ms = (time.perf_counter() - t0) * 1000
        transfer_ms = self.audit_worker.transfer_ms if self.audit_worker is not None else 0.0
        wall = time.monotonic()
        for (m, _), outcome in zip(todo, outcomes):
            m.apply(outcome, wall, wait_ms, transfer_ms)
        now = self.get_clock().now()
        stamp_s = now.nanoseconds * 1e-9
        results = [m.status(wall, stamp_s) for m in self.monitors]
        results = cross_check(results, self.config.sessions, self.monitors)
        if self._stop.is_set():
            return
        self.diag_pub.publish(to_array(results, now.to_msg()))
        for r in results:
            if r.report is not None:
                self.report_pub.publish(report_message(r))
            key = (r.level, r.values.get("decision", ""), r.values.get("shift_frames", ""))
            if self._last_logged.get(r.name) != key:
                self._last_logged[r.name] = key
                self._log(r)
            confirmed = (r.values.get("last_confident_shift", "none"),
                         r.values.get("last_confident_final", "False"))
            if confirmed[0] != "none" and self._last_confirmed.get(r.name) != confirmed:
                self._last_confirmed[r.name] = confirmed
                self.get_logger().info(confirmation_line(r.name, r.values))

    def _log(self, r: Any) -> None:
        # rclpy fixes the severity per call site: one call per level
        line = f"{r.name}: {('OK', 'WARN', 'ERROR', 'STALE')[r.level]} {r.message}"
        log = self.get_logger()
        if r.level == 0:
            log.info(line)
        elif r.level == 2:
            log.error(line)
        else:
            log.warning(line)


def _restart_check() -> Any:
    """info -> whether the publisher restarted: one that restarts numbers its messages from 1
    again (a new episode)."""
    last_seq = [0]

    def restarted(info: Any) -> bool:
        seq = info.get("publication_sequence_number") if isinstance(info, dict) else None
        seq = seq if isinstance(seq, int) else 0       # 0: the middleware does not say
        again = 0 < seq < last_seq[0]
        if 0 < seq < 2**63:
            last_seq[0] = seq
        return again

    return restarted


def confirmation_line(name: str, values: dict[str, str]) -> str:
    """The log line for a newly confirmed shift (provisional while the window fills)."""
    shift = int(values["last_confident_shift"])
    if values.get("last_confident_final") == "True":
        how = "on full windows; a different confirmed shift from now on raises ERROR"
    else:
        how = "provisionally while the window fills"
    note = values.get("last_confident_note", "")
    return f"{name}: shift {shift:+d} confirmed {how}" + (f" ({note})" if note else "")


def _fail(message: str) -> int:
    print(f"actsync monitor: error: {message}", file=sys.stderr)
    return 2


def main(argv: Sequence[str] | None = None) -> int:
    """Run the node until Ctrl-C / SIGTERM; 2 with one line on invalid parameters."""
    argv = list(sys.argv if argv is None else argv)
    if not argv:
        argv = ["monitor"]
    try:
        extra = remove_ros_args(argv)[1:]
    except Exception as err:  # rcl reports a bad params file or argument as RCLError
        return _fail(f"could not read the ROS arguments: {str(err).splitlines()[0]}")
    if extra and extra[0] in ("-h", "--help"):
        print(USAGE, end="")
        return 0
    if extra:
        return _fail(f"unexpected argument(s) {' '.join(extra)}; node options go after "
                     f"--ros-args (see monitor --help)")
    try:
        rclpy.init(args=argv)
    except Exception as err:  # rcl reports a bad params file or argument as RCLError
        return _fail(f"could not start ROS: {str(err).splitlines()[0]}")
    node: MonitorNode | None = None
    executor = None
    try:
        with stop_quietly():  # Ctrl-C may land anywhere, even while the node is being built
            try:
                node = MonitorNode()
            except ConfigError as err:
                return _fail(f"invalid parameters: {err}")
            executor = SingleThreadedExecutor()
            executor.add_node(node)
            node.start()
            executor.spin()
    finally:
        if node is not None:
            node.stop()
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    if node is not None and node.failed:
        return _fail(f"the audit thread failed: {node.failed}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
