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
from collections.abc import Sequence
from functools import lru_cache
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..io.errors import ReaderError
from ..io.msgtypes import MSG_TYPES, field_of
from ..io.rawdecode import BatchDecoder, RawBatch
from .session import SessionMonitor

__all__ = ["RawStream", "takes_raw", "drain_all"]

FloatArray = NDArray[np.float64]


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
        # (bytes, receive time on the node's clock, monotonic time, publisher restarted,
        # arrival number)
        self._pending: deque[tuple[bytes, float, float, bool, int]] = deque()
        self._lock = threading.Lock()
        self.decoded = 0          # messages decoded in batches so far
        self.undecodable = 0      # messages the decoder refused (counted as wrong length)

    def push(self, data: bytes, receive_time: float, wall_time: float,
             restarted: bool = False, seq: int = 0) -> None:
        """Called by the subscription callback: keep the bytes (thread-safe, no decoding).
        ``seq``: when it arrived (any increasing count shared by a node's streams, e.g. the
        middleware's receive time in ns; see :func:`drain_all`)."""
        self._pending.append((data, receive_time, wall_time, restarted, seq))

    def drain(self) -> int:
        """Decode the pending messages and ingest them in arrival order; how many were
        taken off the queue."""
        taken = self.take()
        if taken is not None:
            self.feed(taken, 0, len(taken.seq))
        return 0 if taken is None else len(taken.seq)

    def take(self) -> _Taken | None:
        """The pending messages, decoded (None when there are none)."""
        with self._lock:
            n = len(self._pending)
            if n == 0:
                return None
            items = [self._pending.popleft() for _ in range(n)]
        recv = np.fromiter((it[1] for it in items), dtype=np.float64, count=n)
        wall = np.fromiter((it[2] for it in items), dtype=np.float64, count=n)
        restarted = np.fromiter((it[3] for it in items), dtype=bool, count=n)
        seq = np.fromiter((it[4] for it in items), dtype=np.int64, count=n)
        try:
            dec = self.decoder.decode(RawBatch.from_messages(
                "", np.zeros(n, np.int64), [it[0] for it in items]))
        except ReaderError:
            return _Taken(seq, np.full(n, np.nan), None, None, recv, wall, restarted, False)
        self.decoded += n
        # seconds as the message-by-message path has them (sec + 1e-9 nanosec); 0: no stamp
        ns = dec.stamp_ns
        stamps = np.where(ns != 0, (ns // 1_000_000_000) + 1e-9 * (ns % 1_000_000_000),
                          np.nan) if self.header else np.full(n, np.nan)
        widths = {v.shape[1] for v in dec.values}
        x = np.empty((n, max(widths, default=0)))
        rows: list[NDArray[np.float64]] | None = None
        if len(widths) == 1:
            for idx, vals in zip(dec.rows, dec.values):
                x[idx] = vals
        else:       # messages of several lengths (a multi-array that changed size)
            rows = [np.empty(0)] * n
            for idx, vals in zip(dec.rows, dec.values):
                for i, v in zip(idx.tolist(), vals):
                    rows[i] = v
        return _Taken(seq, stamps, x, rows, recv, wall, restarted, True)

    def feed(self, t: _Taken, lo: int, hi: int) -> None:
        """Ingest messages ``lo:hi`` of what :meth:`take` gave, in order."""
        mon, role = self.monitor, self.role
        if not t.ok:
            c = mon.counts[role]
            c.received += hi - lo
            c.wrong_length += hi - lo
            self.undecodable += hi - lo
            return
        # a message without a header before the node's clock has a time cannot be placed
        unclocked = np.isnan(t.stamps) & (t.recv <= 0.0)
        cuts = {lo + int(i) for i in np.flatnonzero(t.restarted[lo:hi])}
        bounds = sorted(cuts | {lo, hi})
        for a, b in zip(bounds[:-1], bounds[1:]):
            if a in cuts:
                mon.publisher_restarted(role)
            keep = np.arange(a, b)[~unclocked[a:b]]
            for _ in range(b - a - len(keep)):
                mon.unclocked(role)
            if t.rows is None:
                assert t.x is not None
                mon.ingest_batch(role, t.stamps[keep], t.x[keep], t.recv[keep], t.wall[keep])
            else:
                for i in keep.tolist():
                    mon.ingest(role, None if np.isnan(t.stamps[i]) else float(t.stamps[i]),
                               t.rows[i], float(t.recv[i]), float(t.wall[i]))


class _Taken(NamedTuple):
    seq: NDArray[np.int64]
    stamps: FloatArray
    x: FloatArray | None
    rows: list[FloatArray] | None
    recv: FloatArray
    wall: FloatArray
    restarted: NDArray[np.bool_]
    ok: bool                  # decoded (else counted as wrong length)


def drain_all(streams: Sequence[RawStream]) -> int:
    """Every stream's pending messages, ingested in the order they arrived across streams (a
    state that jumps back resets the session's window once, not again for the commands that
    were queued before it); each stream decoded in one batch. How many were taken."""
    taken = [(k, s.take()) for k, s in enumerate(streams)]
    have = [(k, t) for k, t in taken if t is not None]
    if not have:
        return 0
    # each stream in its own order (a clock step back within one stream moves nothing)
    seq = np.concatenate([np.maximum.accumulate(t.seq) for _, t in have])
    who = np.concatenate([np.full(len(t.seq), k) for k, t in have])
    pos = np.concatenate([np.arange(len(t.seq)) for _, t in have])
    order = np.argsort(seq, kind="stable")
    who, pos = who[order], pos[order]
    edges = np.flatnonzero(np.diff(who)) + 1
    parts = dict(have)
    for a, b in zip([0, *edges.tolist()], [*edges.tolist(), len(who)]):
        k = int(who[a])
        streams[k].feed(parts[k], int(pos[a]), int(pos[b - 1]) + 1)
    return len(seq)
