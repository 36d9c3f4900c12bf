"""The streamed audit: one input larger than memory, audited part by part.

`io.stream.open_stream` plans an input as parts of whole episodes; here each part is a shard
of the sharded audit (`driver`), whose passes are sums over shards (`core.stats`). The
engine holds no rows. The first pass decodes each part (LeRobot row groups, HDF5 demos) and
spills its values to a temporary directory; the passes that need the part's design (the
rows every shift is scored on) build it once, keep it there too (without the states unless
a fit reads them, the actions linked to the spilled ones) and memory-map it afterwards; the
motion values of each part are kept there too (one number per step) for the motion
percentile's rounds, which then read nothing else. So peak memory is one part's working set
per process, whatever the corpus's size. ``workers`` > 1 runs the passes in that many
worker processes, part i always in worker i mod ``workers`` (which keeps what it learnt of
the part). The report is the in-memory audit's (the same episodes in the same order, so the
same demo-level split), with one segment (docs/scale.md).
"""
from __future__ import annotations

import dataclasses
import multiprocessing
import os
import shutil
import sys
import tempfile
from collections.abc import Callable, Sequence
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core import stats
from ..core.config import AuditConfig
from ..core.corpus import Corpus
from ..core.design import ShiftDesign, build_design
from ..core.report import AuditReport
from ..core.stats import FitSpec
from ..io.errors import ReaderError
from ..io.stream import EpisodeStream, StreamedPart, save_array, spilled_actions
from .shards import LoadJob, ShardInfo, call

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

__all__ = ["StreamEngine", "audit_stream", "stream_infos"]


class _PartCache:
    """What the process running a part's passes keeps of it between passes: its design
    under the corpus's unit taming (`core.design.build_design`, built once) and its motion
    values under each motion scale asked (one number per step), both beside the spilled
    values on disk and memory-mapped by each later pass (in memory only where the part does
    not spill), so what a process keeps does not grow with its number of parts. A pass over
    a `FitSpec` gets the design (the form `core.stats` takes for a shard already built; the
    Gram pass as `core.stats.gram_rows`, the same sums in the memory of a few copies of the
    training rows); the motion passes of the percentile's rounds read the kept values; any
    other pass reads the part."""

    def __init__(self, part: StreamedPart) -> None:
        self.part = part
        self._designs: dict[bytes, Path] = {}
        self._motion: dict[tuple[bytes, bytes], tuple[FloatArray, FloatArray] | Path] = {}

    def design(self, exps: tuple[IntArray, IntArray], states: bool = False) -> ShiftDesign:
        """The part's design (motion left unscaled, as `core.stats.delta_moments` builds it).
        Kept without its states (a fit with the state covariate alone reads them, and keeps
        them the first time) and with the spilled actions where taming leaves them as read."""
        key = exps[0].tobytes() + b"|" + exps[1].tobytes()
        where = self._designs.get(key)
        if where is not None and (not states or (where / "states.npy").is_file()):
            return _load_design(where)
        d = build_design(self.part.read(), exponents=exps, motion_sd=np.ones(1),
                         require_delta=False)
        spill = self.part.stream.spill_dir
        if spill is not None:
            if where is None:
                where = Path(spill) / (f"design-{self.part.index}-{os.getpid()}-"
                                       f"{len(self._designs)}")
                same = None if exps[0].any() else spilled_actions(Path(spill), self.part.index)
                _save_design(where, d, same)
                self._designs[key] = where
            if states:
                save_array(where / "states.npy", d.states)
        return d

    def motion(self, exps: tuple[IntArray, IntArray], sd: FloatArray
               ) -> tuple[FloatArray, FloatArray]:
        """The part's motion value of every step (zero where no state change is observed)
        under the motion scale ``sd``, as `build_design` computes it, and of the steps with
        an observed change alone (`core.stats.motion_values`); kept beside the design where
        the part spills (memory-mapped after), else in memory."""
        key = (exps[0].tobytes() + b"|" + exps[1].tobytes(), np.asarray(sd).tobytes())
        got = self._motion.get(key)
        if isinstance(got, Path):
            return (np.load(got / "every.npy", mmap_mode="r"),
                    np.load(got / "observed.npy", mmap_mode="r"))
        if got is None:
            d = self.design(exps)
            every = _motion_of(d, sd)
            got = (every, np.ascontiguousarray(every[np.asarray(d.has_delta)]))
            spill = self.part.stream.spill_dir
            if spill is None:
                self._motion[key] = got
            else:
                where = Path(spill) / (f"motion-{self.part.index}-{os.getpid()}-"
                                       f"{len(self._motion)}")
                where.mkdir()
                save_array(where / "every.npy", got[0])
                save_array(where / "observed.npy", got[1])
                self._motion[key] = where
        return got

    def apply(self, view: tuple[int, ...] | None, fn: Callable[..., Any],
              args: tuple[Any, ...]) -> Any:
        if view is None and args and isinstance(args[0], FitSpec) \
                and args[0].exponents is not None:
            spec = args[0]
            d = self.design(spec.exponents, states=spec.state_covariate)
            if spec.motion_sd is not None:
                d = dataclasses.replace(d, motion=self.motion(spec.exponents, spec.motion_sd)[0])
            return _ON_PARTS.get(fn, fn)(d, *args)
        if view is None and fn is stats.delta_moments:
            d = self.design(args[0])
            return stats.Moments.of(d.deltas[d.has_delta])
        if view is None and fn in _MOTION_PASSES:
            return _MOTION_PASSES[fn](self.motion(args[0], args[1])[1], *args[2:])
        return call(self.part.read(), view, fn, args)


