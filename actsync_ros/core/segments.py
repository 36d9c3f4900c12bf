"""Latency that changes during collection: runs of constant shift, in episode order.

Evidence: per episode and shift, the loss of its rows under the whole corpus's fit
(`evidence.episode_costs`). A run [a, b) costs ``min_r sum_{e in [a, b)} cost[e, r]``; the
best single change point of a run is the one that lowers that most (binary segmentation,
one cumulative sum per shift, so O(E S) per candidate). A candidate is kept only when the
two runs, each audited on its own (a fresh fit and split), are both confident and disagree;
each kept run is searched again. A corpus whose latency never changes costs one candidate
and, unless the evidence already shows different best shifts on both sides, no refit.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = ["Run", "best_split", "find_runs", "MIN_RUN", "MAX_RUNS"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: the fewest episodes a run of its own shift may have
MIN_RUN = 10
#: the most runs one audit reports
MAX_RUNS = 8


class Run(NamedTuple):
    start: int            # first episode (0-based, collection order)
    stop: int             # one past the last
    shift: int
    confidence: float


def _best_shift(total: FloatArray, shifts: IntArray) -> int:
    finite = np.flatnonzero(np.isfinite(total))
    if finite.size == 0:
        return 0
    best = float(total[finite].min())
    tied = finite[total[finite] == best]
    return int(min((int(shifts[j]) for j in tied), key=lambda r: (abs(r), r)))


def _rest(whole: FloatArray, head: FloatArray) -> FloatArray:
    """``whole - head``: the cost of what follows a prefix. A shift that is infinite in both
    (an invalid shift inside the prefix) has no defined rest: NaN, without the invalid-value
    warning that ``inf - inf`` raises."""
    both = np.isinf(whole) & np.isinf(head) & (np.sign(whole) == np.sign(head))
    out = np.full(np.broadcast(whole, head).shape, np.nan)
    return np.subtract(whole, head, out=out, where=~both)


def best_split(cost: FloatArray, shifts: IntArray, start: int, stop: int, min_run: int
               ) -> tuple[int, int, int, float] | None:
    """The change point k in (start, stop) that lowers the cost of [start, stop) most, with
    the best shift of each side and the cost saved; None when the run is too short."""
    if stop - start < 2 * min_run:
        return None
    c = cost[start:stop]
    P = np.vstack([np.zeros((1, c.shape[1])), np.cumsum(c, axis=0)])   # (n + 1) x S
    whole = P[-1]
    ks = np.arange(min_run, stop - start - min_run + 1)
    left = np.min(P[ks], axis=1)
    right = np.min(_rest(whole[None, :], P[ks]), axis=1)
    total = left + right
    if not np.isfinite(total).any():
        return None
    i = int(np.nanargmin(np.where(np.isfinite(total), total, np.inf)))
    k = int(ks[i])
    saved = float(np.min(whole) - total[i])
    return (start + k, _best_shift(P[k], shifts), _best_shift(_rest(whole, P[k]), shifts), saved)


def find_runs(cost: FloatArray, shifts: IntArray, whole: Run,
              audit_run: Callable[[int, int], tuple[int, float] | None],
              tau: float, min_run: int = MIN_RUN, max_runs: int = MAX_RUNS) -> list[Run]:
    """Runs of constant shift covering [0, E): ``whole`` when nothing changes.
    ``audit_run(a, b)`` audits episodes [a, b) on their own: (shift, confidence) or None."""
    done: list[Run] = []
    todo = [whole]
    while todo:
        run = todo.pop(0)
        split = (None if len(done) + len(todo) + 2 > max_runs
                 else best_split(cost, shifts, run.start, run.stop, min_run))
        kept = None
        if split is not None:
            k, r_left, r_right, _ = split
            if r_left != r_right:   # the evidence itself disagrees: check by refitting
                a = audit_run(run.start, k)
                b = audit_run(k, run.stop) if a is not None and a[1] >= tau else None
                if b is not None and b[1] >= tau and a is not None and a[0] != b[0]:
                    kept = [Run(run.start, k, a[0], a[1]), Run(k, run.stop, b[0], b[1])]
        if kept is None:
            done.append(run)
        else:
            todo = kept + todo
    return sorted(done, key=lambda r: r.start)
