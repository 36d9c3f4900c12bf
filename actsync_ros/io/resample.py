"""Whole-array helpers over timestamped streams (the block-wise path is :mod:`.grid`)."""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .grid import Cleaner, StreamCounts, median_period, split_by_gaps

__all__ = ["StreamStats", "clean_stream", "median_period", "split_by_gaps"]

FloatArray = NDArray[np.float64]
StreamStats = StreamCounts


def clean_stream(t: FloatArray, x: FloatArray) -> tuple[FloatArray, FloatArray, StreamCounts]:
    """Drop non-finite rows, then rows whose stamp does not increase (counted, never silent)."""
    t = np.asarray(t, dtype=np.float64).ravel()
    x = _rows(np.asarray(x, dtype=np.float64), len(t))
    cl = Cleaner()
    t, x = cl(t, x)
    return t, x, cl.counts


def _rows(x: FloatArray, n: int) -> FloatArray:
    """``x`` as ``n`` rows (``(0, d)`` stays ``(0, d)``; reshape cannot infer d from 0)."""
    if n == 0:
        return x.reshape(0, x.shape[-1] if x.ndim == 2 else 0)
    if x.size % n:
        raise ValueError(f"{x.size} values do not form {n} rows")
    return x.reshape(n, -1)
