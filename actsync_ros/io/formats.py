"""Which reader an input needs, from its content (magic bytes) and layout."""
from __future__ import annotations

from pathlib import Path

from .errors import ReaderError

__all__ = ["detect_format"]

_HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"


def detect_format(path: Path) -> str:
    """One of robomimic, robosuite-raw, rosbag2, mcap, ros1bag, lerobot."""
    from .paths import require_regular

    path = Path(path)
    require_regular(path)  # a FIFO or device would block the read below
    if not path.exists():
        raise ReaderError(f"{path}: no such file or directory")
    if path.is_dir():
        if (path / "meta" / "info.json").is_file():
            return "lerobot"
        marks = ("metadata.yaml",)
        if any((path / m).exists() for m in marks) or any(path.glob("*.mcap")) \
                or any(path.glob("*.db3")):
            return "rosbag2"
        raise ReaderError(f"{path}: directory is not a ROS 2 bag "
                          f"(no metadata.yaml, .mcap or .db3) or a LeRobot dataset "
                          f"(no meta/info.json)")
    try:
        with open(path, "rb") as fh:
            head = fh.read(16)
    except OSError as err:
        raise ReaderError(f"{path}: cannot read input ({err.strerror or err})") from err
    if head.startswith(_HDF5_MAGIC):
        from .robomimic import is_raw_robosuite, open_hdf5

        with open_hdf5(path) as f:
            return "robosuite-raw" if is_raw_robosuite(f) else "robomimic"
    if head.startswith(b"\x89MCAP"):
        return "mcap"
    if head.startswith(b"#ROSBAG V2.0"):
        return "ros1bag"
    if head.startswith(b"SQLite format 3"):
        return "rosbag2"
    raise ReaderError(f"{path}: unsupported input (not RoboMimic/robosuite HDF5, a ROS 2 bag "
                      f"directory, .mcap or ROS 1 .bag)")
