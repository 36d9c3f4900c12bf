"""The streamed audit: one input larger than memory, audited part by part.

`io.stream.open_stream` plans an input as parts of whole episodes; here each part is a shard
of the sharded audit (`driver`), whose passes are sums over shards (`core.stats`). The
engine holds no rows: every pass reads each part again (LeRobot row groups, HDF5 demos),
reduces it to the pass's small arrays and drops it, so peak memory is one part's, whatever
the corpus's size. ``workers`` > 1 reads and reduces parts in a process pool (each worker
holds one part at a time). The report is the in-memory audit's (the same episodes in the
same order, so the same demo-level split), with one segment (docs/scale.md).
"""
from __future__ import annotations

import dataclasses
import multiprocessing
import shutil
import sys
import tempfile
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from ..core.config import AuditConfig
from ..core.corpus import Corpus
from ..core.report import AuditReport
from ..io.errors import ReaderError
from ..io.stream import EpisodeStream, StreamedPart
from .shards import LoadJob, ShardInfo, call

__all__ = ["StreamEngine", "audit_stream", "stream_infos"]


def _apply(part: StreamedPart, view: tuple[int, ...] | None, fn: Callable[..., Any],
           args: tuple[Any, ...]) -> Any:
    """``fn`` on one part, read here (in a worker process, or in this one)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):  # tiny per-shift systems (as local)
        return call(part.read(), view, fn, args)


class StreamEngine:
    """The local engine over parts read on demand: ``run`` reads each part it is given,
    applies the pass and keeps only the result; ``fetch`` (a corpus the passes do not
    cover, which the driver audits whole) reads them all."""

    name = "local"

    def __init__(self, workers: int = 1) -> None:
        self.workers = max(1, int(workers))
        self._pool: Executor | None = None

    def _executor(self) -> Executor | None:
        if self.workers == 1:
            return None
        if self._pool is None:
            ctx = multiprocessing.get_context("forkserver" if "ray" in sys.modules else "fork")
            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx)
        return self._pool

    def run(self, handles: Sequence[StreamedPart], views: Sequence[tuple[int, ...] | None],
            fn: Callable[..., Any], args: Sequence[tuple[Any, ...]]) -> list[Any]:
        pool = self._executor() if len(handles) > 1 else None
        if pool is None:
            return [_apply(h, v, fn, a) for h, v, a in zip(handles, views, args)]
        futures = [pool.submit(_apply, h, v, fn, a) for h, v, a in zip(handles, views, args)]
        try:
            return [f.result() for f in futures]
        except BrokenProcessPool as err:
            raise ReaderError(f"{handles[0].stream.input}: a worker reading its parts died (out "
                              f"of memory?); rerun with a smaller --part-frames or --workers 1"
                              ) from err

    def fetch(self, handles: Sequence[StreamedPart]) -> list[Corpus]:
        return [h.read() for h in handles]

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None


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
