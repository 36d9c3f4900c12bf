"""Timestamped streams onto one control grid, cut into episodes: :func:`grid_episodes`, the
one path of the bag reader and the live monitor's window.

The command stream defines the grid: action a_j is the command stamped t_j (missing ticks
of a run filled by holding the last command), state s_j is each state stream interpolated at
t_j, and the step's next state s_{j+1} is taken at the next grid point (after the last
command of a run, one period later). A grid point is usable when every state stream covers
it without a silence; runs of usable points are cut into blocks, the pseudo-episodes of the
audit's held-out split.

State streams can be far longer than the grid (1 kHz against 20 Hz); ``sampler.Sampler``
takes them in blocks, so nothing here holds a whole high-rate stream.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..core.corpus import Episode
from .errors import ReaderError
from .sampler import Cleaner, Sampler, StreamCounts, median_period

__all__ = ["StreamCounts", "Cleaner", "Sampler", "Segment", "GridPlan", "GridPolicy",
           "EpisodeSpan", "plan_grid", "cut_blocks", "nearest", "hold_last", "split_by_gaps",
           "sample_all", "grid_rows", "SUBFRAME_N", "SUBFRAME_MAX_ROWS", "Subgrid",
           "subgrid_times", "sample_subgrid", "span_rows", "subgrid_rows", "fast_enough",
           "median_period", "GridStream", "SampledStream", "Subframe", "GridEpisodes",
           "grid_episodes", "subframe_skipped"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]


class Segment(NamedTuple):
    """One run of commands without a silence: its (filled) grid and actions; ``next_t`` the
    grid point after the last one."""

    grid: FloatArray
    actions: FloatArray
    next_t: float
    offset: int          # index of grid[0] in GridPlan.times


class GridPlan(NamedTuple):
    period: float
    segments: list[Segment]
    times: FloatArray    # every segment's grid and its next point, in order
    filled: int          # commands inserted for dropped ticks


class GridPolicy(NamedTuple):
    gap_s: float                  # a silence longer than this splits runs
    block_steps: int              # the length of a block
    min_steps: int                # shorter blocks are dropped (counted)
    fixed_blocks: bool = False    # False: runs over 3 blocks are cut, the rest stay whole;
    #                               True: every run cut in blocks, the remainder merged
    fill: bool = True             # fill dropped ticks by holding the last command


def hold_last(t_src: FloatArray, x_src: FloatArray, t: FloatArray) -> FloatArray:
    """The latest value at or before each ``t`` (the first value before the stream starts)."""
    i = np.searchsorted(t_src, t, side="right") - 1
    return x_src[np.clip(i, 0, len(t_src) - 1)]


def _fill_dropped(t: FloatArray, a: FloatArray, period: float, ends: IntArray
                  ) -> tuple[FloatArray, FloatArray, IntArray]:
    """Insert the missing ticks of every run (interval ~k periods: k-1 dropped), holding the
    last command, in one pass; ``ends`` are the runs' stop indices. Returns the new times,
    actions, and where each run starts in them (and the end, last)."""
    d = np.diff(t)
    k = np.maximum(np.rint(d / period).astype(np.int64), 1)
    k[ends[:-1] - 1] = 1          # nothing is filled across the silence between two runs
    reps = np.r_[k, 1]
    starts = np.r_[0, np.cumsum(reps)]
    if not np.any(k > 1):
        return t, a, starts
    idx = np.repeat(np.arange(len(t)), reps)
    within = np.arange(len(idx)) - np.repeat(starts[:-1], reps)
    step = np.r_[d / k, 0.0]
    return t[idx] + within * step[idx], a[idx], starts


def split_by_gaps(t: FloatArray, gap_s: float) -> list[tuple[int, int]]:
    """Index ranges [start, stop) of runs with no silence longer than ``gap_s``."""
    t = np.asarray(t, dtype=np.float64)
    if len(t) == 0:
        return []
    cuts = np.flatnonzero(np.diff(t) > gap_s) + 1
    return [(int(a), int(b)) for a, b in zip(np.r_[0, cuts], np.r_[cuts, len(t)])]


def plan_grid(t_cmd: FloatArray, actions: FloatArray, period: float, policy: GridPolicy,
              markers: FloatArray | None = None, max_fill_ratio: float = np.inf,
              what: str = "commands") -> GridPlan:
    """The grid of a cleaned command stream: runs split at silences (and at ``markers``),
    dropped ticks filled. ReaderError when filling would invent more than
    ``max_fill_ratio`` commands per command received (the stamps are no control rate)."""
    runs = split_by_gaps(t_cmd, policy.gap_s)
    if markers is not None and len(markers):
        cuts = np.unique(np.searchsorted(t_cmd, markers, side="left"))
        split: list[tuple[int, int]] = []
        for a, b in runs:
            cut = [a, *(int(c) for c in cuts if a < c < b), b]
            split.extend(zip(cut[:-1], cut[1:]))
        runs = split
    if policy.fill:
        d = np.diff(t_cmd)
        inside = d[d <= policy.gap_s]
        to_fill = int(np.maximum(np.rint(inside / period) - 1, 0).sum()) if len(inside) else 0
        if to_fill > max_fill_ratio * len(t_cmd):
            raise ReaderError(f"{what} leave {to_fill} ticks of the median period {period:g} s "
                              f"empty, more than {max_fill_ratio:g}x the {len(t_cmd)} "
                              f"received: the stamps are not a control rate (check them, or "
                              f"lower bags.gap_s)")
    if not runs:
        return GridPlan(period, [], np.empty(0), 0)
    bounds = np.array([a for a, _ in runs] + [runs[-1][1]], dtype=np.int64)
    if policy.fill:
        grid, acts, at = _fill_dropped(t_cmd, actions, period, bounds[1:])
        edges = at[bounds]
    else:
        grid, acts, edges = t_cmd, actions, bounds
    nxt = grid[edges[1:] - 1] + period
    segments = [Segment(grid[s:e], acts[s:e], float(n), int(s) + i) for i, (s, e, n)
                in enumerate(zip(edges[:-1].tolist(), edges[1:].tolist(), nxt))]
    filled = int(edges[-1] - edges[0]) - (int(bounds[-1]) - int(bounds[0]))
    times = np.insert(grid[edges[0]:edges[-1]], edges[1:] - edges[0], nxt)
    return GridPlan(period, segments, times, filled)


class EpisodeSpan(NamedTuple):
    segment: int
    start: int           # grid index range [start, stop) within the segment
    stop: int


def _runs(mask: BoolArray) -> list[tuple[int, int]]:
    d = np.diff(np.r_[0, mask.astype(np.int8), 0])
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def _blocks(a: int, b: int, policy: GridPolicy) -> list[tuple[int, int]]:
    block = policy.block_steps
    if policy.fixed_blocks:
        n_full = max((b - a) // block, 1)
        edges = [a + i * block for i in range(n_full)] + [b]
        return list(zip(edges[:-1], edges[1:]))
    if b - a <= 3 * block:
        return [(a, b)]
    return [(s, min(s + block, b)) for s in range(a, b, block)]


def cut_blocks(plan: GridPlan, usable: BoolArray, policy: GridPolicy
               ) -> tuple[list[EpisodeSpan], int, int]:
    """Blocks of usable steps (a step needs its grid point and the next one usable); returns
    them with the steps not usable and the steps in blocks shorter than ``min_steps``."""
    spans: list[EpisodeSpan] = []
    short = 0
    if not plan.segments:
        return spans, 0, 0
    offsets = np.array([seg.offset for seg in plan.segments], dtype=np.int64)
    # a step from each grid point to the next point; none from a segment's next point
    step = np.ones(len(plan.times), dtype=bool)
    step[offsets[1:] - 1] = False
    step[-1] = False
    ok = np.zeros(len(plan.times), dtype=bool)
    ok[:-1] = usable[:-1] & usable[1:]
    ok &= step
    uncovered = int(step.sum() - ok.sum())
    runs = _runs(ok)
    seg_of = np.searchsorted(offsets, [a for a, _ in runs], side="right") - 1
    for (ra, rb), k in zip(runs, seg_of.tolist()):
        off = int(offsets[k])
        for ba, bb in _blocks(ra - off, rb - off, policy):
            if bb - ba < policy.min_steps:
                short += bb - ba
                continue
            spans.append(EpisodeSpan(k, ba, bb))
    return spans, uncovered, short


def nearest(ts: FloatArray, g: FloatArray) -> tuple[NDArray[np.int64], FloatArray]:
    """Index of the stamp nearest each ``g`` and its distance."""
    i = np.clip(np.searchsorted(ts, g), 1, max(len(ts) - 1, 1))
    lo = np.maximum(i - 1, 0)
    hi = np.minimum(i, len(ts) - 1)
    pick = np.where(np.abs(ts[hi] - g) < np.abs(ts[lo] - g), hi, lo)
    return pick.astype(np.int64), np.abs(ts[pick] - g)


def sample_all(times: FloatArray, blocks: Iterable[tuple[FloatArray, FloatArray]],
               gap_s: float, hold: bool = False) -> tuple[Sampler, Cleaner]:
    """Clean and sample one stream given as blocks of (stamps, rows) in arrival order (the
    sampler keeps nothing of a block: a clean one is fed as it is, not copied)."""
    clean, sampler = Cleaner(), Sampler(times, gap_s, hold)
    for t, x in blocks:
        sampler.feed(*clean(t, x, copy=False))
    sampler.finish()
    return sampler, clean


def grid_rows(sampler: Sampler, plan: GridPlan, span: EpisodeSpan) -> FloatArray:
    """A state stream at the grid points of one block and the point after it."""
    assert sampler.values is not None
    return sampler.values[span_rows(plan, span)]


# --- the finer grid where the state is sampled faster than the commands -----------------------

#: sub-steps per control period of the finer state grid (0.1 frame)
SUBFRAME_N = 10
#: the most rows of a finer grid (grid points x sub-steps x streams): bounded memory
SUBFRAME_MAX_ROWS = 400_000


class Subgrid(NamedTuple):
    """One stream at ``j / n_sub`` of a period after each grid point, j = 0..n_sub-1
    (column 0 is exactly what a :class:`Sampler` at the grid points gives)."""

    n_sub: int
    values: FloatArray   # (grid points, n_sub, d)
    covered: BoolArray   # (grid points, n_sub): inside the stream without a silence


def subgrid_times(times: FloatArray, period: float, n_sub: int) -> FloatArray:
    """Every grid point followed by its ``n_sub - 1`` fractional offsets, one flat array."""
    offsets = np.arange(n_sub) * (period / n_sub)
    return (np.asarray(times, dtype=np.float64)[:, None] + offsets[None, :]).ravel()


def sample_subgrid(times: FloatArray, period: float, n_sub: int,
                   blocks: Iterable[tuple[FloatArray, FloatArray]], gap_s: float
                   ) -> tuple[Sampler, Cleaner, Subgrid]:
    """Clean and sample one stream on the finer grid in one pass.

    Linear interpolation where the stream covers a time (the coverage rule of the grid
    points); elsewhere the last sample at or before it (``Sampler`` with ``hold``), so an
    offset that reaches into a silence or past the end repeats the state last seen rather
    than one interpolated across the silence. The fine times stay sorted when grid points are
    at least a period apart; jittered command stamps closer than that are sorted first."""
    fine = subgrid_times(times, period, n_sub)
    order = None if np.all(np.diff(fine) >= 0) else np.argsort(fine, kind="stable")
    smp, clean = sample_all(fine if order is None else fine[order], blocks, gap_s, hold=True)
    width = 0 if smp.values is None else smp.values.shape[1]
    values = smp.values if smp.values is not None else np.zeros((len(fine), 0))
    covered = smp.covered
    if order is not None:
        v, c = np.empty_like(values), np.empty_like(covered)
        v[order], c[order] = values, covered
        values, covered = v, c
    n = len(times)
    return smp, clean, Subgrid(n_sub, values.reshape(n, n_sub, width),
                               covered.reshape(n, n_sub))


def span_rows(plan: GridPlan, span: EpisodeSpan) -> slice:
    """The rows of ``plan.times`` of one block and the point after it."""
    seg = plan.segments[span.segment]
    return slice(seg.offset + span.start, seg.offset + span.stop + 1)


def subgrid_rows(sub: Subgrid, plan: GridPlan, span: EpisodeSpan) -> FloatArray:
    """The finer grid of one block and the point after it, shape (rows, n_sub, d)."""
    return sub.values[span_rows(plan, span)]


def fast_enough(state_period: float | None, period: float) -> bool:
    """Whether a state stream is sampled at least twice per control period (the finer grid
    then holds real samples between the control ticks, not interpolation alone)."""
    return state_period is not None and state_period <= 0.5 * period * (1 + 1e-3)


# --- the one path from streams to episodes ----------------------------------------------------

class GridStream(NamedTuple):
    """One stream to put on the grid: its rows as blocks in arrival order (read once), whether
    it may get a finer grid (a state stream; observations never do) and, when it is known
    before the pass (a window held in memory), its median sample interval: a stream slower
    than half a period is then not sampled on the finer grid at all."""

    key: str
    blocks: Iterable[tuple[FloatArray, FloatArray]]
    fine: bool = True
    period: float | None = None


class SampledStream(NamedTuple):
    sampler: Sampler          # the stream at the grid points (or the subgrid's, column 0)
    counts: StreamCounts      # what cleaning dropped
    subgrid: Subgrid | None   # the finer grid, when it was sampled


class Subframe(NamedTuple):
    """The finer grid's size and why the episodes have none (``skipped``; None: they have)."""

    n_sub: int
    rows: int                        # grid points x n_sub x fine streams
    max_rows: int
    state_period: float | None       # the slowest fine stream's median interval
    held: int                        # fine samples that repeat the last state (not covered)
    skipped: str | None