def _motion_of(d: ShiftDesign, sd: FloatArray) -> FloatArray:
    """`build_design`'s motion under the motion scale ``sd`` (zero where no change)."""
    motion: FloatArray = np.linalg.norm(d.deltas / sd, axis=1)
    motion[~d.has_delta] = 0.0
    return motion


def _summary(v: FloatArray) -> tuple[int, float, float]:
    return (0, np.inf, -np.inf) if v.size == 0 else (int(v.size), float(v.min()),
                                                      float(v.max()))


def _cells(v: FloatArray, lo: float, hi: float, edges: FloatArray) -> IntArray:
    v = v[(v >= lo) & (v <= hi)]
    out: IntArray = np.bincount(np.searchsorted(edges, v, side="right"),
                                minlength=len(edges) + 1).astype(np.int64)
    return out


def _between(v: FloatArray, lo: float, hi: float) -> FloatArray:
    out: FloatArray = v[(v >= lo) & (v <= hi)]
    return out


#: `core.stats`' motion passes, on the motion values a part keeps
_MOTION_PASSES: dict[Callable[..., Any], Callable[..., Any]] = {
    stats.motion_values: lambda v: v, stats.motion_summary: _summary,
    stats.motion_cells: _cells, stats.motion_between: _between}

#: passes with a form for parts read from disk (the same sums in less memory)
_ON_PARTS: dict[Callable[..., Any], Callable[..., Any]] = {stats.gram: stats.gram_rows}

_DESIGN_FIELDS = ("deltas", "has_delta", "local_t", "ep_len", "episode")


def _save_design(where: Path, d: ShiftDesign, actions: Path | None) -> None:
    """A design's arrays as .npy files in ``where``, but for its states and, where
    ``actions`` names a file holding them already, its actions (linked)."""
    where.mkdir()
    for name in _DESIGN_FIELDS:
        save_array(where / f"{name}.npy", getattr(d, name))
    if actions is not None:
        (where / "actions.npy").symlink_to(actions)
    else:
        save_array(where / "actions.npy", d.actions)
    save_array(where / "shape.npy", np.array([d.n_episodes, d.states.shape[1]], dtype=np.int64))


