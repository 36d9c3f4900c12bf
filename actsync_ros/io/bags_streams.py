"""Message types the bag reader understands: which float fields each one offers, and how to
pull them out of a deserialized message without keeping the message."""
from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .errors import ReaderError

__all__ = ["FieldTable", "STATE_TYPES", "COMMAND_TYPES", "SCALAR_TYPES", "extractor",
           "default_field", "has_header", "feature_name", "JOINT_STATE", "JOINT_FIELDS"]

Extract = Callable[[Any], Sequence[float]]


def _xyz(v: Any) -> tuple[float, float, float]:
    return (v.x, v.y, v.z)


def _quat(q: Any) -> tuple[float, float, float, float]:
    return (q.x, q.y, q.z, q.w)


def _first_point(name: str) -> Extract:
    def get(m: Any) -> Sequence[float]:
        if not m.points:
            return ()
        return getattr(m.points[0], name)  # type: ignore[no-any-return]
    return get


class FieldTable(NamedTuple):
    fields: dict[str, Extract]   # field name -> extractor
    state_default: str           # field used when the topic carries the state
    command_default: str         # field used when the topic carries commands


_POSE = FieldTable({
    "position": lambda m: _xyz(m.pose.position),
    "orientation": lambda m: _quat(m.pose.orientation),
    "pose": lambda m: (*_xyz(m.pose.position), *_quat(m.pose.orientation)),
}, "position", "position")
_TWIST = FieldTable({
    "linear": lambda m: _xyz(m.twist.linear),
    "angular": lambda m: _xyz(m.twist.angular),
    "linear+angular": lambda m: (*_xyz(m.twist.linear), *_xyz(m.twist.angular)),
}, "linear+angular", "linear+angular")
_JOINTS = FieldTable({
    "position": lambda m: m.position,
    "velocity": lambda m: m.velocity,
    "effort": lambda m: m.effort,
    "position_or_velocity": lambda m: m.position if len(m.position) else m.velocity,
}, "position", "position_or_velocity")
_ARRAY = FieldTable({"data": lambda m: m.data}, "data", "data")
_SCALAR = FieldTable({"data": lambda m: (m.data,)}, "data", "data")
_TRAJ = FieldTable({
    "positions": _first_point("positions"),
    "velocities": _first_point("velocities"),
    "accelerations": _first_point("accelerations"),
}, "positions", "positions")

#: every supported message type (ROS 1 names are normalised to ``pkg/msg/Name`` by rosbags)
TYPES: dict[str, FieldTable] = {
    "geometry_msgs/msg/PoseStamped": _POSE,
    "geometry_msgs/msg/TwistStamped": _TWIST,
    "sensor_msgs/msg/JointState": _JOINTS,
    "std_msgs/msg/Float64MultiArray": _ARRAY,
    "std_msgs/msg/Float32MultiArray": _ARRAY,
    "std_msgs/msg/Float64": _SCALAR,
    "std_msgs/msg/Float32": _SCALAR,
    "trajectory_msgs/msg/JointTrajectory": _TRAJ,
}
STATE_TYPES = ("geometry_msgs/msg/PoseStamped", "sensor_msgs/msg/JointState",
               "std_msgs/msg/Float64MultiArray")
COMMAND_TYPES = ("geometry_msgs/msg/TwistStamped", "trajectory_msgs/msg/JointTrajectory",
                 "std_msgs/msg/Float64MultiArray", "sensor_msgs/msg/JointState")
SCALAR_TYPES = ("std_msgs/msg/Float64", "std_msgs/msg/Float32")
_HEADERLESS = {"std_msgs/msg/Float64MultiArray", "std_msgs/msg/Float32MultiArray",
               "std_msgs/msg/Float64", "std_msgs/msg/Float32"}


JOINT_STATE = "sensor_msgs/msg/JointState"
#: JointState fields whose values follow the message's name list
JOINT_FIELDS = ("position", "velocity", "effort", "position_or_velocity")

#: (type, field) -> (feature suffix, trailing topic words the suffix replaces)
_POSE_WORDS = ("pose", "eef", "ee", "end_effector")
_JOINT_WORDS = ("joint_states", "joint_state", "joints", "states", "state")
_NAMES: dict[tuple[str, str], tuple[str, tuple[str, ...]]] = {
    ("geometry_msgs/msg/PoseStamped", "position"): ("eef_pos", _POSE_WORDS),
    ("geometry_msgs/msg/PoseStamped", "orientation"): ("eef_quat", _POSE_WORDS),
    ("geometry_msgs/msg/PoseStamped", "pose"): ("eef_pose", _POSE_WORDS),
    (JOINT_STATE, "position"): ("joint_pos", _JOINT_WORDS),
    (JOINT_STATE, "velocity"): ("joint_vel", _JOINT_WORDS),
    (JOINT_STATE, "effort"): ("joint_effort", _JOINT_WORDS),
    (JOINT_STATE, "position_or_velocity"): ("joint_pos_or_vel", _JOINT_WORDS),
}


def feature_name(topic: str, msgtype: str, field: str) -> str:
    """A state feature named by what it holds, in RoboMimic's style: the topic's path with its
    trailing type words replaced by the quantity (``/robot0/eef_pose`` position ->
    ``robot0_eef_pos``, orientation -> ``robot0_eef_quat``; ``/robot0/joint_states``
    position -> ``robot0_joint_pos``). Arrays keep the topic's name (``/object/state`` ->
    ``object_state``), with ``_FIELD`` appended for a field other than the default."""
    base = "_".join(p for p in topic.strip("/").split("/") if p)
    named = _NAMES.get((msgtype, field))
    if named is None:
        base = base or "state"
        default = TYPES[msgtype].state_default if msgtype in TYPES else field
        return base if field == default else f"{base}_{field}"
    suffix, words = named
    stem, changed = base, True
    while changed and stem:
        changed = False
        for w in words:
            if stem == w or stem.endswith("_" + w):
                stem, changed = stem[: max(len(stem) - len(w) - 1, 0)], True
    return f"{stem}_{suffix}" if stem else suffix


def has_header(msgtype: str) -> bool:
    return msgtype in TYPES and msgtype not in _HEADERLESS


def default_field(msgtype: str, role: str) -> str:
    table = _table(msgtype, "?")
    return table.command_default if role == "command" else table.state_default


def _table(msgtype: str, topic: str) -> FieldTable:
    try:
        return TYPES[msgtype]
    except KeyError:
        raise ReaderError(f"topic {topic} has type {msgtype}, which the reader does not "
                          f"support (supported: {', '.join(sorted(TYPES))})") from None


def extractor(msgtype: str, topic: str, field: str | None, role: str) -> tuple[str, Extract]:
    """The field used and a function message -> floats for ``topic`` of type ``msgtype``."""
    table = _table(msgtype, topic)
    name = field or (table.command_default if role == "command" else table.state_default)
    if name not in table.fields:
        raise ReaderError(f"topic {topic} ({msgtype}) has no field {name!r}; choose one of "
                          f"{', '.join(table.fields)}")
    return name, table.fields[name]


def as_row(values: Sequence[float]) -> NDArray[Any]:
    return np.asarray(values, dtype=np.float64).ravel()
