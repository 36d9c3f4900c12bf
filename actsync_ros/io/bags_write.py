"""Writing bags in every container the reader supports (for the recorder, tests, benchmarks):
ROS 2 bag directories with MCAP or sqlite3 storage, bare ``.mcap`` files and ROS 1 ``.bag``.

The bag is written next to the target under a temporary name and renamed into place when
complete, so an interrupted recording never leaves a half-written bag at the target path.
"""
from __future__ import annotations

import contextlib
import shutil
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import WriterError

__all__ = ["CONTAINERS", "BagWriter", "write_bag", "make_message"]

#: container name -> (ROS 1?, rosbag2 storage plugin name or None)
CONTAINERS: dict[str, tuple[bool, str | None]] = {
    "mcap": (False, "MCAP"),        # ROS 2 bag directory, MCAP storage
    "sqlite3": (False, "SQLITE3"),  # ROS 2 bag directory, sqlite3 storage
    "bare-mcap": (False, "MCAP"),   # a single .mcap file
    "ros1": (True, None),           # ROS 1 .bag file
}


def _typestore(ros1: bool) -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_JAZZY)


def make_message(ts: Any, msgtype: str, stamp_ns: int, values: Sequence[float] | NDArray[Any],
                 ros1: bool = False, names: Sequence[str] | None = None) -> Any:
    """A message of a supported type carrying ``values`` (stamped ``stamp_ns`` if it has a
    header). PoseStamped takes 3 (position) or 7 (position + xyzw quaternion) values;
    TwistStamped 6; JointState positions; JointTrajectory one point of positions."""
    T = ts.types
    v = np.asarray(values, dtype=np.float64).ravel()

    def header() -> Any:
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        stamp = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
        if ros1:
            return T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id="base")
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id="base")

    if msgtype == "geometry_msgs/msg/PoseStamped":
        q = v[3:7] if v.size >= 7 else (0.0, 0.0, 0.0, 1.0)
        pose = T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=v[0], y=v[1], z=v[2]),
            orientation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]))
        return T[msgtype](header=header(), pose=pose)
    if msgtype == "geometry_msgs/msg/TwistStamped":
        V = T["geometry_msgs/msg/Vector3"]
        tw = T["geometry_msgs/msg/Twist"](linear=V(x=v[0], y=v[1], z=v[2]),
                                           angular=V(x=v[3], y=v[4], z=v[5]))
        return T[msgtype](header=header(), twist=tw)
    if msgtype == "sensor_msgs/msg/JointState":
        nm = list(names) if names is not None else [f"joint_{i}" for i in range(v.size)]
        return T[msgtype](header=header(), name=nm, position=v, velocity=np.empty(0),
                          effort=np.empty(0))
    if msgtype in ("std_msgs/msg/Float64MultiArray",):
        layout = T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
        return T[msgtype](layout=layout, data=v)
    if msgtype == "std_msgs/msg/Float64":
        return T[msgtype](data=float(v[0]))
    if msgtype == "std_msgs/msg/String":
        raise WriterError("use make_string for std_msgs/msg/String")
    if msgtype == "trajectory_msgs/msg/JointTrajectory":
        dur = T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0)
        pt = T["trajectory_msgs/msg/JointTrajectoryPoint"](
            positions=v, velocities=np.empty(0), accelerations=np.empty(0), effort=np.empty(0),
            time_from_start=dur)
        nm = list(names) if names is not None else [f"joint_{i}" for i in range(v.size)]
        return T[msgtype](header=header(), joint_names=nm, points=[pt])
    raise WriterError(f"cannot build messages of type {msgtype}")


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
        self._serialize: Callable[[Any, str], bytes] = (
            self.typestore.serialize_ros1 if self.ros1 else self.typestore.serialize_cdr)

    def __enter__(self) -> BagWriter:
        parent = self.path.parent if str(self.path.parent) else Path(".")
        if not parent.is_dir():
            raise WriterError(f"output directory {parent} does not exist")
        if self.path.exists():
            raise WriterError(f"{self.path} already exists; choose a new output path")
        self._tmpdir = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.", dir=parent))
        if self.ros1:
            from rosbags.rosbag1 import Writer as W1

            self._tmp = self._tmpdir / "bag.bag"
            self._writer = W1(self._tmp)
        else:
            from rosbags.rosbag2 import StoragePlugin
            from rosbags.rosbag2 import Writer as W2

            self._tmp = self._tmpdir / "bag"
            self._writer = W2(self._tmp, version=9,
                              storage_plugin=getattr(StoragePlugin, str(self._plugin)))
        self._writer.open()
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

    def __exit__(self, exc_type: object, *exc: object) -> None:
        try:
            self._writer.close()
            if exc_type is None:
                assert self._tmp is not None
                src = self._tmp
                if self.container == "bare-mcap":
                    src = next(self._tmp.glob("*.mcap"))
                if self.path.exists():
                    raise WriterError(f"{self.path} appeared while writing; not replaced")
                src.rename(self.path)
        finally:
            shutil.rmtree(self._tmpdir, ignore_errors=True)


@contextlib.contextmanager
def write_bag(path: Path | str, container: str = "mcap") -> Iterator[BagWriter]:
    with BagWriter(path, container) as w:
        yield w
