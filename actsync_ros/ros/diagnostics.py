"""Session results -> ``diagnostic_msgs`` messages (the contract's status layout)."""
from __future__ import annotations

from collections.abc import Sequence

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from .session import SessionResult

__all__ = ["to_status", "to_array"]


def to_status(result: SessionResult) -> DiagnosticStatus:
    """One status: name ``actsync: <session>``, hardware_id the session, values as strings."""
    st = DiagnosticStatus()
    st.level = bytes([result.level])
    st.name = f"actsync: {result.name}"
    st.hardware_id = result.name
    st.message = result.message
    st.values = [KeyValue(key=k, value=v) for k, v in result.values.items()]
    return st


def to_array(results: Sequence[SessionResult], stamp: object) -> DiagnosticArray:
    arr = DiagnosticArray()
    arr.header.stamp = stamp
    arr.status = [to_status(r) for r in results]
    return arr
