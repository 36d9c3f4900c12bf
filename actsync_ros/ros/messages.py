"""Message types the monitor reads, and how each becomes (stamp, vector).

One table keyed by the ROS type name; each entry lists the fields a session may pick
(``<session>.state_field`` / ``command_field``), the first being the default. Messages without
a header (or with a zero stamp) get the receive time; the session reports which was used.
"""
from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = ["MESSAGE_TYPES", "MessageKind", "field_choices", "message_class", "extractor",
           "header_stamp"]

FloatArray = NDArray[np.float64]
Extract = Callable[[Any], FloatArray]


def _xyz(v: Any) -> list[float]:
    return [v.x, v.y, v.z]


def _quat(q: Any) -> list[float]:
    return [q.x, q.y, q.z, q.w]


def _arr(seq: Any) -> FloatArray:
    return np.asarray(seq, dtype=np.float64)


class MessageKind(NamedTuple):
    module: str
    cls: str
    has_header: bool
    fields: dict[str, Extract]        # first key = default field


MESSAGE_TYPES: dict[str, MessageKind] = {
    "geometry_msgs/msg/PoseStamped": MessageKind("geometry_msgs.msg", "PoseStamped", True, {
        "position": lambda m: _arr(_xyz(m.pose.position)),
        "pose": lambda m: _arr(_xyz(m.pose.position) + _quat(m.pose.orientation)),
    }),
    "geometry_msgs/msg/Pose": MessageKind("geometry_msgs.msg", "Pose", False, {
        "position": lambda m: _arr(_xyz(m.position)),
        "pose": lambda m: _arr(_xyz(m.position) + _quat(m.orientation)),
    }),
    "geometry_msgs/msg/TwistStamped": MessageKind("geometry_msgs.msg", "TwistStamped", True, {
        "twist": lambda m: _arr(_xyz(m.twist.linear) + _xyz(m.twist.angular)),
        "linear": lambda m: _arr(_xyz(m.twist.linear)),
    }),
    "geometry_msgs/msg/Twist": MessageKind("geometry_msgs.msg", "Twist", False, {
        "twist": lambda m: _arr(_xyz(m.linear) + _xyz(m.angular)),
        "linear": lambda m: _arr(_xyz(m.linear)),
    }),
    "sensor_msgs/msg/JointState": MessageKind("sensor_msgs.msg", "JointState", True, {
        "position": lambda m: _arr(m.position),
        "velocity": lambda m: _arr(m.velocity),
        "effort": lambda m: _arr(m.effort),
    }),
    "std_msgs/msg/Float64MultiArray": MessageKind("std_msgs.msg", "Float64MultiArray", False, {
        "data": lambda m: _arr(m.data),
    }),
}


def field_choices(type_name: str) -> tuple[str, ...]:
    return tuple(MESSAGE_TYPES[type_name].fields)


def message_class(type_name: str) -> type:
    kind = MESSAGE_TYPES[type_name]
    return getattr(importlib.import_module(kind.module), kind.cls)  # type: ignore[no-any-return]


def extractor(type_name: str, field: str = "") -> Extract:
    kind = MESSAGE_TYPES[type_name]
    return kind.fields[field or next(iter(kind.fields))]


def header_stamp(msg: Any) -> float | None:
    """Seconds from ``msg.header.stamp``; None when absent or zero (then receive time is used)."""
    header = getattr(msg, "header", None)
    if header is None:
        return None
    st = header.stamp
    if st.sec == 0 and st.nanosec == 0:
        return None
    return float(st.sec) + 1e-9 * float(st.nanosec)
