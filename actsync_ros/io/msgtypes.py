"""The one table of message types the tool reads and writes: for each type, whether it has a
header, the float fields a stream may take from it, and how to build one.

A field is a list of *paths* into the message (``pose.position.x``, ``position``,
``points[*].positions``), each naming a number or a sequence of numbers; the field's values are
those numbers in order. ``[*]`` runs over every element of a sequence: the paths are repeated
for element 0, then element 1, ... (a TF message's transforms, a trajectory's points).
The same paths serve three readers, so they cannot disagree:

- a decoded message (rosbags' or rclpy's objects): :func:`values_of`;
- raw CDR or ROS 1 bytes, a whole batch at once: :mod:`.rawdecode` resolves each path to an
  offset in the message layout;
- the live node, which takes the same fields by the same names.

Pure Python and numpy: no rclpy, no rosbags.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .errors import ReaderError, WriterError

__all__ = ["Field", "MsgType", "MSG_TYPES", "STATE_TYPES", "COMMAND_TYPES", "SCALAR_TYPES",
           "JOINT_STATE", "JOINT_FIELDS", "FIELD_ALIASES", "ODOMETRY", "TF_MESSAGE",
           "CONTROLLER_STATE", "JOINT_TRAJECTORY", "msg_type", "field_of", "values_of",
           "names_of", "fell_back", "timed_field", "elements_of", "expand_paths", "wildcard",
           "for_layout", "header_ns", "build_message", "parse_path", "feature_name"]

FloatArray = NDArray[np.float64]


class Field(NamedTuple):
    """The numbers a field takes: ``paths`` in order; when they are all empty (a JointState
    without positions), ``fallback`` instead. ``names``: what each number is, where the table
    fixes it (``position.x``, ``linear.x``: the same in a Pose and a PoseStamped); empty where
    the message names its values itself (``MsgType.names_path``) or they are anonymous."""

    paths: tuple[str, ...]
    fallback: tuple[str, ...] = ()
    names: tuple[str, ...] = ()


class MsgType(NamedTuple):
    name: str                   # ``pkg/msg/Name``
    header: bool                # has ``header.stamp``
    fields: dict[str, Field]    # field name -> paths
    state_default: str          # field used when the topic carries the state
    command_default: str        # field used when the topic carries commands
    names_path: str = ""        # a string list naming the values (JointState ``name``);
    #                             several paths separated by commas (TF frame ids)
    row_time: tuple[str, ...] = ()  # one row per element of a ``[*]`` field, at the header
    #                             stamp plus these (sec, nanosec) of the element
    layouts: tuple[tuple[str, str], ...] = ()  # (field prefix, its name in another layout
    #                             of the same type: ROS 1 ``actual`` for ROS 2 ``feedback``)


def _xyz(base: str) -> tuple[str, ...]:
    return tuple(f"{base}.{c}" for c in "xyz")


def _xyzw(base: str) -> tuple[str, ...]:
    return tuple(f"{base}.{c}" for c in "xyzw")


def _named(pre: str, names: tuple[str, ...]) -> Field:
    """The numbers at ``pre`` + each name, named by the name alone."""
    return Field(tuple(pre + n for n in names), names=names)


def _pose_fields(p: str) -> dict[str, Field]:
    pre = p + "." if p else ""
    return {"position": _named(pre, _xyz("position")),
            "orientation": _named(pre, _xyzw("orientation")),
            "pose": _named(pre, _xyz("position") + _xyzw("orientation"))}


def _twist_fields(p: str) -> dict[str, Field]:
    pre = p + "." if p else ""
    return {"twist": _named(pre, _xyz("linear") + _xyz("angular")),
            "linear": _named(pre, _xyz("linear")),
            "angular": _named(pre, _xyz("angular"))}


JOINT_STATE = "sensor_msgs/msg/JointState"
_JOINT_FIELDS = {"position": Field(("position",)), "velocity": Field(("velocity",)),
                 "effort": Field(("effort",)),
                 "position_or_velocity": Field(("position",), ("velocity",))}
#: JointState fields whose values follow the message's name list
JOINT_FIELDS = tuple(_JOINT_FIELDS)
_ARRAY = {"data": Field(("data",))}
JOINT_TRAJECTORY = "trajectory_msgs/msg/JointTrajectory"
_TRAJ = {"positions": Field(("points[*].positions",)),
         "velocities": Field(("points[*].velocities",)),
         "accelerations": Field(("points[*].accelerations",))}
ODOMETRY = "nav_msgs/msg/Odometry"
_ODOM = {**_pose_fields("pose.pose"),
         "twist": _twist_fields("twist.twist")["twist"]}
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
#: per transform: its stamp (sec, nanosec), translation xyz and rotation xyzw
_TF = {"transforms": Field(("transforms[*].header.stamp.sec",
                            "transforms[*].header.stamp.nanosec",
                            *_xyz("transforms[*].transform.translation"),
                            *_xyzw("transforms[*].transform.rotation")))}
CONTROLLER_STATE = "control_msgs/msg/JointTrajectoryControllerState"
_CTRL = {"feedback": Field(("feedback.positions",)),
         "reference": Field(("reference.positions",)),
         "error": Field(("error.positions",)),
         "feedback_velocity": Field(("feedback.velocities",)),
         "reference_velocity": Field(("reference.velocities",))}

_TYPES = (
    MsgType("geometry_msgs/msg/PoseStamped", True, _pose_fields("pose"), "position", "position"),
    MsgType("geometry_msgs/msg/Pose", False, _pose_fields(""), "position", "position"),
    MsgType("geometry_msgs/msg/TwistStamped", True, _twist_fields("twist"), "twist", "twist"),
    MsgType("geometry_msgs/msg/Twist", False, _twist_fields(""), "twist", "twist"),
    MsgType(JOINT_STATE, True, _JOINT_FIELDS, "position", "position_or_velocity", "name"),
    MsgType("std_msgs/msg/Float64MultiArray", False, _ARRAY, "data", "data"),
    MsgType("std_msgs/msg/Float32MultiArray", False, _ARRAY, "data", "data"),
    MsgType("std_msgs/msg/Float64", False, _ARRAY, "data", "data"),
    MsgType("std_msgs/msg/Float32", False, _ARRAY, "data", "data"),
    MsgType(JOINT_TRAJECTORY, True, _TRAJ, "positions", "positions", "joint_names",
            row_time=("points[*].time_from_start.sec", "points[*].time_from_start.nanosec")),
    MsgType(ODOMETRY, True, _ODOM, "position", "twist"),
    MsgType(TF_MESSAGE, False, _TF, "transforms", "transforms",
            "transforms[*].header.frame_id,transforms[*].child_frame_id"),
    MsgType(CONTROLLER_STATE, True, _CTRL, "feedback", "reference", "joint_names",
            layouts=(("feedback.", "actual."), ("reference.", "desired."))),
)
#: every supported type by name (ROS 1 names are normalised to ``pkg/msg/Name`` by rosbags)
MSG_TYPES: dict[str, MsgType] = {t.name: t for t in _TYPES}
#: older field names still accepted
FIELD_ALIASES = {"linear+angular": "twist", "actual": "feedback", "desired": "reference"}

STATE_TYPES = ("geometry_msgs/msg/PoseStamped", "sensor_msgs/msg/JointState",
               "std_msgs/msg/Float64MultiArray", ODOMETRY, CONTROLLER_STATE)
COMMAND_TYPES = ("geometry_msgs/msg/TwistStamped", "trajectory_msgs/msg/JointTrajectory",
                 "std_msgs/msg/Float64MultiArray", "sensor_msgs/msg/JointState",
                 "geometry_msgs/msg/Twist", CONTROLLER_STATE)
SCALAR_TYPES = ("std_msgs/msg/Float64", "std_msgs/msg/Float32")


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
    (ODOMETRY, "position"): ("base_pos", ("odom", "odometry")),
    (ODOMETRY, "orientation"): ("base_quat", ("odom", "odometry")),
    (ODOMETRY, "pose"): ("base_pose", ("odom", "odometry")),
    (ODOMETRY, "twist"): ("base_twist", ("odom", "odometry")),
    (CONTROLLER_STATE, "feedback"): ("joint_pos", ("controller_state", "state")),
    (CONTROLLER_STATE, "feedback_velocity"): ("joint_vel", ("controller_state", "state")),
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
        default = MSG_TYPES[msgtype].state_default if msgtype in MSG_TYPES else field
        return base if field == default else f"{base}_{field}"
    suffix, words = named
    stem, changed = base, True
    while changed and stem:
        changed = False
        for w in words:
            if stem == w or stem.endswith("_" + w):
                stem, changed = stem[: max(len(stem) - len(w) - 1, 0)], True
    return f"{stem}_{suffix}" if stem else suffix


def msg_type(name: str, topic: str = "?") -> MsgType:
    try:
        return MSG_TYPES[name]
    except KeyError:
        raise ReaderError(f"topic {topic} has type {name}, which the reader does not "
                          f"support (supported: {', '.join(sorted(MSG_TYPES))})") from None


def field_of(name: str, topic: str, field: str | None, role: str) -> tuple[str, Field]:
    """The field used (its canonical name) and its paths, for ``topic`` of type ``name``."""
    t = msg_type(name, topic)
    used = field or (t.command_default if role == "command" else t.state_default)
    used = FIELD_ALIASES.get(used, used)
    if used not in t.fields:
        raise ReaderError(f"topic {topic} ({name}) has no field {used!r}; choose one of "
                          f"{', '.join(t.fields)}")
    return used, t.fields[used]


def parse_path(path: str) -> tuple[str | int, ...]:
    """``points[0].positions`` -> ("points", 0, "positions")."""
    out: list[str | int] = []
    for part in path.split("."):
        name, _, rest = part.partition("[")
        out.append(name)
        while rest:
            idx, _, rest = rest.partition("]")
            out.append(int(idx))
            rest = rest.lstrip("[")
    return tuple(out)


_PARSED: dict[str, tuple[str | int, ...]] = {}


def _resolve(msg: Any, path: str) -> Any:
    steps = _PARSED.get(path)
    if steps is None:
        steps = _PARSED[path] = parse_path(path)
    v = msg
    for s in steps:
        if isinstance(s, int):
            if len(v) <= s:
                return ()
            v = v[s]
        else:
            v = getattr(v, s)
    return v


def wildcard(paths: Sequence[str]) -> str:
    """The sequence a ``[*]`` path runs over (``points[*].positions`` -> ``points``), or
    "" when the paths have no ``[*]``."""
    for p in paths:
        head, star, _ = p.partition("[*]")
        if star:
            return head
    return ""


def expand_paths(paths: Sequence[str], n: int) -> tuple[str, ...]:
    """``[*]`` paths for elements 0..n-1, element by element (paths without ``[*]`` once)."""
    if not wildcard(paths):
        return tuple(paths)
    return tuple(p.replace("[*]", f"[{i}]", 1) for i in range(n) for p in paths)


def elements_of(msg: Any, paths: Sequence[str]) -> int:
    """How many elements the ``[*]`` of ``paths`` runs over in ``msg`` (1 without one)."""
    head = wildcard(paths)
    return len(_resolve(msg, head)) if head else 1


def for_layout(t: MsgType, fld: Field, top: Sequence[str]) -> Field:
    """``fld`` with its paths renamed for the layout whose top-level fields are ``top`` (a
    ROS 1 controller state has ``actual``/``desired`` where ROS 2 has ``feedback``/
    ``reference``)."""
    for ours, theirs in t.layouts:
        if ours.rstrip(".") not in top and theirs.rstrip(".") in top:
            fld = Field(*(tuple(theirs + p[len(ours):] if p.startswith(ours) else p
                                for p in paths) for paths in fld))
    return fld


def _strings_at(msg: Any, names_path: str) -> tuple[str, ...]:
    """The strings at ``names_path`` (comma-separated paths, ``[*]`` allowed), in order."""
    paths = names_path.split(",")
    out: list[str] = []
    for p in expand_paths(paths, elements_of(msg, paths)):
        v = _resolve(msg, p)
        out.extend([v] if isinstance(v, str) else map(str, v))
    return tuple(out)


def values_of(msg: Any, field: Field) -> FloatArray:
    """The field's numbers in a decoded message, as one float64 row (empty when absent)."""
    row = _gather(msg, field.paths)
    if row.size == 0 and field.fallback:
        row = _gather(msg, field.fallback)
    return row


