"""A structural check of an MCAP file before the MCAP reader trusts its declared lengths.

The reader allocates what a record's length field says before it reads; a damaged length
(up to 2**64 - 1) then becomes a ``MemoryError`` or ``OverflowError`` instead of a clear error.
This walk reads only record headers (a few bytes each, seeking over the bodies) and checks that
every declared length, offset and size lies inside the file, so a damaged file is refused with
the offset of the first bad record before anything large is allocated.
"""
from __future__ import annotations

import struct
from pathlib import Path
from typing import BinaryIO

from .errors import ReaderError

__all__ = ["check_mcap", "MCAP_MAGIC"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
_OP_FOOTER, _OP_CHUNK, _OP_CHUNK_INDEX, _OP_DATA_END = 0x02, 0x06, 0x08, 0x0F
_FOOTER_LEN = 37  # opcode, length, summary start, summary offset start, crc, end magic


class _Bad(Exception):
    """One structural problem (turned into a ReaderError naming the file)."""


def _read(fh: BinaryIO, pos: int, n: int) -> bytes:
    fh.seek(pos)
    data = fh.read(n)
    if len(data) != n:
        raise _Bad(f"truncated at offset {pos}")
    return data


def _u64(b: bytes, off: int = 0) -> int:
    return int(struct.unpack_from("<Q", b, off)[0])


def _u32(b: bytes, off: int = 0) -> int:
    return int(struct.unpack_from("<I", b, off)[0])


def _check_chunk(fh: BinaryIO, pos: int, length: int) -> None:
    """Chunk: start/end time, uncompressed size and crc, compression, records."""
    if length < 8 + 8 + 8 + 4 + 4 + 8:
        raise _Bad(f"chunk at offset {pos} is {length} bytes, shorter than its header")
    head = _read(fh, pos + 9, 32)
    clen = _u32(head, 28)
    if 32 + clen + 8 > length:
        raise _Bad(f"chunk at offset {pos}: compression name of {clen} bytes overruns it")
    compression = _read(fh, pos + 9 + 32, clen)
    rec_len = _u64(_read(fh, pos + 9 + 32 + clen, 8))
    if 32 + clen + 8 + rec_len > length:
        raise _Bad(f"chunk at offset {pos}: {rec_len} bytes of records overrun the chunk")
    if not compression:  # uncompressed: the records inside must fit too
        _check_records(_read(fh, pos + 9 + 32 + clen + 8, rec_len), pos)


def _check_records(data: bytes, chunk: int) -> None:
    """The records inside an uncompressed chunk: each declared length fits the chunk.
    (A compressed chunk's records are checked by its CRC after decompression.)"""
    n, off = len(data), 0
    unpack = struct.Struct("<Q").unpack_from
    while off < n:
        if off + 9 > n:
            raise _Bad(f"chunk at offset {chunk}: record header truncated")
        (length,) = unpack(data, off + 1)
        if length > n - off - 9:
            raise _Bad(f"chunk at offset {chunk}: record at +{off} declares {length} bytes, "
                       f"beyond the chunk")
        off += 9 + length


def _check_chunk_index(fh: BinaryIO, pos: int, length: int, size: int,
                       chunks: dict[int, int]) -> None:
    """Chunk index: times, chunk offset and length, message index offsets, index length,
    compression, compressed and uncompressed size; the chunk it names must be a chunk."""
    body = _read(fh, pos + 9, length)
    if length < 32 + 4:
        raise _Bad(f"chunk index at offset {pos} is too short")
    start, clen = _u64(body, 16), _u64(body, 24)
    off = 32
    mlen = _u32(body, off)
    off += 4 + mlen
    if off + 8 + 4 > length:
        raise _Bad(f"chunk index at offset {pos}: message index map overruns it")
    off += 8
    nlen = _u32(body, off)
    off += 4 + nlen
    if off + 16 > length:
        raise _Bad(f"chunk index at offset {pos}: compression name overruns it")
    compressed = _u64(body, off)
    if start + clen > size or chunks.get(start) != clen - 9:
        raise _Bad(f"chunk index at offset {pos} points at offset {start}, which is not a "
                   f"chunk of {clen} bytes")
    if compressed > clen:
        raise _Bad(f"chunk index at offset {pos} declares {compressed} compressed bytes in a "
                   f"chunk of {clen}")


def _walk(fh: BinaryIO, size: int) -> None:
    if size < len(MCAP_MAGIC) + _FOOTER_LEN:
        raise _Bad(f"only {size} bytes, too short for an MCAP file")
    if _read(fh, 0, 8) != MCAP_MAGIC:
        raise _Bad("no MCAP magic at the start")
    tail = _read(fh, size - _FOOTER_LEN, _FOOTER_LEN)
    if tail[-8:] != MCAP_MAGIC:
        raise _Bad("no MCAP magic at the end (truncated, or still being recorded?)")
    summary_start = _u64(tail, 9)
    end = size - 8
    pos = 8
    starts: set[int] = set()
    chunks: dict[int, int] = {}
    index: list[tuple[int, int]] = []
    footer = False
    while pos < end:
        head = _read(fh, pos, 9)
        op, length = head[0], _u64(head, 1)
        if length > end - pos - 9:
            raise _Bad(f"record at offset {pos} (opcode 0x{op:02x}) declares {length} bytes, "
                       f"beyond the end of the file")
        starts.add(pos)
        if op == _OP_CHUNK:
            _check_chunk(fh, pos, length)
            chunks[pos] = length
        elif op == _OP_CHUNK_INDEX:
            index.append((pos, length))
        elif op == _OP_FOOTER:
            footer = True
            if pos + 9 + length != end:
                raise _Bad(f"footer at offset {pos} is not the last record")
        pos += 9 + length
    if not footer:
        raise _Bad("no footer record")
    if summary_start and summary_start not in starts:
        raise _Bad(f"the footer's summary offset {summary_start} is not the start of a record")
    for p, n in index:
        _check_chunk_index(fh, p, n, size, chunks)


def check_mcap(path: Path) -> None:
    """Raise ReaderError when ``path`` is not a structurally sound MCAP file."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            size = fh.seek(0, 2)
            _walk(fh, size)
    except _Bad as err:
        raise ReaderError(f"{path}: cannot read MCAP file, its structure is damaged ({err}); "
                          f"is it truncated or corrupt?") from None
    except OSError as err:
        raise ReaderError(f"{path}: cannot read ({err.strerror or err})") from err
