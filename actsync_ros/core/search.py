"""Pick the best shift from a score curve and measure how sure that pick is."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = ["Selection", "select_shift"]


class Selection(NamedTuple):
    shift: int
    confidence: float
    best: float
    second: float | None


def select_shift(shifts: NDArray[np.int64], scores: NDArray[np.float64]) -> Selection | None:
    """argmin of the finite scores, exact ties broken toward smaller |r| (then negative r);
    confidence = (s2 - s1) / s2 with s1, s2 the two lowest finite scores. None if no score is
    finite."""
    finite = np.isfinite(scores)
    if not finite.any():
        return None
    order = sorted((int(j) for j in np.flatnonzero(finite)),
                   key=lambda j: (float(scores[j]), abs(int(shifts[j])), int(shifts[j])))
    j1 = order[0]
    s1 = float(scores[j1])
    if len(order) == 1:
        return Selection(int(shifts[j1]), 0.0, s1, None)
    s2 = float(scores[order[1]])
    conf = (s2 - s1) / s2 if s2 > 0 else 0.0
    return Selection(int(shifts[j1]), float(max(conf, 0.0)), s1, s2)
