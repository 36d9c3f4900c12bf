"""Real DDS for the monitor tests: one ROS_DOMAIN_ID per test process, localhost only."""
from __future__ import annotations

import contextlib
import hashlib
import os
import random
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any, NamedTuple

import pytest

from ..monitor.streams import Event
from ..waiting import poll_until


def domain_id() -> int:
    """A domain in 1..101 of this test process. Under pytest-xdist the workers of one run
    take consecutive domains from a base the run's id picks, so parallel live tests never
    hear each other; a run of its own takes a random one (another checkout's tests may be
    running on the same machine)."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    run = os.environ.get("PYTEST_XDIST_TESTRUNUID")
    if not (run and worker.startswith("gw") and worker[2:].isdigit()):
        return random.SystemRandom().randint(1, 101)
    base = int(hashlib.sha256(run.encode()).hexdigest(), 16) % 101
    return 1 + (base + int(worker[2:])) % 101


@pytest.fixture(scope="session", autouse=True)
def ros_domain() -> Iterator[int]:
    """Set before any test here starts rclpy; node processes the tests start inherit it."""
    old = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    domain = domain_id()
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    yield domain
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


def to_message(type_name: str, stamp: float | None, value: Any) -> Any:
    """A message of ``type_name`` carrying ``value`` (None stamp = leave the header empty)."""
    from geometry_msgs.msg import PoseStamped, TwistStamped
    from std_msgs.msg import Float64MultiArray

    if type_name == "std_msgs/msg/Float64MultiArray":
        return Float64MultiArray(data=[float(v) for v in value])
    msg: Any
    if type_name == "geometry_msgs/msg/PoseStamped":
        msg = PoseStamped()
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = map(float, value[:3])
        msg.pose.orientation.w = 1.0
    elif type_name == "geometry_msgs/msg/TwistStamped":
        msg = TwistStamped()
        msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z = map(float, value[:3])
        msg.twist.angular.x, msg.twist.angular.y, msg.twist.angular.z = map(float, value[3:6])
    else:
        raise ValueError(type_name)
    if stamp is not None:
        msg.header.stamp.sec = int(stamp)
        msg.header.stamp.nanosec = int(round((stamp - int(stamp)) * 1e9)) % 1_000_000_000
    return msg


class Collector:
    """Subscribes to /diagnostics and /actsync/report and keeps everything, per session."""

    def __init__(self, node: Any) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from std_msgs.msg import String

        self.lock = threading.Lock()
        self.statuses: dict[str, list[Any]] = {}
        self.reports: list[str] = []
        node.create_subscription(DiagnosticArray, "/diagnostics", self._diag, 50)
        node.create_subscription(String, "/actsync/report", self._report, 50)

    def _diag(self, msg: Any) -> None:
        with self.lock:
            for st in msg.status:
                self.statuses.setdefault(st.hardware_id, []).append(st)

    def _report(self, msg: Any) -> None:
        with self.lock:
            self.reports.append(msg.data)

    def history(self, session: str) -> list[tuple[int, str, dict[str, str]]]:
        """(level, message, values) of every status of ``session``, oldest first."""
        with self.lock:
            return [(st.level[0] if isinstance(st.level, bytes) else int(st.level), st.message,
                     {kv.key: kv.value for kv in st.values})
                    for st in self.statuses.get(session, [])]

    def wait_for(self, predicate: Any, timeout: float) -> bool:
        return bool(poll_until(predicate, timeout))


def await_condition(predicate: Any, what: str, timeout: float = 60.0) -> None:
    """Block until ``predicate()`` holds, polling, instead of sleeping a fixed time: on a
    loaded machine discovery and delivery take as long as they take. ``what`` says what never
    happened when it times out."""
    if not poll_until(predicate, timeout, every=0.02):
        raise AssertionError(f"{what} within {timeout:.0f} s")


def await_subscribers(publishers: Any, timeout: float = 60.0) -> None:
    """Block until every publisher sees a subscriber (the node's)."""
    pubs = list(publishers.values()) if isinstance(publishers, dict) else list(publishers)
    await_condition(lambda: all(p.get_subscription_count() >= 1 for p in pubs),
                    "the monitor never subscribed to the test's topics", timeout)


def stop_process(proc: subprocess.Popen[str], timeout: float = 60.0) -> tuple[int, str]:
    """Ctrl-C a node process and collect its exit status and output; killed only when it has
    not ended within ``timeout`` (a loaded machine is slow to shut down, not hung)."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return proc.returncode, out


def received(monitor: Any) -> dict[str, int]:
    """Messages the node has taken in so far, per session (every one counts, dropped or not)."""
    return {m.session.name: sum(c.received for c in m.counts.values())
            for m in monitor.monitors}


def settle(r: Running, published: int = 0, timeout: float = 60.0) -> None:
    """Block until the node has received ``published`` messages (each of one row; 0: do not
    count them), then until every session has two more statuses: the second one's audit began
    an audit period after the first was out, when all the data was in, so each session's last
    status covers it ("an audit or two after the end", awaited instead of slept)."""
    await_condition(lambda: sum(received(r.monitor).values()) >= published,
                    f"the node never received all {published} published messages", timeout)
    seen = {name: len(r.collector.history(name)) for name in received(r.monitor)}
    await_condition(lambda: all(len(r.collector.history(name)) >= n + 2
                                for name, n in seen.items()),
                    "the node published no two statuses after the last message", timeout)


class Stream(NamedTuple):
    state_topic: str
    state_type: str
    command_topic: str
    command_type: str
    events: Sequence[Event]
    header: bool = True                       # False: leave header stamps empty
    pause: tuple[float, float] | None = None  # publish nothing in this interval


def publish_paced(node: Any, streams: Sequence[Stream], speed: float,
                  gate: Callable[[float], None] | None = None) -> int:
    """Publish the streams interleaved by publish time (``Event.at`` or its stamp), at
    ``speed`` times real time; the number of messages published. Header stamps are offset by
    1000 s. ``gate(at)`` runs before each message, with its publish time from the start: it may
    wait (for the node's audits to keep up), and the rest of the schedule waits with it."""
    from rclpy.qos import QoSProfile

    qos = QoSProfile(depth=200)
    merged = []
    for s in streams:
        pubs = {"state": (node.create_publisher(_cls(s.state_type), s.state_topic, qos),
                          s.state_type, s.header),
                "command": (node.create_publisher(_cls(s.command_type), s.command_topic, qos),
                            s.command_type, s.header)}
        for i, e in enumerate(s.events):
            at = e.stamp if e.at is None else e.at
            if s.pause and s.pause[0] <= at < s.pause[1]:
                continue
            merged.append((at, i, pubs[e.role], e))
    merged.sort(key=lambda m: (m[0], m[1]))
    await_subscribers({id(m[2][0]): m[2][0] for m in merged}.values())
    start_stamp = merged[0][0]
    start = time.monotonic()
    for at, _, (pub, mtype, header), e in merged:
        delay = start + (at - start_stamp) / speed - time.monotonic()
        if delay > 0.002:
            time.sleep(delay)
        if gate is not None:     # the time it waits moves the rest of the schedule on
            held = time.monotonic()
            gate(at - start_stamp)
            start += time.monotonic() - held
        pub.publish(to_message(mtype, 1000.0 + e.stamp if header else None, e.value))
    return len(merged)


def _cls(type_name: str) -> type:
    from actsync_ros.ros.messages import message_class

    return message_class(type_name)


class Running(NamedTuple):
    ctx: Any
    monitor: Any
    helper: Any          # a node of the test's own, to publish from
    collector: Collector


@contextlib.contextmanager
def running_monitor(params: Sequence[Any], helper_name: str,
                    args: Sequence[str] | None = None) -> Iterator[Running]:
    """A MonitorNode with ``params`` (and ROS ``args``, e.g. a params file) and a helper node
    spinning in one executor of their own context; stopped, destroyed and shut down on exit."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from actsync_ros.ros.monitor import MonitorNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx, args=None if args is None else ["test", *args])
    monitor = MonitorNode(context=ctx, parameter_overrides=list(params))
    helper = rclpy.create_node(helper_name, context=ctx)
    collector = Collector(helper)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(monitor)
    ex.add_node(helper)
    spinner = threading.Thread(target=ex.spin, daemon=True)
    spinner.start()
    monitor.start()
    try:
        yield Running(ctx, monitor, helper, collector)
    finally:
        monitor.stop()
        ex.shutdown()
        monitor.destroy_node()
        helper.destroy_node()
        rclpy.try_shutdown(context=ctx)
        spinner.join(5)
