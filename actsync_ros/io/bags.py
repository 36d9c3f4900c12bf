"""ROS 2 bags (sqlite3 or MCAP storage), bare ``.mcap`` files and ROS 1 ``.bag`` files read into
a Corpus: the state streams resampled onto the command grid, episodes split at silences.

One pass over the needed topics only; each message is deserialized, its few floats are copied
into growing arrays and the message is dropped, so memory grows with the number of floats kept,
not with the size of the bag.
"""
from __future__ import annotations

import json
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
from .bags_streams import (COMMAND_TYPES, SCALAR_TYPES, STATE_TYPES, TYPES, extractor,
                           has_header)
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

    def feature_key(self, used_field: str, default_field: str) -> str:
        if self.key:
            return self.key
        base = self.topic.strip("/").replace("/", "_") or "state"
        return base if used_field == default_field else f"{base}_{used_field}"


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
            elif k == "gap_s":
                ch[k] = _positive(float(v), where)
            elif k in ("block_steps", "min_steps"):
                if not isinstance(v, int) or v < 1:
                    raise ConfigError(f"{where}: expected a positive integer, got {v!r}")
                ch[k] = v
            elif k == "use_log_time":
                if not isinstance(v, bool):
                    raise ConfigError(f"{where}: expected true or false, got {v!r}")
                ch[k] = v
        return replace(cfg, **ch)


def _positive(v: float, where: str) -> float:
    if not v > 0:
        raise ConfigError(f"{where}: expected a positive number, got {v}")
    return v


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


def _read_errors() -> tuple[type[BaseException], ...]:
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as R1Error
    from rosbags.rosbag2 import ReaderError as R2Error

    errs: list[type[BaseException]] = [AnyReaderError, R1Error, R2Error, struct.error,
                                       sqlite3.DatabaseError, EOFError, IndexError, KeyError,
                                       ValueError, OSError, UnicodeDecodeError]
    try:
        from rosbags.serde import SerdeError
        errs.append(SerdeError)
    except ImportError:  # pragma: no cover - older rosbags
        pass
    return tuple(errs)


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
        self._reader = AnyReader(_reader_paths(self.path, self.format),
                                 default_typestore=get_typestore(store))
        self._open = False

    def __enter__(self) -> OpenBag:
        try:
            self._reader.open()
        except ReaderError:
            raise
        except _read_errors() as err:
            raise ReaderError(f"{self.path}: cannot open {self.backend.what} ({_why(err)}); "
                              f"is it truncated or still being recorded?") from err
        self._open = True
        return self

    def __exit__(self, *exc: object) -> None:
        if self._open:
            self._open = False
            try:
                self._reader.close()
            except _read_errors():  # pragma: no cover - closing a broken file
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
        except ReaderError:
            raise
        except _read_errors() as err:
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
    buf: _Growing = field(default_factory=_Growing)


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


def _pick(topics: Mapping[str, tuple[str, int]], role: str, path: Path) -> str:
    """The one topic of the preferred types for ``role``, else a ReaderError."""
    order = ((("geometry_msgs/msg/PoseStamped",), ("sensor_msgs/msg/JointState",),
              ("std_msgs/msg/Float64MultiArray",)) if role == "state" else
             (("geometry_msgs/msg/TwistStamped", "trajectory_msgs/msg/JointTrajectory"),
              ("std_msgs/msg/Float64MultiArray",)))
    flag = "--state-topic" if role == "state" else "--action-topic"
    for types in order:
        cands = sorted(t for t, (typ, n) in topics.items()
                       if typ in types and n > 0 and not t.startswith("/actsync/"))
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
    """``bags`` settings and env_args a recorder stored in the bag itself, if any."""
    if topics.get(RECORDING_TOPIC, ("", 0))[0] != "std_msgs/msg/String":
        return {}, None
    for _, _, msg in bag.messages([RECORDING_TOPIC]):
        try:
            doc = json.loads(msg.data)
        except ValueError as err:
            raise ReaderError(f"{bag.path}: {RECORDING_TOPIC} is not JSON ({err})") from err
        if not isinstance(doc, dict):
            break
        env = doc.get("env_args")
        return dict(doc.get("bags") or {}), (dict(env) if isinstance(env, dict) else None)
    return {}, None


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
        cfg = BagConfig.from_mapping(rec_cfg)
        cfg = config if isinstance(config, BagConfig) else BagConfig.from_mapping(config, cfg)
        if state_topic:
            cfg = replace(cfg, state=tuple(Stream.parse(s, "--state-topic")
                                           for s in state_topic.split(",") if s))
        if action_topic:
            cfg = replace(cfg, action=Stream.parse(action_topic, "--action-topic"))
        sinks = _sinks(cfg, topics, path)
        _fill(bag, sinks, path)
    return _assemble(path, cfg, sinks, env_args, session)


