"""Streaming reads: a LeRobot dataset or a RoboMimic HDF5 file as parts of whole episodes.

An archive larger than memory is audited part by part (``engine/stream.py``): the audit's
statistics are sums over episodes, so each pass reads one part, reduces it to small arrays
and lets it go, and peak memory is set by the part size, not by the corpus.

`open_stream` plans the parts without reading the data columns: the episode list (LeRobot
``meta/``, the HDF5 demos' shapes) and, for LeRobot v3.0, each row group's
``episode_index`` column, so that a part is a run of consecutive episodes and the row groups
that hold them. `EpisodeStream.read` reads one part, with the same checks and the same
episodes, in the same order, as the whole-file readers (``io/lerobot.py``,
``io/hdf5_read.py``): a streamed audit is the in-memory audit of the same corpus.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.corpus import Corpus, Episode
from .errors import ReaderError

__all__ = ["PART_FRAMES", "STREAM_BYTES", "Part", "EpisodeStream", "StreamedPart",
           "open_stream", "decoded_bytes", "save_array", "spilled_actions", "STREAM_FORMATS"]

#: frames per part by default (about 60 MB of 14 + 14 float64 columns)
PART_FRAMES = 1 << 18
#: the decoded size (float64 state and action values) above which `actsync audit` streams:
#: the in-memory audit's peak is about six times the decoded values (1.4 GB for 1M frames
#: of 14 + 14 values), so larger inputs are read part by part
STREAM_BYTES = 1 << 28
STREAM_FORMATS = ("lerobot", "robomimic")


@dataclass(frozen=True)
class Part:
    """Consecutive episodes (positions in the stream's episode order) and where they lie:
    LeRobot v3.0, (data file, row groups); v2.x and HDF5, one entry per episode."""

    episodes: tuple[int, ...]
    reads: tuple[tuple[int, tuple[int, ...]], ...]


@dataclass(frozen=True)
class EpisodeStream:
    """A planned streaming read of one input. ``read(i)`` is part i as a corpus (episode
    ids, sessions and metadata as the whole-file reader gives them)."""

    input: str
    format: str
    parts: tuple[Part, ...]
    episode_ids: tuple[str, ...]
    sessions: tuple[str, ...]
    n_steps: tuple[int, ...]
    state_keys: tuple[str, ...]
    period_s: float | None
    meta: Mapping[str, Any]
    files: tuple[Path, ...]
    n_row_groups: int                      # the row groups (HDF5: demos) the parts read
    source: Any                            # the format's plan (`_LeRobotPlan`, `_Hdf5Plan`)
    session_map: Mapping[str, str] | None = None
    #: a directory for each part's decoded values once read (``spill``), or None
    spill_dir: str | None = None

    @property
    def n_episodes(self) -> int:
        return len(self.episode_ids)

    @property
    def widths(self) -> tuple[tuple[int, ...], int]:
        """The width of each state feature and of the action, from the plan."""
        out: tuple[tuple[int, ...], int] = self.source.shapes()
        return out

    def read(self, i: int) -> Corpus:
        part = self.parts[i]
        spill = None if self.spill_dir is None else Path(self.spill_dir)
        episodes = None if spill is None else _unspill(spill, i, part, self)
        if episodes is None:
            episodes = self.source.read(self, part)
            if spill is not None:
                _spill(spill, i, episodes)
            if self.session_map is not None:
                episodes = [dataclasses.replace(e, session=self.sessions[p])
                            for e, p in zip(episodes, part.episodes)]
        return Corpus(tuple(episodes), self.state_keys, self.period_s, (self.input,),
                      dict(self.meta))

    def shard(self, i: int) -> StreamedPart:
        return StreamedPart(self, i)


@dataclass(frozen=True)
class StreamedPart:
    """A part not yet read: what an engine holds instead of the corpus (it reads the part
    each time a pass needs it)."""

    stream: EpisodeStream
    index: int

    def read(self) -> Corpus:
        return self.stream.read(self.index)


def _spill(where: Path, i: int, episodes: Sequence[Episode]) -> None:
    """A part's decoded values as two float64 .npy files (states side by side, actions),
    written to a temporary name and renamed, so a reader never sees half a file."""
    first = episodes[0]
    keys = list(first.states)
    if any(list(e.states) != keys or e.substates is not None or e.timestamps is not None
           or len({len(v) for v in e.states.values()}) != 1 for e in episodes):
        return  # not one state row count per episode: read again each time
    rows = np.array([[len(e.states[keys[0]]), e.n_steps] for e in episodes], dtype=np.int64)
    widths = np.array([first.states[k].reshape(len(first.states[k]), -1).shape[1]
                       for k in keys])
    states = np.concatenate([np.concatenate([e.states[k].reshape(len(e.states[k]), -1)
                                             for k in keys], axis=1) for e in episodes])
    actions = np.concatenate([e.actions for e in episodes])
    for name, arr in (("states", states), ("actions", actions), ("rows", rows),
                      ("widths", widths)):
        save_array(where / f"part-{i}-{name}.npy",
                   arr.astype(np.int64 if arr.dtype.kind == "i" else np.float64, copy=False))
    (where / f"part-{i}.keys").write_text("\n".join(keys))


def save_array(path: Path, arr: NDArray[Any]) -> None:
    """``arr`` as a .npy file, written to a temporary name and renamed (a reader never sees
    half a file)."""
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as fh:
        np.save(fh, np.ascontiguousarray(arr))
    tmp.replace(path)


def spilled_actions(where: Path, i: int) -> Path | None:
    """The file holding part i's actions, concatenated in episode order, where it was
    spilled (None: not spilled)."""
    path = where / f"part-{i}-actions.npy"
    return path if (where / f"part-{i}.keys").is_file() else None


def _unspill(where: Path, i: int, part: Part, stream: EpisodeStream) -> list[Episode] | None:
    """The episodes of a spilled part, as views of memory-mapped files (None: not spilled)."""
    marker = where / f"part-{i}.keys"
    if not marker.is_file():
        return None
    keys = marker.read_text().split("\n")
    states = np.load(where / f"part-{i}-states.npy", mmap_mode="r")
    actions = np.load(where / f"part-{i}-actions.npy", mmap_mode="r")
    rows = np.load(where / f"part-{i}-rows.npy")
    cuts = np.r_[0, np.cumsum(np.load(where / f"part-{i}-widths.npy"))]
    out = []
    s0 = a0 = 0
    for pos, (ns, na) in zip(part.episodes, rows.tolist()):
        block = states[s0:s0 + ns]
        out.append(Episode(states={k: block[:, cuts[j]:cuts[j + 1]] for j, k in enumerate(keys)},
                           actions=actions[a0:a0 + na], episode_id=stream.episode_ids[pos],
                           session=stream.sessions[pos]))
        s0, a0 = s0 + ns, a0 + na
    return out


def _chunks(n_steps: Sequence[int], part_frames: int,
            clean: Sequence[bool] | None = None) -> list[list[int]]:
    """Consecutive episode positions, about ``part_frames`` frames each (episodes whole).
    ``clean[i]``: episode i ends where a row group ends; a part past ``part_frames`` closes
    at the next such end (no row group read twice), or at ``2 * part_frames`` without one."""
    out: list[list[int]] = [[]]
    frames = 0
    for i, n in enumerate(n_steps):
        out[-1].append(i)
        frames += n
        full = frames >= part_frames
        if full and (clean is None or clean[i] or frames >= 2 * part_frames):
            out.append([])
            frames = 0
    return [c for c in out if c]


# --- LeRobot --------------------------------------------------------------------------------

@dataclass(frozen=True)
class _LeRobotPlan:
    sel: Any                               # io.lerobot.Selection
    index: tuple[int, ...]                 # episode_index of each position
    want: Mapping[int, int]
    session: str

    def shapes(self) -> tuple[tuple[int, ...], int]:
        """The width of each state feature and of the action."""
        return tuple(len(d) for _, d, _ in self.sel.sel_s), len(self.sel.a_dims)

    def value_width(self) -> int:
        states, action = self.shapes()
        return sum(states) + action

    def read(self, stream: EpisodeStream, part: Part) -> list[Episode]:
        from .lerobot import read_table

        if self.sel.info.major == 2:
            out = []
            for (f, _), pos in zip(part.reads, part.episodes):
                path = stream.files[f]
                t = read_table(path, self.sel.columns)
                ep = self.index[pos]
                if t.num_rows != self.want[ep]:
                    raise ReaderError(f"{path}: {t.num_rows} rows, meta/episodes.jsonl says "
                                      f"episode {ep} has {self.want[ep]}")
                out.append(self.sel.episode(ep, self.sel.matrices(t, path), path, self.session))
            return out
        only = np.array([self.index[p] for p in part.episodes], dtype=np.int64)
        got: dict[int, Episode] = {}
        for f, groups in part.reads:
            path = stream.files[f]
            t = _row_groups(path, groups, [*self.sel.columns, "episode_index"])
            got.update(self.sel.split(t, path, self.want, self.session, only=only))
        return [got[int(e)] for e in only]


def _parquet_error(path: Path, err: BaseException) -> ReaderError:
    msg = " ".join(str(err).split())[:200] or type(err).__name__
    return ReaderError(f"{path}: not a readable parquet file ({msg})")


def _open_parquet(path: Path, columns: Sequence[str]) -> Any:
    """A parquet file holding ``columns``, opened; any damage is a ReaderError."""
    from .lerobot import arrow

    pa = arrow()
    import pyarrow.parquet as pq

    if not path.is_file():
        raise ReaderError(f"{path}: no such file (listed by the dataset's metadata)")
    try:
        pf = pq.ParquetFile(path)
    except (pa.ArrowException, OSError, MemoryError, IndexError, KeyError,
            UnicodeDecodeError) as err:
        raise _parquet_error(path, err) from err
    names = pf.schema_arrow.names
    missing = [c for c in columns if c not in names]
    if missing:
        pf.close()
        raise ReaderError(f"{path}: missing column(s) {', '.join(missing)} (has "
                          f"{', '.join(names)})")
    return pf


def _row_groups(path: Path, groups: Sequence[int], columns: Sequence[str]) -> Any:
    """Row groups of a parquet file, only ``columns``, as one table."""
    from .lerobot import arrow

    pa = arrow()
    pf = _open_parquet(path, columns)
    try:
        with pf:
            return pf.read_row_groups(list(groups), columns=list(columns))
    except (pa.ArrowException, OSError, MemoryError, IndexError, KeyError,
            UnicodeDecodeError) as err:
        raise _parquet_error(path, err) from err


def _v3_layout(files: Sequence[Path], want: Mapping[int, int]
               ) -> tuple[dict[int, dict[int, set[int]]], int]:
    """Per episode, the data file and the row groups holding its rows (from the
    ``episode_index`` column alone); every episode's row count checked against ``want``."""
    from .lerobot import arrow

    pa = arrow()
    where: dict[int, dict[int, set[int]]] = {}
    rows: dict[int, int] = {}
    n_groups = 0
    for fi, path in enumerate(files):
        pf = _open_parquet(path, ["episode_index"])
        try:
            with pf:
                for g in range(pf.metadata.num_row_groups):
                    col = pf.read_row_group(g, columns=["episode_index"]).column(0)
                    if not pa.types.is_integer(col.type) or col.null_count:
                        raise ReaderError(f"{path}: column 'episode_index' must hold integers "
                                          f"without nulls, got {col.type}")
                    eps, counts = np.unique(np.asarray(col.to_numpy(), dtype=np.int64),
                                            return_counts=True)
                    for ep, c in zip(eps.tolist(), counts.tolist()):
                        if ep not in want:
                            raise ReaderError(f"{path}: episode_index {ep} is not listed in "
                                              f"meta/episodes")
                        seen = where.setdefault(ep, {})
                        if fi not in seen and seen:
                            raise ReaderError(f"{path}: episode {ep} is split across data "
                                              f"files")
                        seen.setdefault(fi, set()).add(g)
                        rows[ep] = rows.get(ep, 0) + c
                    n_groups += 1
        except (pa.ArrowException, OSError, MemoryError, IndexError, KeyError,
            UnicodeDecodeError) as err:
            raise _parquet_error(path, err) from err
    for ep, n in rows.items():
        if n != want[ep]:
            f = next(iter(where[ep]))
            raise ReaderError(f"{files[f]}: episode {ep} has {n} rows, meta/episodes says "
                              f"{want[ep]}")
    return where, n_groups


def _lerobot_stream(root: Path, settings: Mapping[str, Any], part_frames: int
                    ) -> EpisodeStream:
    from .lerobot import episode_files, episode_list, selection

    sel = selection(root, settings.get("state_keys"), settings.get("action_key"))
    info = sel.info
    eps = episode_list(info)
    want = {e: n for e, n in eps}
    session = settings.get("session") or root.resolve().name
    index = tuple(e for e, _ in eps)
    n_steps = tuple(n for _, n in eps)
    if info.major == 2:
        chunks = _chunks(n_steps, part_frames)
        files = tuple(episode_files(info, eps))
        for f in files:  # the schema of every file up front: a bad one stops the audit early
            _open_parquet(f, sel.columns).close()
        parts = tuple(Part(tuple(c), tuple((i, ()) for i in c)) for c in chunks)
        n_groups = len(files)
    else:
        files = tuple(sorted((root / "data").glob("chunk-*/file-*.parquet")))
        if not files:
            raise ReaderError(f"{root / 'data'}: no chunk-*/file-*.parquet data files")
        for f in files:
            _open_parquet(f, [*sel.columns, "episode_index"]).close()
        where, _ = _v3_layout(files, want)
        missing = [e for e in index if e not in where]
        if missing:
            raise ReaderError(f"{root / 'data'}: no rows for episode(s) "
                              f"{', '.join(map(str, missing[:5]))} listed in meta/episodes")
        last = [(max(where[e]), max(max(g) for g in where[e].values())) for e in index]
        first = [(min(where[e]), min(min(g) for g in where[e].values())) for e in index]
        clean = [i + 1 == len(index) or first[i + 1] > last[i] for i in range(len(index))]
        built = []
        for c in _chunks(n_steps, part_frames, clean):
            reads: dict[int, set[int]] = {}
            for pos in c:
                for fi, groups in where[index[pos]].items():
                    reads.setdefault(fi, set()).update(groups)
            built.append(Part(tuple(c), tuple((fi, tuple(sorted(g)))
                                              for fi, g in sorted(reads.items()))))
        parts = tuple(built)
        n_groups = sum(len(g) for p in parts for _, g in p.reads)
    plan = _LeRobotPlan(sel, index, want, session)
    return EpisodeStream(str(root), "lerobot", parts, tuple(f"episode_{e:06d}" for e in index),
                         (session,) * len(index), n_steps, tuple(sel.s_specs), info.period_s,
                         sel.meta(eps), files, n_groups, plan)


# --- RoboMimic HDF5 -------------------------------------------------------------------------

@dataclass(frozen=True)
class _Hdf5Plan:
    names: tuple[str, ...]
    keys: tuple[str, ...]
    widths: Mapping[str, int]
    session: str
    extra: tuple[str, ...]                 # the gripper state, read when every demo has it

    def shapes(self) -> tuple[tuple[int, ...], int]:
        """The width of each state feature and of the action (the first demo's)."""
        return tuple(self.widths[k] for k in self.keys), self.widths["actions"]

    def value_width(self) -> int:
        return sum(self.widths.values())

    def read(self, stream: EpisodeStream, part: Part) -> list[Episode]:
        from .hdf5_read import _data_group, _read_demo, open_hdf5

        where = stream.input
        widths = dict(self.widths)
        with open_hdf5(Path(where)) as f:
            data = _data_group(f, where, "RoboMimic dataset")
            return [_read_demo(data, self.names[p], self.keys, where, widths, self.session,
                               self.extra) for p in part.episodes]


def _hdf5_stream(path: Path, settings: Mapping[str, Any], part_frames: int) -> EpisodeStream:
    """RoboMimic HDF5 as `io.robomimic.read_robomimic` reads it: the demos' shapes and
    sessions come from the metadata; the first demo gives the widths every other is held to
    and whether the gripper channel applies."""
    from .hdf5_read import (_read_demo, _session_text, file_header, has_member, member,
                            open_hdf5, read_attr)
    from .robomimic import GRIPPER_STATE_KEY

    where = str(path)
    session = settings.get("session") or path.stem
    with open_hdf5(path) as f:
        data, names, period, keys = file_header(f, where, settings.get("state_keys"))
        widths: dict[str, int] = {}
        e0 = _read_demo(data, names[0], keys, where, widths, session)
        extra: tuple[str, ...] = ()
        gripper = (GRIPPER_STATE_KEY not in keys and int(e0.actions.shape[1]) == 7)
        n_steps, sessions = [], []
        for name in names:
            g = member(data, name, "group", f"{where}: data")
            base = f"{where}: data/{name}"
            if not has_member(g, "actions", base):
                raise ReaderError(f"{base} has no 'actions' dataset")
            shape = member(g, "actions", "dataset", base).shape
            n_steps.append(int(shape[0]) if len(shape) else 0)
            raw = read_attr(g, "session", base)
            sessions.append(session if raw is None
                            else _session_text(raw, f"{base}: attribute session"))
            if gripper:
                gripper = has_member(g, "obs", base) and has_member(
                    member(g, "obs", "group", base), GRIPPER_STATE_KEY, f"{base}/obs")
        if gripper:  # the gripper state must be well formed in every demo, as the reader's
            extra = (GRIPPER_STATE_KEY,)
            absent: set[str] = set()
            _read_demo(data, names[0], keys, where, widths, session, extra, absent)
            if absent:
                extra = ()
    meta: dict[str, Any] = {}
    if extra:
        meta["channels"] = f"arm=0-5:{','.join(keys)};gripper=6:{GRIPPER_STATE_KEY}"
    parts = tuple(Part(tuple(c), tuple((i, ()) for i in c))
                  for c in _chunks(n_steps, part_frames))
    plan = _Hdf5Plan(tuple(names), tuple(keys), widths, session, extra)
    return EpisodeStream(where, "robomimic", parts, tuple(names), tuple(sessions),
                         tuple(n_steps), tuple(keys), period, meta, (path,), len(names), plan)


# --- entry points ---------------------------------------------------------------------------

def decoded_bytes(path: Path, settings: Mapping[str, Any] | None = None) -> int | None:
    """The float64 size of an input's state and action values, from its metadata alone;
    None for a format this module does not stream."""
    from .formats import detect_format

    path = Path(path)
    fmt = detect_format(path)
    settings = settings or {}
    if fmt == "lerobot":
        from .lerobot import episode_list, selection

        sel = selection(path, settings.get("state_keys"), settings.get("action_key"))
        width = sum(len(d) for _, d, _ in sel.sel_s) + len(sel.a_dims)
        return 8 * width * sum(n for _, n in episode_list(sel.info))
    if fmt == "robomimic":
        stream = open_stream(path, settings)
        return 8 * int(stream.source.value_width()) * sum(stream.n_steps)
    return None


def open_stream(path: Path, settings: Mapping[str, Any] | None = None,
                part_frames: int = PART_FRAMES,
                session_map: Mapping[str, str] | None = None) -> EpisodeStream:
    """Plan the streaming read of one LeRobot dataset (v2.x, v3.0) or RoboMimic HDF5 file
    (``settings``: ``state_keys``, ``action_key``, ``session`` as the readers take them).
    `ReaderError` for another format, or anything the whole-file reader would refuse
    before reading the values."""
    from .formats import detect_format

    path = Path(path)
    if part_frames < 1:
        raise ReaderError(f"part_frames must be >= 1, got {part_frames}")
    fmt = detect_format(path)
    settings = dict(settings or {})
    if isinstance(settings.get("state_keys"), str):
        settings["state_keys"] = [k for k in settings["state_keys"].split(",") if k.strip()]
    if fmt == "lerobot":
        stream = _lerobot_stream(path, settings, part_frames)
    elif fmt == "robomimic":
        stream = _hdf5_stream(path, settings, part_frames)
    else:
        raise ReaderError(f"{path}: a streamed audit reads LeRobot datasets and RoboMimic HDF5 "
                          f"files, not {fmt}; audit it without --stream")
    if session_map is not None:
        sessions = tuple(str(session_map.get(i, session_map.get(s, s)))
                         for i, s in zip(stream.episode_ids, stream.sessions))
        stream = dataclasses.replace(stream, sessions=sessions, session_map=dict(session_map))
    return stream
