"""ROS 2 bags (sqlite3 or MCAP storage), bare ``.mcap`` files and ROS 1 ``.bag`` files read into
a Corpus: the state streams resampled onto the command grid, episodes split at silences.

One pass over the needed topics only; each message is deserialized, its few floats are copied
into growing arrays and the message is dropped, so memory grows with the number of floats kept,
not with the size of the bag.
"""
from __future__ import annotations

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

from ..core.corpus import Corpus, Episode
from ..core.errors import ConfigError
from .bags_mcap import MCAP_MAGIC, check_mcap
from .bags_streams import (COMMAND_TYPES, JOINT_FIELDS, JOINT_STATE, SCALAR_TYPES,
                           STATE_TYPES, extractor, feature_name, has_header)
from .errors import ReaderError
from .resample import clean_stream, median_period, resample_onto, split_by_gaps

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
    field: str | None = None   # None: the type's default (see bags_streams.TYPES)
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
        position -> ``robot0_joint_pos``; see ``bags_streams.feature_name``)."""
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
    session: str | None = None          # session name (default: the bag's name)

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
            elif k in ("block_steps", "min_steps"):
                if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                    raise ConfigError(f"{where}: expected a positive integer, got {v!r}")
                ch[k] = v
            elif k == "use_log_time":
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

        from .load import detect_format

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


# --- streams ----------------------------------------------------------------------------------

class _Growing:
    """Timestamps and fixed-width float rows, buffered in short lists and packed into float64
    chunks (the messages themselves are not kept)."""

    CHUNK = 16384

    def __init__(self) -> None:
        self._t: list[float] = []
        self._rows: list[Any] = []
        self._tc: list[FloatArray] = []
        self._xc: list[FloatArray] = []
        self.width: int | None = None
        self.malformed = 0

    @property
    def received(self) -> int:
        return sum(len(c) for c in self._tc) + len(self._t) + self.malformed

    def append(self, t: float, row: Any) -> None:
        self._t.append(t)
        self._rows.append(row)
        if len(self._rows) >= self.CHUNK:
            self._flush()

    def _flush(self) -> None:
        if not self._rows:
            return
        t, rows = self._t, self._rows
        self._t, self._rows = [], []
        try:
            x = np.asarray(rows, dtype=np.float64)
        except ValueError:  # ragged: rows of different lengths
            x = None
        if x is None or x.ndim != 2 or x.shape[1] == 0 or (
                self.width is not None and x.shape[1] != self.width):
            self._flush_rows(t, rows)
            return
        self.width = x.shape[1]
        self._tc.append(np.asarray(t, dtype=np.float64))
        self._xc.append(x)

    def _flush_rows(self, t: list[float], rows: list[Any]) -> None:
        keep_t, keep_x = [], []
        for ti, r in zip(t, rows):
            v = np.asarray(r, dtype=np.float64).ravel()
            if self.width is None and v.size:
                self.width = v.size
            if v.size == 0 or v.size != self.width:
                self.malformed += 1
                continue
            keep_t.append(ti)
            keep_x.append(v)
        if keep_x:
            self._tc.append(np.asarray(keep_t, dtype=np.float64))
            self._xc.append(np.stack(keep_x))

    def arrays(self) -> tuple[FloatArray, FloatArray]:
        self._flush()
        if not self._xc:
            return np.empty(0), np.empty((0, self.width or 0))
        return np.concatenate(self._tc), np.concatenate(self._xc)


@dataclass
class _Sink:
    role: str
    topic: str
    key: str
    extract: Any
    header: bool
    msgtype: str = ""
    used_field: str = ""
    buf: _Growing = field(default_factory=_Growing)
    joint_names: bool = False           # JointState: check the name list of each message
    names: tuple[str, ...] | None = None  # the first message's joint names


class _Cleaned(NamedTuple):
    t: FloatArray
    x: FloatArray
    counts: dict[str, int]


def _clean(sink: _Sink) -> _Cleaned:
    t, x = sink.buf.arrays()
    t, x, st = clean_stream(t, x)
    counts = {"received": st.received + sink.buf.malformed, "non_finite": st.non_finite,
              "out_of_order": st.out_of_order, "duplicates": st.duplicates,
              "malformed": sink.buf.malformed, "kept": len(t)}
    return _Cleaned(t, x, counts)


def _pick(topics: Mapping[str, tuple[str, int]], role: str, path: Path,
          taken: Sequence[str] = ()) -> str:
    """The one topic of the preferred types for ``role`` (not one of ``taken``), else a
    ReaderError."""
    order = ((("geometry_msgs/msg/PoseStamped",), ("sensor_msgs/msg/JointState",),
              ("std_msgs/msg/Float64MultiArray",)) if role == "state" else
             (("geometry_msgs/msg/TwistStamped", "trajectory_msgs/msg/JointTrajectory"),
              ("std_msgs/msg/Float64MultiArray",)))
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

def _zoh(t_src: FloatArray, x_src: FloatArray, t: FloatArray) -> FloatArray:
    """The latest value at or before each ``t`` (the first value before the stream starts)."""
    i = np.searchsorted(t_src, t, side="right") - 1
    return x_src[np.clip(i, 0, len(t_src) - 1)]


def _fill_dropped(t: FloatArray, a: FloatArray, period: float
                  ) -> tuple[FloatArray, FloatArray, int]:
    """Insert the missing ticks of a run (interval ~k periods: k-1 dropped), holding the last
    command; returns the new times, actions and the number filled."""
    d = np.diff(t)
    k = np.maximum(np.rint(d / period).astype(np.int64), 1)
    if not np.any(k > 1):
        return t, a, 0
    reps = np.r_[k, 1]
    idx = np.repeat(np.arange(len(t)), reps)
    within = np.arange(len(idx)) - np.repeat(np.cumsum(reps) - reps, reps)
    step = np.r_[d / k, 0.0]
    return t[idx] + within * step[idx], a[idx], int((k - 1).sum())


def _covered(ts: FloatArray, g: FloatArray, gap_s: float) -> NDArray[np.bool_]:
    """Grid times inside the stream's span and not inside one of its silences."""
    if len(ts) < 2:
        return np.zeros(len(g), dtype=bool)
    i = np.clip(np.searchsorted(ts, g, side="left"), 1, len(ts) - 1)
    out: NDArray[np.bool_] = (g >= ts[0]) & (g <= ts[-1]) & ((ts[i] - ts[i - 1]) <= gap_s)
    return out


