"""Telling a Ctrl-C/SIGTERM shutdown apart from a real failure.

rclpy's signal handler shuts the context down from wherever the main thread is. If that is
inside `Executor.spin()` while it builds its wait set, or inside a `publish()`, rclpy raises
`RCLError` ("the given context is not valid") instead of `ExternalShutdownException`. That is a
normal stop, not a crash, and must exit 0 like any other Ctrl-C.
"""
from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any


def stopped_by_shutdown(err: BaseException, context: Any = None, wait_s: float = 1.0) -> bool:
    """True when `err` is rclpy reporting that the context was shut down under it. rclpy shuts
    the context down from its own signal-handling thread, so a Ctrl-C that has already broken
    a call in the main thread (a message being taken fails with pybind11's "Unable to convert
    call argument") may not have shut it down yet: the context gets ``wait_s`` to follow."""
    import time

    import rclpy

    if not isinstance(err, RuntimeError):
        return False
    deadline = time.monotonic() + wait_s
    while rclpy.ok(context=context):
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.01)
    return True


@contextmanager
def stop_quietly(context: Any = None) -> Iterator[None]:
    """Run a spin or publish loop; Ctrl-C, SIGTERM and their rclpy aftermath end it quietly,
    anything else propagates."""
    from rclpy.executors import ExternalShutdownException

    try:
        yield
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError as err:
        if not stopped_by_shutdown(err, context):
            raise


def split_ros_args(argv: Sequence[str] | None) -> tuple[list[str], list[str]]:
    """A console script's own arguments and the ROS ones (``--ros-args`` onwards), from
    ``sys.argv`` when ``argv`` is None (its first item is the program name)."""
    import sys

    args = list(sys.argv if argv is None else argv)[1:]
    if "--ros-args" not in args:
        return args, []
    i = args.index("--ros-args")
    return args[:i], args[i:]