def _load_design(where: Path) -> ShiftDesign:
    """The design `_save_design` kept, memory-mapped; zeros as its states where they were
    not kept (no pass that reads them runs on it)."""
    arrays = {name: np.load(where / f"{name}.npy", mmap_mode="r")
              for name in (*_DESIGN_FIELDS, "actions")}
    n_episodes, width = (int(x) for x in np.load(where / "shape.npy"))
    n = len(arrays["actions"])
    states = (np.load(where / "states.npy", mmap_mode="r") if (where / "states.npy").is_file()
              else np.broadcast_to(np.zeros(1), (n, width)))
    return ShiftDesign(**arrays, states=states, motion=np.zeros(n), n_episodes=n_episodes)


def _serve(stream: EpisodeStream, conn: Connection) -> None:
    """A worker process: runs the passes of the parts it is sent (each part always goes to
    the same worker, which keeps its `_PartCache`) until told to stop."""
    from threadpoolctl import threadpool_limits

    caches: dict[int, _PartCache] = {}
    with threadpool_limits(limits=1, user_api="blas"):  # tiny per-shift systems (as local)
        while True:
            try:
                batch = conn.recv()
            except (EOFError, OSError):
                return
            if batch is None:
                return
            try:
                out = [caches.setdefault(i, _PartCache(stream.shard(i))).apply(v, fn, a)
                       for i, v, fn, a in batch]
            except Exception as err:  # the pass's refusal travels back to the driver
                try:
                    conn.send(("error", err))
                except Exception:  # an error that does not pickle: its text
                    conn.send(("error", RuntimeError(f"{type(err).__name__}: {err}")))
                continue
            conn.send(("ok", out))


class StreamEngine:
    """The local engine over parts read on demand: ``run`` applies a pass to each part it is
    given and keeps only the result; ``fetch`` (a corpus the passes do not cover, which the
    driver audits whole) reads them all. With ``workers`` > 1, part i always runs in worker
    process i mod ``workers``, which keeps what it learnt of the part (`_PartCache`)."""

    name = "local"

    def __init__(self, workers: int = 1) -> None:
        self.workers = max(1, int(workers))
        self._caches: dict[int, _PartCache] = {}
        self._procs: list[tuple[BaseProcess, Connection]] = []

    def _start(self, stream: EpisodeStream) -> None:
        ctx = multiprocessing.get_context("forkserver" if "ray" in sys.modules else "fork")
        for _ in range(self.workers):
            here, there = ctx.Pipe()
            proc = ctx.Process(target=_serve, args=(stream, there), daemon=True)
            proc.start()
            there.close()
            self._procs.append((proc, here))

    def run(self, handles: Sequence[StreamedPart], views: Sequence[tuple[int, ...] | None],
            fn: Callable[..., Any], args: Sequence[tuple[Any, ...]]) -> list[Any]:
        if self.workers == 1 or len(handles) < 2:
            return [self._local(h, v, fn, a) for h, v, a in zip(handles, views, args)]
        if not self._procs:
            self._start(handles[0].stream)
        batches: list[list[tuple[int, Any, Any, Any]]] = [[] for _ in self._procs]
        slots: list[list[int]] = [[] for _ in self._procs]
        for k, (h, v, a) in enumerate(zip(handles, views, args)):
            w = h.index % len(self._procs)
            batches[w].append((h.index, v, fn, a))
            slots[w].append(k)
        out: list[Any] = [None] * len(handles)
        error: BaseException | None = None
        try:
            busy = [w for w, b in enumerate(batches) if b]
            for w in busy:
                self._procs[w][1].send(batches[w])
            for w in busy:
                status, got = self._procs[w][1].recv()
                if status == "error":
                    error = error or got
                    continue
                for k, r in zip(slots[w], got):
                    out[k] = r
        except (EOFError, OSError) as err:
            self.close()
            raise ReaderError(f"{handles[0].stream.input}: a worker reading its parts died (out "
                              f"of memory?); rerun with a smaller --part-frames or --workers 1"
                              ) from err
        if error is not None:
            raise error
        return out

    def _local(self, part: StreamedPart, view: tuple[int, ...] | None, fn: Callable[..., Any],
               args: tuple[Any, ...]) -> Any:
        from threadpoolctl import threadpool_limits

        cache = self._caches.setdefault(part.index, _PartCache(part))
        with threadpool_limits(limits=1, user_api="blas"):  # tiny per-shift systems
            return cache.apply(view, fn, args)

    def fetch(self, handles: Sequence[StreamedPart]) -> list[Corpus]:
        return [h.read() for h in handles]

    def close(self) -> None:
        procs, self._procs = self._procs, []
        for _, conn in procs:
            try:
                conn.send(None)
            except OSError:
                pass
        for proc, conn in procs:
            proc.join(timeout=10)
            if proc.is_alive():
                proc.terminate()
                proc.join()
            conn.close()
        self._caches.clear()


