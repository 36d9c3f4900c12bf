"""Sequential detection of a change of the confirmed shift over successive window audits.

Each audit scores every candidate shift (a held-out loss, lower is better). Given the
confirmed shift r0, the audit's evidence for an alternative r is the relative loss it saves,

    e_r = clip((L(r0) - L(r)) / L(r0), -1, 1)

(positive when r fits the window better than r0; it is about ``-confidence`` when r0 is the
clear winner). A one-sided CUSUM per alternative accumulates it above a drift ``k``:

    S_r <- max(0, S_r + e_r - k)

and the shift r is confirmed when ``S_r > h``. The drift absorbs the small, correlated
excursions of a steady stream (successive windows share most of their data, so a window that
slightly prefers a neighbouring shift tends to do so for several audits); a real change gives
evidence that keeps growing as new data fills the window. ``k`` and ``h`` are the monitor's
``change_drift`` and ``change_threshold``, tuned on hours of replayed steady teleoperation
(``benchmarks/monitor_changes.py``).

Until full windows have backed it, the confirmed shift is provisional. While the window grows
every audit sees the earlier data plus more, so the confirmed shift follows the confident
estimates (the estimate settling, not the logging changing). Short full windows can still be
biased by a frame for a while, so the first ``settle_audits`` confident full-window audits (one
window's worth) are pooled: their relative losses are summed per shift, and the shift with the
lowest sum becomes final (audits too weak to decide are not pooled: their score curves are
flat or noisy). From then on only the CUSUM confirms a new shift, and that is a change.

A window can also hold the change itself: when its audit splits it into runs of different
shifts (the report's ``segments``, found from the blocks' own evidence), the latency changed
inside the window. That is a change to the last run's shift, confirmed at once, unless the
detector already moved there by a change; such a mixed window is neither CUSUM evidence nor
pooled, since its whole-window score curve averages two latencies.
Pure numpy, no rclpy.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

__all__ = ["ShiftChangeDetector", "Step", "evidence"]


class Step(NamedTuple):
    """What one audit did to the detector."""
    kind: str                # "none" | "adopted" | "settled" | "changed" | "final"
    old: int | None          # the confirmed shift before
    new: int | None          # the confirmed shift after
    statistic: float         # the largest CUSUM statistic after this audit
    segments: tuple[int, ...] = ()  # shifts of the window's runs when it held the change


def evidence(shifts: Sequence[int], scores: Sequence[float | None], reference: int
             ) -> dict[int, float]:
    """Relative loss each alternative saves over ``reference`` (empty when the reference has no
    finite positive loss)."""
    s = np.array([np.nan if v is None else float(v) for v in scores], dtype=np.float64)
    r = np.asarray(shifts, dtype=np.int64)
    at = np.flatnonzero(r == reference)
    if len(at) != 1 or not np.isfinite(s[at[0]]) or s[at[0]] <= 0:
        return {}
    ref = s[at[0]]
    keep = np.isfinite(s) & (r != reference)
    gain = np.clip((ref - s[keep]) / ref, -1.0, 1.0)
    return {int(k): float(g) for k, g in zip(r[keep], gain)}


class ShiftChangeDetector:
    """One-sided CUSUM per alternative shift against the confirmed one.

    ``drift`` (k) is the evidence per audit an alternative must exceed to accumulate,
    ``threshold`` (h) the accumulated evidence that confirms it.
    """

    def __init__(self, drift: float, threshold: float, settle_audits: int = 15) -> None:
        if settle_audits < 1:
            raise ValueError(f"settle_audits must be >= 1, got {settle_audits}")
        if not drift >= 0:
            raise ValueError(f"drift must be >= 0, got {drift}")
        if not threshold > 0:
            raise ValueError(f"threshold must be > 0, got {threshold}")
        self.drift = float(drift)
        self.threshold = float(threshold)
        self.reference: int | None = None
        self.settle_audits = int(settle_audits)
        self.final = False
        self._stats: dict[int, float] = {}
        self._pool: dict[int, float] = {}     # summed relative losses of full-window audits
        self._pooled = 0
        self._alarmed: int | None = None      # the shift the last change moved the reference to

    @property
    def statistic(self) -> float:
        """The largest CUSUM statistic (0 before any evidence)."""
        return max(self._stats.values(), default=0.0)

    def provisional(self) -> None:
        """Stamps went back (a bag loop): keep the shift as the last word, but let the growing
        window settle it again before a confirmation counts as a change."""
        self.final = False
        self._stats.clear()
        self._pool.clear()
        self._pooled = 0
        self._alarmed = None

    def _settle(self, shifts: Sequence[int], scores: Sequence[float | None]) -> int | None:
        """Pool one full-window audit; the pooled best shift once ``settle_audits`` are in."""
        s = np.array([np.nan if v is None else float(v) for v in scores], dtype=np.float64)
        finite = np.isfinite(s)
        if not finite.any() or np.nanmin(s) <= 0:
            return None
        rel = s / np.nanmin(s)
        for r, x, ok in zip(shifts, rel, finite):
            self._pool[int(r)] = self._pool.get(int(r), 0.0) + (float(x) if ok else np.inf)
        self._pooled += 1
        if self._pooled < self.settle_audits:
            return None
        return min(self._pool, key=lambda r: (self._pool[r], abs(r)))

    def _within(self, segments: tuple[int, ...]) -> Step:
        """An audit whose window holds runs of different shifts (``segments``, in order)."""
        old = self.reference
        if old == segments[-1] and self._alarmed == old:   # this change was already reported
            return Step("none", old, old, self.statistic)
        self.reference = self._alarmed = segments[-1]
        self._stats.clear()
        self._pool.clear()
        self._pooled = 0
        return Step("changed", old, self.reference, 0.0, segments)

    def update(self, shifts: Sequence[int], scores: Sequence[float | None], *,
               confident: int | None, window_full: bool,
               segments: Sequence[int] = ()) -> Step:
        """One audit: its score curve, the shift it is confident in (None when it is not),
        whether its window was full, and the shifts of the runs its audit split the window
        into (empty or one shift when the latency is constant over the window)."""
        runs = tuple(int(r) for r in segments)
        if len(set(runs)) > 1:
            return self._within(runs)
        if self.reference is None:
            if confident is None:
                return Step("none", None, None, 0.0)
            self.reference = int(confident)
            self._stats.clear()
            return Step("adopted", None, self.reference, 0.0)
        if not self.final:
            pooled = (self._settle(shifts, scores) if window_full and confident is not None
                      else None)
            old = self.reference
            if pooled is not None:
                self.reference, self.final = pooled, True
                self._stats.clear()
                return Step("final" if pooled == old else "settled", old, pooled, 0.0)
            if confident is not None and confident != old:
                self.reference = int(confident)
                return Step("settled", old, self.reference, 0.0)
            return Step("none", old, old, 0.0)
        for r, gain in evidence(shifts, scores, self.reference).items():
            self._stats[r] = max(0.0, self._stats.get(r, 0.0) + gain - self.drift)
        old = self.reference
        best = max(self._stats, key=lambda r: (self._stats[r], -abs(r - old)), default=None)
        if best is not None and self._stats[best] > self.threshold:
            top = self._stats[best]
            self.reference = self._alarmed = best
            self._stats.clear()
            return Step("changed", old, best, top)
        return Step("none", old, old, self.statistic)
