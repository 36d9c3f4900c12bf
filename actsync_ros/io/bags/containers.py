"""The bag containers (ROS 2 bag directories with sqlite3 or MCAP storage, bare MCAP files,
ROS 1 bags) behind one open-bag interface: topics, messages, and serialized batches read
straight from the storage where a fast path exists."""
from __future__ import annotations

import functools
import sqlite3
import struct
import sys
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple, cast

from ..bag_sources import NotFast, generic_batches, mcap_batches, ros1_batches, sqlite_batches
from ..bags_mcap import MCAP_MAGIC, check_mcap
from ..errors import ReaderError
from ..rawdecode import RawBatch
from .sqlite_meta import SqliteBagMeta, sqlite_bag_meta

__all__ = ["Backend", "BACKENDS", "OpenBag", "open_bag", "bag_topics", "read_errors"]

# --- containers -------------------------------------------------------------------------------

class Backend(NamedTuple):
    what: str              # human name of the container
    ros1: bool             # ROS 1 serialization and type store


BACKENDS: dict[str, Backend] = {
    "rosbag2": Backend("ROS 2 bag", False),
    "mcap": Backend("MCAP file", False),
    "ros1bag": Backend("ROS 1 bag", True),
}


def _reader_paths(path: Path, fmt: str) -> list[Path]:
    if fmt != "rosbag2":
        return [path]
    if path.is_file():  # a .db3/.mcap inside a bag directory
        if (path.parent / "metadata.yaml").exists():
            return [path.parent]
        if path.suffix == ".mcap":
            return [path]
        raise ReaderError(f"{path}: a sqlite3 bag file needs its metadata.yaml next to it")
    if (path / "metadata.yaml").exists():
        return [path]
    parts = sorted(path.glob("*.mcap"))
    if parts:
        return parts
    raise ReaderError(f"{path}: ROS 2 bag directory without metadata.yaml; only MCAP storage "
                      f"can be read without it")


@functools.cache
def read_errors() -> tuple[type[BaseException], ...]:
    """Every exception the bag libraries raise on a damaged or malformed bag (one list, used
    at each call into them; anything else is a bug and stays visible):

    - rosbags' own errors: ``AnyReaderError``, ``rosbag1.ReaderError``, ``rosbag2.ReaderError``
      (truncated or inconsistent records, bad metadata.yaml), ``SerdeError`` (a message that
      does not deserialize), ``TypesysError`` (a message definition stored in the bag that
      does not parse);
    - ``struct.error``, ``IndexError``, ``ValueError`` (incl. ``UnicodeDecodeError``),
      ``KeyError`` and ``TypeError`` (``ord()`` of a short read in the MCAP storage): raised
      by rosbags' parsers and deserializers when a length or count points past the data;
    - ``AssertionError``: ``rosbags.rosbag1`` asserts on record layout (chunk and index sizes);
    - ``apsw.Error`` (``CorruptError``, ``NotADBError``, ...): the sqlite3 storage;
      ``sqlite3.DatabaseError`` likewise;
    - ``RuntimeError`` from ``lz4.frame`` and ``ZstdError`` from zstd: a damaged compressed
      MCAP chunk; ``EOFError``, ``OSError``: short or unreadable files.

    ``MemoryError`` and ``OverflowError`` (a damaged MCAP length) are not caught: MCAP files
    are checked first (``bags_mcap.check_mcap``) so the reader never sees such a length."""
    import apsw
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as R1Error
    from rosbags.rosbag2 import ReaderError as R2Error
    from rosbags.serde import SerdeError
    from rosbags.typesys import TypesysError

    errs: list[type[BaseException]] = [
        AnyReaderError, R1Error, R2Error, SerdeError, TypesysError, struct.error, IndexError,
        ValueError, KeyError, TypeError, AssertionError, apsw.Error, sqlite3.DatabaseError,
        RuntimeError, EOFError, OSError]
    if sys.version_info >= (3, 14):  # the zstd module rosbags' MCAP storage uses
        from compression.zstd import ZstdError
    else:
        from backports.zstd import ZstdError
    errs.append(ZstdError)
    return tuple(errs)


def _mcap_files(paths: Sequence[Path]) -> list[Path]:
    """The MCAP files among the reader's inputs (bare files and the parts of a bag dir)."""
    out: list[Path] = []
    for p in paths:
        if p.is_dir():
            out.extend(q for q in sorted(p.iterdir()) if q.is_file() and _is_mcap(q))
        elif p.is_file() and _is_mcap(p):
            out.append(p)
    return out


