"""Serialized messages of chosen topics, in batches, read straight from the container.

- MCAP (bare files and the parts of a ROS 2 bag): the summary's chunk index and each chunk's
  message index locate every message of the wanted channels; a chunk is decompressed once and
  its messages are sliced out with numpy, without a record-by-record walk. Chunks without a
  wanted channel are not read at all.
- sqlite3 (ROS 2 bags): per file, blocks of the wanted topics' rows in time order, each
  read by SQLite into one blob of message bytes and one table of times and lengths.
- Anything else (ROS 1 bags, MCAP without an index, compressed sqlite3 bags, messages whose
  order across chunks needs a merge): rosbags' reader, its raw messages grouped in batches.

Each batch holds one topic's messages in log-time order, the order rosbags yields them in.
"""
from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .errors import ReaderError
from .rawdecode import RawBatch

__all__ = ["NotFast", "mcap_batches", "sqlite_batches", "ros1_batches", "generic_batches",
           "BATCH"]

#: messages per batch on the sqlite3 and generic paths
BATCH = 65536
IntArray = NDArray[np.int64]


class NotFast(Exception):
    """This file needs the generic reader (the reason)."""


class _Chunk(NamedTuple):
    start: int                       # file offset of the chunk record
    indexes: dict[int, int]          # channel id -> file offset of its message index
    compression: str
    compressed: int
    uncompressed: int


def _str(b: bytes, off: int) -> tuple[str, int]:
    n = struct.unpack_from("<I", b, off)[0]
    return b[off + 4:off + 4 + n].decode("utf-8", "replace"), off + 4 + n


def _summary(fh: Any, size: int) -> tuple[dict[int, str], list[_Chunk]]:
    """Channel id -> topic and the chunk index, from the summary section."""
    fh.seek(size - 37)
    footer = fh.read(37)
    summary_start = struct.unpack_from("<Q", footer, 9)[0]
    if not summary_start:
        raise NotFast("no summary section")
    fh.seek(summary_start)
    data = fh.read(size - 37 - summary_start)
    channels: dict[int, str] = {}
    chunks: list[_Chunk] = []
    off = 0
    while off + 9 <= len(data):
        op, length = data[off], struct.unpack_from("<Q", data, off + 1)[0]
        body = data[off + 9:off + 9 + length]
        if op == 0x04:      # channel: id, schema id, topic, encoding, metadata
            cid = struct.unpack_from("<H", body, 0)[0]
            channels[cid], _ = _str(body, 4)
        elif op == 0x08:    # chunk index
            start = struct.unpack_from("<Q", body, 16)[0]
            mlen = struct.unpack_from("<I", body, 32)[0]
            entries = np.frombuffer(body[36:36 + mlen], dtype=np.dtype([("c", "<u2"),
                                                                       ("o", "<u8")]))
            p = 36 + mlen + 8
            comp, p = _str(body, p)
            compressed, uncompressed = struct.unpack_from("<QQ", body, p)
            chunks.append(_Chunk(start, {int(c): int(o) for c, o in zip(entries["c"],
                                                                       entries["o"])},
                                 comp, compressed, uncompressed))
        off += 9 + length
    if not chunks:
        raise NotFast("no chunk index")
    return channels, sorted(chunks)


def _decompress(data: bytes, compression: str, size: int, crc: int) -> bytes:
    if compression == "":
        raw = data
    elif compression == "zstd":
        from backports.zstd import decompress
        raw = decompress(data)
    elif compression == "lz4":
        from lz4.frame import decompress as lz4_decompress
        raw = lz4_decompress(data)
    else:
        raise NotFast(f"chunk compression {compression!r}")
    if len(raw) != size:
        raise ReaderError(f"an MCAP chunk holds {len(raw)} bytes, its header says {size}")
    if crc and zlib.crc32(raw) != crc:
        raise ReaderError("an MCAP chunk fails its checksum")
    return raw


