"""The message types the live monitor subscribes to: a view of the one message-type table
(``io.msgtypes``, shared with the bag reader, the bag writer and ``sim_teleop``), so a field
has the same name and the same numbers live and in a bag. No rclpy here: the extractors only
read attributes; the message classes themselves are the ROS adapter's (``ros/messages.py``).
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..io.msgtypes import FIELD_ALIASES, MSG_TYPES, fell_back, field_of, names_of, values_of

__all__ = ["MESSAGE_TYPES", "MessageKind", "field_choices", "extractor", "names_reader",
           "fallback_reader"]

FloatArray = NDArray[np.float64]
Extract = Callable[[Any], FloatArray]


class MessageKind(NamedTuple):
    module: str          # the rclpy message module
    cls: str
    has_header: bool


def _kind(name: str) -> MessageKind:
    pkg, _, cls = name.split("/")
    return MessageKind(f"{pkg}.msg", cls, MSG_TYPES[name].header)


#: the types a session may subscribe to
MESSAGE_TYPES: dict[str, MessageKind] = {n: _kind(n) for n in (
    "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/Pose",
    "geometry_msgs/msg/TwistStamped", "geometry_msgs/msg/Twist",
    "sensor_msgs/msg/JointState", "std_msgs/msg/Float64MultiArray")}


def field_choices(type_name: str) -> tuple[str, ...]:
    """The fields a session may take from ``type_name`` (older names accepted too)."""
    fields = tuple(MSG_TYPES[type_name].fields)
    return fields + tuple(a for a, f in FIELD_ALIASES.items() if f in fields)


def extractor(type_name: str, field: str = "", role: str = "state") -> Extract:
    """message -> its field's numbers; an empty ``field`` is the type's default for the role
    (as in the bag reader)."""
    _, fld = field_of(type_name, "?", field or None, role)
    return lambda m: values_of(m, fld)


def names_reader(type_name: str) -> Callable[[Any], tuple[str, ...] | None]:
    """message -> the names it gives its values (JointState ``name``); None for a type that
    names none."""
    if not MSG_TYPES[type_name].names_path:
        return lambda m: None
    return lambda m: names_of(m, type_name)


def fallback_reader(type_name: str, field: str = "", role: str = "state"
                    ) -> Callable[[Any], bool]:
    """message -> whether its values are the field's fallback (a JointState command with
    velocities and no positions: a velocity command)."""
    _, fld = field_of(type_name, "?", field or None, role)
    if not fld.fallback:
        return lambda m: False
    return lambda m: fell_back(m, fld)
