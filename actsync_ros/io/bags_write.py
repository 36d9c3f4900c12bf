"""Writing bags in every container the reader supports (for the recorder, tests, benchmarks):
ROS 2 bag directories with MCAP or sqlite3 storage, bare ``.mcap`` files and ROS 1 ``.bag``.

The bag is written through ``atomic.atomic_output``: under a hidden temporary name next to the
target, flushed to disk and renamed into place when complete, with interrupts held back while
the temporary name is made and removed. An interrupted or killed recording never leaves a
half-written bag at the target path.
"""
from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .atomic import atomic_output
from .errors import WriterError
from .msgtypes import CONTROLLER_STATE, TF_MESSAGE, build_message

__all__ = ["CONTAINERS", "BagWriter", "write_bag", "make_message", "CONTROLLER_STATE_MSG"]

#: container name -> (ROS 1?, rosbag2 storage plugin name or None)
CONTAINERS: dict[str, tuple[bool, str | None]] = {
    "mcap": (False, "MCAP"),        # ROS 2 bag directory, MCAP storage
    "sqlite3": (False, "SQLITE3"),  # ROS 2 bag directory, sqlite3 storage
    "bare-mcap": (False, "MCAP"),   # a single .mcap file
    "ros1": (True, None),           # ROS 1 .bag file
}


#: control_msgs/JointTrajectoryControllerState as each ROS release defines it (neither is in
#: rosbags' built-in type stores; a bag carries the definition it was written with)
CONTROLLER_STATE_MSG = {
    False: """std_msgs/Header header
string[] joint_names
trajectory_msgs/JointTrajectoryPoint reference
trajectory_msgs/JointTrajectoryPoint feedback
trajectory_msgs/JointTrajectoryPoint error
trajectory_msgs/JointTrajectoryPoint output
string[] multi_dof_joint_names
""",
    True: """std_msgs/Header header
string[] joint_names
trajectory_msgs/JointTrajectoryPoint desired
trajectory_msgs/JointTrajectoryPoint actual
trajectory_msgs/JointTrajectoryPoint error
"""}


def _typestore(ros1: bool) -> Any:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_JAZZY)
    ts.register(get_types_from_msg(CONTROLLER_STATE_MSG[ros1], CONTROLLER_STATE))
    if TF_MESSAGE not in ts.types:
        ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                       TF_MESSAGE))
    return ts


def make_message(ts: Any, msgtype: str, stamp_ns: int, values: Sequence[float] | NDArray[Any],
                 ros1: bool = False, names: Sequence[str] | None = None) -> Any:
    """A rosbags message of a supported type carrying ``values`` (see
    ``msgtypes.build_message``, the one builder the recorder and the live publisher share)."""
    if msgtype == "std_msgs/msg/String":
        raise WriterError("use BagWriter.string for std_msgs/msg/String")
    return build_message(lambda name: ts.types[name], msgtype, stamp_ns, values, ros1=ros1,
                         names=names)


