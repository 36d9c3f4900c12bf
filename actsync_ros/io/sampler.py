"""Streams consumed block by block: cleaning (:class:`Cleaner`), sampling at sorted times
(:class:`Sampler`) and the median interval between stamps (:func:`median_period`), so a
high-rate stream never has to be held whole."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = ["median_period", "StreamCounts", "Cleaner", "Sampler"]

FloatArray = NDArray[np.float64]


def median_period(t: FloatArray) -> float | None:
    """The median interval between increasing stamps (None with fewer than two)."""
    d = np.diff(np.asarray(t, dtype=np.float64))
    d = d[d > 0]
    return float(np.median(d)) if len(d) else None


class StreamCounts(NamedTuple):
    received: int
    non_finite: int      # rows dropped for NaN/inf values
    out_of_order: int    # rows dropped because their stamp went backwards
    duplicates: int      # rows dropped for repeating the previous stamp


class Cleaner:
    """Drops non-finite rows, then rows whose stamp does not pass every earlier stamp (a
    running maximum carried across blocks); counts each kind, never silently."""

    def __init__(self) -> None:
        self.last = -np.inf
        self.received = self.non_finite = self.out_of_order = self.duplicates = 0

    def __call__(self, t: FloatArray, x: FloatArray, copy: bool = True
                 ) -> tuple[FloatArray, FloatArray]:
        """The clean rows; without ``copy``, a block that is clean already comes back as
        it is (for a caller that keeps none of it)."""
        n = len(t)
        self.received += n
        if n and t[0] > self.last and bool(np.all(t[1:] > t[:-1])) \
                and bool(np.isfinite(t[-1])) and bool(np.isfinite(x).all()):
            # already clean (a live window, most bag blocks): the same rows, in one check
            # rather than a pass per rule
            self.last = float(t[-1])
            return (t.copy(), x.copy()) if copy else (t, x)
        finite = np.isfinite(t) & np.all(np.isfinite(x), axis=1)
        t, x = t[finite], x[finite]
        self.non_finite += int(n - len(t))
        before = np.empty(len(t))
        if len(t):
            before[0] = self.last
            np.maximum.accumulate(t[:-1], out=before[1:])
            np.maximum(before, self.last, out=before)
            self.last = max(self.last, float(t.max()))
        keep = t > before
        dup = int(np.count_nonzero(t == before))
        self.duplicates += dup
        self.out_of_order += int(len(t) - keep.sum() - dup)
        return t[keep], x[keep]

    @property
    def counts(self) -> StreamCounts:
        return StreamCounts(self.received, self.non_finite, self.out_of_order,
                            self.duplicates)


class Sampler:
    """One cleaned stream, fed in increasing blocks, sampled at sorted ``times``: the linear
    interpolation and whether each time lies inside the stream without a silence longer
    than ``gap_s`` or exactly on a sample (the same numbers ``np.interp`` over the whole
    stream gives).

    With ``hold``, a time the stream does not cover takes the last sample at or before it
    instead (nothing interpolated across a silence; past the end, once :meth:`finish` is
    called, the last sample). The stream's median sample interval is kept as it passes
    (:attr:`median_period`: exact for one block, else the count-weighted median of the
    blocks' :func:`median_period`), so its rate is known after the one pass."""

    def __init__(self, times: FloatArray, gap_s: float, hold: bool = False) -> None:
        self.times = np.asarray(times, dtype=np.float64)
        self.gap_s = gap_s
        self.hold = hold
        self.values: FloatArray | None = None
        self.covered = np.zeros(len(self.times), dtype=bool)
        self._k = 0                       # times before this index are done
        self._prev: tuple[float, FloatArray] | None = None
        self.kept = 0
        self.max_abs = 0.0
        self._steps: list[tuple[float, int]] = []   # (median interval, intervals) per block

    @property
    def median_period(self) -> float | None:
        """The median interval between the stream's samples (None with fewer than two)."""
        if not self._steps:
            return None
        if len(self._steps) == 1:
            return self._steps[0][0]
        med = np.array([m for m, _ in self._steps])
        n = np.array([c for _, c in self._steps], dtype=np.float64)
        order = np.argsort(med, kind="stable")
        cum = np.cumsum(n[order])
        return float(med[order][int(np.searchsorted(cum, 0.5 * cum[-1]))])

    def feed(self, t: FloatArray, x: FloatArray) -> None:
        if len(t) == 0:
            return
        self.kept += len(t)
        self.max_abs = max(self.max_abs, float(np.max(np.abs(x))) if x.size else 0.0)
        if self.values is None:
            self.values = np.zeros((len(self.times), x.shape[1]))
        if self._prev is None:    # times before the stream starts stay uncovered
            self._k = int(np.searchsorted(self.times, t[0], side="left"))
        else:
            t = np.r_[self._prev[0], t]
            x = np.concatenate([self._prev[1][None, :], x])
        self._prev = (float(t[-1]), x[-1].copy())
        if len(t) < 2:
            return
        step = median_period(t)   # cleaned: every interval is positive
        if step is not None:
            self._steps.append((step, len(t) - 1))
        k1 = int(np.searchsorted(self.times, t[-1], side="right"))
        g = self.times[self._k:k1]
        if len(g):
            at = np.searchsorted(t, g, side="left")
            i = np.clip(at, 1, len(t) - 1)
            # inside the stream without a silence, or exactly on a sample (the first one
            # after a pause needs no interpolation across it)
            self.covered[self._k:k1] = ((t[i] - t[i - 1]) <= self.gap_s) | \
                (t[np.minimum(at, len(t) - 1)] == g)
            with np.errstate(over="ignore", invalid="ignore"):
                for j in range(x.shape[1]):
                    self.values[self._k:k1, j] = np.interp(g, t, x[:, j])
            if self.hold:
                out = np.flatnonzero(~self.covered[self._k:k1])
                if len(out):
                    last = np.searchsorted(t, g[out], side="right") - 1
                    self.values[self._k + out] = x[last]
        self._k = k1

    def finish(self) -> None:
        """With ``hold``: the times after the stream's last sample take that sample."""
        if self.hold and self._prev is not None and self.values is not None:
            self.values[self._k:] = self._prev[1]
