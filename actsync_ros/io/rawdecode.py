"""Batch decoding of serialized messages (ROS 2 CDR and ROS 1) with numpy.

Messages of one topic almost always share one layout: the same string lengths and array
counts, so every number sits at the same byte offset. A batch is grouped by message length;
for each group the layout of its first message is planned from the type's definition
(rosbags' typestore), every other message is checked to carry the same length fields and
the same name list (vectorised byte comparisons), and each field's numbers are read for the
whole group with one strided view. A message that does not fit its group's layout is decoded
with rosbags' own deserializer, one by one, and counted (``fallback``). The first message of
each group is also decoded by rosbags and compared, so a planning error cannot pass silently.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .errors import ReaderError
from .msgtypes import (MSG_TYPES, Field, elements_of, expand_paths, header_ns, names_of,
                       values_of, wildcard)

__all__ = ["RawBatch", "Decoded", "BatchDecoder"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

_DTYPES = {"bool": "u1", "byte": "u1", "char": "u1", "int8": "i1", "uint8": "u1",
           "int16": "<i2", "uint16": "<u2", "int32": "<i4", "uint32": "<u4", "int64": "<i8",
           "uint64": "<u8", "float32": "<f4", "float64": "<f8"}


class RawBatch(NamedTuple):
    """Serialized messages of one topic: message i is ``buf[starts[i]:starts[i] + sizes[i]]``,
    logged at ``log_ns[i]``; in log-time order."""

    topic: str
    log_ns: IntArray
    buf: NDArray[np.uint8]
    starts: IntArray
    sizes: IntArray

    @classmethod
    def from_messages(cls, topic: str, log_ns: Sequence[int] | IntArray,
                      datas: Sequence[bytes]) -> RawBatch:
        sizes = np.fromiter(map(len, datas), dtype=np.int64, count=len(datas))
        starts = np.zeros(len(datas), dtype=np.int64)
        if len(datas) > 1:
            np.cumsum(sizes[:-1], out=starts[1:])
        buf = np.frombuffer(b"".join(datas), dtype=np.uint8)
        return cls(topic, np.asarray(log_ns, dtype=np.int64), buf, starts, sizes)


class Leaf(NamedTuple):
    offset: int
    dtype: str
    n: int              # -1: a scalar; else the number of elements


class _Mismatch(Exception):
    """A message does not follow the layout being planned (decoded one by one instead)."""


@dataclass
class Layout:
    size: int
    leaves: dict[str, Leaf] = field(default_factory=dict)
    lengths: list[int] = field(default_factory=list)            # offsets of u32 lengths
    strings: dict[str, tuple[int, int, tuple[str, ...]]] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)       # elements of each sequence


def _plan(ts: Any, typename: str, raw: NDArray[np.uint8], ros1: bool) -> Layout:
    """The byte layout of one serialized message (offsets from the start of ``raw``)."""
    from rosbags.interfaces import Nodetype as N

    data = raw.tobytes()
    base = 0 if ros1 else 4
    if not ros1 and data[:2] != b"\x00\x01":   # little-endian CDR only
        raise _Mismatch("not little-endian CDR")
    lay = Layout(len(data))

    def align(pos: int, n: int) -> int:
        if ros1 or n <= 1:
            return pos
        return base + ((pos - base + n - 1) & -n)

    def u32(pos: int) -> int:
        if pos + 4 > len(data):
            raise _Mismatch("short")
        return int.from_bytes(data[pos:pos + 4], "little")

    def string(pos: int, path: str = "") -> tuple[int, str]:
        pos = align(pos, 4)
        n = u32(pos)
        lay.lengths.append(pos)
        end = pos + 4 + n
        if end > len(data):
            raise _Mismatch("short")
        text = data[pos + 4:end - (0 if ros1 else 1)].decode("utf-8", "replace")
        if path:
            lay.strings[path] = (pos, end, (text,))
        return end, text

    def strings(pos: int, n: int, path: str) -> int:
        start, names = pos, []
        for _ in range(n):
            pos, s = string(pos)
            names.append(s)
        lay.strings[path] = (start, pos, tuple(names))
        return pos

    def numbers(pos: int, tname: str, count: int, path: str) -> int:
        size = np.dtype(_DTYPES[tname]).itemsize
        if count:
            pos = align(pos, size)
        lay.leaves[path] = Leaf(pos, _DTYPES[tname], count)
        pos += size * (1 if count < 0 else count)
        if pos > len(data):
            raise _Mismatch("short")
        return pos

    def walk(name: str, pos: int, prefix: str) -> int:
        for fname, (nt, detail) in ts.fielddefs[name][1]:
            path = prefix + fname
            if nt == N.BASE:
                if detail[0] == "string":
                    pos, _ = string(pos, path)
                else:
                    pos = numbers(pos, detail[0], -1, path)
            elif nt == N.NAME:
                pos = walk(detail, pos, path + ".")
            else:
                sub, length = detail
                if nt == N.SEQUENCE:
                    pos = align(pos, 4)
                    length = u32(pos)
                    lay.lengths.append(pos)
                    pos += 4
                    if length > len(data):
                        raise _Mismatch("count")
                lay.counts[path] = length
                if sub[0] == N.BASE and sub[1][0] == "string":
                    pos = strings(pos, length, path)
                elif sub[0] == N.BASE:
                    pos = numbers(pos, sub[1][0], length, path)
                else:
                    for i in range(length):
                        pos = walk(sub[1], pos, f"{path}[{i}].")
        return pos

    if typename not in ts.fielddefs:
        raise _Mismatch("type not defined")
    end = walk(typename, base, "")
    if end > len(data) or (ros1 and end != len(data)) or len(data) - end > 7:
        raise _Mismatch("size")
    return lay


def _merged(spans: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """Byte ranges joined where they touch or overlap."""
    out: list[tuple[int, int]] = []
    for a, b in sorted(spans):
        if out and a <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    return out


def _leaf(mat: NDArray[np.uint8], leaf: Leaf) -> NDArray[Any]:
    """The leaf's numbers in every row of ``mat``, as a strided view of its bytes (no copy;
    the rows' last axis is contiguous, so the bytes can be read as the leaf's type)."""
    dt = np.dtype(leaf.dtype)
    n = 1 if leaf.n < 0 else leaf.n
    return mat[:, leaf.offset:leaf.offset + n * dt.itemsize].view(dt)


def _gather(mat: NDArray[np.uint8], leaves: Sequence[Leaf]) -> FloatArray:
    """The leaves' numbers side by side as float64, each copied (and converted) once."""
    widths = [1 if leaf.n < 0 else leaf.n for leaf in leaves]
    out = np.empty((len(mat), sum(widths)))
    k = 0
    for leaf, w in zip(leaves, widths):
        out[:, k:k + w] = _leaf(mat, leaf)
        k += w
    return out