def stream_infos(stream: EpisodeStream) -> list[ShardInfo]:
    """What the driver knows of each part before reading it (the metadata on the first)."""
    widths, action_width = stream.widths
    out = []
    for i, p in enumerate(stream.parts):
        pos = p.episodes
        out.append(ShardInfo(
            input=stream.input, n_episodes=len(pos),
            n_steps=tuple(stream.n_steps[j] for j in pos),
            episode_ids=tuple(stream.episode_ids[j] for j in pos),
            sessions=tuple(stream.sessions[j] for j in pos), state_keys=stream.state_keys,
            period_s=stream.period_s, meta=dict(stream.meta) if i == 0 else {},
            action_width=action_width, state_widths=widths))
    return out


def _spill_dir(stream: EpisodeStream, spill: bool) -> str | None:
    """A temporary directory for the parts' decoded values, where the disk holds them twice
    over (None: every pass decodes the parts again)."""
    if not spill:
        return None
    width = stream.source.value_width()
    need = 2 * 8 * width * sum(stream.n_steps)
    tmp = tempfile.gettempdir()
    try:
        if shutil.disk_usage(tmp).free < need:
            return None
        return tempfile.mkdtemp(prefix="actsync-stream-", dir=tmp)
    except OSError:
        return None


def audit_stream(stream: EpisodeStream, config: AuditConfig, workers: int = 1,
                 per_episode: bool = False, spill: bool = True,
                 inputs: Sequence[str] | None = None
                 ) -> tuple[AuditReport, dict[str, Any], list[dict[str, Any]] | None]:
    """Audit a planned stream part by part: the report, the engine's summary (``engine`` of
    the report, with ``stream``: parts, row groups and files of the input) and, with
    ``per_episode``, one row per episode. ``spill``: the first pass keeps each part's decoded
    values in a temporary directory (memory-mapped by the later passes, removed at the
    end), where the disk has room; the values are the same either way. ``inputs``: the
    input as the user named it (an ``hf://`` name; default the stream's path), for the
    report."""
    from .driver import _audit_shards, _Shard

    engine = StreamEngine(workers)
    job = LoadJob(stream.input, {}, None, None)
    where = _spill_dir(stream, spill)
    if where is not None:
        stream = dataclasses.replace(stream, spill_dir=where)
    try:
        shards = [_Shard(info, stream.shard(i), job)
                  for i, info in enumerate(stream_infos(stream))]
        report = _audit_shards(engine, shards, config, [], False, 1, False)
    finally:
        engine.close()
        if where is not None:
            shutil.rmtree(where, ignore_errors=True)
    report = dataclasses.replace(report, inputs=tuple(inputs or (stream.input,)))
    summary = {"name": engine.name, "workers": engine.workers, "cache_hits": 0,
               "cache_misses": 0,
               "stream": {"parts": len(stream.parts), "row_groups": stream.n_row_groups,
                          "files": len(stream.files), "episodes": stream.n_episodes,
                          "spilled": where is not None}}
    rows = None
    if per_episode:
        rows = [{"id": i, "session": s, "n_steps": n}
                for i, s, n in zip(stream.episode_ids, stream.sessions, stream.n_steps)]
    return report, summary, rows
