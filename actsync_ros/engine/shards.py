"""What runs where the files are: read one input (or take it from the cache) into a shard,
and apply a statistics pass to a shard. Plain functions, so any engine can ship them."""
from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..core.corpus import Corpus
from ..core.errors import CorpusError

__all__ = ["LoadJob", "ShardInfo", "load_shard", "call", "validate_shard", "session_estimate",
           "ShardLost"]


class ShardLost(Exception):
    """A statistics pass lost its shard: the worker holding it died, also on the retry."""

    def __init__(self, index: int) -> None:
        super().__init__(index)
        self.index = index


@dataclass(frozen=True)
class LoadJob:
    input: str
    reader: Mapping[str, Any]              # keyword arguments of the format's reader
    prefix: str | None                     # episode id prefix (several inputs)
    session_map: Mapping[str, str] | None
    cache_dir: str | None = None
    cache_max_bytes: int = 0
    #: format -> reader, carried to the worker (None: ``io``'s own, ``io.load.FORMATS``);
    #: the driver's caller passes the full table (``actsync_ros.api.readers()``), so a worker
    #: reads raw robosuite demos whatever it imported before
    readers: Mapping[str, Callable[..., Corpus]] | None = None


@dataclass(frozen=True)
class ShardInfo:
    """The small part of a shard that travels back to the driver."""

    input: str
    error: str | None = None               # one line; the input is unusable
    error_kind: str = ""                   # ReaderError | CorpusError | WorkerDied
    n_episodes: int = 0
    n_steps: tuple[int, ...] = ()
    episode_ids: tuple[str, ...] = ()
    sessions: tuple[str, ...] = ()
    state_keys: tuple[str, ...] = ()
    period_s: float | None = None
    meta: Mapping[str, Any] = field(default_factory=dict)
    action_width: int = 0
    state_widths: tuple[int, ...] = ()
    cache: str = ""                        # hit | miss | "" (no cache)


def _read(job: LoadJob) -> tuple[Corpus, str]:
    from ..io.load import FORMATS, detect_format

    path = Path(job.input)
    fmt = detect_format(path)
    read = (FORMATS if job.readers is None else job.readers)[fmt]
    if not job.cache_dir:
        return read(path, **job.reader), ""
    from .cache import content_hash, entry_key, evict, read_entry, write_entry

    try:
        digest = content_hash(path)
    except OSError as err:
        from ..io.errors import ReaderError

        raise ReaderError(f"{path}: cannot read input ({err.strerror or err})") from err
    key = entry_key(digest, {"format": fmt, **{k: v for k, v in job.reader.items()}})
    hit = read_entry(Path(job.cache_dir), key)
    if hit is not None:
        return hit, "hit"
    corpus = read(path, **job.reader)
    if write_entry(Path(job.cache_dir), key, corpus) and job.cache_max_bytes > 0:
        evict(Path(job.cache_dir), job.cache_max_bytes)
    return corpus, "miss"


def load_shard(job: LoadJob) -> tuple[ShardInfo, Corpus | None]:
    """Read one input; a reader's refusal comes back as a one-line error, not an exception,
    so that the driver decides whether it stops the audit (default) or is skipped."""
    from ..io.errors import ReaderError

    try:
        corpus, cache = _read(job)
    except (ReaderError, CorpusError) as err:
        return ShardInfo(input=job.input, error=str(err), error_kind=type(err).__name__), None
    if job.prefix is not None:
        corpus = corpus.with_episodes([replace(e, episode_id=f"{job.prefix}:{e.episode_id}")
                                       for e in corpus.episodes])
    if job.session_map is not None:
        from ..io.load import apply_session_map

        corpus = apply_session_map(corpus, job.session_map)
    e0 = corpus.episodes[0] if corpus.episodes else None
    widths: tuple[int, ...] = ()
    if e0 is not None:
        widths = tuple(int(np.asarray(e0.states[k]).reshape(len(e0.states[k]), -1).shape[1])
                       if k in e0.states and np.asarray(e0.states[k]).ndim else -1
                       for k in corpus.state_keys)
    info = ShardInfo(
        input=job.input, n_episodes=corpus.n_episodes,
        n_steps=tuple(e.n_steps for e in corpus.episodes),
        episode_ids=tuple(e.episode_id for e in corpus.episodes),
        sessions=tuple(e.session for e in corpus.episodes), state_keys=corpus.state_keys,
        period_s=corpus.period_s, meta=dict(corpus.meta),
        action_width=int(e0.actions.shape[1]) if e0 is not None and e0.actions.ndim == 2
        else -1,
        state_widths=widths, cache=cache)
    return info, corpus


def call(corpus: Corpus, episodes: tuple[int, ...] | None, fn: Callable[..., Any],
         args: tuple[Any, ...]) -> Any:
    """``fn`` on the shard, or on the given episodes of it (a session of several shards)."""
    if episodes is not None:
        corpus = corpus.subset([corpus.episodes[i] for i in episodes])
    return fn(corpus, *args)


def at_fine_column(corpus: Corpus, j: int, fn: Callable[..., Any], *args: Any) -> Any:
    """``fn`` on the shard's states re-gridded ``j / n_sub`` of a period after each command
    (``core.finegrid.fine_column``)."""
    from ..core.finegrid import fine_column

    return fn(fine_column(corpus, j), *args)


def validate_shard(corpus: Corpus, max_shift: int) -> str | None:
    """`Corpus.validate` on the shard: its one-line refusal, or None."""
    try:
        corpus.validate(max_shift)
    except CorpusError as err:
        return str(err)
    return None


def session_estimate(corpus: Corpus, config: Any) -> Any:
    """A session held by one shard is estimated there, by the local audit's own code (its
    estimate travels back without the per-episode evidence)."""
    from ..core.audit import estimate

    try:
        est = estimate(corpus, config)
    except CorpusError:  # as the local audit does for a session
        return None
    # the driver reads the session's shift and confidence: its per-episode evidence stays
    return None if est is None else est._replace(evidence=None)
