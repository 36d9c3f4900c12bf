"""The driver: read every input where an engine runs, reduce the statistics, decide.

It follows `core.audit.audit` step by step (validation, the action model, the sessions, the
decision ladder) with the per-shift fit computed by `core.stats.fit_sharded`. Corpora the
map-reduce does not cover (baseline estimators, named dimension groups, too few episodes
to split, nothing usable, a state dimension that echoes a command) are gathered and audited
by `core.audit.audit` itself; the shards are still read in parallel and cached.
"""
from __future__ import annotations

import dataclasses
import pickle
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from ..core.action_models import action_groups, resolve_max_shift
from ..core.audit import (Estimate, _may_group_by_lag, audit, choose_model, estimate_of,
                          report_of, search)
from ..core.evidence import EpisodeLosses, subframe
from ..core.finegrid import fine_fits, fine_width
from ..core.config import AuditConfig
from ..core.corpus import Corpus, Episode
from ..core.design import shift_grid
from ..core.echo import Echo, find_echoes
from ..core.errors import CorpusError
from ..core.report import AuditReport, SessionEstimate
from ..core.stats import RidgeParams, fit_sharded
from ..io.errors import ReaderError
from .shards import (LoadJob, ShardInfo, ShardLost, at_fine_column, session_estimate,
                     validate_shard)

__all__ = ["EngineOptions", "Shard", "audit_inputs", "audit_shards", "engine_summary"]


@dataclass(frozen=True)
class EngineOptions:
    engine: str = "local"
    workers: int = 1
    ray_address: str | None = None
    cache_dir: str | None = None
    cache_max_gb: float = 20.0
    skip_bad: bool = False


@dataclass
class Shard:
    """One input read where an engine runs: what travelled back (``info``), the engine's
    handle on its rows, and the job that read it."""

    info: ShardInfo
    handle: Any
    job: LoadJob



class _Metered:
    """The engine with what each shard sends back weighed: the pickled bytes of every
    statistics pass's result (what Ray moves from a worker to the driver), and of the rows
    of a shard the audit has to gather whole."""

    def __init__(self, engine: Any, shards: Sequence[Shard]) -> None:
        self.engine = engine
        self.name, self.workers = engine.name, engine.workers
        self._index = {id(s.handle): k for k, s in enumerate(shards)}
        self.sent = [0] * len(shards)
        self.gathered = False

    def _add(self, handles: Sequence[Any], results: Sequence[Any]) -> None:
        for h, out in zip(handles, results):
            k = self._index.get(id(h))
            if k is not None:
                self.sent[k] += len(pickle.dumps(out, protocol=pickle.HIGHEST_PROTOCOL))

    def run(self, handles: Sequence[Any], views: Sequence[tuple[int, ...] | None],
            fn: Callable[..., Any], args: Sequence[tuple[Any, ...]]) -> list[Any]:
        out = list(self.engine.run(handles, views, fn, args))
        self._add(handles, out)
        return out

    def fetch(self, handles: Sequence[Any]) -> list[Corpus]:
        out = list(self.engine.fetch(handles))
        self.gathered = True
        self._add(handles, out)
        return out

    def summary(self) -> dict[str, Any]:
        """The report's ``engine`` entries on transfers: what travelled (``statistics``, or
        ``rows`` for a corpus audited in memory after gathering) and how many bytes per shard."""
        return {"transfer": "rows" if self.gathered else "statistics",
                "transfer_bytes": [int(b) for b in self.sent],
                "transfer_bytes_max": int(max(self.sent, default=0))}


class _Summary:
    """What the audit's rules read off a corpus, without its rows: the metadata, the episode
    count and one episode's widths."""

    def __init__(self, shards: Sequence[Shard], keys: tuple[str, ...], period: float | None,
                 inputs: tuple[str, ...], meta: Mapping[str, Any]) -> None:
        first = next(s.info for s in shards if s.info.n_episodes)
        self.meta = meta
        self.state_keys = keys
        self.period_s = period
        self.inputs = inputs
        self.n_episodes = sum(s.info.n_episodes for s in shards)
        self.episodes = (Episode(states={k: np.zeros((2, max(w, 1)))
                                         for k, w in zip(keys, first.state_widths)},
                                 actions=np.zeros((1, max(first.action_width, 1)))),)


