"""Message types the monitor reads, and how each becomes a vector (no rclpy here).

One table keyed by the ROS type name; each entry lists the fields a session may pick
(``<session>.state_field`` / ``command_field``), the first being the default. The extractors
only read attributes, so they work on rclpy messages and on any object of the same shape. The
message classes themselves and header stamps are the ROS adapter's (``ros/messages.py``).
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = ["MESSAGE_TYPES", "MessageKind", "field_choices", "extractor"]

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


def extractor(type_name: str, field: str = "") -> Extract:
    kind = MESSAGE_TYPES[type_name]
    return kind.fields[field or next(iter(kind.fields))]