def _gather(msg: Any, paths: Sequence[str]) -> FloatArray:
    if not paths:   # a field without numbers (an episode marker): one constant
        return np.zeros(1)
    if wildcard(paths):
        parts = [np.asarray(_resolve(msg, p), dtype=np.float64).ravel()
                 for p in expand_paths(paths, elements_of(msg, paths))]
        return np.concatenate(parts) if parts else np.empty(0)
    if len(paths) == 1:
        return np.asarray(_resolve(msg, paths[0]), dtype=np.float64).ravel()
    return np.array([_resolve(msg, p) for p in paths], dtype=np.float64).ravel()


def timed_field(t: MsgType, fld: Field) -> Field:
    """``fld`` of a type with ``row_time``, each element's (sec, nanosec) before its numbers:
    one row per element (a trajectory point) with its own time."""
    return Field(t.row_time + fld.paths, t.row_time + fld.fallback if fld.fallback else ())


def names_of(msg: Any, name: str) -> tuple[str, ...] | None:
    """The names a message gives its values (JointState ``name``; a TF message its frame
    ids, parent and child of each transform), None for a type that names none."""
    t = MSG_TYPES.get(name)
    if t is None or not t.names_path:
        return None
    return _strings_at(msg, t.names_path)


def fell_back(msg: Any, field: Field) -> bool:
    """Whether the message's values come from the field's ``fallback`` (a JointState command
    with an empty ``position`` and a filled ``velocity``)."""
    return bool(field.fallback) and _gather(msg, field.paths).size == 0 \
        and _gather(msg, field.fallback).size > 0