def make_engine(opts: EngineOptions) -> Any:
    if opts.engine == "ray":
        from .ray_engine import RayEngine

        return RayEngine(opts.workers, opts.ray_address)
    from .local import LocalEngine

    return LocalEngine(opts.workers)


def audit_inputs(inputs: Sequence[str], config: AuditConfig, opts: EngineOptions,
                 reader: Mapping[str, Any], session_map: Mapping[str, str] | None = None,
                 per_episode: bool = False,
                 readers: Mapping[str, Callable[..., Corpus]] | None = None
                 ) -> tuple[AuditReport, dict[str, Any], list[dict[str, Any]] | None]:
    """Audit ``inputs`` as one corpus with the chosen engine: the report, the engine's
    summary (``engine`` of the report) and, with ``per_episode``, one row per episode.
    ``reader`` holds the readers' settings, ``readers`` the reader of each format (None:
    ``io``'s own; the command line passes ``actsync_ros.api.readers()``)."""
    from ..io.load import _input_path, session_names

    if not inputs:
        raise ReaderError("no input given")
    paths = [_input_path(raw) for raw in inputs]
    names, renamed = session_names(paths)
    several = len(paths) > 1
    max_bytes = int(opts.cache_max_gb * (1 << 30))
    jobs = [LoadJob(str(raw), {**reader, "session": name if moved else None},
                    (name if moved else p.name) if several else None, session_map,
                    opts.cache_dir, max_bytes, None if readers is None else dict(readers))
            for raw, p, name, moved in zip(inputs, paths, names, renamed)]
    engine = make_engine(opts)
    try:
        loaded = engine.load(jobs)
        if opts.cache_dir and Path(opts.cache_dir).is_dir():
            from .cache import evict

            evict(Path(opts.cache_dir), max_bytes)  # the bound holds after every run
        shards: list[Shard] = []
        skipped: list[dict[str, str]] = []
        for job, (info, handle) in zip(jobs, loaded):
            if info.error is None:
                shards.append(Shard(info, handle, job))
            elif not opts.skip_bad:
                _raise(info, several)
            else:
                skipped.append({"input": info.input, "reason": info.error})
        hits = sum(s.info.cache == "hit" for s in shards)
        misses = sum(s.info.cache == "miss" for s in shards)
        while True:
            metered = _Metered(engine, shards)
            try:
                report = audit_shards(metered, shards, config, skipped, opts.skip_bad,
                                      len(jobs), several)
                break
            except ShardLost as lost:
                bad = shards[lost.index]
                reason = (f"{bad.info.input}: the worker computing its statistics died "
                          f"twice (out of memory, or the node was lost)")
                if not opts.skip_bad:
                    raise ReaderError(reason + "; rerun, or pass --skip-bad") from lost
                skipped.append({"input": bad.info.input, "reason": reason})
                shards = [s for s in shards if s is not bad]
        summary = {"name": engine.name, "workers": int(engine.workers),
                   "cache_hits": int(hits), "cache_misses": int(misses), **metered.summary()}
        rows = None
        if per_episode:
            rows = [{"id": i, "session": sid, "n_steps": n}
                    for s in shards for i, sid, n in zip(s.info.episode_ids, s.info.sessions,
                                                         s.info.n_steps)]
        return report, summary, rows
    finally:
        engine.close()


def engine_summary(name: str = "local", workers: int = 1) -> dict[str, Any]:
    return {"name": name, "workers": workers, "cache_hits": 0, "cache_misses": 0}


def _raise(info: ShardInfo, several: bool) -> None:
    hint = "; pass --skip-bad to audit the other inputs" if several else ""
    if info.error_kind == "CorpusError":
        raise CorpusError(f"{info.error}{hint}")
    raise ReaderError(f"{info.error}{hint}")