def _nearest(ts: FloatArray, g: FloatArray) -> tuple[NDArray[np.int64], FloatArray]:
    i = np.clip(np.searchsorted(ts, g), 1, max(len(ts) - 1, 1))
    lo = np.maximum(i - 1, 0)
    pick = np.where(np.abs(ts[np.minimum(i, len(ts) - 1)] - g) < np.abs(ts[lo] - g),
                    np.minimum(i, len(ts) - 1), lo)
    return pick.astype(np.int64), np.abs(ts[pick] - g)


def _runs(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    d = np.diff(np.r_[0, mask.astype(np.int8), 0])
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def _blocks(a: int, b: int, block: int) -> list[tuple[int, int]]:
    if b - a <= 3 * block:
        return [(a, b)]
    return [(s, min(s + block, b)) for s in range(a, b, block)]


def read_bag(path: Path | str, state_topic: str | None = None,
             action_topic: str | None = None, session: str | None = None,
             config: Mapping[str, Any] | BagConfig | None = None) -> Corpus:
    """Read one bag (any supported container) into a Corpus.

    ``state_topic`` may name several topics separated by commas and each may carry a field
    (``/joint_states:velocity``); these and ``action_topic`` override ``config``. Cleaning
    counts, time sources and rates go in ``corpus.meta["bags"]`` (one record per bag)."""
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
        sinks = _sinks(cfg, topics, path)
        _fill(bag, sinks, path)
    for s in sinks:  # the bag's index lists messages its data do not hold
        listed = topics[s.topic][1]
        if listed > 0 and s.buf.received == 0:
            raise ReaderError(f"{path}: the bag lists {listed} message(s) on {s.topic} "
                              f"({topics[s.topic][0]}) but none could be read: its index and "
                              f"its data disagree (a damaged or edited bag)")
    return _assemble(path, cfg, sinks, env_args, session)


def _sinks(cfg: BagConfig, topics: Mapping[str, tuple[str, int]], path: Path) -> list[_Sink]:
    state = cfg.state or (Stream(_pick(topics, "state", path)),)
    action = cfg.action or Stream(_pick(topics, "command", path, [s.topic for s in state]))
    out = []
    keys: set[str] = set()

    def sink(role: str, topic: str, key: str, typ: str, used: str, ex: Any,
             header: bool | None = None) -> _Sink:
        hdr = has_header(typ) and not cfg.use_log_time if header is None else header
        return _Sink(role, topic, key, ex, hdr, typ, used,
                     joint_names=typ == JOINT_STATE and used in JOINT_FIELDS)

    for role, streams in (("state", state), ("obs", cfg.obs)):
        for s in streams:
            typ = _need(topics, s.topic, STATE_TYPES, role, path)
            used, ex = extractor(typ, s.topic, s.field, "state")
            key = s.feature_key(used, typ)
            if key in keys or key == SIM_STATE_KEY:
                raise ReaderError(f"{path}: two state streams would both be called {key!r}; "
                                  f"give them distinct keys in the bags: config")
            keys.add(key)
            out.append(sink(role, s.topic, key, typ, used, ex))
    if action.topic in {s.topic for s in (*state, *cfg.obs)}:
        raise ReaderError(f"{path}: topic {action.topic} cannot be both a state and the "
                          f"command; choose them with --state-topic and --action-topic")
    typ = _need(topics, action.topic, COMMAND_TYPES, "command", path)
    used, ex = extractor(typ, action.topic, action.field, "command")
    out.append(sink("action", action.topic, "action", typ, used, ex))
    if cfg.gripper:
        g = cfg.gripper
        typ = _need(topics, g.topic, (*COMMAND_TYPES, *SCALAR_TYPES), "gripper", path)
        used, ex = extractor(typ, g.topic, g.field, "command")
        out.append(sink("gripper", g.topic, "gripper", typ, used, ex))
    if cfg.sim_state_topic:
        typ = _need(topics, cfg.sim_state_topic, ("std_msgs/msg/Float64MultiArray",),
                    "simulator state", path)
        used, ex = extractor(typ, cfg.sim_state_topic, "data", "state")
        out.append(sink("sim_state", cfg.sim_state_topic, SIM_STATE_KEY, typ, used, ex,
                        header=False))
    if cfg.episode_topic:
        if cfg.episode_topic not in topics:
            raise ReaderError(f"{path}: no episode marker topic {cfg.episode_topic} (topics "
                              f"present: {_topic_list(topics)})")
        typ = topics[cfg.episode_topic][0]
        out.append(sink("marker", cfg.episode_topic, "marker", typ, "", lambda m: (0.0,)))
    return out


def _fill(bag: OpenBag, sinks: list[_Sink], path: Path) -> None:
    from tqdm import tqdm

    by_topic: dict[str, list[_Sink]] = {}
    for s in sinks:
        by_topic.setdefault(s.topic, []).append(s)
    topics = bag.topics()
    total = sum(topics[t][1] for t in by_topic)
    origin = bag.start_ns
    bar = tqdm(total=total, unit="msg", unit_scale=True, desc=f"reading {path.name}",
               file=sys.stderr, disable=None, mininterval=0.5, leave=False)
    n = 0
    try:
        for topic, log_ns, msg in bag.messages(list(by_topic)):
            for s in by_topic[topic]:
                ns = log_ns
                try:
                    if s.header:
                        st = msg.header.stamp
                        hns = int(st.sec) * 1_000_000_000 + int(st.nanosec)
                        ns = hns if hns else log_ns
                    row = s.extract(msg)
                    if s.joint_names:
                        row = _by_name(s, tuple(msg.name), row)
                except (AttributeError, TypeError, ValueError) as err:
                    raise ReaderError(f"{path}: a message on {topic} does not have the layout "
                                      f"of {s.msgtype} ({_why(err)}); is the bag's type "
                                      f"table damaged?") from err
                s.buf.append((ns - origin) * 1e-9, row)
            n += 1
            if n & 4095 == 0:
                bar.update(4096)
    finally:
        bar.close()


def _by_name(sink: _Sink, names: tuple[str, ...], row: Any) -> Any:
    """JointState values in the order of the topic's first name list: a message that lists
    the same joints in another order is reordered; other joints make it malformed (counted)."""
    if sink.names is None:
        sink.names = names
        return row
    if names == sink.names or not names:
        return row
    if len(names) != len(sink.names) or set(names) != set(sink.names) \
            or len(row) != len(names):
        return ()
    pos = {nm: i for i, nm in enumerate(names)}
    return np.asarray(row, dtype=np.float64)[[pos[nm] for nm in sink.names]]


class _Unusable(Exception):
    """The bag was read fine but holds nothing the audit can use (the reason)."""


def _usable(path: Path, sink: _Sink, c: _Cleaned, need: int, what: str) -> None:
    """Malformed messages only (every one has an empty or mismatched field): bad input;
    too few usable messages: nothing usable (the audit abstains)."""
    n = c.counts["received"]
    if n and c.counts["malformed"] == n:
        raise ReaderError(f"{path}: all {n} message(s) on {what} topic {sink.topic} have an "
                          f"empty or inconsistent {sink.used_field or 'value'} field "
                          f"({sink.msgtype}); choose another topic or field")
    if len(c.t) < need:
        dropped = [f"{v} {k.replace('_', '-')}" for k, v in c.counts.items()
                   if k in ("non_finite", "out_of_order", "duplicates", "malformed") and v]
        raise _Unusable(f"{what} topic {sink.topic} has {len(c.t)} usable message(s) of {n}"
                        + (f" ({', '.join(dropped)})" if dropped else "")
                        + f"; at least {need} are needed")


#: the shortest command period taken as a control rate (1 MHz); closer stamps are not one
MIN_PERIOD_S = 1e-6
#: at most this many commands may be filled in per command received (dropped ticks)
MAX_FILL_RATIO = 4


def _assemble(path: Path, cfg: BagConfig, sinks: list[_Sink], env_args: dict[str, Any] | None,
              session: str | None) -> Corpus:
    streams = {s.role + ":" + s.key: (s, _clean(s)) for s in sinks}
    name = session or cfg.session or path.stem or path.name
    state_sinks = [s for s in sinks if s.role == "state"]
    record: dict[str, Any] = {
        "input": str(path),
        "session": name,
        "state_topics": [s.topic for s in state_sinks],
        "state_features": {s.key: {"topic": s.topic, "field": s.used_field,
                                   "type": s.msgtype} for s in sinks
                           if s.role in ("state", "obs")},
        "action_topic": next(s.topic for s in sinks if s.role == "action"),
        "gripper_topic": next((s.topic for s in sinks if s.role == "gripper"), None),
        "time_source": {s.topic: ("header" if s.header else "log") for s in sinks
                        if s.role != "marker"},
        "streams": {s.topic: c.counts for s, c in streams.values() if s.role != "marker"},
    }
    try:
        episodes, stats = _episodes(path, cfg, sinks, {k: c for k, (_, c) in streams.items()},
                                    name)
    except _Unusable as why:
        episodes, stats = [], {"reason": str(why)}
    if not episodes and "reason" not in stats:
        stats["reason"] = (f"no episode of at least {stats.get('min_steps', cfg.min_steps)} "
                           f"steps where the state "
                           f"topics cover the commands ({stats.get('n_commands', 0)} usable "
                           f"commands, {stats.get('steps_dropped_short', 0)} steps in shorter "
                           f"runs, {stats.get('steps_uncovered', 0)} not covered; check the "
                           f"topics, gap_s and min_steps)")
    record.update(stats)
    record["n_episodes"] = len(episodes)
    meta: dict[str, Any] = {"bags": [record]}
    if not episodes:
        meta["unusable"] = [f"{path}: {record['reason']}"]
    if env_args is not None:
        meta["env_args"] = env_args
    keys = tuple(s.key for s in state_sinks)
    return Corpus(tuple(episodes), keys, stats.get("period_s"), (str(path),), meta)


def _resampled(path: Path, sink: _Sink, c: _Cleaned, grid: FloatArray) -> FloatArray:
    """The stream at the grid times; finite values whose differences overflow (|x| near the
    float64 limit) cannot be interpolated and are refused rather than passed on as inf/NaN."""
    with np.errstate(over="ignore", invalid="ignore"):
        out = resample_onto(c.t, c.x, grid)
    if not np.isfinite(out).all():
        raise ReaderError(f"{path}: values on {sink.topic} are too large to interpolate "
                          f"(|x| up to {np.max(np.abs(c.x)):.3g}); check the {sink.used_field} "
                          f"field")
    return out


def _episodes(path: Path, cfg: BagConfig, sinks: list[_Sink], cleaned: Mapping[str, _Cleaned],
              name: str) -> tuple[list[Episode], dict[str, Any]]:
    """The episodes on the command grid and their counts; _Unusable when there is too little
    data, ReaderError when the data are malformed."""
    act_sink = next(s for s in sinks if s.role == "action")
    cmd = cleaned["action:action"]
    _usable(path, act_sink, cmd, 2, "command")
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
        _usable(path, grip, gc, 1, "gripper")
        actions = np.concatenate([actions, _zoh(gc.t, gc.x, cmd.t)], axis=1)
    state_sinks = [(s, cleaned["state:" + s.key]) for s in sinks if s.role == "state"]
    obs_sinks = [(s, cleaned["obs:" + s.key]) for s in sinks if s.role == "obs"]
    for s, c in [*state_sinks, *obs_sinks]:
        _usable(path, s, c, 2, "state" if s.role == "state" else "observation")
    sim = next(((s, cleaned["sim_state:" + s.key]) for s in sinks if s.role == "sim_state"),
               None)
    if sim is not None:
        _usable(path, sim[0], sim[1], 1, "simulator state")
    marker = next((cleaned["marker:marker"] for s in sinks if s.role == "marker"), None)

    segments = split_by_gaps(cmd.t, cfg.gap_s)
    if marker is not None and len(marker.t):
        cuts = np.unique(np.searchsorted(cmd.t, marker.t, side="left"))
        seg2: list[tuple[int, int]] = []
        for a, b in segments:
            inner = [int(c) for c in cuts if a < c < b]
            edges = [a, *inner, b]
            seg2.extend(zip(edges[:-1], edges[1:]))
        segments = seg2
    episodes: list[Episode] = []
    filled = dropped_short = uncovered = 0
    # in steps, but never shorter than the durations: at 1 kHz, 20 steps are 20 ms
    min_steps = max(cfg.min_steps, int(np.ceil(cfg.min_s / period - 1e-9)))
    block_steps = max(cfg.block_steps, int(round(cfg.block_s / period)))
    d = np.diff(cmd.t)
    inside = d[d <= cfg.gap_s]
    to_fill = int(np.maximum(np.rint(inside / period) - 1, 0).sum()) if len(inside) else 0
    if to_fill > MAX_FILL_RATIO * len(cmd.t):
        raise ReaderError(f"{path}: commands on {act_sink.topic} leave {to_fill} ticks of the "
                          f"median period {period:g} s empty, more than {MAX_FILL_RATIO}x the "
                          f"{len(cmd.t)} received: the stamps are not a control rate (check "
                          f"them, or lower bags.gap_s)")
    for a, b in segments:
        g, act, nfill = _fill_dropped(cmd.t[a:b], actions[a:b], period)
        filled += nfill
        g_next = np.r_[g[1:], g[-1] + period]
        ok = np.ones(len(g), dtype=bool)
        for _, c in [*state_sinks, *obs_sinks]:
            cov = _covered(c.t, np.r_[g, g_next[-1]], cfg.gap_s)
            ok &= cov[:-1] & cov[1:]
        if sim is not None:
            _, dist = _nearest(sim[1].t, np.r_[g, g_next[-1]])
            near = dist <= 0.5 * period + 1e-9
            ok &= near[:-1] & near[1:]
        uncovered += int((~ok).sum())
        for ra, rb in _runs(ok):
            for ba, bb in _blocks(ra, rb, block_steps):
                if bb - ba < min_steps:
                    dropped_short += bb - ba
                    continue
                grid = np.r_[g[ba:bb], g_next[bb - 1]]
                states = {s.key: _resampled(path, s, c, grid)
                          for s, c in [*state_sinks, *obs_sinks]}
                if sim is not None:
                    idx, _ = _nearest(sim[1].t, grid)
                    states[SIM_STATE_KEY] = sim[1].x[idx]
                episodes.append(Episode(states=states, actions=act[ba:bb],
                                        episode_id=f"episode_{len(episodes)}", session=name,
                                        timestamps=g[ba:bb].copy()))
    return episodes, {"period_s": period, "n_commands": len(cmd.t), "commands_filled": filled,
                      "steps_uncovered": uncovered, "steps_dropped_short": dropped_short,
                      "min_steps": min_steps, "block_steps": block_steps}
