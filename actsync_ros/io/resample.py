"""Timestamped streams onto the control grid: cleaning, gap splitting, interpolation."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = ["StreamStats", "clean_stream", "median_period", "split_by_gaps", "resample_onto"]

FloatArray = NDArray[np.float64]


class StreamStats(NamedTuple):
    received: int
    non_finite: int      # rows dropped for NaN/inf values
    out_of_order: int    # rows dropped because their stamp went backwards
    duplicates: int      # rows dropped for repeating the previous stamp


def clean_stream(t: FloatArray, x: FloatArray) -> tuple[FloatArray, FloatArray, StreamStats]:
    """Drop non-finite rows, then rows whose stamp does not increase (counted, never silent)."""
    t = np.asarray(t, dtype=np.float64).ravel()
    x = _rows(np.asarray(x, dtype=np.float64), len(t))
    n = len(t)
    finite = np.isfinite(t) & np.all(np.isfinite(x), axis=1)
    t, x = t[finite], x[finite]
    # a stamp is kept when it passes every earlier one (the running maximum, vectorised)
    before = np.empty(len(t))
    if len(t):
        before[0] = -np.inf
        np.maximum.accumulate(t[:-1], out=before[1:])
    keep = t > before
    duplicates = int(np.count_nonzero(t == before))
    out_of_order = int(len(t) - keep.sum() - duplicates)
    return t[keep], x[keep], StreamStats(n, int(n - finite.sum()), out_of_order, duplicates)


def _rows(x: FloatArray, n: int) -> FloatArray:
    """``x`` as ``n`` rows (``(0, d)`` stays ``(0, d)``; reshape cannot infer d from 0)."""
    if n == 0:
        return x.reshape(0, x.shape[-1] if x.ndim == 2 else 0)
    if x.size % n:
        raise ValueError(f"{x.size} values do not form {n} rows")
    return x.reshape(n, -1)


def median_period(t: FloatArray) -> float | None:
    d = np.diff(np.asarray(t, dtype=np.float64))
    d = d[d > 0]
    return float(np.median(d)) if len(d) else None


def split_by_gaps(t: FloatArray, gap_s: float) -> list[tuple[int, int]]:
    """Index ranges [start, stop) of runs with no silence longer than ``gap_s``."""
    t = np.asarray(t, dtype=np.float64)
    if len(t) == 0:
        return []
    cuts = np.flatnonzero(np.diff(t) > gap_s) + 1
    starts = np.r_[0, cuts]
    stops = np.r_[cuts, len(t)]
    return [(int(a), int(b)) for a, b in zip(starts, stops)]


def resample_onto(t_src: FloatArray, x_src: FloatArray, t_grid: FloatArray) -> FloatArray:
    """Linear interpolation of each column of ``x_src`` at ``t_grid`` (which must lie inside
    the source span; callers trim the grid first)."""
    x_src = np.asarray(x_src, dtype=np.float64).reshape(len(t_src), -1)
    out = np.empty((len(t_grid), x_src.shape[1]))
    for j in range(x_src.shape[1]):
        out[:, j] = np.interp(t_grid, t_src, x_src[:, j])
    return out