class BagWriter:
    """Write messages to one bag; ``with BagWriter(path, container) as w: w.add(...)``."""

    def __init__(self, path: Path | str, container: str = "mcap") -> None:
        if container not in CONTAINERS:
            raise WriterError(f"unknown bag container {container!r}; choose one of "
                              f"{', '.join(CONTAINERS)}")
        self.path = Path(path)
        self.container = container
        self.ros1, self._plugin = CONTAINERS[container]
        self.typestore = _typestore(self.ros1)
        self._conns: dict[str, Any] = {}
        self._writer: Any = None
        self._tmp: Path | None = None
        self._output: contextlib.ExitStack | None = None
        self._serialize: Callable[[Any, str], bytes] = (
            self.typestore.serialize_ros1 if self.ros1 else self.typestore.serialize_cdr)

    def __enter__(self) -> BagWriter:
        # the bag library names a ROS 2 bag's files after its directory: the bag is made as
        # ``bag`` inside a workspace, and only it (or its one .mcap file) takes the target's
        # place; an existing target gets the message every writer gives
        inner = "bag.bag" if self.ros1 else "bag/bag.mcap" if self.container == "bare-mcap" \
            else "bag"
        stack = contextlib.ExitStack()
        work = stack.enter_context(atomic_output(self.path, "dir", overwrite=False,
                                                 keep=inner))
        try:
            if self.ros1:
                from rosbags.rosbag1 import Writer as W1

                self._tmp = work / inner
                self._writer = W1(self._tmp)
            else:
                from rosbags.rosbag2 import StoragePlugin
                from rosbags.rosbag2 import Writer as W2

                self._tmp = work / "bag"
                self._writer = W2(self._tmp, version=9,
                                  storage_plugin=getattr(StoragePlugin, str(self._plugin)))
            self._writer.open()
        except BaseException:
            stack.__exit__(*sys.exc_info())
            raise
        self._output = stack
        return self

    def add_topic(self, topic: str, msgtype: str) -> None:
        self._conns[topic] = self._writer.add_connection(topic, msgtype, typestore=self.typestore)

    def write(self, topic: str, log_ns: int, msg: Any) -> None:
        self._writer.write(self._conns[topic], int(log_ns), self._serialize(msg, msg.__msgtype__))

    def write_raw(self, topic: str, log_ns: int, data: bytes) -> None:
        self._writer.write(self._conns[topic], int(log_ns), data)

    def string(self, text: str) -> Any:
        return self.typestore.types["std_msgs/msg/String"](data=text)

    def message(self, msgtype: str, stamp_ns: int, values: Sequence[float] | NDArray[Any],
                names: Sequence[str] | None = None) -> Any:
        return make_message(self.typestore, msgtype, stamp_ns, values, self.ros1, names)

    def _header(self, stamp_ns: int, frame_id: str = "") -> Any:
        T = self.typestore.types
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        stamp = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
        if self.ros1:
            return T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame_id)
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)

    def tf_message(self, transforms: Sequence[tuple[int, str, str, Sequence[float]]]) -> Any:
        """A tf2_msgs/TFMessage of (stamp ns, parent, child, pose): pose is translation xyz,
        optionally followed by the rotation quaternion xyzw (identity if absent)."""
        T = self.typestore.types
        V, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
        out = []
        for stamp, parent, child, pose in transforms:
            p = [float(x) for x in pose]
            q = p[3:7] if len(p) >= 7 else [0.0, 0.0, 0.0, 1.0]
            out.append(T["geometry_msgs/msg/TransformStamped"](
                header=self._header(stamp, parent), child_frame_id=child,
                transform=T["geometry_msgs/msg/Transform"](
                    translation=V(x=p[0], y=p[1], z=p[2]),
                    rotation=Q(x=q[0], y=q[1], z=q[2], w=q[3]))))
        return T[TF_MESSAGE](transforms=out)

    def controller_state(self, stamp_ns: int, names: Sequence[str],
                         reference: Sequence[float] | NDArray[Any],
                         feedback: Sequence[float] | NDArray[Any]) -> Any:
        """A control_msgs JointTrajectoryControllerState in this container's layout (ROS 2
        reference/feedback/error/output, ROS 1 desired/actual/error)."""
        T = self.typestore.types
        z = np.zeros(0)

        def pt(q: Any) -> Any:
            return T["trajectory_msgs/msg/JointTrajectoryPoint"](
                positions=np.asarray(q, dtype=np.float64), velocities=z, accelerations=z,
                effort=z, time_from_start=T["builtin_interfaces/msg/Duration"](sec=0,
                                                                               nanosec=0))
        ref, fb = np.asarray(reference, dtype=np.float64), np.asarray(feedback, dtype=np.float64)
        err = ref - fb if ref.shape == fb.shape else z
        if self.ros1:
            return T[CONTROLLER_STATE](header=self._header(stamp_ns), joint_names=list(names),
                                       desired=pt(ref), actual=pt(fb), error=pt(err))
        return T[CONTROLLER_STATE](header=self._header(stamp_ns), joint_names=list(names),
                                   reference=pt(ref), feedback=pt(fb), error=pt(err),
                                   output=pt(z), multi_dof_joint_names=[])

    def trajectory(self, stamp_ns: int, names: Sequence[str],
                   points: Sequence[tuple[float, Sequence[float]]]) -> Any:
        """A trajectory_msgs/JointTrajectory of (time_from_start s, positions) points."""
        return build_message(lambda name: self.typestore.types[name],
                             "trajectory_msgs/msg/JointTrajectory", stamp_ns,
                             np.array([p for _, p in points], dtype=np.float64), ros1=self.ros1,
                             names=names, points_s=[t for t, _ in points])

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        """Close the bag; without an error it takes the target's place (``atomic_output``),
        with one it is removed and the target stays as it was."""
        assert self._output is not None
        output, self._output = self._output, None
        try:
            self._writer.close()
        except BaseException:
            output.__exit__(*sys.exc_info())
            raise
        output.__exit__(exc_type, exc, tb)


@contextlib.contextmanager
def write_bag(path: Path | str, container: str = "mcap") -> Iterator[BagWriter]:
    with BagWriter(path, container) as w:
        yield w
