"""rclpy glue for the monitor's message table: message classes and header stamps.

The table itself (type names, fields, extractors) is rclpy-free: ``monitor/messages.py``.
Messages without a header (or with a zero stamp) get the receive time; the session reports
which was used.
"""
from __future__ import annotations

import importlib
from typing import Any

from ..monitor.messages import (MESSAGE_TYPES, MessageKind, extractor, fallback_reader,
                                field_choices, names_reader)

__all__ = ["MESSAGE_TYPES", "MessageKind", "field_choices", "message_class", "ros_class",
           "extractor", "names_reader", "fallback_reader", "header_stamp"]


def ros_class(type_name: str) -> Any:
    """The rclpy class of any ``pkg/msg/Name`` (headers, points, ... as well)."""
    pkg, _, cls = type_name.rpartition("/")
    return getattr(importlib.import_module(pkg.replace("/", ".")), cls)


def message_class(type_name: str) -> type:
    kind = MESSAGE_TYPES[type_name]
    return getattr(importlib.import_module(kind.module), kind.cls)  # type: ignore[no-any-return]


def header_stamp(msg: Any) -> float | None:
    """Seconds from ``msg.header.stamp``; None when absent or zero (then receive time is used)."""
    header = getattr(msg, "header", None)
    if header is None:
        return None
    st = header.stamp
    if st.sec == 0 and st.nanosec == 0:
        return None
    return float(st.sec) + 1e-9 * float(st.nanosec)
