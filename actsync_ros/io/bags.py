"""ROS 2 bags (sqlite3 or MCAP storage), bare ``.mcap`` files and ROS 1 ``.bag`` files read into
a Corpus: the state streams resampled onto the command grid, episodes split at silences.

One pass over the needed topics only; each message is deserialized, its few floats are copied
into growing arrays and the message is dropped, so memory grows with the number of floats kept,
not with the size of the bag.
"""
from __future__ import annotations

import gc
import json
import math
import sqlite3
import struct
import sys
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..core.channels import channel_kind, format_dims
from ..core.corpus import Corpus, Episode
from ..core.joints import in_order, named_corpus
from ..core.errors import ConfigError
from .bags_mcap import MCAP_MAGIC, check_mcap
from .bag_sources import (NotFast, generic_batches, mcap_batches, ros1_batches,
                          sqlite_batches)
from .msgtypes import (COMMAND_TYPES, CONTROLLER_STATE, MSG_TYPES, SCALAR_TYPES, STATE_TYPES,
                       TF_MESSAGE, ODOMETRY, Field, fell_back, feature_name, field_of,
                       for_layout, timed_field)
from .tfchain import (TF_FIELDS, TF_STATIC_TOPIC, TF_TOPIC, TfEdges, TfSpec, compose,
                      parse_tf_spec, tf_key)
from .rawdecode import BatchDecoder, Decoded, RawBatch
from .errors import ReaderError
from .grid import (SUBFRAME_MAX_ROWS, SUBFRAME_N, Cleaner, EpisodeSpan, GridPlan, GridPolicy,
                   Sampler, StreamCounts, Subgrid, cut_blocks, fast_enough, grid_rows,
                   hold_last, nearest, plan_grid, sample_all, sample_subgrid, span_rows,
                   subgrid_rows)
from .resample import median_period

__all__ = ["BagConfig", "Stream", "BACKENDS", "read_bag", "open_bag", "bag_topics",
           "SIM_STATE_KEY", "RECORDING_TOPIC"]

FloatArray = NDArray[np.float64]

#: Episode.states key of the flattened simulator state (written as the HDF5 ``states``)
SIM_STATE_KEY = "sim_state"
#: a std_msgs/String topic whose JSON describes a recording (``bags`` defaults, ``env_args``)
RECORDING_TOPIC = "/actsync/recording"


# --- configuration ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Stream:
    """One topic and the float field taken from it."""

    topic: str
    field: str | None = None   # None: the type's default (see msgtypes.MSG_TYPES)
    key: str | None = None     # feature name in the corpus / HDF5 obs; None: from the topic

    @classmethod
    def parse(cls, spec: Any, where: str) -> Stream:
        """``"/topic"``, ``"/topic:field"`` or a mapping with topic, field, key."""
        if isinstance(spec, str):
            topic, _, fld = spec.partition(":")
            if not topic:
                raise ConfigError(f"{where}: empty topic name")
            return cls(topic, fld or None)
        if isinstance(spec, Mapping):
            unknown = sorted(set(spec) - {"topic", "field", "key"})
            if unknown or "topic" not in spec:
                raise ConfigError(f"{where}: expected topic, field, key; got "
                                  f"{', '.join(map(str, spec)) or 'nothing'}")
            return cls(str(spec["topic"]), _opt_str(spec.get("field")), _opt_str(spec.get("key")))
        raise ConfigError(f"{where}: expected a topic name or a mapping, got {spec!r}")

    def feature_key(self, used_field: str, msgtype: str) -> str:
        """The feature name: ``key`` when given, else named by what the field is
        (``/robot0/eef_pose`` position -> ``robot0_eef_pos``, ``/robot0/joint_states``
        position -> ``robot0_joint_pos``; see ``msgtypes.feature_name``)."""
        return self.key or feature_name(self.topic, msgtype, used_field)


def _opt_str(v: Any) -> str | None:
    return None if v is None else str(v)