def audit_shards(engine: Any, shards: list[Shard], config: AuditConfig,
                 skipped: list[dict[str, str]], skip_bad: bool, n_given: int,
                 several: bool) -> AuditReport:
    """The audit of shards already read by ``engine`` (``load``): reduced from per-shift
    statistics where the map-reduce covers the corpus, else gathered and audited in memory.
    ``skipped``: the inputs left out as unreadable (noted in the report with ``skip_bad``);
    ``n_given``: how many inputs were given; ``several``: more than one (sessions by input)."""
    from ..io.load import _merge_meta

    if not shards:
        raise ReaderError(f"no input could be read: {skipped[0]['reason']}" if skipped
                          else "no input given")
    keys = shards[0].info.state_keys
    for s in shards[1:]:
        if s.info.state_keys != keys:
            raise ReaderError(f"inputs disagree on state features: {keys} vs "
                              f"{s.info.state_keys}; pass --state-keys")
    periods = {s.info.period_s for s in shards if s.info.period_s is not None}
    period = periods.pop() if len(periods) == 1 else None
    meta = _merge_meta([s.info.meta for s in shards])
    if several:
        meta["session_names"] = [
            {"input": s.info.input, "session": s.job.reader.get("session") or Path(
                s.info.input).stem,
             "named_by": "path (stems collide)" if s.job.reader.get("session")
             else "file stem"} for s in shards]
    if skip_bad:
        meta["skipped"] = list(skipped)
    inputs = tuple(s.info.input for s in shards)
    used = [s for s in shards if s.info.n_episodes]
    widths = sorted({s.info.action_width for s in used})
    if len(widths) > 1:
        raise CorpusError(f"episodes disagree on the action dimension: {widths}")
    cfg = config
    k = resolve_max_shift(cfg, period)
    if k != cfg.max_shift:
        cfg = dataclasses.replace(cfg, max_shift=k)
    summary = _Summary(used, keys, period, inputs, meta) if used else None
    n_total = sum(s.info.n_episodes for s in used)
    gather = (summary is None or cfg.estimator != "ridge" or n_total < max(cfg.min_episodes, 2)
              or bool(action_groups(cast(Corpus, summary), cfg.channels))
              or _may_group_by_lag(cast(Corpus, summary), cfg)
              or _echoed(engine, used, cfg))
    if gather:
        report = _gathered(engine, shards, keys, period, inputs, meta, config)
    else:
        assert summary is not None
        report = _reduced(engine, used, cfg, summary, meta)
    if skipped:
        note = (f"{len(skipped)} of {n_given} inputs skipped as unreadable (see "
                f"input_meta.skipped); the decision covers the other {len(shards)}")
        report = dataclasses.replace(report, reasons=(*report.reasons, note))
    return report



def shard_echoes(corpus: Corpus, max_shift: int) -> tuple[Echo, ...]:
    """`core.echo.find_echoes` on one shard (none for a shard the search refuses: its
    refusal comes from `validate_shard`)."""
    try:
        return find_echoes(corpus, max_shift)
    except CorpusError:
        return ()


def _echoed(engine: Any, shards: list[Shard], cfg: AuditConfig) -> bool:
    """Whether any shard holds a state dimension that copies a command: such a corpus is
    gathered, so that the in-memory audit leaves the echo out of the fit and names it."""
    run = _Runner(engine, shards, [(i, None) for i in range(len(shards))])
    return any(run(shard_echoes, [(cfg.max_shift,)] * len(shards)))


def _gathered(engine: Any, shards: list[Shard], keys: tuple[str, ...], period: float | None,
              inputs: tuple[str, ...], meta: dict[str, Any], config: AuditConfig
              ) -> AuditReport:
    corpora = engine.fetch([s.handle for s in shards])
    eps = [e for c in corpora for e in c.episodes]
    return audit(Corpus(tuple(eps), keys, period, inputs, meta), config=config)


class _Runner:
    """``run(fn, args)`` over a view: each shard (or part of one) of it in order."""

    def __init__(self, engine: Any, shards: list[Shard],
                 parts: Sequence[tuple[int, tuple[int, ...] | None]]) -> None:
        self.engine, self.shards, self.parts = engine, shards, parts
        self.n_eps = [len(v) if v is not None else shards[i].info.n_episodes
                      for i, v in parts]

    def __call__(self, fn: Any, args: Sequence[tuple[Any, ...]]) -> list[Any]:
        handles = [self.shards[i].handle for i, _ in self.parts]
        try:
            return list(self.engine.run(handles, [v for _, v in self.parts], fn, args))
        except ShardLost as lost:
            raise ShardLost(self.parts[lost.index][0]) from lost


