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

from ..io.msgtypes import (CONTROLLER_STATE, FIELD_ALIASES, JOINT_TRAJECTORY, MSG_TYPES,
                           ODOMETRY, TF_MESSAGE, elements_of, fell_back, field_of, names_of,
                           timed_field, values_of)

__all__ = ["MESSAGE_TYPES", "MessageKind", "field_choices", "extractor", "rows_extractor",
           "SHARED_TOPIC_TYPES", "STATE_ONLY_TYPES", "names_reader", "fallback_reader",
           "PointQueue", "has_points"]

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
    "sensor_msgs/msg/JointState", "std_msgs/msg/Float64MultiArray", ODOMETRY,
    JOINT_TRAJECTORY, CONTROLLER_STATE, TF_MESSAGE)}
#: types a session may take its state from but not its commands, and why
STATE_ONLY_TYPES = {TF_MESSAGE: "a TF chain is a state (state_topic: /tf:BASE->TIP, composed "
                                "from /tf and /tf_static); take the commands from another "
                                "topic"}
#: types whose one topic may carry both the state and the commands of a session
SHARED_TOPIC_TYPES = (CONTROLLER_STATE,)
Rows = Callable[[Any], list[tuple[float, FloatArray]]]


def field_choices(type_name: str) -> tuple[str, ...]:
    """The fields a session may take from ``type_name`` (older names accepted too)."""
    fields = tuple(MSG_TYPES[type_name].fields)
    return fields + tuple(a for a, f in FIELD_ALIASES.items() if f in fields)


def extractor(type_name: str, field: str = "", role: str = "state") -> Extract:
    """message -> its field's numbers; an empty ``field`` is the type's default for the role
    (as in the bag reader)."""
    _, fld = field_of(type_name, "?", field or None, role)
    return lambda m: values_of(m, fld)


def rows_extractor(type_name: str, field: str = "", role: str = "state") -> Rows:
    """message -> its rows as (offset from the stamp in seconds, numbers): one row at 0 for
    most types; a trajectory gives one row per point at its ``time_from_start`` (as the bag
    reader does)."""
    t = MSG_TYPES[type_name]
    _, fld = field_of(type_name, "?", field or None, role)
    if not t.row_time:
        return lambda m: [(0.0, values_of(m, fld))]
    timed = timed_field(t, fld)

    def rows(m: Any) -> list[tuple[float, FloatArray]]:
        n = elements_of(m, timed.paths)
        row = values_of(m, timed)
        if n == 0 or row.size % n:
            return [(0.0, np.empty(0))]
        pts = row.reshape(n, -1)
        return [(float(p[0]) + 1e-9 * float(p[1]), p[2:]) for p in pts]

    return rows


def has_points(type_name: str) -> bool:
    """Whether a message of ``type_name`` carries several timed rows (a trajectory)."""
    return bool(MSG_TYPES[type_name].row_time)


class PointQueue:
    """Trajectory points live, as the bag reader takes them: each trajectory's points are
    held until the next trajectory arrives, and those at or after its start are replaced by
    it. ``push(start, points)`` gives the points that are final now."""

    def __init__(self) -> None:
        self._held: list[Any] = []

    def push(self, start: float, points: list[Any]) -> list[Any]:
        """``points``: tuples whose first item is the point's time."""
        out = [p for p in self._held if p[0] < start]
        self._held = list(points)
        return out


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