@dataclass(frozen=True)
class BagConfig:
    """How a bag becomes a corpus (the ``bags:`` section of the settings file)."""

    state: tuple[Stream, ...] = ()      # state streams (empty: pick one by type)
    obs: tuple[Stream, ...] = ()        # further streams kept as observations, not audited
    action: Stream | None = None        # command stream (None: pick one by type)
    gripper: Stream | None = None       # separate gripper command, appended to the action
    sim_state_topic: str | None = None  # flattened simulator state -> HDF5 ``states``
    episode_topic: str | None = None    # optional marker: each message starts an episode
    gap_s: float = 0.5                  # a command silence longer than this ends an episode
    block_steps: int = 200              # runs longer than 3x this are cut into blocks of it
    min_steps: int = 20                 # shorter episodes are dropped (and counted)
    block_s: float = 5.0                # ... and blocks last at least this long (high rates)
    min_s: float = 1.0                  # ... and episodes shorter than this are dropped too
    use_log_time: bool = False          # ignore header stamps, use the bag's log time
    fixed_blocks: bool = False          # cut every run into block_steps blocks (the remainder
    #                                     joins the last), as the live monitor's window does
    session: str | None = None          # session name (default: the bag's name)
    subframe_n: int = SUBFRAME_N        # state re-gridded at j/subframe_n of a period after
    #                                     each command when the state is at least twice as
    #                                     fast (Episode.substates); 1: control ticks only
    subframe_max_rows: int = SUBFRAME_MAX_ROWS  # no finer grid above this many fine rows
    #                                     (commands x subframe_n x state streams): memory
    #                                     stays bounded

    @classmethod
    def from_mapping(cls, m: Mapping[str, Any] | None, base: BagConfig | None = None
                     ) -> BagConfig:
        cfg = base or cls()
        if not m:
            return cfg
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(m) - known)
        if unknown:
            raise ConfigError(f"bags: unknown setting(s) {', '.join(unknown)}; known: "
                              f"{', '.join(sorted(known))}")
        ch: dict[str, Any] = {}
        for k, v in m.items():
            where = f"bags.{k}"
            if v is None:
                ch[k] = () if k in ("state", "obs") else None
            elif k in ("state", "obs"):
                items = v if isinstance(v, list) else [v]
                ch[k] = tuple(Stream.parse(s, f"{where}[{i}]") for i, s in enumerate(items))
            elif k in ("action", "gripper"):
                ch[k] = Stream.parse(v, where)
            elif k in ("sim_state_topic", "episode_topic", "session"):
                ch[k] = str(v)
            elif k in ("gap_s", "block_s", "min_s"):
                ch[k] = _positive(v, where)
            elif k in ("block_steps", "min_steps", "subframe_n", "subframe_max_rows"):
                if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                    raise ConfigError(f"{where}: expected a positive integer, got {v!r}")
                ch[k] = v
            elif k in ("use_log_time", "fixed_blocks"):
                if not isinstance(v, bool):
                    raise ConfigError(f"{where}: expected true or false, got {v!r}")
                ch[k] = v
        return replace(cfg, **ch)