def _is_mcap(p: Path) -> bool:
    if p.suffix == ".mcap":
        return True
    try:
        with open(p, "rb") as fh:
            return fh.read(8) == MCAP_MAGIC
    except OSError:
        return False


class _DefaultStore:
    """The type store a bag without message definitions of its own is read with (rosbags
    uses only its ``fielddefs``), built on first use: a bag that carries its definitions
    never loads the distribution's whole store."""

    def __init__(self, store: Any) -> None:
        self._store = store
        self._built: Any = None

    @property
    def fielddefs(self) -> Any:
        if self._built is None:
            from rosbags.typesys import get_typestore

            self._built = get_typestore(self._store)
        return self._built.fielddefs


class OpenBag:
    """An open bag: its connections by topic and a message iterator (a context manager)."""

    def __init__(self, path: Path) -> None:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores

        from ..formats import detect_format

        self.path = Path(path)
        self.format = detect_format(self.path)
        if self.format not in BACKENDS:
            raise ReaderError(f"{self.path}: not a ROS bag or MCAP file ({self.format})")
        self.backend = BACKENDS[self.format]
        store = Stores.ROS1_NOETIC if self.backend.ros1 else Stores.ROS2_JAZZY
        paths = _reader_paths(self.path, self.format)
        if not self.backend.ros1:
            for p in _mcap_files(paths):
                check_mcap(p)
        self._default_typestore = _DefaultStore(store)
        try:
            self._reader = AnyReader(paths,  # rosbags reads only its fielddefs
                                     default_typestore=cast(Any, self._default_typestore))
        except read_errors() as err:
            raise ReaderError(f"{self.path}: cannot open {self.backend.what} ({_why(err)}); "
                              f"is it truncated or corrupt?") from err
        self._open = False
        self._reader_open = False
        # a sqlite3 bag directory: opened from its metadata (``sqlite_meta``) on first use,
        # rosbags' reader only where a path needs it
        self._deferred = self.format == "rosbag2" and (paths[0] / "metadata.yaml").is_file()
        self._bag_dir = paths[0]
        self._meta: SqliteBagMeta | None = None
        self.decoded_one_by_one = 0   # messages the batch decoder left to rosbags

    def __enter__(self) -> OpenBag:
        if not self._deferred:
            self._open_reader()
        self._open = True
        return self

    def _open_reader(self) -> Any:
        """rosbags' reader, opened."""
        if not self._reader_open:
            try:
                self._reader.open()
            except read_errors() as err:
                raise ReaderError(f"{self.path}: cannot open {self.backend.what} "
                                  f"({_why(err)}); is it truncated or still being "
                                  f"recorded?") from err
            self._reader_open = True
        return self._reader

    def _opened(self) -> SqliteBagMeta | Any:
        """What the bag's connections, start time and type store come from: the sqlite3
        metadata where it reads as rosbags reads it, else rosbags' open reader."""
        self._check()
        if self._deferred:
            self._deferred = False
            meta = _bag_metadata(self._bag_dir / "metadata.yaml")
            if meta is not None:
                self._meta = sqlite_bag_meta(self._bag_dir, meta, self._default_typestore,
                                             read_errors())
        return self._meta if self._meta is not None else self._open_reader()

    def __exit__(self, *exc: object) -> None:
        if self._open:
            self._open = False
            if self._reader_open:
                self._reader_open = False
                try:
                    self._reader.close()
                except read_errors():  # pragma: no cover - closing a broken file
                    pass

    def _check(self) -> None:
        if not self._open:
            raise ReaderError(f"{self.path}: bag is not open")

    @property
    def start_ns(self) -> int:
        src = self._opened()
        return int(src.start_ns if isinstance(src, SqliteBagMeta) else src.start_time)

    def topics(self) -> dict[str, tuple[str, int]]:
        """Topic -> (message type, message count)."""
        out: dict[str, tuple[str, int]] = {}
        for c in self._opened().connections:
            typ, n = out.get(c.topic, (c.msgtype, 0))
            out[c.topic] = (typ, n + int(c.msgcount))
        return out

    def messages(self, topics: Sequence[str]) -> Iterator[tuple[str, int, Any]]:
        """(topic, log time ns, deserialized message) for the given topics, in log time order."""
        self._check()
        reader = self._open_reader()
        conns = [c for c in reader.connections if c.topic in set(topics)]
        deser = reader.deserialize
        try:
            for c, log_ns, raw in reader.messages(connections=conns):
                yield c.topic, log_ns, deser(raw, c.msgtype)
        except read_errors() as err:
            raise ReaderError(f"{self.path}: cannot read {self.backend.what} ({_why(err)}); "
                              f"is it truncated or corrupt?") from err

    def raw_messages(self, topics: Sequence[str]) -> Iterator[tuple[Any, int, bytes]]:
        """Undecoded messages (for benchmarks of the bare read rate): rosbags' reader."""
        self._check()
        reader = self._open_reader()
        conns = [c for c in reader.connections if c.topic in set(topics)]
        yield from reader.messages(connections=conns)

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        self._check()
        return self._open_reader().deserialize(raw, msgtype)

    @property
    def typestore(self) -> Any:
        """The type store holding the bag's own message definitions."""
        return self._opened().typestore

    def batches(self, topics: Sequence[str], fast: bool = True) -> Iterator[RawBatch]:
        """The topics' serialized messages in batches (see ``bag_sources``): read straight
        from MCAP chunks or sqlite3 where possible (``fast``), else through rosbags. Raises
        NotFast when a fast path finds it cannot keep rosbags' order."""
        self._check()
        if fast:
            source = self._fast_source(topics)
            if source is not None:
                yield from _in_order(source)
                return
        reader = self._open_reader()
        conns = [c for c in reader.connections if c.topic in set(topics)]
        yield from generic_batches((c.topic, ns, raw) for c, ns, raw
                                   in reader.messages(connections=conns))

    def _fast_source(self, topics: Sequence[str]) -> Iterator[RawBatch] | None:
        if self.format == "ros1bag":
            readers = getattr(self._open_reader(), "readers", [])
            return ros1_batches(readers[0], topics) if len(readers) == 1 else None
        if self.format == "mcap":
            return mcap_batches(self.path, topics)
        if self.format != "rosbag2":
            return None
        if isinstance(self._opened(), SqliteBagMeta):
            assert self._meta is not None
            types = {t: typ for t, (typ, _) in self.topics().items() if t in set(topics)}
            return sqlite_batches(self._meta.files, types)
        paths = _reader_paths(self.path, self.format)
        meta = paths[0] / "metadata.yaml"
        if not meta.is_file():
            return _chain(mcap_batches(p, topics) for p in paths)
        info = _bag_metadata(meta)
        if info is None or info.get("compression_mode"):
            return None
        files = [paths[0] / str(f) for f in info.get("relative_file_paths") or ()]
        if not files or not all(f.is_file() for f in files):
            return None
        storage = info.get("storage_identifier")
        if storage == "mcap":
            return _chain(mcap_batches(p, topics) for p in files)
        if storage == "sqlite3":
            types = {t: typ for t, (typ, _) in self.topics().items() if t in set(topics)}
            return sqlite_batches(files, types)
        return None


