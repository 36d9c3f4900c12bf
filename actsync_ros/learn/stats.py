"""Matched-seed statistics: exact sign test, paired t interval, recovery, clean gate.

Pure numpy/scipy; every function takes plain per-seed numbers so it is checked on known inputs.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

__all__ = ["SignTest", "PairedInterval", "Paired", "Tally", "sign_test", "paired_interval",
           "recovery", "clean_gate", "tally", "CLEAN_GATE"]

CLEAN_GATE = 0.30  # a clean policy below this success rate makes the comparison uninterpretable


class SignTest(NamedTuple):
    n_pos: int      # seeds where the delta is > 0
    n_neg: int      # seeds where the delta is < 0
    n_ties: int     # seeds with delta == 0 (dropped, as the textbook test does)
    p_value: float  # two-sided exact binomial p under P(+) = 1/2; 1.0 when no untied seeds


class PairedInterval(NamedTuple):
    mean: float
    low: float | None   # None when fewer than two seeds
    high: float | None
    level: float


def sign_test(deltas: Sequence[float]) -> SignTest:
    """Two-sided exact sign test on per-seed paired deltas (8 of 8 positive: p = 0.0078)."""
    d = np.asarray(deltas, dtype=np.float64)
    pos, neg = int((d > 0).sum()), int((d < 0).sum())
    n = pos + neg
    if n == 0:
        return SignTest(pos, neg, int(d.size), 1.0)
    k = max(pos, neg)
    tail = sum(math.comb(n, i) for i in range(k, n + 1)) / 2.0 ** n
    return SignTest(pos, neg, int(d.size) - n, min(1.0, 2.0 * tail))


def paired_interval(deltas: Sequence[float], level: float = 0.95) -> PairedInterval:
    """Student-t interval of the mean paired delta over seeds."""
    from scipy import stats

    d = np.asarray(deltas, dtype=np.float64)
    if d.size == 0:
        return PairedInterval(float("nan"), None, None, level)
    mean = float(d.mean())
    if d.size < 2:
        return PairedInterval(mean, None, None, level)
    half = float(stats.t.ppf(0.5 + level / 2, d.size - 1) * d.std(ddof=1) / math.sqrt(d.size))
    return PairedInterval(mean, mean - half, mean + half, level)


def recovery(clean: float, corrupt: float, repaired: float) -> float | None:
    """(repaired - corrupt) / (clean - corrupt); None when the shift did no damage."""
    gap = clean - corrupt
    if gap <= 0:
        return None
    return (repaired - corrupt) / gap


def clean_gate(clean_rate: float, threshold: float = CLEAN_GATE) -> str:
    """'ok' when the clean reference policy works well enough to measure damage against."""
    return "ok" if clean_rate >= threshold else "uninterpretable"


class Paired(NamedTuple):
    """Per-seed deltas a - b (as rates), their exact sign test and paired interval."""
    deltas: tuple[float, ...]
    sign: SignTest
    interval: PairedInterval


@dataclass(frozen=True)
class Tally:
    """The statistics of the complete seeds of one run: what ``validation.json`` and the
    tables both report, unrounded."""
    seeds: int                                  # complete seeds counted
    rollouts: int                               # rollouts per seed
    totals: dict[str, int]                      # condition -> successes over the seeds
    rates: dict[str, float]                     # condition -> success rate
    pairs: dict[tuple[str, str], Paired]        # (a, b) -> a against b, seed by seed
    every_seed: dict[tuple[str, str], bool]     # (a, b) -> a beat b on every seed
    finer: str | None                           # the kind's finer repair, if any

    def recovery_of(self, repaired: str) -> float | None:
        """How much of the damage ``repaired`` wins back (None: no damage)."""
        return recovery(self.rates["clean"], self.rates["corrupt"], self.rates[repaired])

    @property
    def gate(self) -> str:
        return clean_gate(self.rates["clean"])


def tally(rows: Sequence[Mapping[str, int]], conditions: Sequence[str], rollouts: int,
          finer: str | None = None) -> Tally | None:
    """Totals, rates, sign tests and paired intervals over per-seed success counts (rows
    holding every condition); the pairs are ActSync and clean against the corrupted data,
    ActSync against clean and, with a finer repair, that repair against ActSync and the
    corrupted data. None for no rows."""
    if not rows:
        return None
    n = int(rollouts)
    tot = {c: int(sum(int(r[c]) for r in rows)) for c in conditions}
    rate = {c: tot[c] / (n * len(rows)) for c in conditions}
    names = [("actsync", "corrupt"), ("clean", "corrupt"), ("actsync", "clean")]
    if finer:
        names += [(finer, "actsync"), (finer, "corrupt")]
    pairs, every = {}, {}
    for a, b in names:
        d = [(int(r[a]) - int(r[b])) / n for r in rows]
        pairs[(a, b)] = Paired(tuple(d), sign_test(d), paired_interval(d))
        every[(a, b)] = all(int(r[a]) > int(r[b]) for r in rows)
    return Tally(len(rows), n, tot, rate, pairs, every, finer or None)
