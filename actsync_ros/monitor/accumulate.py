"""A session's evidence accumulated over audits: what the level and the shown shift come from.

One window audit is noisy: a 30 s window holds a few teleoperation episodes, and its own pick
moves by a frame or two from audit to audit, or abstains. The session's verdict therefore rests
on every audit's held-out score curve, combined over a horizon of stream time ``H``
(``evidence_horizon_s``):

    A_r <- w A_r + q L_r / min_r' L_r'        W <- w W + q        w = exp(-dt / H)

per candidate shift ``r``, where ``L`` is the audit's held-out loss curve, divided by its own
minimum so that windows of little and of much motion count alike, ``dt`` the stream time
the window moved on since the previous audit, and ``q`` the audit's weight: the square of the
share of a full window it held, so that the first audits of a growing window (a handful of
blocks, a weak held-out split, and data the later windows hold again) do not steer the
verdict. The accumulated curve ``A / W`` is read like one audit's curve
(``core.search.select_shift``: the best shift and the relative gap to the second). The
coupling over the horizon is one minus the accumulated relative loss at that shift over the
weighted mean of the audits' relative action-blind loss (``1 / (1 - coupling)`` of each audit
that reports a coupling).

``evidence_s`` is the stream time behind the accumulation, in audited blocks (pauses and
silences are not blocks), decayed the same way: it grows to about ``H`` on a steady stream.
The change detector (``change.py``) keeps working on the single audits and resets the
accumulation when it confirms a change. Whether the coupling over the horizon is weak is a
:class:`Persistent` flag: it flips only when every audit over a window's length of stream time
says the other (the accumulated coupling of the first minute moves a lot: a foreign state
topic's went 0.48, 0.29, 0.13, 0.04, 0.22, 0.30 over its first audits), or at once on a
coupling under half the threshold (commands that add nothing, white noise). Pure numpy, no rclpy.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..core.search import select_shift

__all__ = ["Accumulated", "EvidenceAccumulator", "Persistent"]

FloatArray = NDArray[np.float64]


class Accumulated(NamedTuple):
    shift: int
    confidence: float
    coupling: float | None   # None when no audit of the horizon had one
    evidence_s: float
    audits: int              # audits behind it since the last reset
    curve: tuple[tuple[int, float], ...] = ()   # (shift, accumulated relative loss)

    @property
    def on_edge(self) -> bool:
        """Whether the best shift is the first or the last one searched."""
        return bool(self.curve) and self.shift in (self.curve[0][0], self.curve[-1][0])

    def against(self, shift: int | None) -> float:
        """How much better the best shift fits than ``shift`` (relative: (L(shift) - L(best))
        / L(shift)); 0 when ``shift`` is the best or unknown."""
        at = dict(self.curve).get(shift) if shift is not None else None
        best = min((v for _, v in self.curve), default=None)
        if at is None or best is None or not np.isfinite(at) or at <= 0:
            return 0.0
        return float(max(0.0, (at - best) / at))


class EvidenceAccumulator:
    """Exponentially weighted sums of relative held-out losses per shift."""

    def __init__(self, horizon_s: float) -> None:
        if not horizon_s > 0:
            raise ValueError(f"horizon_s must be > 0, got {horizon_s}")
        self.horizon_s = float(horizon_s)
        self.reset()

    def reset(self, since: float = -math.inf) -> None:
        """Forget the evidence; windows whose first stamp is before ``since`` are not taken
        (they hold data from before a change)."""
        self._shifts: tuple[int, ...] = ()
        self._sum: FloatArray = np.zeros(0)
        self._weight = 0.0
        self._blind = 0.0           # accumulated relative action-blind loss
        self._blind_weight = 0.0    # ... and the weight of the audits that had one
        self._evidence = 0.0
        self._newest = -math.inf
        self._audits = 0
        self.since = float(since)

    def add(self, shifts: Sequence[int], scores: Sequence[float | None],
            coupling: float | None, first: float, last: float, usable_s: float,
            weight: float = 1.0) -> bool:
        """Take one audit: its score curve, its coupling, the first and last command stamp of
        its window, the seconds of the window in audited blocks and its weight (0..1]. False
        when it was not
        taken (no finite positive loss, a window reaching back before the reset, or one that
        brings nothing new)."""
        if first < self.since or not last > self._newest:
            return False
        s = np.array([np.nan if v is None else float(v) for v in scores], dtype=np.float64)
        finite = np.isfinite(s)
        if not finite.any() or np.nanmin(s) <= 0:
            return False
        key = tuple(int(r) for r in shifts)
        if key != self._shifts:      # the search range changed: start over on the new one
            if self._audits:
                self.reset(self.since)
            self._shifts, self._sum = key, np.zeros(len(key))
        low = float(np.nanmin(s))
        rel = np.where(finite, s / low, np.inf)
        new_s = min(usable_s, last - self._newest)
        w = 1.0 if not math.isfinite(self._newest) else math.exp(-(last - self._newest)
                                                                 / self.horizon_s)
        q = min(1.0, max(float(weight), 1e-6))
        self._sum = w * self._sum + q * rel
        self._weight = w * self._weight + q
        self._evidence = w * self._evidence + max(0.0, new_s)
        self._blind *= w
        self._blind_weight *= w
        if coupling is not None and math.isfinite(coupling) and coupling < 1:
            self._blind += q / (1.0 - coupling)
            self._blind_weight += q
        self._newest = last
        self._audits += 1
        return True

    def rebase(self) -> None:
        """The stamps went back (a bag loop, a simulation restart): keep the evidence, and take
        the next audit as the newest whatever its stamps."""
        self._newest = -math.inf
        self.since = -math.inf

    @property
    def evidence_s(self) -> float:
        return self._evidence

    def estimate(self) -> Accumulated | None:
        """The accumulated verdict (None before the first audit)."""
        if not self._audits:
            return None
        sel = select_shift(np.asarray(self._shifts, dtype=np.int64), self._sum / self._weight)
        if sel is None:
            return None
        coupling = None
        if self._blind_weight > 0 and self._blind > 0:
            coupling = 1.0 - sel.best / (self._blind / self._blind_weight)
        curve = tuple((r, float(v)) for r, v in zip(self._shifts, self._sum / self._weight))
        return Accumulated(sel.shift, sel.confidence, coupling, self._evidence, self._audits,
                           curve)


class Persistent:
    """A yes/no that flips only after every observation over ``hold_s`` of stream time said
    the other: ``update(now, t)`` with the observation ``now`` at stream time ``t``."""

    def __init__(self, hold_s: float) -> None:
        self.hold_s = float(hold_s)
        self.state = False
        self._since: float | None = None     # stream time of the first contrary observation

    def update(self, now: bool, t: float, at_once: bool = False) -> bool:
        """``at_once``: the observation is clear enough to flip the flag to ``now`` now."""
        if at_once:
            self.state, self._since = now, None
        if now == self.state:
            self._since = None
        elif self._since is None or t < self._since:   # stamps that went back start over
            self._since = t
        if self._since is not None and t - self._since >= self.hold_s:
            self.state, self._since = now, None
        return self.state

    def pause(self) -> None:
        """No observation counts now (too little evidence): contrary ones start over."""
        self._since = None