def _positive(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
            or not v > 0:
        raise ConfigError(f"{where}: expected a positive number, got {v!r}")
    return float(v)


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


_READ_ERRORS: tuple[type[BaseException], ...] | None = None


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
    global _READ_ERRORS
    if _READ_ERRORS is not None:
        return _READ_ERRORS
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
    _READ_ERRORS = tuple(errs)
    return _READ_ERRORS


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


class OpenBag:
    """An open bag: its connections by topic and a message iterator (a context manager)."""

    def __init__(self, path: Path) -> None:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        from .formats import detect_format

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
        try:
            self._reader = AnyReader(paths, default_typestore=get_typestore(store))
        except read_errors() as err:
            raise ReaderError(f"{self.path}: cannot open {self.backend.what} ({_why(err)}); "
                              f"is it truncated or corrupt?") from err
        self._open = False
        self.decoded_one_by_one = 0   # messages the batch decoder left to rosbags

    def __enter__(self) -> OpenBag:
        try:
            self._reader.open()
        except read_errors() as err:
            raise ReaderError(f"{self.path}: cannot open {self.backend.what} ({_why(err)}); "
                              f"is it truncated or still being recorded?") from err
        self._open = True
        return self

    def __exit__(self, *exc: object) -> None:
        if self._open:
            self._open = False
            try:
                self._reader.close()
            except read_errors():  # pragma: no cover - closing a broken file
                pass

    def _check(self) -> None:
        if not self._open:
            raise ReaderError(f"{self.path}: bag is not open")

    @property
    def start_ns(self) -> int:
        self._check()
        return int(self._reader.start_time)

    def topics(self) -> dict[str, tuple[str, int]]:
        """Topic -> (message type, message count)."""
        self._check()
        out: dict[str, tuple[str, int]] = {}
        for c in self._reader.connections:
            typ, n = out.get(c.topic, (c.msgtype, 0))
            out[c.topic] = (typ, n + int(c.msgcount))
        return out

    def messages(self, topics: Sequence[str]) -> Iterator[tuple[str, int, Any]]:
        """(topic, log time ns, deserialized message) for the given topics, in log time order."""
        self._check()
        conns = [c for c in self._reader.connections if c.topic in set(topics)]
        deser = self._reader.deserialize
        try:
            for c, log_ns, raw in self._reader.messages(connections=conns):
                yield c.topic, log_ns, deser(raw, c.msgtype)
        except read_errors() as err:
            raise ReaderError(f"{self.path}: cannot read {self.backend.what} ({_why(err)}); "
                              f"is it truncated or corrupt?") from err

    def raw_messages(self, topics: Sequence[str]) -> Iterator[tuple[Any, int, bytes]]:
        """Undecoded messages (for benchmarks of the bare read rate)."""
        self._check()
        conns = [c for c in self._reader.connections if c.topic in set(topics)]
        yield from self._reader.messages(connections=conns)

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        return self._reader.deserialize(raw, msgtype)

    @property
    def typestore(self) -> Any:
        """The type store holding the bag's own message definitions."""
        return self._reader.typestore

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
        conns = [c for c in self._reader.connections if c.topic in set(topics)]
        yield from generic_batches((c.topic, ns, raw) for c, ns, raw
                                   in self._reader.messages(connections=conns))

    def _fast_source(self, topics: Sequence[str]) -> Iterator[RawBatch] | None:
        if self.format == "ros1bag":
            readers = getattr(self._reader, "readers", [])
            return ros1_batches(readers[0], topics) if len(readers) == 1 else None
        if self.format == "mcap":
            return mcap_batches(self.path, topics)
        if self.format != "rosbag2":
            return None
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
        doc = yaml.safe_load(path.read_text())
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


# --- streams ---------------------------------------------------------------------------------

class _Growing:
    """Timestamps and fixed-width float rows in preallocated arrays that double when full (no
    per-message objects). The width is that of the first non-empty row; rows of another width
    or empty ones are counted as malformed and dropped. With ``spill``, rows beyond
    ``SPILL_BYTES`` go to an anonymous temporary file, so memory stays flat however long the
    stream; :meth:`blocks` gives them back in order."""

    SPILL_BYTES = 48 << 20

    def __init__(self, spill: bool = False) -> None:
        self.spill = spill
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
            cap = max(2 * len(self._t), self.n + k, 1024)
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
        self.buf, self.names, self._pending = _Growing(self.buf.spill), None, None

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
        x = np.empty((n, b.width))
        for rows, vals in groups:
            if vals.shape[1] == b.width:
                x[rows] = vals
        ns = batch.log_ns
        if self.header:
            ns = np.where(dec.stamp_ns != 0, dec.stamp_ns, batch.log_ns)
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


class _Cleaned(NamedTuple):
    t: FloatArray
    x: FloatArray
    counts: dict[str, int]


def _clean(sink: _Sink) -> _Cleaned:
    """A low-rate stream (commands, gripper, simulator state, markers) cleaned in memory."""
    cl = Cleaner()
    t, x = sink.buf.arrays()
    t, x = cl(t, x)
    return _Cleaned(t, x, _counts(sink, cl.counts, len(t)))


def _pick(topics: Mapping[str, tuple[str, int]], role: str, path: Path,
          taken: Sequence[str] = ()) -> str:
    """The one topic of the preferred types for ``role`` (not one of ``taken``), else a
    ReaderError."""
    order = ((("geometry_msgs/msg/PoseStamped",), ("sensor_msgs/msg/JointState",),
              (ODOMETRY,), ("std_msgs/msg/Float64MultiArray",)) if role == "state" else
             (("geometry_msgs/msg/TwistStamped", "trajectory_msgs/msg/JointTrajectory"),
              ("geometry_msgs/msg/Twist",), ("std_msgs/msg/Float64MultiArray",)))
    flag = "--state-topic" if role == "state" else "--action-topic"
    for types in order:
        cands = sorted(t for t, (typ, n) in topics.items()
                       if typ in types and n > 0 and not t.startswith("/actsync/")
                       and t not in taken)
        if len(cands) == 1:
            return cands[0]
        if len(cands) > 1:
            raise ReaderError(f"{path}: several {role} topics could be meant "
                              f"({', '.join(cands)}); choose one with {flag}")
    raise ReaderError(f"{path}: no {role} topic of a supported type; choose one with {flag} "
                      f"(topics present: {_topic_list(topics)})")


def _need(topics: Mapping[str, tuple[str, int]], topic: str, allowed: Sequence[str], role: str,
          path: Path) -> str:
    if topic not in topics:
        raise ReaderError(f"{path}: no topic {topic} (topics present: {_topic_list(topics)})")
    typ = topics[topic][0]
    if typ not in allowed:
        raise ReaderError(f"{path}: {role} topic {topic} has type {typ}; supported: "
                          f"{', '.join(allowed)}")
    return typ


def _recording_defaults(bag: OpenBag, topics: Mapping[str, tuple[str, int]]
                        ) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """``bags`` settings and env_args a recorder stored in the bag itself, if any (the first
    message of RECORDING_TOPIC: a JSON object with optional ``bags`` and ``env_args`` objects).
    """
    if topics.get(RECORDING_TOPIC, ("", 0))[0] != "std_msgs/msg/String":
        return {}, None
    where = f"{bag.path}: {RECORDING_TOPIC}"
    for _, _, msg in bag.messages([RECORDING_TOPIC]):
        text = getattr(msg, "data", None)
        if not isinstance(text, str):
            raise ReaderError(f"{where} is not a std_msgs/String message")
        try:
            doc = json.loads(text)
        except (ValueError, RecursionError) as err:
            raise ReaderError(f"{where} is not JSON ({_why(err)}); re-record the bag or "
                              f"pass the topics with --state-topic/--action-topic") from err
        if not isinstance(doc, dict):
            raise ReaderError(f"{where}: expected a JSON object, got "
                              f"{type(doc).__name__}")
        bags, env = doc.get("bags"), doc.get("env_args")
        for name, v in (("bags", bags), ("env_args", env)):
            if v is not None and not isinstance(v, dict):
                raise ReaderError(f"{where}: {name!r} must be a JSON object, got "
                                  f"{type(v).__name__}")
        return dict(bags or {}), (None if env is None else dict(env))
    return {}, None


def _recorded_config(bag: OpenBag, rec: Mapping[str, Any]) -> BagConfig:
    try:
        return BagConfig.from_mapping(rec)
    except ConfigError as err:
        raise ReaderError(f"{bag.path}: {RECORDING_TOPIC}: {err}") from err


# --- episodes ---------------------------------------------------------------------------------

def read_bag(path: Path | str, state_topic: str | None = None,
             action_topic: str | None = None, session: str | None = None,
             config: Mapping[str, Any] | BagConfig | None = None,
             decode: str = "batch", progress: bool = True) -> Corpus:
    """Read one bag (any supported container) into a Corpus.

    ``state_topic`` may name several topics separated by commas and each may carry a field
    (``/joint_states:velocity``); these and ``action_topic`` override ``config``. Cleaning
    counts, time sources and rates go in ``corpus.meta["bags"]`` (one record per bag).
    ``decode="rosbags"`` reads every message through rosbags' reader and deserializer one
    by one: the reference the batch decoder is tested against (same result, slower)."""
    if decode not in ("batch", "rosbags"):
        raise ConfigError(f"decode: expected batch or rosbags, got {decode!r}")
    path = Path(path)
    with open_bag(path) as bag:
        topics = bag.topics()
        rec_cfg, env_args = _recording_defaults(bag, topics)
        cfg = _recorded_config(bag, rec_cfg)
        cfg = config if isinstance(config, BagConfig) else BagConfig.from_mapping(config, cfg)
        if state_topic:
            cfg = replace(cfg, state=tuple(Stream.parse(s, "--state-topic")
                                           for s in state_topic.split(",") if s))
        if action_topic:
            cfg = replace(cfg, action=Stream.parse(action_topic, "--action-topic"))
        sinks = _sinks(cfg, topics, path, bag.typestore)
        try:
            _fill(bag, sinks, path, reference=decode == "rosbags", progress=progress)
            for s in sinks:
                s.finish(path)
            _velocity_commands(bag, sinks)
        except BaseException:
            for s in sinks:
                s.buf.close()
            raise
    for s in sinks:  # the bag's index lists messages its data do not hold
        listed = topics[s.topic][1]
        if listed > 0 and s.buf.received == 0:
            raise ReaderError(f"{path}: the bag lists {listed} message(s) on {s.topic} "
                              f"({topics[s.topic][0]}) but none could be read: its index and "
                              f"its data disagree (a damaged or edited bag)")
    try:
        # how the messages were decoded: in batches, and how many needed rosbags one by one
        return _assemble(path, cfg, sinks, env_args, session,
                         {"decoder": decode, "decoded_one_by_one": bag.decoded_one_by_one})
    finally:
        for s in sinks:
            s.buf.close()


def _sinks(cfg: BagConfig, topics: Mapping[str, tuple[str, int]], path: Path,
           typestore: Any = None) -> list[_Sink]:
    state, action = _default_streams(cfg, topics, path)
    out: list[_Sink] = []
    keys: set[str] = set()

    def sink(role: str, topic: str, key: str, typ: str, used: str, ex: Any,
             header: bool | None = None) -> _Sink:
        hdr = (typ in MSG_TYPES and MSG_TYPES[typ].header and not cfg.use_log_time
               if header is None else header)
        t = MSG_TYPES.get(typ)
        if t is not None and t.layouts and typestore is not None \
                and typ in getattr(typestore, "fielddefs", {}):
            ex = for_layout(t, ex, [f for f, _ in typestore.fielddefs[typ][1]])
        rows = bool(t is not None and t.row_time and role != "marker")
        if rows:
            assert t is not None
            ex = timed_field(t, ex)
        return _Sink(role, topic, key, ex, hdr, typ, used, _Growing(role in _ROLES_SAMPLED),
                     joint_names=typ in MSG_TYPES and bool(MSG_TYPES[typ].names_path),
                     row_time=rows)

    tf = [s for s in state if _is_tf(s)]
    for s in tf:
        out.append(_tf_sink(cfg, topics, path, s))
        keys.add(out[-1].key)
    for role, streams in (("state", state), ("obs", cfg.obs)):
        for s in streams:
            if s in tf:
                continue
            typ = _need(topics, s.topic, STATE_TYPES, role, path)
            used, ex = field_of(typ, s.topic, s.field, "state")
            key = s.feature_key(used, typ)
            if key in keys or key == SIM_STATE_KEY:
                raise ReaderError(f"{path}: two state streams would both be called {key!r}; "
                                  f"give them distinct keys in the bags: config")
            keys.add(key)
            out.append(sink(role, s.topic, key, typ, used, ex))
    both = topics.get(action.topic, ("", 0))[0] == CONTROLLER_STATE
    if action.topic in {s.topic for s in (*state, *cfg.obs)} and not both:
        raise ReaderError(f"{path}: topic {action.topic} cannot be both a state and the "
                          f"command; choose them with --state-topic and --action-topic")
    typ = _need(topics, action.topic, COMMAND_TYPES, "command", path)
    used, ex = field_of(typ, action.topic, action.field, "command")
    out.append(sink("action", action.topic, "action", typ, used, ex))
    if cfg.gripper:
        g = cfg.gripper
        typ = _need(topics, g.topic, (*COMMAND_TYPES, *SCALAR_TYPES), "gripper", path)
        used, ex = field_of(typ, g.topic, g.field, "command")
        out.append(sink("gripper", g.topic, "gripper", typ, used, ex))
    if cfg.sim_state_topic:
        typ = _need(topics, cfg.sim_state_topic, ("std_msgs/msg/Float64MultiArray",),
                    "simulator state", path)
        used, ex = field_of(typ, cfg.sim_state_topic, "data", "state")
        out.append(sink("sim_state", cfg.sim_state_topic, SIM_STATE_KEY, typ, used, ex,
                        header=False))
    if cfg.episode_topic:
        if cfg.episode_topic not in topics:
            raise ReaderError(f"{path}: no episode marker topic {cfg.episode_topic} (topics "
                              f"present: {_topic_list(topics)})")
        typ = topics[cfg.episode_topic][0]
        out.append(sink("marker", cfg.episode_topic, "marker", typ, "", Field(())))
    return out


def _is_tf(s: Stream) -> bool:
    """``/tf:BASE->TIP``: a pose composed from the TF tree."""
    return s.topic == TF_TOPIC and s.field is not None and "->" in s.field


def _tf_sink(cfg: BagConfig, topics: Mapping[str, tuple[str, int]], path: Path, s: Stream
             ) -> _TfSink:
    assert s.field is not None
    spec = parse_tf_spec(s.field, f"{path}: --state-topic {s.topic}:{s.field}")
    have = [t for t in (TF_TOPIC, TF_STATIC_TOPIC) if t in topics]
    if TF_TOPIC not in have:
        raise ReaderError(f"{path}: a TF state needs a {TF_TOPIC} topic (topics present: "
                          f"{_topic_list(topics)})")
    for t in have:
        if topics[t][0] != TF_MESSAGE:
            raise ReaderError(f"{path}: {t} has type {topics[t][0]}; a TF state needs "
                              f"{TF_MESSAGE}")
    _, ex = field_of(TF_MESSAGE, s.topic, None, "state")
    return _TfSink("state", TF_TOPIC, tf_key(spec, s.key), ex, False, TF_MESSAGE,
                   f"{spec.base}->{spec.tip}:{spec.field}", _Growing(True),
                   extra_topics=tuple(t for t in have if t != TF_TOPIC), spec=spec,
                   stamps=not cfg.use_log_time)


def _default_streams(cfg: BagConfig, topics: Mapping[str, tuple[str, int]], path: Path
                     ) -> tuple[tuple[Stream, ...], Stream]:
    """The state streams and the command stream: as configured, else picked by type. A
    controller state gives both (``TOPIC:feedback`` and ``TOPIC:reference``): when it is
    the state and no command is named, and, with no topic named, when it is the bag's only
    candidate."""
    ctrl = sorted(t for t, (typ, n) in topics.items() if typ == CONTROLLER_STATE and n > 0)
    state = cfg.state
    if not state:
        others = [t for t, (typ, n) in topics.items() if n > 0 and typ in STATE_TYPES
                  and typ != CONTROLLER_STATE and not t.startswith("/actsync/")]
        if len(ctrl) == 1 and not others and (cfg.action is None
                                              or cfg.action.topic == ctrl[0]):
            state = (Stream(ctrl[0], "feedback"),)
        else:
            state = (Stream(_pick(topics, "state", path)),)
    action = cfg.action
    if action is None and len(state) == 1 and \
            topics.get(state[0].topic, ("", 0))[0] == CONTROLLER_STATE:
        action = Stream(state[0].topic, "reference")
    if action is None:
        action = Stream(_pick(topics, "command", path, [s.topic for s in state]))
    return state, action


def _velocity_commands(bag: OpenBag, sinks: list[_Sink]) -> None:
    """A command field with a fallback (JointState ``position``, else ``velocity``) is a
    velocity command when its first message has no positions but velocities."""
    for s in sinks:
        if s.role == "action" and s.fld.fallback and s.buf.received:
            for _, _, msg in bag.messages([s.topic]):
                s.velocity = fell_back(msg, s.fld)
                break


def _fill(bag: OpenBag, sinks: list[_Sink], path: Path, reference: bool = False,
          progress: bool = True) -> None:
    """Every wanted topic's messages decoded into its sinks: the container's fast path where
    there is one, else rosbags' reader (either way the same values, in the same order)."""
    from tqdm import tqdm

    by_topic: dict[str, list[_Sink]] = {}
    for s in sinks:
        for t in (s.topic, *s.extra_topics):
            by_topic.setdefault(t, []).append(s)
    topics = bag.topics()
    total = sum(topics[t][1] for t in by_topic)
    origin = bag.start_ns
    errors = read_errors()
    shared: dict[tuple[str, str, bool], dict[str, Any]] = {}
    for s in sinks:  # a marker of a type without header only needs its log times
        if s.role != "marker" or s.header:
            # sinks of one topic (a controller state's feedback and reference) group each
            # batch once
            memo = shared.setdefault((s.topic, s.msgtype, s.header), {})
            s.decoder = BatchDecoder(bag.typestore, s.msgtype, s.fld, bag.backend.ros1,
                                     s.header, errors, one_by_one=reference, shared=memo)
    # messages against the index's count, their rate, and the bytes read so far; shown only
    # on a terminal and only once a read has taken two seconds
    bar = tqdm(total=total, unit="msg", unit_scale=True, desc=f"reading {path.name}",
               file=sys.stderr, disable=None if progress else True, mininterval=0.5,
               delay=2.0, leave=False)
    read = [0]

    def tick(batch: RawBatch) -> None:
        read[0] += int(batch.sizes.sum())
        bar.set_postfix_str(f"{read[0] / 1e6:.0f} MB", refresh=False)
        bar.update(len(batch.log_ns))

    counted = [0]

    def drain(fast: bool) -> None:
        for batch in bag.batches(list(by_topic), fast=fast):
            for s in by_topic[batch.topic]:
                counted[0] += s.add(batch, origin)
            tick(batch)

    # the sqlite3 and generic paths hold a batch of row tuples at a time: with the cycle
    # collector running, each new batch makes it rescan the live ones (slower than linear)
    gc_was = gc.isenabled()
    gc.disable()
    try:
        try:
            try:
                drain(not reference)
            except NotFast:
                for s in sinks:  # start again on the generic path
                    s.reset()
                counted[0] = read[0] = 0
                bar.reset()
                drain(False)
        except errors as err:
            raise ReaderError(f"{path}: cannot read {bag.backend.what} ({_why(err)}); "
                              f"is it truncated or corrupt?") from err
    except ReaderError as err:
        if str(err).startswith(str(path)):
            raise
        raise ReaderError(f"{path}: {err}") from err
    finally:
        bar.close()
        if gc_was:
            gc.enable()
    fallback = counted[0]
    bag.decoded_one_by_one = fallback


class _Unusable(Exception):
    """The bag was read fine but holds nothing the audit can use (the reason)."""


def _usable(path: Path, sink: _Sink, counts: Mapping[str, int], need: int, what: str) -> None:
    """Malformed messages only (every one has an empty or mismatched field): bad input;
    too few usable messages: nothing usable (the audit abstains)."""
    n = counts["received"]
    if n and counts["malformed"] == n:
        raise ReaderError(f"{path}: all {n} message(s) on {what} topic {sink.topic} have an "
                          f"empty or inconsistent {sink.used_field or 'value'} field "
                          f"({sink.msgtype}); choose another topic or field")
    if counts["kept"] < need:
        dropped = [f"{v} {k.replace('_', '-')}" for k, v in counts.items()
                   if k in ("non_finite", "out_of_order", "duplicates", "malformed") and v]
        raise _Unusable(f"{what} topic {sink.topic} has {counts['kept']} usable message(s) "
                        f"of {n}" + (f" ({', '.join(dropped)})" if dropped else "")
                        + f"; at least {need} are needed")


#: the shortest command period taken as a control rate (1 MHz); closer stamps are not one
MIN_PERIOD_S = 1e-6
#: at most this many commands may be filled in per command received (dropped ticks)
MAX_FILL_RATIO = 4
_ROLES_SAMPLED = ("state", "obs")


def _counts(sink: _Sink, c: StreamCounts, kept: int) -> dict[str, int]:
    return {"received": c.received + sink.buf.malformed, "non_finite": c.non_finite,
            "out_of_order": c.out_of_order, "duplicates": c.duplicates,
            "malformed": sink.buf.malformed, "kept": kept}


def _assemble(path: Path, cfg: BagConfig, sinks: list[_Sink], env_args: dict[str, Any] | None,
              session: str | None, decoding: dict[str, Any]) -> Corpus:
    small = {s.role + ":" + s.key: _clean(s) for s in sinks if s.role not in _ROLES_SAMPLED}
    sampled: dict[str, tuple[Sampler | None, dict[str, int]]] = {}
    name = session or cfg.session or path.stem or path.name
    state_sinks = [s for s in sinks if s.role == "state"]
    try:
        episodes, stats = _episodes(path, cfg, sinks, small, sampled, name)
    except _Unusable as why:
        episodes, stats = [], {"reason": str(why)}
    streams: dict[str, dict[str, int]] = {}
    for s in sinks:
        if s.role == "marker":
            continue
        if s.role in _ROLES_SAMPLED:
            if s.key not in sampled:  # not sampled (the commands were unusable): counts only
                cl = Cleaner()
                kept = sum(len(cl(t, x)[0]) for t, x in s.buf.blocks())
                sampled[s.key] = (None, _counts(s, cl.counts, kept))
            streams[s.topic] = sampled[s.key][1]
        else:
            streams[s.topic] = small[s.role + ":" + s.key].counts
    record: dict[str, Any] = {
        "input": str(path),
        "session": name,
        "state_topics": [s.topic for s in state_sinks],
        "state_features": {s.key: {"topic": s.topic, "field": s.used_field,
                                   "type": s.msgtype} for s in sinks
                           if s.role in _ROLES_SAMPLED},
        "action_topic": next(s.topic for s in sinks if s.role == "action"),
        "gripper_topic": next((s.topic for s in sinks if s.role == "gripper"), None),
        "time_source": {s.topic: _time_source(s) for s in sinks if s.role != "marker"},
        "streams": streams,
        "decoding": decoding,
    }
    if not episodes and "reason" not in stats:
        stats["reason"] = (f"no episode of at least {stats.get('min_steps', cfg.min_steps)} "
                           f"steps where the state "
                           f"topics cover the commands ({stats.get('n_commands', 0)} usable "
                           f"commands, {stats.get('steps_dropped_short', 0)} steps in shorter "
                           f"runs, {stats.get('steps_uncovered', 0)} not covered; check the "
                           f"topics, gap_s and min_steps)")
    tf = {s.key: s.info for s in sinks if isinstance(s, _TfSink) and s.info}
    if tf:
        record["tf"] = tf
    record.update(stats)
    record.setdefault("subframe", {"n_sub": cfg.subframe_n, "state_rate_hz": None,
                                   "command_rate_hz": None, "rows": 0,
                                   "max_rows": cfg.subframe_max_rows, "held": 0,
                                   "skipped": "the commands are not usable"})
    record["n_episodes"] = len(episodes)
    meta: dict[str, Any] = {"bags": [record]}
    if not episodes:
        meta["unusable"] = [f"{path}: {record['reason']}"]
    if env_args is not None:
        meta["env_args"] = env_args
    keys = tuple(s.key for s in state_sinks)
    corpus = _named(Corpus(tuple(episodes), keys, stats.get("period_s"), (str(path),), meta),
                    sinks)
    hint = _channels_hint(sinks, small, corpus.episodes, keys)
    if hint is not None:
        corpus = replace(corpus, meta={**corpus.meta, "channels": hint})
    return corpus


def _named(corpus: Corpus, sinks: list[_Sink]) -> Corpus:
    """The commands' dimensions matched by name to the first named state stream's
    (``core/joints.py``): JointState joint names, else the table's field names. The match is
    reported (``joints``) when both streams name joints."""
    act = next(s for s in sinks if s.role == "action")
    state = next((s for s in sinks if s.role == "state" and s.dim_names()), None)
    if state is None:
        return named_corpus(corpus, "", None, None, velocity=act.velocity)
    return named_corpus(corpus, state.key, act.dim_names(), state.dim_names(),
                        joints=act.joint_names and state.joint_names, velocity=act.velocity)


def _time_source(s: _Sink) -> str:
    """Where a stream's times come from: header stamps, or the bag's log time (a type
    without a header, such as an unstamped Twist, or ``use_log_time``)."""
    if isinstance(s, _TfSink):
        return "header (each transform)" if s.stamps else "log"
    if s.row_time:
        return "header + time_from_start" if s.header else "log + time_from_start"
    return "header" if s.header else "log"


def _channels_hint(sinks: list[_Sink], small: Mapping[str, _Cleaned],
                   episodes: Sequence[Episode], keys: tuple[str, ...]) -> str | None:
    """With a gripper topic, one channel per command topic (``core/channels.py``): the
    command's dims against the state features, the gripper's against the observed features
    whose name says gripper (else the state features too)."""
    grip = next((s for s in sinks if s.role == "gripper"), None)
    if grip is None or not episodes:
        return None
    act = next(s for s in sinks if s.role == "action")
    total = int(episodes[0].actions.shape[1])
    gx = np.asarray(small["gripper:gripper"].x)
    g_width = int(gx.shape[1]) if gx.ndim == 2 else 1
    if not 0 < g_width < total:
        return None
    g_keys = [s.key for s in sinks if s.role in _ROLES_SAMPLED and channel_kind(s.key)]
    g_name = grip.topic if channel_kind(grip.topic) else f"gripper {grip.topic}"
    cmd = total - g_width
    return (f"{act.topic}={format_dims(range(cmd))}:{','.join(keys)};"
            f"{g_name}={format_dims(range(cmd, total))}:{','.join(g_keys or keys)}")


def _episodes(path: Path, cfg: BagConfig, sinks: list[_Sink], cleaned: Mapping[str, _Cleaned],
              sampled: dict[str, tuple[Sampler | None, dict[str, int]]], name: str
              ) -> tuple[list[Episode], dict[str, Any]]:
    """The episodes on the command grid and their counts; _Unusable when there is too little
    data, ReaderError when the data are malformed. State streams are sampled block by block
    (their counts land in ``sampled``).

    The finer grid (``Episode.substates``): when every state stream's median sample interval
    is at most half the command period and ``commands x subframe_n x state streams`` fits in
    ``subframe_max_rows``, each state stream is sampled at ``j / subframe_n`` of a period
    after every grid point in the same single pass (the grid points are its column 0, so
    ``states`` are unchanged, bit for bit). The grid points alone decide which episodes and
    rows there are, as without it. A fine sample the stream does not cover (in practice an
    offset of an episode's last row, the state after its final action, that reaches into a
    silence or past the end of the stream) repeats the last state sample before it, never an
    interpolation across the silence; such samples are counted in ``subframe.held``. The
    record's ``subframe`` says the rates, the size, and why there is no finer grid
    (``skipped``, None when the episodes have one)."""
    act_sink = next(s for s in sinks if s.role == "action")
    cmd = cleaned["action:action"]
    _usable(path, act_sink, cmd.counts, 2, "command")
    period = median_period(cmd.t)
    if period is None or not round(period, 6) >= MIN_PERIOD_S:
        raise ReaderError(f"{path}: commands on {act_sink.topic} are stamped less than "
                          f"{MIN_PERIOD_S:g} s apart (median); these stamps are not a control "
                          f"rate: check the header stamps or set bags.use_log_time")
    period = round(period, 6)
    actions = cmd.x
    grip = next((s for s in sinks if s.role == "gripper"), None)
    if grip is not None:
        gc = cleaned["gripper:gripper"]
        _usable(path, grip, gc.counts, 1, "gripper")
        actions = np.concatenate([actions, hold_last(gc.t, gc.x, cmd.t)], axis=1)
    sim = next(((s, cleaned["sim_state:" + s.key]) for s in sinks if s.role == "sim_state"),
               None)
    marker = next((cleaned["marker:marker"] for s in sinks if s.role == "marker"), None)
    # in steps, but never shorter than the durations: at 1 kHz, 20 steps are 20 ms
    policy = GridPolicy(cfg.gap_s, max(cfg.block_steps, int(round(cfg.block_s / period))),
                        max(cfg.min_steps, int(np.ceil(cfg.min_s / period - 1e-9))),
                        fixed_blocks=cfg.fixed_blocks)
    try:
        plan = plan_grid(cmd.t, actions, period, policy,
                         None if marker is None else marker.t, MAX_FILL_RATIO)
    except ReaderError as err:
        raise ReaderError(f"{path}: commands on {act_sink.topic} {err}") from err
    usable = np.ones(len(plan.times), dtype=bool)
    samplers: list[tuple[_Sink, Sampler]] = []
    n_state = sum(s.role == "state" for s in sinks)
    fine_rows = len(plan.times) * cfg.subframe_n * n_state
    fine = cfg.subframe_n > 1 and fine_rows <= cfg.subframe_max_rows
    subgrids: dict[str, Subgrid] = {}
    for s in sinks:
        if s.role not in _ROLES_SAMPLED:
            continue
        if fine and s.role == "state":  # one pass: the grid points are its column 0
            smp, cl, subgrids[s.key] = sample_subgrid(plan.times, period, cfg.subframe_n,
                                                      s.buf.blocks(), cfg.gap_s)
            covered = subgrids[s.key].covered[:, 0]
        else:
            smp, cl = sample_all(plan.times, s.buf.blocks(), cfg.gap_s)
            covered = smp.covered
        sampled[s.key] = (smp, _counts(s, cl.counts, smp.kept))
        _usable(path, s, sampled[s.key][1], 2,
                "state" if s.role == "state" else "observation")
        usable &= covered
        samplers.append((s, smp))
    subframe = _subframe_record(cfg, period, fine_rows,
                                [(s, smp) for s, smp in samplers if s.role == "state"])
    if sim is not None:
        _usable(path, sim[0], sim[1].counts, 1, "simulator state")
        sim_idx, dist = nearest(sim[1].t, plan.times)
        usable &= dist <= 0.5 * period + 1e-9
    spans, uncovered, short = cut_blocks(plan, usable, policy)
    episodes: list[Episode] = []
    held = 0
    for span in spans:
        seg = plan.segments[span.segment]
        states, substates = _span_states(path, plan, span, samplers, subgrids)
        if subframe["skipped"] is None:
            held += sum(int((~g.covered[span_rows(plan, span)]).sum())
                        for g in subgrids.values())
        else:
            substates = None
        if sim is not None:
            at = seg.offset + span.start
            states[SIM_STATE_KEY] = sim[1].x[sim_idx[at:at + span.stop - span.start + 1]]
        episodes.append(Episode(states=states, actions=seg.actions[span.start:span.stop],
                                episode_id=f"episode_{len(episodes)}", session=name,
                                timestamps=seg.grid[span.start:span.stop].copy(),
                                substates=substates))
    if subframe["skipped"] is None:
        subframe["held"] = held
    return episodes, {"period_s": period, "n_commands": len(cmd.t),
                      "commands_filled": plan.filled, "steps_uncovered": uncovered,
                      "steps_dropped_short": short, "min_steps": policy.min_steps,
                      "block_steps": policy.block_steps, "subframe": subframe}


def _span_states(path: Path, plan: GridPlan, span: EpisodeSpan,
                 samplers: list[tuple[_Sink, Sampler]], subgrids: Mapping[str, Subgrid]
                 ) -> tuple[dict[str, FloatArray], dict[str, FloatArray] | None]:
    """One episode's states at the grid points and, where there is a finer grid, its
    substates (their column 0 is the states, bit for bit)."""
    states: dict[str, FloatArray] = {}
    substates: dict[str, FloatArray] = {}
    for s, smp in samplers:
        if s.key in subgrids:
            rows = _finite(path, s, smp, subgrid_rows(subgrids[s.key], plan, span))
            substates[s.key] = rows
            states[s.key] = np.ascontiguousarray(rows[:, 0])
        else:
            states[s.key] = _finite(path, s, smp, grid_rows(smp, plan, span))
    return states, substates or None


def _subframe_record(cfg: BagConfig, period: float, fine_rows: int,
                     samplers: Sequence[tuple[_Sink, Sampler]]) -> dict[str, Any]:
    """What the bag record says of the finer grid: the slowest state rate, the command rate,
    and why there is none (``skipped``; None when the episodes have substates)."""
    periods = {s.topic: smp.median_period for s, smp in samplers}
    known = [p for p in periods.values() if p]
    slowest = max(known) if len(known) == len(periods) and known else None
    rec: dict[str, Any] = {
        "n_sub": cfg.subframe_n,
        "state_rate_hz": None if slowest is None else round(1.0 / slowest, 3),
        "command_rate_hz": round(1.0 / period, 3),
        "rows": fine_rows, "max_rows": cfg.subframe_max_rows, "held": 0, "skipped": None}
    slow = [t for t, p in periods.items() if not fast_enough(p, period)]
    if cfg.subframe_n <= 1:
        rec["skipped"] = "bags.subframe_n is 1"
    elif slow:
        rec["skipped"] = (f"state on {', '.join(slow)} is not sampled at least twice per "
                          f"command period ({period:g} s)")
    elif fine_rows > cfg.subframe_max_rows:
        rec["skipped"] = (f"the finer grid would hold {fine_rows} rows, more than "
                          f"bags.subframe_max_rows = {cfg.subframe_max_rows}")
    return rec


def _finite(path: Path, sink: _Sink, smp: Sampler, rows: FloatArray) -> FloatArray:
    """Finite values whose differences overflow (|x| near the float64 limit) cannot be
    interpolated and are refused rather than passed on as inf/NaN."""
    if not np.isfinite(rows).all():
        raise ReaderError(f"{path}: values on {sink.topic} are too large to interpolate "
                          f"(|x| up to {smp.max_abs:.3g}); check the {sink.used_field} field")
    return rows