def _message_index(fh: Any, off: int, cid: int) -> NDArray[Any]:
    fh.seek(off)
    head = fh.read(15)
    if len(head) != 15 or head[0] != 0x07 or struct.unpack_from("<H", head, 9)[0] != cid:
        raise NotFast("message index not where the chunk index says")
    n = struct.unpack_from("<I", head, 11)[0]
    body = fh.read(n)
    if len(body) != n or n % 16:
        raise NotFast("short message index")
    return np.frombuffer(body, dtype=np.dtype([("t", "<u8"), ("o", "<u8")]))


def _gather_u64(arr: NDArray[np.uint8], at: IntArray) -> NDArray[np.uint64]:
    return arr[at[:, None] + np.arange(8)].copy().view("<u8").ravel()


def mcap_batches(path: Path, topics: Sequence[str]) -> Iterator[RawBatch]:
    """Batches (one per topic and chunk) of an indexed MCAP file; NotFast when the file
    needs the generic reader. Damage found on the way is a ReaderError."""
    with open(path, "rb") as fh:
        size = fh.seek(0, 2)
        channels, chunks = _summary(fh, size)
        wanted = {cid: t for cid, t in channels.items() if t in set(topics)}
        for ch in chunks:
            present = [c for c in wanted if c in ch.indexes]
            if not present:
                continue
            fh.seek(ch.start)
            head = fh.read(9 + 28)
            crc = struct.unpack_from("<I", head, 9 + 24)[0]
            clen = struct.unpack_from("<I", fh.read(4))[0]
            comp = fh.read(clen).decode("utf-8", "replace")
            (rec_len,) = struct.unpack("<Q", fh.read(8))
            if comp != ch.compression or rec_len != ch.compressed:
                raise NotFast("chunk index and chunk disagree")
            raw = _decompress(fh.read(rec_len), comp, ch.uncompressed, crc)
            arr = np.frombuffer(raw, dtype=np.uint8)
            by_topic: dict[str, list[IntArray]] = {}
            for c in present:
                idx = _message_index(fh, ch.indexes[c], c)
                by_topic.setdefault(wanted[c], []).append(idx["o"].astype(np.int64))
            for topic, parts in by_topic.items():
                yield _slice(arr, np.sort(np.concatenate(parts)), topic)


def _slice(arr: NDArray[np.uint8], offs: IntArray, topic: str) -> RawBatch:
    """The message records at ``offs`` of a decompressed chunk: checked, in rosbags' order
    (chunk order, then log time, stable)."""
    n = len(arr)
    if len(offs) and (offs[-1] + 31 > n or offs[0] < 0):
        raise ReaderError("an MCAP message index points outside its chunk")
    if len(offs) and not (arr[offs] == 0x05).all():
        raise ReaderError("an MCAP message index points at a record that is no message")
    length = _gather_u64(arr, offs + 1).astype(np.int64)
    log_ns = _gather_u64(arr, offs + 15).astype(np.int64)
    sizes = length - 22
    starts = offs + 31
    if (sizes < 0).any() or (starts + sizes > n).any():
        raise ReaderError("an MCAP message record overruns its chunk")
    order = np.argsort(log_ns, kind="stable")
    log_ns, starts, sizes = log_ns[order], starts[order], sizes[order]
    return RawBatch(topic, log_ns, arr, starts, sizes)


#: bytes of messages per sqlite3 block (each block's row count is sized from the last one's
#: mean message size, down to one row, or the rows of one log time: a bag of large messages,
#: such as images, never makes SQLite build one value near its 1 GB limit). 4 MB rather than
#: more: the allocator reuses blocks of this size between reads, where larger ones are mapped
#: afresh each time and cost a page fault per 4 kB (twice the faults and a tenth more CPU on
#: a 300 MB bag of controller states)
SQLITE_BLOCK_BYTES = 4 << 20
#: rows in the first block, before any message size is known
SQLITE_FIRST_ROWS = 64


