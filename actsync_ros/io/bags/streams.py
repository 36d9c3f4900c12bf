"""Decoding sinks: each wanted stream's batches decoded into growing (and, for long streams,
spilling) float buffers, with the counts of what was dropped."""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ...core.joints import in_order
from ..grid import Cleaner, StreamCounts
from ..msgtypes import Field
from ..rawdecode import BatchDecoder, Decoded, RawBatch
from ..tfchain import TF_FIELDS, TF_STATIC_TOPIC, TfEdges, TfSpec, compose

FloatArray = NDArray[np.float64]

#: the roles whose streams are sampled block by block onto the grid (the others fit memory)
_ROLES_SAMPLED = ("state", "obs")

# --- streams ---------------------------------------------------------------------------------

class _Growing:
    """Timestamps and fixed-width float rows in preallocated arrays that double when full (no
    per-message objects). The width is that of the first non-empty row; rows of another width
    or empty ones are counted as malformed and dropped. With ``spill``, rows beyond
    ``SPILL_BYTES`` go to an anonymous temporary file, so memory stays flat however long the
    stream; :meth:`blocks` gives them back in order. ``expect`` (the bag index's message
    count) sizes the first allocation, so a stream of one row per message is never copied."""

    SPILL_BYTES = 48 << 20

    def __init__(self, spill: bool = False, expect: int = 0) -> None:
        self.spill = spill
        self.expect = expect
        self._t = np.empty(0)
        self._x = np.empty((0, 0))
        self.n = 0                  # rows in memory
        self.width: int | None = None
        self.malformed = 0
        self._file: Any = None
        self._spilled: list[int] = []  # rows per block on disk

    @property
    def received(self) -> int:
        return self.n + sum(self._spilled) + self.malformed

    def extend(self, t: FloatArray, x: FloatArray) -> None:
        k = len(t)
        if k == 0:
            return
        if self.spill and self.n and (self.n + k) * (x.shape[1] + 1) * 8 > self.SPILL_BYTES:
            self._to_disk()
        if self.n + k > len(self._t):
            cap = max(2 * len(self._t), self.n + k, 1024, self.expect)
            if self.spill:  # never more than a spill's worth (plus this batch) in memory
                cap = min(cap, max(self.n + k, self.SPILL_BYTES // ((x.shape[1] + 1) * 8)))
            t2, x2 = np.empty(cap), np.empty((cap, x.shape[1]))
            if self.n:
                t2[:self.n], x2[:self.n] = self._t[:self.n], self._x[:self.n]
            self._t, self._x = t2, x2
        self._t[self.n:self.n + k] = t
        self._x[self.n:self.n + k] = x
        self.n += k

    def _to_disk(self) -> None:
        import tempfile

        if self._file is None:
            self._file = tempfile.TemporaryFile(prefix="actsync-stream-")
        self._t[:self.n].tofile(self._file)
        self._x[:self.n].tofile(self._file)
        self._spilled.append(self.n)
        self.n = 0

    def arrays(self) -> tuple[FloatArray, FloatArray]:
        """Everything in memory at once (streams that never spill)."""
        if self._spilled:
            return (np.concatenate([t for t, _ in self.blocks()]),
                    np.concatenate([x for _, x in self.blocks()]))
        if self.n == 0:
            return np.empty(0), np.empty((0, self.width or 0))
        return self._t[:self.n], self._x[:self.n]

    def blocks(self) -> Iterator[tuple[FloatArray, FloatArray]]:
        """The rows in arrival order, one block at a time."""
        w = self.width or 0
        if self._file is not None:
            self._file.seek(0)
            for rows in self._spilled:
                t = np.fromfile(self._file, dtype=np.float64, count=rows)
                x = np.fromfile(self._file, dtype=np.float64, count=rows * w)
                yield t, x.reshape(rows, w)
        if self.n:
            yield self._t[:self.n], self._x[:self.n]

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


@dataclass
class _Sink:
    role: str
    topic: str
    key: str
    fld: Field
    header: bool
    msgtype: str = ""
    used_field: str = ""
    buf: _Growing = field(default_factory=_Growing)
    joint_names: bool = False           # JointState: check the name list of each message
    names: tuple[str, ...] | None = None  # the first message's joint names
    velocity: bool = False              # the values are the field's fallback (velocities)
    decoder: BatchDecoder | None = None
    extra_topics: tuple[str, ...] = ()  # further topics read into this sink (/tf_static)
    row_time: bool = False              # one row per element (trajectory points), each at
    #                                     the stamp plus its time_from_start
    info: dict[str, Any] | None = None  # what the bag record says of this stream
    _pending: tuple[NDArray[np.int64], FloatArray, int] | None = None  # the batch's last
    #                                     trajectory, until the next one's stamp is known

    def reset(self) -> None:
        """Everything read so far dropped (the read starts again on the generic path)."""
        self.buf.close()
        self.buf, self.names, self._pending = _Growing(self.buf.spill, self.buf.expect), None, None

    def finish(self, path: Path) -> None:
        """Called once every message is in (streams built from several messages)."""
        self._flush_points(np.iinfo(np.int64).max)

    def add(self, batch: RawBatch, origin: int) -> int:
        """Decode one batch into the buffer; returns how many messages needed rosbags."""
        n = len(batch.log_ns)
        if self.decoder is None:   # an episode marker: its log times only
            self.buf.width = 1
            self.buf.extend((batch.log_ns - origin) * 1e-9, np.zeros((n, 1)))
            return 0
        dec = self.decoder.decode(batch)
        width = np.zeros(n, dtype=np.int64)
        groups = []
        if self.joint_names and self.names is None:  # the topic's first message names them
            self.names = next(nm or () for rows, nm in zip(dec.rows, dec.names) if 0 in rows)
        if self.row_time:
            return self._add_points(batch, dec, origin)
        for rows, vals, names in zip(dec.rows, dec.values, dec.names):
            if self.joint_names:
                vals = self._by_name(names or (), vals)
            width[rows] = vals.shape[1]
            groups.append((rows, vals))
        b = self.buf
        if b.width is None:
            first = np.flatnonzero(width > 0)
            if len(first) == 0:
                b.malformed += n
                return dec.fallback
            b.width = int(width[first[0]])
        ok = width == b.width
        b.malformed += int(n - ok.sum())
        ns = batch.log_ns
        if self.header:
            ns = np.where(dec.stamp_ns != 0, dec.stamp_ns, batch.log_ns)
        if len(groups) == 1 and ok.all() and np.array_equal(groups[0][0], np.arange(n)):
            b.extend((ns - origin) * 1e-9, groups[0][1])   # one layout: its rows as they are
            return dec.fallback
        x = np.empty((n, b.width))
        for rows, vals in groups:
            if vals.shape[1] == b.width:
                x[rows] = vals
        b.extend((ns[ok] - origin) * 1e-9, x[ok])
        return dec.fallback

    def _add_points(self, batch: RawBatch, dec: Decoded, origin: int) -> int:
        """Trajectories: each point a row at the stamp plus its time_from_start; a point at
        or after the next trajectory's stamp is replaced by that trajectory (dropped)."""
        start = np.where(dec.stamp_ns != 0, dec.stamp_ns, batch.log_ns) if self.header \
            else batch.log_ns
        msg_of, t_of, rows_x = [], [], []
        b = self.buf
        for rows, vals, count in zip(dec.rows, dec.values, dec.elements):
            w = vals.shape[1] // count if count else 0
            if not count or w < 3 or w * count != vals.shape[1]:
                b.malformed += len(rows)
                continue
            pts = vals.reshape(len(rows), count, w)
            if b.width is None:
                b.width = w - 2
            if w - 2 != b.width:
                b.malformed += len(rows)
                continue
            off = pts[:, :, 0].astype(np.int64) * 1_000_000_000 + pts[:, :, 1].astype(np.int64)
            msg_of.append(np.repeat(rows, count))
            t_of.append((start[rows][:, None] + off).ravel())
            rows_x.append(pts[:, :, 2:].reshape(-1, w - 2))
        if not msg_of:
            return dec.fallback
        m, t, x = np.concatenate(msg_of), np.concatenate(t_of), np.concatenate(rows_x)
        order = np.lexsort((t, m))
        m, t, x = m[order], t[order], x[order]
        self._flush_points(int(start[m[0]]))   # the last trajectory of the batch before
        nxt = np.append(start[1:], np.iinfo(np.int64).max)[m]
        last = m == m[-1]      # its successor may be in the next batch: held until then
        keep = (t < nxt) & ~last
        b.extend((t[keep] - origin) * 1e-9, x[keep])
        self._pending = (t[last], x[last], origin)
        return dec.fallback

    def _flush_points(self, before_ns: int) -> None:
        """The held points of the last trajectory so far, up to ``before_ns``."""
        if self._pending is not None:
            t, x, origin = self._pending
            self._pending = None
            k = t < before_ns
            self.buf.extend((t[k] - origin) * 1e-9, x[k])

    def _by_name(self, names: tuple[str, ...], vals: FloatArray) -> FloatArray:
        """JointState values in the order of the topic's first name list: messages that list
        the same joints in another order are reordered; other joints make them malformed."""
        return vals if self.names is None else in_order(names, self.names, vals)

    def dim_names(self) -> tuple[str, ...] | None:
        """What each value is: the joints the messages name, else the table's field names
        (``position.x``, ``linear.x``), else None."""
        if self.joint_names:
            return self.names or None
        return self.fld.names or None


@dataclass
class _TfSink(_Sink):
    """A pose composed from TF: every transform of ``/tf`` and ``/tf_static`` kept per edge;
    once all are in, the chain BASE -> TIP is composed into the state stream."""

    spec: TfSpec = TfSpec("", "", "position")
    edges: TfEdges = field(default_factory=TfEdges)
    stamps: bool = True     # each transform at its own header stamp (else the log time)

    def reset(self) -> None:
        super().reset()
        self.edges = TfEdges()

    def add(self, batch: RawBatch, origin: int) -> int:
        assert self.decoder is not None
        dec = self.decoder.decode(batch)
        static = batch.topic == TF_STATIC_TOPIC
        for rows, vals, names in zip(dec.rows, dec.values, dec.names):
            k = len(names or ()) // 2
            if k == 0 or vals.shape[1] != 9 * k:
                self.buf.malformed += len(rows)
                continue
            log = batch.log_ns[rows]
            for j in range(k):
                c = vals[:, 9 * j:9 * j + 9]
                ns = c[:, 0].astype(np.int64) * 1_000_000_000 + c[:, 1].astype(np.int64)
                ns = np.where(ns != 0, ns, log) if self.stamps else log
                assert names is not None
                self.edges.add(names[2 * j], names[2 * j + 1], (ns - origin) * 1e-9,
                               c[:, 2:9], static)
        return dec.fallback

    def finish(self, path: Path) -> None:
        where = f"{path}: state {self.topic}:{self.spec.base}->{self.spec.tip}"
        chain = self.edges.chain(self.spec, where)
        t, pose = compose(self.edges, chain, where)
        self.buf.width = TF_FIELDS[self.spec.field].stop - TF_FIELDS[self.spec.field].start
        self.buf.extend(t, pose[:, TF_FIELDS[self.spec.field]])
        self.info = {"base": self.spec.base, "tip": self.spec.tip,
                     "chain": chain.describe(self.edges.static),
                     "topics": [self.topic, *self.extra_topics], "samples": len(t)}


@dataclass(frozen=True)
class StreamTally:
    """What became of one stream's messages (the bag record's ``streams`` entry)."""

    received: int
    non_finite: int
    out_of_order: int
    duplicates: int
    malformed: int
    kept: int

    @classmethod
    def of(cls, sink: _Sink, c: StreamCounts, kept: int) -> StreamTally:
        m = sink.buf.malformed
        return cls(c.received + m, c.non_finite, c.out_of_order, c.duplicates, m, kept)

    def dropped(self) -> list[str]:
        """The nonzero drop counts as ``"3 non-finite"`` phrases."""
        return [f"{v} {k.replace('_', '-')}" for k, v in
                (("non_finite", self.non_finite), ("out_of_order", self.out_of_order),
                 ("duplicates", self.duplicates), ("malformed", self.malformed)) if v]


class _Cleaned(NamedTuple):
    t: FloatArray
    x: FloatArray
    tally: StreamTally


def _clean(sink: _Sink) -> _Cleaned:
    """A low-rate stream (commands, gripper, simulator state, markers) cleaned in memory."""
    cl = Cleaner()
    t, x = sink.buf.arrays()
    t, x = cl(t, x)
    return _Cleaned(t, x, StreamTally.of(sink, cl.counts, len(t)))
