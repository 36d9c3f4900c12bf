"""Pick the best shift from a score curve, measure how sure that pick is, and say how far the
search looked.

Two confidences:

- the paper's (`Selection.confidence`, reported as ``confidence_paper``): the relative gap
  (s2 - s1) / s2 between the best score and the second best, wherever that lies;
- the gate's (`peak_confidence`, reported as ``confidence``): the same gap, taken to the best
  score *outside the estimate's own peak*, on each side of it, and to any second mode inside
  it, the smallest of these. The peak is the 95 % range of the shifts that resamples of the
  held-out episodes pick (`evidence.pick_counts`), holding the estimate. On a sharp minimum
  no resample leaves the estimate, the peak is the estimate alone and the two confidences
  agree; on a broad minimum (a slow arm at a high frame rate) the estimate's neighbours,
  which the held-out data cannot tell apart from it, no longer count as rivals. A peak that
  reaches the edge of the range has no rival on one side and gets 0: a curve that keeps
  falling toward the edge (what actions unrelated to the motion tend to give) is not
  evidence of a shift.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = ["Selection", "Search", "select_shift", "peak", "peak_confidence", "widen_steps"]


class Selection(NamedTuple):
    shift: int
    confidence: float
    best: float
    second: float | None


class Search(NamedTuple):
    """How far the shift search looked (frames): the range it started with, the one the
    estimate comes from, whether it was widened, and whether the estimate lies on its edge."""

    initial_max_shift: int
    max_shift: int
    widened: bool
    at_edge: bool

    def to_dict(self) -> dict[str, int | bool]:
        return {"initial_max_shift": int(self.initial_max_shift),
                "max_shift": int(self.max_shift), "widened": bool(self.widened),
                "at_edge": bool(self.at_edge)}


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


def _cut(picked: NDArray[np.int64]) -> float:
    """Picks below this count are left out (2.5 % of the resamples on each side)."""
    return 0.025 * float(picked.sum())


def peak(shifts: NDArray[np.int64], shift: int, picked: NDArray[np.int64]) -> tuple[int, int]:
    """[lo, hi]: the 95 % range of the shifts that resamples picked (``picked``: per shift, how
    many resamples chose it; 2.5 % left out on each side), stretched to hold ``shift``;
    ``shift`` alone when no resample picked anything."""
    if int(picked.sum()) == 0:
        return shift, shift
    cut = _cut(picked)
    below = np.cumsum(picked)                       # picks at or left of each shift
    above = np.cumsum(picked[::-1])[::-1]           # picks at or right of each shift
    lo = int(shifts[int(np.flatnonzero(below > cut)[0])])
    hi = int(shifts[int(np.flatnonzero(above > cut)[-1])])
    return min(lo, shift), max(hi, shift)


def _gap(s1: float, s: float) -> float:
    return (s - s1) / s if s > 0 else 0.0


def peak_confidence(shifts: NDArray[np.int64], scores: NDArray[np.float64], shift: int,
                    picked: NDArray[np.int64]) -> float:
    """The gate's confidence: (s_r - s1) / s_r for the strongest rival r, s1 the score at
    ``shift``. Rivals: on each side of the peak (`peak`), the lowest finite score beyond it,
    and within it every other local minimum of the curve that resamples pick (a second mode
    the held-out data cannot rule out; a neighbour of the estimate never is one). 0 when a
    side has no scored shift beyond the peak (a minimum that runs into the edge of the range
    is not a peak). With no resample leaving the estimate, this is the paper's gap to the
    second best."""
    at = np.flatnonzero(shifts == shift)
    if at.size == 0 or not np.isfinite(scores[at[0]]):
        return 0.0
    s1 = float(scores[at[0]])
    lo, hi = peak(shifts, shift, picked)
    finite = np.isfinite(scores)
    gaps = []
    for side in (shifts < lo, shifts > hi):
        if not (side & finite).any():
            return 0.0
        gaps.append(_gap(s1, float(scores[side & finite].min())))
    padded = np.concatenate([[np.inf], np.where(finite, scores, np.inf), [np.inf]])
    local = (padded[1:-1] < padded[:-2]) & (padded[1:-1] < padded[2:])
    mode = local & finite & (picked >= max(_cut(picked), 1)) & (shifts != shift)
    gaps += [_gap(s1, float(x)) for x in scores[mode]]
    return float(max(min(gaps), 0.0))


def widen_steps(initial: int, cap: int) -> list[int]:
    """The ranges a widening search tries after ``initial``: doubling, the last one ``cap``."""
    out: list[int] = []
    k = initial
    while k < cap:
        k = min(2 * k, cap)
        out.append(k)
    return out
