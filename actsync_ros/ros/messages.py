"""rclpy glue for the monitor's message table: message classes and header stamps.

The table itself (type names, fields, extractors) is rclpy-free: ``monitor/messages.py``.
Messages without a header (or with a zero stamp) get the receive time; the session reports
which was used.
"""
from __future__ import annotations

import importlib
from typing import Any

from ..core import ConfigError
from ..monitor.messages import (MESSAGE_TYPES, MessageKind, PointQueue, extractor,
                                fallback_reader, field_choices, has_points, names_reader,
                                rows_extractor)

__all__ = ["MESSAGE_TYPES", "MessageKind", "field_choices", "message_class", "ros_class",
           "extractor", "rows_extractor", "names_reader", "fallback_reader", "header_stamp",
           "PointQueue", "has_points"]


def ros_class(type_name: str) -> Any:
    """The rclpy class of any ``pkg/msg/Name`` (headers, points, ... as well)."""
    pkg, _, cls = type_name.rpartition("/")
    return getattr(importlib.import_module(pkg.replace("/", ".")), cls)


#: message packages with no wheel on PyPI: the repository's interfaces/ builds them
BUILT_HERE = ("tf2_msgs", "control_msgs")


def message_class(type_name: str) -> type:
    """The rclpy class; ConfigError naming the package when its Python package is missing."""
    kind = MESSAGE_TYPES[type_name]
    try:
        module = importlib.import_module(kind.module)
    except ImportError:
        pkg = kind.module.split(".")[0]
        how = ("build it into this environment with scripts/build_interfaces.sh (make venv "
               "does)" if pkg in BUILT_HERE else f"pip install ros-jazzy-{pkg.replace('_', '-')}")
        raise ConfigError(f"message type {type_name} needs the ROS 2 Python package {pkg}, "
                          f"which is not installed ({how}, or source a ROS 2 installation "
                          f"that has it)") from None
    return getattr(module, kind.cls)  # type: ignore[no-any-return]


def header_stamp(msg: Any) -> float | None:
    """Seconds from ``msg.header.stamp``; None when absent or zero (then receive time is used)."""
    header = getattr(msg, "header", None)
    if header is None:
        return None
    st = header.stamp
    if st.sec == 0 and st.nanosec == 0:
        return None
    return float(st.sec) + 1e-9 * float(st.nanosec)
