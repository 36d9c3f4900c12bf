"""`actsync dashboard`: the live monitor's sessions as a web page and /status.json."""
from __future__ import annotations

import argparse

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    from .extras import add_placeholder, missing_extras

    if missing_extras("dashboard"):  # its options live beside the node, which needs ROS
        add_placeholder(sub, "dashboard", "serve the live monitor's sessions as a web page")
        return
    from ..ros.dashboard import add_arguments

    p = sub.add_parser(
        "dashboard", help="serve the live monitor's sessions as a web page (/) and "
        "/status.json", description="A ROS 2 node that subscribes to /diagnostics and "
        "/actsync/report and serves one card per session, the latency and confidence over the "
        "last hour and the alarm history. Binds to 127.0.0.1 unless --host says otherwise; "
        "Ctrl-C stops it.")
    add_arguments(p)
    p.add_argument("--ros-args", dest="ros_args", nargs=argparse.REMAINDER, default=[],
                   metavar="...", help="ROS arguments for the node (e.g. -r __ns:=/robot1)")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from ..ros.dashboard import run

    return run(args, ["--ros-args", *args.ros_args] if args.ros_args else [])