def _words(spans: list[tuple[int, int]]) -> list[tuple[int, str]]:
    """Words covering the byte ranges: 8 bytes each (the last of a range overlapping the one
    before it when its width is no multiple of 8), or one narrower word for a short range;
    as (offset, dtype)."""
    out: list[tuple[int, str]] = []
    for a, b in _merged(spans):
        width = b - a
        if width < 8:
            word = next(w for w in (4, 2, 1) if width >= w)
            cuts = sorted({0, width - word})
        else:
            word = 8
            cuts = list(range(0, width - 7, 8)) + ([width - 8] if width % 8 else [])
        out.extend((a + c, f"<u{word}" if word > 1 else "u1") for c in cuts)
    return out


def _same_as_first(mat: NDArray[np.uint8], spans: list[tuple[int, int]]
                   ) -> NDArray[np.bool_]:
    """Per row: its bytes in ``spans`` equal row 0's, compared as words."""
    same = np.ones(len(mat), dtype=bool)
    for o, dt in _words(spans):
        col = mat[:, o:o + np.dtype(dt).itemsize].view(dt)[:, 0]
        same &= col == col[0]
    return same


class Decoded(NamedTuple):
    """One batch decoded: per message its stamp (header, 0 if none) and its value row in a
    group matrix; ``rows[k]`` are the message indices of group ``k``, ``values[k]`` their
    numbers and ``names[k]`` their name list (or None)."""

    stamp_ns: IntArray
    rows: list[IntArray]
    values: list[FloatArray]
    names: list[tuple[str, ...] | None]
    fallback: int
    elements: tuple[int, ...] = ()      # per group: elements a ``[*]`` field runs over


