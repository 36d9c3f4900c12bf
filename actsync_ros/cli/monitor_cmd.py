"""`actsync monitor`: the live node (same as `ros2 run actsync_ros monitor`)."""
from __future__ import annotations

import argparse

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    # Never reached through parse_args: main() hands `monitor ...` to the node unparsed, so
    # --ros-args stays intact. Listed here so it shows in --help.
    sub.add_parser("monitor", help="the live ROS 2 node (accepts --ros-args ...)",
                   add_help=False)
