"""Serialized messages taken as they arrive and decoded in batches: the node's ingestion path
for the fixed-layout message types.

Deserializing every message into a Python object costs more than the rest of the node's work on
it; at four sessions of 1 kHz state that alone keeps the executor from taking the messages as
fast as they come, and the middleware drops what its queue cannot hold. A subscription of one
of these types therefore takes the message's CDR bytes (``raw``), and its callback only
:meth:`RawStream.push`-es them with their receive times. :meth:`RawStream.drain` (the node's
ingest thread, and the audit before each snapshot) decodes what is pending with the bag
reader's batch decoder (``io/rawdecode.py``: the same field, the same numbers as a bag) and
hands it to the session in one :meth:`SessionMonitor.ingest_batch`. A restarted publisher, a
message before the first ``/clock``, a malformed or a late message are taken exactly as
message by message. JointState (names), trajectories (points) and fields with a fallback keep
the message-by-message path. No rclpy here.
"""
from __future__ import annotations

import threading
from collections import deque
from functools import lru_cache
from typing import Any

import numpy as np

from ..io.errors import ReaderError
from ..io.msgtypes import MSG_TYPES, field_of
from ..io.rawdecode import BatchDecoder, RawBatch
from .session import SessionMonitor

__all__ = ["RawStream", "takes_raw"]


def takes_raw(type_name: str, field: str, role: str) -> bool:
    """Whether a stream of ``type_name`` is decoded in batches: one row per message, no names
    and no fallback field."""
    t = MSG_TYPES.get(type_name)
    if t is None or t.names_path or t.row_time:
        return False
    return not field_of(type_name, "?", field or None, role)[1].fallback


@lru_cache(maxsize=1)
def _typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _decode_errors() -> tuple[type[BaseException], ...]:
    from rosbags.serde import SerdeError

    return (SerdeError, IndexError, ValueError, KeyError, TypeError, AssertionError)


class RawStream:
    """One stream's pending serialized messages and their decoder."""

    def __init__(self, monitor: SessionMonitor, role: str, type_name: str,
                 field: str = "") -> None:
        self.monitor = monitor
        self.role = role
        self.header = MSG_TYPES[type_name].header
        _, fld = field_of(type_name, "?", field or None, role)
        self.decoder = BatchDecoder(_typestore(), type_name, fld, False, self.header,
                                    _decode_errors())
        # (bytes, receive time on the node's clock, monotonic time, publisher restarted)
        self._pending: deque[tuple[bytes, float, float, bool]] = deque()
        self._lock = threading.Lock()
        self.decoded = 0          # messages decoded in batches so far
        self.undecodable = 0      # messages the decoder refused (counted as wrong length)

    def push(self, data: bytes, receive_time: float, wall_time: float,
             restarted: bool = False) -> None:
        """Called by the subscription callback: keep the bytes (thread-safe, no decoding)."""
        self._pending.append((data, receive_time, wall_time, restarted))

    def drain(self) -> int:
        """Decode the pending messages in arrival order and ingest them; how many were
        taken off the queue."""
        with self._lock:
            n = len(self._pending)
            if n == 0:
                return 0
            items = [self._pending.popleft() for _ in range(n)]
            self._ingest(items)
            return n

    def _ingest(self, items: list[tuple[bytes, float, float, bool]]) -> None:
        mon, role = self.monitor, self.role
        n = len(items)
        datas = [it[0] for it in items]
        recv = np.fromiter((it[1] for it in items), dtype=np.float64, count=n)
        wall = np.fromiter((it[2] for it in items), dtype=np.float64, count=n)
        try:
            dec = self.decoder.decode(RawBatch.from_messages("", np.zeros(n, np.int64), datas))
        except ReaderError:
            c = mon.counts[role]
            c.received += n
            c.wrong_length += n
            self.undecodable += n
            return
        self.decoded += n
        # seconds as the message-by-message path has them (sec + 1e-9 nanosec); 0: no stamp
        ns = dec.stamp_ns
        stamps = np.where(ns != 0, (ns // 1_000_000_000) + 1e-9 * (ns % 1_000_000_000),
                          np.nan) if self.header else np.full(n, np.nan)
        widths = {v.shape[1] for v in dec.values}
        x = np.empty((n, max(widths, default=0)))
        rows: list[np.ndarray] | None = None
        if len(widths) == 1:
            for idx, vals in zip(dec.rows, dec.values):
                x[idx] = vals
        else:       # messages of several lengths (a multi-array that changed size)
            rows = [np.empty(0)] * n
            for idx, vals in zip(dec.rows, dec.values):
                for i, v in zip(idx.tolist(), vals):
                    rows[i] = v
        # a message without a header before the node's clock has a time cannot be placed
        unclocked = np.isnan(stamps) & (recv <= 0.0)
        cuts = {i for i, it in enumerate(items) if it[3]}
        bounds = sorted(cuts | {0, n})
        for a, b in zip(bounds[:-1], bounds[1:]):
            if a in cuts:
                mon.publisher_restarted(role)
            keep = np.arange(a, b)[~unclocked[a:b]]
            for _ in range(b - a - len(keep)):
                mon.unclocked(role)
            if rows is None:
                mon.ingest_batch(role, stamps[keep], x[keep], recv[keep], wall[keep])
            else:
                for i in keep.tolist():
                    mon.ingest(role, None if np.isnan(stamps[i]) else float(stamps[i]),
                               rows[i], float(recv[i]), float(wall[i]))