def _sqlite_block_query(ids: Sequence[int]) -> str:
    """One block of the wanted topics' rows in rosbags' order (log time, then row id, as the
    timestamp index yields them) from log time ``?`` on: the count, each topic's messages'
    bytes back to back, and every row's log time and ``length * M + topic id`` (M: one more
    than the highest id) as decimal lists."""
    m = max(int(i) for i in ids) + 1
    blobs = ", ".join(f"CAST(group_concat(data, '') FILTER (WHERE topic_id = {int(i)}) "
                      f"AS BLOB)" for i in ids) if len(ids) > 1 else \
        "CAST(group_concat(data, '') AS BLOB)"   # one topic: every row is its own
    return (f"SELECT count(*), {blobs}, group_concat(timestamp), "
            f"group_concat(length(data) * {m} + topic_id) FROM (SELECT timestamp, id, "
            f"topic_id, data FROM messages WHERE topic_id IN "
            f"({','.join(str(int(i)) for i in ids)}) AND timestamp >= ? "
            f"ORDER BY timestamp, id LIMIT ?)")


def sqlite_batches(files: Sequence[Path], topics: dict[str, str]) -> Iterator[RawBatch]:
    """Batches of the wanted topics (name -> type) from the .db3 files of a ROS 2 bag, in
    file order; a topic whose table row names another type holds none of them (as rosbags).
    SQLite reads each block of rows into one blob of message bytes per topic and one table of
    their times, lengths and topics; numpy cuts them into batches, with no Python work per
    row. A block that fills its row limit ends before its last log time, where the next one
    starts (so no row id is needed to continue in rosbags' order). The blocks are read by a
    thread a block ahead of the caller: SQLite runs without the GIL while the caller decodes
    the batches before."""
    yield from _ahead(_sqlite_blocks(files, topics))


def _ahead(blocks: Iterator[list[RawBatch]]) -> Iterator[RawBatch]:
    """The batches of each block, the blocks produced by a thread that runs one block ahead;
    what it raises is raised here, and it stops when the caller does."""
    import queue
    import threading

    q: queue.Queue[tuple[list[RawBatch] | None, BaseException | None]] = queue.Queue(1)
    stop = threading.Event()

    def put(item: tuple[list[RawBatch] | None, BaseException | None]) -> bool:
        while not stop.is_set():
            try:
                q.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def run() -> None:
        try:
            for block in blocks:
                if not put((block, None)):
                    return
            put((None, None))
        except BaseException as err:  # noqa: BLE001 - handed to the caller, raised there
            put((None, err))
        finally:
            blocks.close()   # type: ignore[attr-defined]

    worker = threading.Thread(target=run, name="sqlite-blocks", daemon=True)
    worker.start()
    try:
        while True:
            block, err = q.get()
            if err is not None:
                raise err
            if block is None:
                return
            yield from block
    finally:
        stop.set()
        worker.join()