def header_ns(msg: Any) -> int:
    """``header.stamp`` in nanoseconds (0 when zero: the caller then uses receive/log time)."""
    st = msg.header.stamp
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


Factory = Callable[[str], Any]


def build_message(make: Factory, name: str, stamp_ns: int, values: Sequence[float] | FloatArray,
                  *, ros1: bool = False, names: Sequence[str] | None = None,
                  as_list: bool = False, frame_id: str = "base",
                  points_s: Sequence[float] | None = None) -> Any:
    """A message of type ``name`` carrying ``values`` in its default field, built from the
    classes ``make(type_name)`` returns (rosbags' typestore or rclpy's generated classes).
    PoseStamped/Pose/Odometry take 3 (position) or 7 (position + xyzw) values; Twist(Stamped)
    6; JointState positions; JointTrajectory one point of positions, or with ``points_s``
    (each point's time_from_start) one row of ``values`` per point; arrays any number.
    ``as_list`` passes sequences as lists of floats (rclpy), else as float64 arrays."""
    v = np.asarray(values, dtype=np.float64).ravel()

    def seq(x: NDArray[Any]) -> Any:
        return [float(e) for e in x] if as_list else x

    def header() -> Any:
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        stamp = make("builtin_interfaces/msg/Time")(sec=sec, nanosec=nsec)
        if ros1:
            return make("std_msgs/msg/Header")(seq=0, stamp=stamp, frame_id=frame_id)
        return make("std_msgs/msg/Header")(stamp=stamp, frame_id=frame_id)

    def joint_names() -> list[str]:
        return list(names) if names is not None else [f"joint_{i}" for i in range(v.size)]

    def twist(w: NDArray[Any]) -> Any:
        V = make("geometry_msgs/msg/Vector3")
        return make("geometry_msgs/msg/Twist")(
            linear=V(x=float(w[0]), y=float(w[1]), z=float(w[2])),
            angular=V(x=float(w[3]), y=float(w[4]), z=float(w[5])))

    if name in ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/Pose", ODOMETRY):
        q = v[3:7] if v.size >= 7 else np.array([0.0, 0.0, 0.0, 1.0])
        pose = make("geometry_msgs/msg/Pose")(
            position=make("geometry_msgs/msg/Point")(x=float(v[0]), y=float(v[1]),
                                                      z=float(v[2])),
            orientation=make("geometry_msgs/msg/Quaternion")(
                x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])))
        if name == ODOMETRY:
            cov = np.zeros(36)
            return make(name)(
                header=header(), child_frame_id="base_link",
                pose=make("geometry_msgs/msg/PoseWithCovariance")(pose=pose,
                                                                  covariance=seq(cov)),
                twist=make("geometry_msgs/msg/TwistWithCovariance")(twist=twist(np.zeros(6)),
                                                                    covariance=seq(cov)))
        return pose if name.endswith("/Pose") else make(name)(header=header(), pose=pose)
    if name in ("geometry_msgs/msg/TwistStamped", "geometry_msgs/msg/Twist"):
        tw = twist(v)
        return tw if name.endswith("/Twist") else make(name)(header=header(), twist=tw)
    if name == JOINT_STATE:
        empty = np.empty(0)
        return make(name)(header=header(), name=joint_names(), position=seq(v),
                          velocity=seq(empty), effort=seq(empty))
    if name in ("std_msgs/msg/Float64MultiArray", "std_msgs/msg/Float32MultiArray"):
        layout = make("std_msgs/msg/MultiArrayLayout")(dim=[], data_offset=0)
        data = v.astype(np.float32) if name.endswith("32MultiArray") and not as_list else v
        return make(name)(layout=layout, data=seq(data) if as_list else data)
    if name in ("std_msgs/msg/Float64", "std_msgs/msg/Float32"):
        return make(name)(data=float(v[0]))
    if name == JOINT_TRAJECTORY:
        empty = np.empty(0)
        offsets = [0.0] if points_s is None else [float(x) for x in points_s]
        rows = v.reshape(len(offsets), -1)
        pts = []
        for off, row in zip(offsets, rows):
            sec, nsec = divmod(int(round(off * 1e9)), 1_000_000_000)
            pts.append(make("trajectory_msgs/msg/JointTrajectoryPoint")(
                positions=seq(row), velocities=seq(empty), accelerations=seq(empty),
                effort=seq(empty),
                time_from_start=make("builtin_interfaces/msg/Duration")(sec=sec,
                                                                        nanosec=nsec)))
        v = rows[0]
        return make(name)(header=header(), joint_names=joint_names(), points=pts)
    raise WriterError(f"cannot build messages of type {name}; supported: "
                      f"{', '.join(sorted(MSG_TYPES))}")
