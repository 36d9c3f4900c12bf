"""The flattened design every estimator scores shifts on.

A corpus is concatenated into row arrays, one row per control step, so that pairing the
action at t + r with the state change at t is a fancy index ``rows + r`` restricted to rows
where t + r stays inside the same episode. Everything that does not depend on the shift
(standardisation, the motion filter, the demo-level split) is computed once here.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .corpus import Corpus
from .errors import ConfigError, CorpusError

__all__ = ["ShiftDesign", "action_changes", "build_design", "column_maxima", "demo_split",
           "make_rng", "shift_grid", "tame_exponents"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


def make_rng(seed: int | None, *stream: int) -> np.random.Generator:
    """The one place seeded randomness comes from; ``stream`` separates independent uses."""
    if seed is None:
        return np.random.default_rng()
    return np.random.default_rng([int(seed) % (1 << 32), *[int(s) % (1 << 32) for s in stream]])


def shift_grid(max_shift: int) -> IntArray:
    if not isinstance(max_shift, (int, np.integer)) or max_shift < 0:
        raise ConfigError(f"max_shift must be a non-negative integer, got {max_shift!r}")
    return np.arange(-int(max_shift), int(max_shift) + 1, dtype=np.int64)


def demo_split(n_episodes: int, train_frac: float, seed: int | None,
               split_index: int = 0) -> BoolArray:
    """A demo-level train mask: a seeded permutation, ``round(train_frac * n)`` episodes train,
    at least one on each side."""
    if not 0.0 < train_frac < 1.0:
        raise ConfigError(f"train_frac must lie strictly between 0 and 1, got {train_frac}")
    if n_episodes < 2:
        raise CorpusError(f"a demo-level split needs at least 2 episodes, got {n_episodes}")
    n_train = int(min(max(round(train_frac * n_episodes), 1), n_episodes - 1))
    perm = make_rng(seed, split_index).permutation(n_episodes)
    mask = np.zeros(n_episodes, dtype=bool)
    mask[perm[:n_train]] = True
    return mask


@dataclass(frozen=True)
class ShiftDesign:
    """Row arrays for one corpus (N rows = total control steps).

    ``actions`` and ``states`` are raw; ``has_delta`` marks rows whose state change is
    observed; ``deltas`` holds s_{t+1} - s_t there (zeros elsewhere); ``motion`` is the norm of
    the per-dimension standardised delta, used by the moving-state filter.
    """

    actions: FloatArray
    states: FloatArray
    deltas: FloatArray
    has_delta: BoolArray
    local_t: IntArray
    ep_len: IntArray
    episode: IntArray
    motion: FloatArray
    n_episodes: int
    _motion_masks: dict[float, BoolArray] = field(default_factory=dict, init=False,
                                                  repr=False, compare=False)

    @property
    def n_rows(self) -> int:
        return int(self.actions.shape[0])

    def pair_mask(self, r: int, lags: int = 0) -> BoolArray:
        """Rows t whose state change can be paired with actions t+r-lags .. t+r."""
        lo = self.local_t + r - lags
        hi = self.local_t + r
        return self.has_delta & (lo >= 0) & (hi < self.ep_len)

    def motion_mask(self, percentile: float | None) -> BoolArray:
        """Rows at or above the given percentile of motion (all observed rows if None).
        Computed once per percentile (the estimator and the audit both ask); a copy is
        returned."""
        if percentile is None or percentile <= 0:
            return self.has_delta.copy()
        if not 0 <= percentile < 100:
            raise ConfigError(f"motion_percentile must lie in [0, 100), got {percentile}")
        key = float(percentile)
        cached = self._motion_masks.get(key)
        if cached is None:
            thr = float(np.percentile(self.motion[self.has_delta], percentile))
            cached = self.has_delta & (self.motion >= thr)
            self._motion_masks[key] = cached
        return cached.copy()

    def rows_of(self, episode_mask: BoolArray) -> BoolArray:
        return episode_mask[self.episode]


#: a column larger than this in magnitude could overflow squares, sums and differences
_HUGE = 2.0 ** 100


def tame_exponents(big: FloatArray) -> IntArray:
    """Per column, the power of two a column of magnitude ``big`` is divided by (0: none)."""
    big = np.asarray(big, dtype=np.float64)
    out: IntArray = np.where(big > _HUGE, np.frexp(big)[1], 0).astype(np.int64)
    return out


def _apply_exponents(x: FloatArray, exps: IntArray) -> FloatArray:
    cols = np.flatnonzero(exps)
    if cols.size == 0:
        return x
    out = x.copy()
    out[:, cols] = np.ldexp(x[:, cols], -exps[cols])
    return out


def _tame(x: FloatArray) -> FloatArray:
    """Columns of magnitude above 2**100 (units the sums of squares would overflow on, e.g.
    values near 1e300) divided by a power of two. That is exact, and every estimator
    standardises its inputs, so the scores are those of the data in sensible units."""
    if x.size == 0:
        return x
    return _apply_exponents(x, tame_exponents(np.abs(x).max(axis=0)))


def column_maxima(corpus: Corpus) -> tuple[FloatArray, FloatArray]:
    """Largest magnitude per action column and per state column (of the selected features):
    what `_tame` decides on, mergeable across shards with ``np.maximum``."""
    eps = corpus.episodes
    a = np.abs(np.concatenate([np.asarray(e.actions, dtype=np.float64) for e in eps]))
    s = np.abs(np.concatenate([e.state_matrix(corpus.state_keys) for e in eps]))
    return (a.max(axis=0) if a.size else np.zeros(a.shape[1:]),
            s.max(axis=0) if s.size else np.zeros(s.shape[1:]))


def build_design(corpus: Corpus, exponents: tuple[IntArray, IntArray] | None = None,
                 motion_sd: FloatArray | None = None, require_delta: bool = True
                 ) -> ShiftDesign:
    """The design of ``corpus``. A shard of a larger corpus passes the larger corpus's
    ``exponents`` (`tame_exponents` of the merged `column_maxima`: actions, states) and
    ``motion_sd`` (the standard deviation of its observed state changes), so that its rows
    are exactly the rows the whole corpus's design has; ``require_delta`` False accepts a
    shard without any observed state change."""
    eps = corpus.episodes
    T = np.array([e.n_steps for e in eps], dtype=np.int64)           # actions per episode
    mats = [e.state_matrix(corpus.state_keys) for e in eps]
    Ts = np.array([m.shape[0] for m in mats], dtype=np.int64)        # states per episode
    nd = np.minimum(Ts - 1, T)                                       # observed changes
    a_raw = np.concatenate([np.asarray(e.actions, dtype=np.float64) for e in eps])
    s_raw = np.concatenate(mats)
    if exponents is None:
        actions, s_all = _tame(a_raw), _tame(s_raw)
    else:
        actions = _apply_exponents(a_raw, exponents[0])
        s_all = _apply_exponents(s_raw, exponents[1])
    n = int(T.sum())
    # Row r of episode e, local step t: its state is s_all[s_start[e] + t] when t < Ts[e].
    episode = np.repeat(np.arange(len(eps), dtype=np.int64), T)
    a_start = np.cumsum(T) - T
    s_start = np.cumsum(Ts) - Ts
    local_t = np.arange(n, dtype=np.int64) - a_start[episode]
    ep_len = T[episode]
    has_delta = local_t < nd[episode]
    src = s_start[episode] + local_t
    # Row gathers (clipped indices only land on rows that are zeroed right after), which is
    # much faster than boolean-mask assignment; the values are the same.
    s_all = np.ascontiguousarray(s_all)
    has_state = local_t < Ts[episode]
    states = np.take(s_all, src, axis=0, mode="clip")
    if not has_state.all():
        states[~has_state] = 0.0
    deltas = np.take(s_all, src + 1, axis=0, mode="clip")
    deltas -= states
    deltas[~has_delta] = 0.0
    if not has_delta.any() and require_delta:
        raise CorpusError("no episode has an observed state change")
    if motion_sd is None:
        sd = deltas[has_delta].std(axis=0)
        sd = np.where(sd > 0, sd, 1.0)
    else:
        sd = motion_sd
    motion = np.linalg.norm(deltas / sd, axis=1)
    motion[~has_delta] = 0.0
    return ShiftDesign(actions=actions, states=states, deltas=deltas, has_delta=has_delta,
                       local_t=local_t, ep_len=ep_len, episode=episode, motion=motion,
                       n_episodes=corpus.n_episodes)


def action_changes(design: ShiftDesign) -> FloatArray:
    """a_t - a_{t-1} per row (zero at each episode's first step, where it is undefined): the
    regressor of the ``target`` action model."""
    a = np.ascontiguousarray(design.actions)
    if len(a) == 0:
        return np.zeros_like(a)
    out = np.empty_like(a)
    out[0] = 0.0
    np.subtract(a[1:], a[:-1], out=out[1:])     # row t minus row t - 1, then the first
    out[design.local_t == 0] = 0.0              # step of every episode is zeroed
    return out
