"""The flattened design every estimator scores shifts on.

A corpus is concatenated into row arrays, one row per control step, so that pairing the
action at t + r with the state change at t is a fancy index ``rows + r`` restricted to rows
where t + r stays inside the same episode. Everything that does not depend on the shift
(standardisation, the motion filter, the demo-level split) is computed once here.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .corpus import Corpus
from .errors import ConfigError, CorpusError

__all__ = ["ShiftDesign", "build_design", "demo_split", "make_rng", "shift_grid"]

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

    @property
    def n_rows(self) -> int:
        return int(self.actions.shape[0])

    def pair_mask(self, r: int, lags: int = 0) -> BoolArray:
        """Rows t whose state change can be paired with actions t+r-lags .. t+r."""
        lo = self.local_t + r - lags
        hi = self.local_t + r
        return self.has_delta & (lo >= 0) & (hi < self.ep_len)

    def motion_mask(self, percentile: float | None) -> BoolArray:
        """Rows at or above the given percentile of motion (all observed rows if None)."""
        if percentile is None or percentile <= 0:
            return self.has_delta.copy()
        if not 0 <= percentile < 100:
            raise ConfigError(f"motion_percentile must lie in [0, 100), got {percentile}")
        thr = float(np.percentile(self.motion[self.has_delta], percentile))
        return self.has_delta & (self.motion >= thr)

    def rows_of(self, episode_mask: BoolArray) -> BoolArray:
        return episode_mask[self.episode]


def build_design(corpus: Corpus) -> ShiftDesign:
    eps = corpus.episodes
    T = np.array([e.n_steps for e in eps], dtype=np.int64)           # actions per episode
    mats = [e.state_matrix(corpus.state_keys) for e in eps]
    Ts = np.array([m.shape[0] for m in mats], dtype=np.int64)        # states per episode
    nd = np.minimum(Ts - 1, T)                                       # observed changes
    actions = np.concatenate([np.asarray(e.actions, dtype=np.float64) for e in eps])
    s_all = np.concatenate(mats)
    n = int(T.sum())
    # Row r of episode e, local step t: its state is s_all[s_start[e] + t] when t < Ts[e].
    episode = np.repeat(np.arange(len(eps), dtype=np.int64), T)
    a_start = np.cumsum(T) - T
    s_start = np.cumsum(Ts) - Ts
    local_t = np.arange(n, dtype=np.int64) - a_start[episode]
    ep_len = T[episode]
    has_delta = local_t < nd[episode]
    src = s_start[episode] + local_t
    states = np.zeros((n, s_all.shape[1]))
    has_state = local_t < Ts[episode]
    states[has_state] = s_all[src[has_state]]
    deltas = np.zeros_like(states)
    deltas[has_delta] = s_all[src[has_delta] + 1] - s_all[src[has_delta]]
    if not has_delta.any():
        raise CorpusError("no episode has an observed state change")
    sd = deltas[has_delta].std(axis=0)
    sd = np.where(sd > 0, sd, 1.0)
    motion = np.linalg.norm(deltas / sd, axis=1)
    motion[~has_delta] = 0.0
    return ShiftDesign(actions=actions, states=states, deltas=deltas, has_delta=has_delta,
                       local_t=local_t, ep_len=ep_len, episode=episode, motion=motion,
                       n_episodes=corpus.n_episodes)
