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

from numpy.typing import NDArray

from .errors import WriterError
from .msgtypes import build_message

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