class GridEpisodes(NamedTuple):
    episodes: list[Episode]
    spans: list[EpisodeSpan]         # where each episode lies on the plan
    streams: dict[str, SampledStream]
    subframe: Subframe
    uncovered: int                   # steps not covered by every stream
    short: int                       # steps in blocks shorter than min_steps


def subframe_skipped(n_sub: int, rows: int, max_rows: int,
                     periods: Mapping[str, float | None], period: float,
                     prefix: str = "bags.") -> str | None:
    """Why there is no finer grid (None: there is one): the one test of the bags and the
    live window. ``periods`` are the fine streams' (name, median interval)."""
    slow = [name for name, p in periods.items() if not fast_enough(p, period)]
    if n_sub <= 1:
        return f"{prefix}subframe_n is 1"
    if slow:
        return (f"state on {', '.join(slow)} is not sampled at least twice per command "
                f"period ({period:g} s)")
    if rows > max_rows:
        return (f"the finer grid would hold {rows} rows, more than {prefix}subframe_max_rows "
                f"= {max_rows}")
    return None


def grid_episodes(plan: GridPlan, policy: GridPolicy, streams: Sequence[GridStream],
                  session: str, id_prefix: str, n_sub: int = SUBFRAME_N,
                  max_rows: int = SUBFRAME_MAX_ROWS, usable: BoolArray | None = None,
                  names: Sequence[str] | None = None) -> GridEpisodes:
    """Every stream on the plan's grid, in one pass each, cut into episodes.

    A grid point is usable when every stream (and ``usable``, when given) covers it. The fine
    streams are sampled at ``j / n_sub`` of a period after each grid point in the same pass
    when ``grid points x n_sub x fine streams`` fits in ``max_rows`` (the grid points are
    its column 0, so ``states`` are the same bit for bit); the episodes keep these
    ``substates`` when every fine stream turns out at least twice as fast as the commands
    (``subframe_skipped``). ``names`` label the fine streams in that test's reason."""
    period = plan.period
    fine_keys = [s.key for s in streams if s.fine]
    rows = len(plan.times) * n_sub * len(fine_keys)
    known = {s.key: s.period for s in streams if s.fine and s.period is not None}
    try_fine = subframe_skipped(n_sub, rows, max_rows, known, period) is None
    ok = np.ones(len(plan.times), dtype=bool) if usable is None else usable.copy()
    sampled: dict[str, SampledStream] = {}
    for s in streams:
        if try_fine and s.fine:
            smp, cl, sub = sample_subgrid(plan.times, period, n_sub, s.blocks, policy.gap_s)
            sampled[s.key] = SampledStream(smp, cl.counts, sub)
            ok &= sub.covered[:, 0]
        else:
            smp, cl = sample_all(plan.times, s.blocks, policy.gap_s)
            sampled[s.key] = SampledStream(smp, cl.counts, None)
            ok &= smp.covered
    labels = dict(zip(fine_keys, names or fine_keys))
    periods = {labels[k]: sampled[k].sampler.median_period for k in fine_keys}
    skipped = subframe_skipped(n_sub, rows, max_rows, periods, period)
    spans, uncovered, short = cut_blocks(plan, ok, policy)
    episodes: list[Episode] = []
    held = 0
    for span in spans:
        seg = plan.segments[span.segment]
        states: dict[str, FloatArray] = {}
        substates: dict[str, FloatArray] = {}
        for key, st in sampled.items():
            if st.subgrid is not None:
                fine_rows = subgrid_rows(st.subgrid, plan, span)
                states[key] = np.ascontiguousarray(fine_rows[:, 0])
                if skipped is None:
                    substates[key] = fine_rows
                    held += int((~st.subgrid.covered[span_rows(plan, span)]).sum())
            else:
                states[key] = grid_rows(st.sampler, plan, span)
        episodes.append(Episode(
            states=states, actions=np.ascontiguousarray(seg.actions[span.start:span.stop]),
            episode_id=f"{id_prefix}{len(episodes)}", session=session,
            timestamps=seg.grid[span.start:span.stop].copy(), substates=substates or None))
    known_p = [p for p in periods.values() if p]
    slowest = max(known_p) if known_p and len(known_p) == len(periods) else None
    frame = Subframe(n_sub, rows, max_rows, slowest, held, skipped)
    return GridEpisodes(episodes, spans, sampled, frame, uncovered, short)