def _sqlite_blocks(files: Sequence[Path], topics: dict[str, str]
                   ) -> Iterator[list[RawBatch]]:
    """Each block's batches (see :func:`sqlite_batches`)."""
    import apsw  # what rosbags reads sqlite3 bags with

    for f in files:
        con = apsw.Connection(f"file:{f}?mode=ro&immutable=1",
                              flags=apsw.SQLITE_OPEN_READONLY | apsw.SQLITE_OPEN_URI)
        try:
            ids = {int(i): str(nm) for i, nm, typ in
                   con.execute("SELECT id, name, type FROM topics")
                   if nm in topics and typ == topics[nm]}
            if not ids:
                continue
            enc = con.execute("PRAGMA encoding").fetchall()
            if not enc or enc[0][0] != "UTF-8":   # blobs read as text would be converted
                raise NotFast("sqlite3 database not in UTF-8")
            query = _sqlite_block_query(list(ids))
            m = max(ids) + 1
            start, rows = -(2 ** 63), SQLITE_FIRST_ROWS
            while True:
                n, *blobs, times, tagged = next(con.execute(query, (start, rows)))
                if not n:
                    break
                log_ns, tag = _sqlite_lists(n, times, tagged)
                full = n == rows
                keep = n
                if full:   # the rows of the last log time are read again by the next block
                    keep = int(np.searchsorted(log_ns, log_ns[-1]))
                    if keep == 0:   # one log time fills the block: a larger one
                        rows *= 2
                        continue
                nbytes = 0
                of, sizes = np.divmod(tag, m)[::-1]
                block = []
                for blob, (tid, topic) in zip(blobs, ids.items()):
                    mine = np.flatnonzero(of == tid)
                    if int(sizes[mine].sum()) != len(blob or b""):   # data stored as text
                        raise NotFast("sqlite3 message data not stored as blobs")
                    mine = mine[:int(np.searchsorted(mine, keep))]
                    if len(mine) == 0:
                        continue
                    batch, _ = _sqlite_batch(topic, blob, (log_ns[mine], sizes[mine]))
                    nbytes += len(batch.buf)
                    block.append(batch)
                yield block
                if not full:
                    break
                start = int(log_ns[-1])
                rows = int(np.clip(SQLITE_BLOCK_BYTES * keep // max(nbytes, 1), 1, BATCH))
        finally:
            con.close()


def _sqlite_lists(n: int, times: str | None, tagged: str | None
                  ) -> tuple[IntArray, IntArray]:
    """A block's log times and tags, checked: one each per row, in time order."""
    log_ns, tag = (np.fromstring(v or "", dtype=np.int64, sep=",") for v in (times, tagged))
    if not len(log_ns) == len(tag) == n:
        raise ReaderError("a sqlite3 bag has messages without a time or data")
    if (np.diff(log_ns) < 0).any():
        raise NotFast("sqlite3 rows not in time order")
    return log_ns, tag


def _sqlite_batch(topic: str, blob: bytes, lists: tuple[IntArray, IntArray]
                  ) -> tuple[RawBatch, int]:
    """One topic's part of a block (its log times and message lengths): the first messages
    of its blob, and the log time of its last one."""
    log_ns, sizes = lists
    starts = np.zeros(len(sizes), dtype=np.int64)
    np.cumsum(sizes[:-1], out=starts[1:])
    buf = np.frombuffer(blob, dtype=np.uint8)[:int(sizes.sum())]
    return RawBatch(topic, log_ns, buf, starts, sizes), int(log_ns[-1])


def generic_batches(messages: Iterator[tuple[str, int, bytes]]) -> Iterator[RawBatch]:
    """Batches from any (topic, log ns, raw bytes) iterator (rosbags' raw messages)."""
    pending: dict[str, tuple[list[int], list[bytes]]] = {}
    for topic, ns, data in messages:
        ts, ds = pending.setdefault(topic, ([], []))
        ts.append(ns)
        ds.append(data)
        if len(ts) >= BATCH:
            del pending[topic]
            yield RawBatch.from_messages(topic, ts, ds)
    for topic, (ts, ds) in pending.items():
        yield RawBatch.from_messages(topic, ts, ds)


def _ros1_msgdata(arr: NDArray[np.uint8], off: int) -> tuple[int, int, int, int]:
    """(data start, data length, header time ns, offset of the time field) of the message
    record at ``off``, skipping the connection records a writer may place before it."""
    while True:
        if off + 4 > len(arr):
            raise ReaderError("a ROS 1 chunk index points outside its chunk")
        hl = int(arr[off:off + 4].view("<u4")[0])
        header = arr[off + 4:off + 4 + hl].tobytes()
        op, time_ns, time_at, pos = None, -1, -1, 0
        while pos + 4 <= len(header):
            n = struct.unpack_from("<I", header, pos)[0]
            name, _, value = header[pos + 4:pos + 4 + n].partition(b"=")
            if name == b"op":
                op = value[:1]
            elif name == b"time" and len(value) == 8:
                sec, nsec = struct.unpack("<II", value)
                time_ns, time_at = sec * 1_000_000_000 + nsec, off + 4 + pos + 4 + n - 8
            pos += 4 + n
        dl_at = off + 4 + hl
        if dl_at + 4 > len(arr):
            raise ReaderError("a ROS 1 record overruns its chunk")
        dl = int(arr[dl_at:dl_at + 4].view("<u4")[0])
        if op == b"\x02":
            return dl_at + 4, dl, time_ns, time_at
        if op != b"\x07":
            raise ReaderError("a ROS 1 chunk index points at a record that is no message")
        off = dl_at + 4 + dl


def ros1_batches(reader: Any, topics: Sequence[str]) -> Iterator[RawBatch]:
    """Batches (one per topic and chunk) of an open ``rosbags.rosbag1.Reader``, from its
    chunk index: each chunk is decompressed once and its messages sliced out with numpy.
    NotFast when a topic's messages interleave across chunks (rosbags merges them)."""
    conns = [c for c in reader.connections if c.topic in set(topics)]
    entries: dict[str, list[Any]] = {}
    for c in conns:
        entries.setdefault(c.topic, []).extend(reader.indexes[c.id])
    plan: dict[int, dict[str, IntArray]] = {}     # chunk -> topic -> offsets in time order
    stamps: dict[tuple[int, str], IntArray] = {}
    for topic, es in entries.items():
        if not es:
            continue
        arr = np.empty((len(es), 3), dtype=np.int64)   # no list of tuples on the way
        for k, name in enumerate(("time", "chunk_pos", "offset")):
            arr[:, k] = np.fromiter((getattr(e, name) for e in es), dtype=np.int64,
                                    count=len(es))
        arr = arr[np.argsort(arr[:, 0], kind="stable")]   # rosbags: by time, stable
        chunks = arr[:, 1]
        starts = np.r_[0, np.flatnonzero(np.diff(chunks)) + 1]
        if len(np.unique(chunks[starts])) != len(starts):
            raise NotFast(f"messages of {topic} interleave across chunks")
        for a, b in zip(starts, np.r_[starts[1:], len(arr)]):
            pos = int(chunks[a])
            plan.setdefault(pos, {})[topic] = arr[a:b, 2]
            stamps[(pos, topic)] = arr[a:b, 0]
    with open(reader.path, "rb") as fh:
        for pos in sorted(plan):
            chunk = reader.chunks[pos]
            fh.seek(chunk.datapos)
            raw = fh.read(chunk.datasize)
            if len(raw) != chunk.datasize:
                raise ReaderError("a ROS 1 chunk is truncated")
            arr8 = np.frombuffer(chunk.decompressor(raw), dtype=np.uint8)
            for topic, offs in plan[pos].items():
                yield _ros1_slice(arr8, offs, stamps[(pos, topic)], topic)


def _ros1_slice(arr: NDArray[np.uint8], offs: IntArray, log_ns: IntArray, topic: str
                ) -> RawBatch:
    """The message records at ``offs`` of a decompressed chunk, each checked to be a message
    stamped as its index says (rosbags asserts the same)."""
    n = len(arr)
    if len(offs) == 0:
        return RawBatch(topic, log_ns, arr, offs, offs)
    if offs.max() + 8 > n or offs.min() < 0:
        raise ReaderError("a ROS 1 chunk index points outside its chunk")
    hl = arr[offs[:, None] + np.arange(4)].copy().view("<u4").ravel().astype(np.int64)
    # the common case: every record laid out as the first one (same header length, a
    # message record directly at the offset, the time field at the same place)
    o0 = int(offs[0])
    s0, _, _, t0 = _ros1_msgdata(arr, o0)
    ok = (hl == s0 - 8 - o0) & (offs + (s0 - o0) <= n)
    if t0 >= 0:
        rel = t0 - o0
        ok &= offs + rel + 8 <= n
        at = offs[ok] + rel
        tb = arr[at[:, None] + np.arange(8)].copy().view("<u4").reshape(-1, 2).astype(np.int64)
        good = tb[:, 0] * 1_000_000_000 + tb[:, 1] == log_ns[ok]
        ok[np.flatnonzero(ok)[~good]] = False
    else:
        ok[:] = False
    starts = np.empty(len(offs), dtype=np.int64)
    sizes = np.empty(len(offs), dtype=np.int64)
    at = offs[ok] + (s0 - o0) - 4
    sizes[ok] = arr[at[:, None] + np.arange(4)].copy().view("<u4").ravel()
    starts[ok] = at + 4
    for i in np.flatnonzero(~ok):
        starts[i], sizes[i], t, _ = _ros1_msgdata(arr, int(offs[i]))
        if t != log_ns[i]:
            raise ReaderError("a ROS 1 message record is not stamped as its index says")
    if (starts + sizes > n).any():
        raise ReaderError("a ROS 1 message record overruns its chunk")
    return RawBatch(topic, log_ns, arr, starts, sizes)