def _chain(parts: Iterator[Iterator[RawBatch]]) -> Iterator[RawBatch]:
    for p in parts:
        yield from p


def _in_order(batches: Iterator[RawBatch]) -> Iterator[RawBatch]:
    """The batches, checked to continue each topic in log-time order (else NotFast: rosbags
    would merge them, and so does the generic path)."""
    last: dict[str, int] = {}
    for b in batches:
        if len(b.log_ns):
            if b.log_ns[0] < last.get(b.topic, -(2 ** 63)):
                raise NotFast(f"messages of {b.topic} overlap in time across chunks or files")
            last[b.topic] = int(b.log_ns[-1])
        yield b


def _bag_metadata(path: Path) -> dict[str, Any] | None:
    import yaml

    try:
        doc = yaml.load(path.read_text(), Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    except (OSError, ValueError, yaml.YAMLError):
        return None  # the generic reader says what is wrong with it
    info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    return info if isinstance(info, dict) else None


def _why(err: BaseException) -> str:
    text = str(err).strip().splitlines()[0] if str(err).strip() else ""
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


def open_bag(path: Path | str) -> OpenBag:
    return OpenBag(Path(path))


def bag_topics(path: Path | str) -> dict[str, tuple[str, int]]:
    with open_bag(path) as bag:
        return bag.topics()


def _topic_list(topics: Mapping[str, tuple[str, int]]) -> str:
    return ", ".join(f"{t} ({typ})" for t, (typ, _) in sorted(topics.items())) or "none"