def _reduced(engine: Any, shards: list[Shard], cfg: AuditConfig, summary: _Summary,
             meta: dict[str, Any]) -> AuditReport:
    whole = _Runner(engine, shards, [(i, None) for i in range(len(shards))])
    problems = whole(validate_shard, [(cfg.max_shift,)] * len(shards))
    for p in problems:
        if p is not None:
            raise CorpusError(p)
    corpus = cast(Corpus, summary)
    shortest = min((n - 1 for s in shards for n in s.info.n_steps), default=0)
    k0 = cfg.max_shift

    def estimate_at(c: AuditConfig) -> Estimate | None:
        if c.max_shift != k0:
            for p in whole(validate_shard, [(c.max_shift,)] * len(shards)):
                if p is not None:
                    raise CorpusError(p)
        return _estimate(whole, corpus, c)

    est, cfg, searched = search(cfg, summary.period_s, shortest, estimate_at)
    if est is not None:
        cfg = dataclasses.replace(cfg, action_model=est.action_model)
    order: dict[str, list[tuple[int, int]]] = {}
    for i, s in enumerate(shards):
        for j, sid in enumerate(s.info.sessions):
            order.setdefault(sid, []).append((i, j))
    sessions: list[SessionEstimate] = []
    if len(order) == 1:
        sid = next(iter(order))
        sessions.append(SessionEstimate(sid, summary.n_episodes,
                                        None if est is None else est.shift,
                                        None if est is None else est.confidence))
    else:
        views: dict[str, list[tuple[int, tuple[int, ...] | None]]] = {}
        for sid, members in order.items():
            by: dict[int, list[int]] = {}
            for i, j in members:
                by.setdefault(i, []).append(j)
            views[sid] = [(i, None if len(js) == shards[i].info.n_episodes else tuple(js))
                          for i, js in by.items()]
        alone = [sid for sid, v in views.items() if len(v) == 1]
        local = _Runner(engine, shards, [views[sid][0] for sid in alone])
        found: dict[str, Estimate | None] = dict(
            zip(alone, local(session_estimate, [(cfg,)] * len(alone))))
        for sid, v in views.items():
            if sid not in found:
                try:
                    found[sid] = _estimate(_Runner(engine, shards, v), corpus, cfg)
                except CorpusError:
                    found[sid] = None
        for sid, members in order.items():
            e = found[sid]
            sessions.append(SessionEstimate(sid, len(members), None if e is None else e.shift,
                                            None if e is None else e.confidence))
    # The interval from the held-out episodes' losses (as the in-memory audit). The
    # change-point search needs every episode's evidence and refits of its parts, which
    # this engine does not compute: its report has one segment (docs/scale.md).
    sub = (None if est is None or est.evidence is None
           else subframe(est.shifts, est.shift, est.evidence, _fine(whole, cfg, est),
                         seed=cfg.seed))
    return report_of(est, sessions, corpus, cfg, inputs=summary.inputs,
                     n_episodes=summary.n_episodes,
                     n_samples=sum(sum(s.info.n_steps) for s in shards),
                     period_s=summary.period_s, meta=meta, subframe=sub, search=searched)


class _FineRunner:
    """A runner over the shards' states re-gridded ``j / n_sub`` of a period later."""

    def __init__(self, run: _Runner, j: int) -> None:
        self.run, self.j, self.n_eps = run, j, run.n_eps

    def __call__(self, fn: Any, args: Sequence[tuple[Any, ...]]) -> list[Any]:
        return self.run(at_fine_column, [(self.j, fn, *a) for a in args])


def _fine(run: _Runner, cfg: AuditConfig, est: Estimate
          ) -> list[tuple[float, EpisodeLosses]] | None:
    """`core.audit._fine_fits` shard by shard: the same fractions of a frame, where every
    shard has the same finer grid."""
    widths = set(run(fine_width, [()] * len(run.parts)))
    n_sub = widths.pop() if len(widths) == 1 else None
    if n_sub is None:
        return None
    return fine_fits(est, cfg, n_sub, lambda j, c: _fit(_FineRunner(run, j), c,
                                                        est.action_model))


def _estimate(run: _Runner, corpus: Corpus, config: AuditConfig) -> Estimate | None:
    """`core.audit.estimate` with the fit computed shard by shard."""
    n = sum(run.n_eps)
    if n < config.min_episodes:
        return None
    return choose_model(corpus, config, lambda m: _fit(run, config, m))


def _fit(run: _Runner, config: AuditConfig, model: str) -> Estimate:
    """`core.audit._fit` for the ridge estimator, shard by shard."""
    fit = fit_sharded(run, run.n_eps, shift_grid(config.max_shift),
                      RidgeParams.from_config(config, model))
    return estimate_of(fit, fit.n_pairs, config.seed)
