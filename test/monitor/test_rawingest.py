"""Serialized messages decoded in batches feed a session exactly as message by message would.

The bytes are real CDR from rosbags' serializer (what rclpy hands a raw subscription); the
reference is :meth:`SessionMonitor.ingest` on the same values, one message at a time.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from actsync_ros.monitor.buffers import RingBuffer
from actsync_ros.monitor.config import parse_parameters
from actsync_ros.monitor.rawingest import RawStream, takes_raw
from actsync_ros.monitor.session import SessionMonitor

POSE, TWIST = "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TwistStamped"


def _monitor(state_type: str = POSE, command_type: str = TWIST) -> SessionMonitor:
    cfg = parse_parameters({"sessions": ["s"], "s.state_topic": "/a", "s.command_topic": "/b",
                            "s.state_type": state_type, "s.command_type": command_type,
                            "s.control_period_s": 0.02, "window_s": 30.0})
    return SessionMonitor(cfg.sessions[0], cfg)


def _store() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _pose(ts: Any, stamp: float | None, xyz: tuple[float, float, float]) -> bytes:
    T = ts.types
    sec, nsec = (0, 0) if stamp is None else (int(stamp), int(round((stamp % 1) * 1e9)))
    msg = T["geometry_msgs/msg/PoseStamped"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
            sec=sec, nanosec=nsec), frame_id="world"),
        pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](*xyz),
                                         orientation=T["geometry_msgs/msg/Quaternion"](
                                             0.0, 0.0, 0.0, 1.0)))
    return bytes(ts.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped"))


def _seconds(stamp: float | None) -> float | None:
    """The stamp as a header carries it and the node reads it (sec + 1e-9 nanosec)."""
    if stamp is None:
        return None
    return float(int(stamp)) + 1e-9 * float(int(round((stamp % 1) * 1e9)))


def _twist(ts: Any, v: tuple[float, ...]) -> bytes:
    T = ts.types
    V = T["geometry_msgs/msg/Vector3"]
    msg = T["geometry_msgs/msg/Twist"](linear=V(*v[:3]), angular=V(*v[3:]))
    return bytes(ts.serialize_cdr(msg, "geometry_msgs/msg/Twist"))


def _same(a: SessionMonitor, b: SessionMonitor, role: str) -> None:
    assert vars(a.counts[role]) == vars(b.counts[role])
    ta, xa = (a.state if role == "state" else a.command).window(-np.inf)
    tb, xb = (b.state if role == "state" else b.command).window(-np.inf)
    assert ta.tolist() == tb.tolist() and np.array_equal(xa, xb)
    assert list(a.latency[role]) == pytest.approx(list(b.latency[role]))
    assert a.breaks == b.breaks and a.resets == b.resets
    assert a.last_receive[role] == b.last_receive[role]


def test_only_one_row_types_without_names_or_fallback_are_batched() -> None:
    assert takes_raw(POSE, "", "state") and takes_raw(TWIST, "", "command")
    assert takes_raw("std_msgs/msg/Float64MultiArray", "", "state")
    assert not takes_raw("sensor_msgs/msg/JointState", "", "state")
    assert not takes_raw("trajectory_msgs/msg/JointTrajectory", "", "command")


def test_a_clean_batch_equals_message_by_message() -> None:
    ts = _store()
    batch, ref = _monitor(), _monitor()
    stream = RawStream(batch, "state", POSE)
    rng = np.random.default_rng(0)
    for i in range(500):
        xyz = tuple(float(v) for v in rng.normal(size=3))
        stamp = 100.0 + i * 0.001
        stream.push(_pose(ts, stamp, xyz), stamp + 0.004, 7.0 + i)
        ref.ingest("state", _seconds(stamp), np.array(xyz), stamp + 0.004, 7.0 + i)
        if i % 97 == 0:
            stream.drain()
    stream.drain()
    assert stream.decoded == 500 and batch.counts["state"].accepted == 500
    _same(batch, ref, "state")


@pytest.mark.parametrize("case", ["late", "nan", "backjump", "zero_stamp", "restart"])
def test_irregular_messages_are_counted_as_one_by_one(case: str) -> None:
    ts = _store()
    batch, ref = _monitor(), _monitor()
    stream = RawStream(batch, "state", POSE)
    stamps: list[float | None] = [50.0 + 0.01 * i for i in range(40)]
    values = [(0.1 * i, 0.0, 1.0) for i in range(40)]
    restart = [False] * 40
    if case == "late":
        stamps[20] = stamps[5]
    elif case == "nan":
        values[12] = (math.nan, 0.0, 1.0)
    elif case == "backjump":
        stamps[30:] = [1.0 + 0.01 * i for i in range(10)]
    elif case == "zero_stamp":
        stamps[25] = None
    else:
        restart[18] = True
    for i, (st, v) in enumerate(zip(stamps, values)):
        recv = 50.003 + 0.01 * i
        stream.push(_pose(ts, st, v), recv, float(i), restart[i])
        if restart[i]:
            ref.publisher_restarted("state")
        ref.ingest("state", _seconds(st), np.array(v), recv, float(i))
    stream.drain()
    _same(batch, ref, "state")
    c = batch.counts["state"]
    assert (c.out_of_order, c.non_finite, c.receive_stamped, c.restarts, batch.resets) == {
        "late": (1, 0, 0, 0, 0), "nan": (0, 1, 0, 0, 0), "backjump": (0, 0, 0, 0, 1),
        "zero_stamp": (0, 0, 1, 0, 0), "restart": (0, 0, 0, 1, 0)}[case]


def test_unstamped_commands_take_the_receive_time_and_wait_for_a_clock() -> None:
    ts = _store()
    batch, ref = _monitor(command_type="geometry_msgs/msg/Twist"), \
        _monitor(command_type="geometry_msgs/msg/Twist")
    stream = RawStream(batch, "command", "geometry_msgs/msg/Twist")
    for i in range(30):
        recv = 0.0 if i < 4 else 10.0 + 0.02 * i     # no clock yet for the first four
        v = (0.01 * i, 0.0, 0.0, 0.0, 0.0, -0.01 * i)
        stream.push(_twist(ts, v), recv, float(i))
        if recv <= 0:
            ref.unclocked("command")
        else:
            ref.ingest("command", None, np.array(v), recv, float(i))
    stream.drain()
    _same(batch, ref, "command")
    assert batch.counts["command"].no_clock == 4
    assert batch.counts["command"].receive_stamped == 26


def test_ring_buffer_extend_drops_as_append_does() -> None:
    a, b = RingBuffer(capacity=10, window_s=0.15), RingBuffer(capacity=10, window_s=0.15)
    t = np.cumsum(np.random.default_rng(3).uniform(0.001, 0.03, 37))   # some overwritten
    # rows are inside the window, some are not
    x = np.column_stack([t, -t])
    for k in range(len(t)):
        a.append(float(t[k]), x[k])
    for lo, hi in ((0, 4), (4, 11), (11, 25), (25, 37)):
        b.extend(t[lo:hi], x[lo:hi])
    assert 0 < a.dropped == b.dropped < 27
    assert a.window(-np.inf)[0].tolist() == b.window(-np.inf)[0].tolist()
    assert np.array_equal(a.window(-np.inf)[1], b.window(-np.inf)[1])


def test_streams_are_ingested_in_arrival_order_so_a_loop_resets_once() -> None:
    from actsync_ros.monitor.rawingest import drain_all

    ts = _store()
    mon = _monitor(command_type="geometry_msgs/msg/Twist")
    state, command = RawStream(mon, "state", POSE), RawStream(mon, "command",
                                                              "geometry_msgs/msg/Twist")
    seq = iter(range(10_000))
    # a bag that loops: the stamps of both streams go back 20 s at message 60; the commands
    # (stamped on receipt here, so paired by arrival) are queued between the states
    for i in range(100):
        stamp = 100.0 + 0.05 * i - (20.0 if i >= 60 else 0.0)
        state.push(_pose(ts, stamp, (0.01 * i, 0.0, 1.0)), stamp, float(i), False, next(seq))
        command.push(_twist(ts, (0.1, 0, 0, 0, 0, 0)), stamp, float(i), False, next(seq))
    assert drain_all([state, command]) == 200
    assert mon.resets == 1
    assert mon.counts["state"].accepted == mon.counts["command"].accepted == 100