class BatchDecoder:
    """Decodes ``field`` (and the header stamp) of every message in a batch of one type."""

    def __init__(self, typestore: Any, typename: str, fld: Field, ros1: bool,
                 stamped: bool, errors: tuple[type[BaseException], ...],
                 one_by_one: bool = False, shared: dict[str, Any] | None = None) -> None:
        self.ts = typestore
        self.typename = typename
        self.field = fld
        self.ros1 = ros1
        self.stamped = stamped
        self.errors = errors            # what rosbags raises on a damaged message
        self.one_by_one = one_by_one    # the reference: every message through rosbags
        self.names_path = MSG_TYPES[typename].names_path if typename in MSG_TYPES else ""
        self._deser = typestore.deserialize_ros1 if ros1 else typestore.deserialize_cdr
        self.shared = shared            # one slot: the last batch's groups (see _groups)

    def _one(self, data: bytes, msg: Any = None
             ) -> tuple[int, FloatArray, tuple[str, ...] | None, int]:
        """One message through rosbags (``msg``: ``data`` already deserialized)."""
        if msg is None:
            msg = self._message(data)
        try:
            ns = header_ns(msg) if self.stamped else 0
            row = values_of(msg, self.field)
            names = names_of(msg, self.typename) if self.names_path else None
            count = elements_of(msg, self.field.paths)
        except (AttributeError, TypeError, ValueError) as err:
            raise ReaderError(f"a message does not have the layout of {self.typename} "
                              f"({type(err).__name__}: {err}); is the bag's type table "
                              f"damaged?") from err
        return ns, row, names, count

    def _message(self, data: bytes) -> Any:
        try:
            return self._deser(data, self.typename)
        except self.errors as err:
            raise ReaderError(f"a {self.typename} message does not deserialize "
                              f"({type(err).__name__}: {str(err)[:80]}); is the bag "
                              f"truncated or corrupt?") from err

    def _first(self, k: int, m: NDArray[np.uint8]) -> Any:
        """Group ``k``'s first message deserialized by rosbags, once per batch for the
        decoders that share ``shared`` (they read it, never change it)."""
        firsts = {} if self.shared is None else self.shared.setdefault("firsts", {})
        if k not in firsts:
            firsts[k] = self._message(m[0].tobytes())
        return firsts[k]

    def _field_cols(self, mat: NDArray[np.uint8], lay: Layout) -> FloatArray:
        cols = self._paths(mat, lay, self.field.paths)
        if cols.shape[1] == 0 and self.field.fallback:
            cols = self._paths(mat, lay, self.field.fallback)
        return cols

    @staticmethod
    def _paths(mat: NDArray[np.uint8], lay: Layout, paths: tuple[str, ...]) -> FloatArray:
        if not paths:   # a field without numbers (an episode marker): one constant
            return np.zeros((len(mat), 1))
        head = wildcard(paths)
        if head:
            paths = expand_paths(paths, lay.counts.get(head, 0))
            if not paths:
                return np.empty((len(mat), 0))
        leaves = []
        for p in paths:
            leaf = lay.leaves.get(p)
            if leaf is None:         # e.g. points[0] of a trajectory without points
                return np.empty((len(mat), 0))
            leaves.append(leaf)
        return _gather(mat, leaves)

    def _groups(self, batch: RawBatch) -> tuple[list[_Group], list[int]]:
        """The batch's messages grouped by layout (each group checked to repeat its first
        message's lengths, names and encapsulation) and the messages that fit none. Decoders
        of one topic and type that share ``shared`` work this out once per batch."""
        memo = self.shared
        if memo is not None and memo.get("batch") is batch:
            return memo["groups"], memo["slow"]
        n = len(batch.log_ns)
        groups: list[_Group] = []
        slow: list[int] = []
        buf, starts = batch.buf, batch.starts
        order = np.argsort(batch.sizes, kind="stable")
        sizes_sorted = batch.sizes[order]
        cuts = np.flatnonzero(np.diff(sizes_sorted)) + 1
        for idx in np.split(order, cuts) if n and not self.one_by_one else ():
            size = int(batch.sizes[idx[0]])
            if size == 0 or size > len(buf):
                slow.extend(idx.tolist())
                continue
            st = starts[idx]
            if len(idx) == n and st[0] + n * size <= len(buf) and \
                    np.array_equal(st, st[0] + size * np.arange(n)):
                mat = buf[st[0]:st[0] + n * size].reshape(n, size)   # back to back: a view
            else:  # rows of ``size`` bytes from each start: one copy, no index per byte
                mat = np.lib.stride_tricks.sliding_window_view(buf, size)[st]
            try:
                lay = _plan(self.ts, self.typename, mat[0], self.ros1)
            except _Mismatch:
                slow.extend(idx.tolist())
                continue
            # every length field, the name list and the encapsulation bytes as in row 0
            group_names = None
            spans = [(off, off + 4) for off in lay.lengths]
            if self.names_path:
                group_names, name_spans = _names(lay, self.names_path)
                spans.extend(name_spans)
            if not self.ros1:
                spans.append((0, 2))
            same = _same_as_first(mat, spans)
            if same.all():
                m = mat
            else:
                slow.extend(idx[~same].tolist())
                m = mat[same]
            stamp = None
            if self.stamped:
                sec = lay.leaves["header.stamp.sec"]
                nsec = lay.leaves["header.stamp.nanosec"]
                stamp = _leaf(m, sec)[:, 0].astype(np.int64) * 1_000_000_000 \
                    + _leaf(m, nsec)[:, 0].astype(np.int64)
            groups.append(_Group(idx if m is mat else idx[same], m, lay, group_names, stamp))
        if memo is not None:
            memo.update(batch=batch, groups=groups, slow=slow, firsts={})
        return groups, slow

    def decode(self, batch: RawBatch) -> Decoded:
        n = len(batch.log_ns)
        stamp = np.zeros(n, dtype=np.int64)
        rows: list[IntArray] = []
        values: list[FloatArray] = []
        names: list[tuple[str, ...] | None] = []
        elements: list[int] = []
        buf, starts = batch.buf, batch.starts
        groups, slow = self._groups(batch)
        slow = list(slow)
        for k, (keep, m, lay, group_names, st) in enumerate(groups):
            vals = self._field_cols(m, lay)
            if st is not None:
                stamp[keep] = st
            # the first message checked against rosbags' own decoding
            ns0, row0, names0, count0 = self._one(b"", self._first(k, m))
            if (self.stamped and ns0 != stamp[keep[0]]) or row0.shape != vals[0].shape \
                    or not np.array_equal(row0, vals[0], equal_nan=True) \
                    or (self.names_path and names0 != group_names):
                slow.extend(keep.tolist())
                continue
            rows.append(keep)
            values.append(vals)
            names.append(group_names)
            elements.append(count0)
        if self.one_by_one:
            slow = list(range(n))
        for i in sorted(slow):
            ns, row, nm, count = self._one(buf[starts[i]:starts[i] + batch.sizes[i]].tobytes())
            stamp[i] = ns
            rows.append(np.array([i], dtype=np.int64))
            values.append(row.reshape(1, -1))
            names.append(nm)
            elements.append(count)
        return Decoded(stamp, rows, values, names, len(slow), tuple(elements))


class _Group(NamedTuple):
    """Messages of one layout: their indices, bytes (one row each), layout, name list and
    header stamps (None without a header)."""

    rows: IntArray
    mat: NDArray[np.uint8]
    layout: Layout
    names: tuple[str, ...] | None
    stamp_ns: IntArray | None


def _names(lay: Layout, names_path: str) -> tuple[tuple[str, ...], list[tuple[int, int]]]:
    """The strings at ``names_path`` in a planned layout and their byte spans (the rows of a
    group must repeat them byte for byte); () when the layout has none."""
    paths = names_path.split(",")
    head = wildcard(paths)
    out: list[str] = []
    spans: list[tuple[int, int]] = []
    for p in expand_paths(paths, lay.counts.get(head, 0) if head else 1):
        if p not in lay.strings:
            return (), spans
        a, b, texts = lay.strings[p]
        out.extend(texts)
        spans.append((a, b))
    return tuple(out), spans