def _sinks(cfg: BagConfig, topics: Mapping[str, tuple[str, int]], path: Path) -> list[_Sink]:
    state = cfg.state or (Stream(_pick(topics, "state", path)),)
    action = cfg.action or Stream(_pick(topics, "command", path))
    out = []
    keys: set[str] = set()
    for role, streams in (("state", state), ("obs", cfg.obs)):
        for s in streams:
            typ = _need(topics, s.topic, STATE_TYPES, role, path)
            used, ex = extractor(typ, s.topic, s.field, "state")
            key = s.feature_key(used, TYPES[typ].state_default)
            if key in keys or key == SIM_STATE_KEY:
                raise ReaderError(f"{path}: two state streams would both be called {key!r}; "
                                  f"give them distinct keys in the bags: config")
            keys.add(key)
            out.append(_Sink(role, s.topic, key, ex, has_header(typ) and not cfg.use_log_time))
    typ = _need(topics, action.topic, COMMAND_TYPES, "command", path)
    _, ex = extractor(typ, action.topic, action.field, "command")
    out.append(_Sink("action", action.topic, "action", ex,
                     has_header(typ) and not cfg.use_log_time))
    if cfg.gripper:
        g = cfg.gripper
        typ = _need(topics, g.topic, (*COMMAND_TYPES, *SCALAR_TYPES), "gripper", path)
        _, ex = extractor(typ, g.topic, g.field, "command")
        out.append(_Sink("gripper", g.topic, "gripper", ex,
                         has_header(typ) and not cfg.use_log_time))
    if cfg.sim_state_topic:
        typ = _need(topics, cfg.sim_state_topic, ("std_msgs/msg/Float64MultiArray",),
                    "simulator state", path)
        _, ex = extractor(typ, cfg.sim_state_topic, "data", "state")
        out.append(_Sink("sim_state", cfg.sim_state_topic, SIM_STATE_KEY, ex, False))
    if cfg.episode_topic:
        if cfg.episode_topic not in topics:
            raise ReaderError(f"{path}: no episode marker topic {cfg.episode_topic} (topics "
                              f"present: {_topic_list(topics)})")
        typ = topics[cfg.episode_topic][0]
        out.append(_Sink("marker", cfg.episode_topic, "marker", lambda m: (0.0,),
                         has_header(typ) and not cfg.use_log_time))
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
                if s.header:
                    st = msg.header.stamp
                    hns = st.sec * 1_000_000_000 + st.nanosec
                    ns = hns if hns else log_ns
                s.buf.append((ns - origin) * 1e-9, s.extract(msg))
            n += 1
            if n & 4095 == 0:
                bar.update(4096)
    finally:
        bar.close()


def _assemble(path: Path, cfg: BagConfig, sinks: list[_Sink], env_args: dict[str, Any] | None,
              session: str | None) -> Corpus:
    streams = {s.role + ":" + s.key: (s, _clean(s)) for s in sinks}
    cleaned = {k: c for k, (_, c) in streams.items()}
    act_sink = next(s for s in sinks if s.role == "action")
    cmd = cleaned["action:action"]
    if len(cmd.t) < 2:
        raise ReaderError(f"{path}: command topic {act_sink.topic} has {len(cmd.t)} usable "
                          f"message(s); at least 2 are needed")
    period = median_period(cmd.t)
    assert period is not None
    period = round(period, 6)
    actions = cmd.x
    grip = next((s for s in sinks if s.role == "gripper"), None)
    if grip is not None:
        gc = cleaned["gripper:gripper"]
        if len(gc.t) == 0:
            raise ReaderError(f"{path}: gripper topic {grip.topic} has no usable message")
        actions = np.concatenate([actions, _zoh(gc.t, gc.x, cmd.t)], axis=1)
    state_sinks = [(s, cleaned["state:" + s.key]) for s in sinks if s.role == "state"]
    obs_sinks = [(s, cleaned["obs:" + s.key]) for s in sinks if s.role == "obs"]
    for s, c in [*state_sinks, *obs_sinks]:
        if len(c.t) < 2:
            raise ReaderError(f"{path}: state topic {s.topic} has {len(c.t)} usable message(s)")
    sim = next(((s, cleaned["sim_state:" + s.key]) for s in sinks if s.role == "sim_state"),
               None)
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
    name = session or cfg.session or path.stem or path.name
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
            for ba, bb in _blocks(ra, rb, cfg.block_steps):
                if bb - ba < cfg.min_steps:
                    dropped_short += bb - ba
                    continue
                grid = np.r_[g[ba:bb], g_next[bb - 1]]
                states = {s.key: resample_onto(c.t, c.x, grid)
                          for s, c in [*state_sinks, *obs_sinks]}
                if sim is not None:
                    idx, _ = _nearest(sim[1].t, grid)
                    states[SIM_STATE_KEY] = sim[1].x[idx]
                episodes.append(Episode(states=states, actions=act[ba:bb],
                                        episode_id=f"episode_{len(episodes)}", session=name,
                                        timestamps=g[ba:bb].copy()))
    if not episodes:
        raise ReaderError(f"{path}: no episode of at least {cfg.min_steps} steps where the "
                          f"state topics cover the commands (check the topics and gap_s)")
    record: dict[str, Any] = {
        "input": str(path),
        "session": name,
        "state_topics": [s.topic for s, _ in state_sinks],
        "action_topic": act_sink.topic,
        "gripper_topic": None if grip is None else grip.topic,
        "time_source": {s.topic: ("header" if s.header else "log") for s in sinks
                        if s.role != "marker"},
        "period_s": period,
        "streams": {s.topic: c.counts for s, c in streams.values() if s.role != "marker"},
        "commands_filled": filled,
        "steps_uncovered": uncovered,
        "steps_dropped_short": dropped_short,
        "n_episodes": len(episodes),
    }
    meta: dict[str, Any] = {"bags": [record]}
    if env_args is not None:
        meta["env_args"] = env_args
    keys = tuple(s.key for s, _ in state_sinks)
    return Corpus(tuple(episodes), keys, period, (str(path),), meta)
