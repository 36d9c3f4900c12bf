"""Perturbations for tests and experiments: negative controls, noise, non-integer delays,
session mixing. All are deterministic given a ``numpy.random.Generator``."""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from .corpus import Corpus, Episode
from .errors import ConfigError, CorpusError
from .repair import label_shift

__all__ = ["label_shift", "circular_shift", "reverse_actions", "action_noise",
           "fractional_delay", "jittered_delay", "mix_sessions"]


def _replace_actions(ep: Episode, actions: NDArray[np.float64]) -> Episode:
    return replace(ep, actions=actions)


def circular_shift(corpus: Corpus, rng: np.random.Generator, min_shift: int = 8) -> Corpus:
    """Rotate each episode's actions by a random c in [min_shift, T - min_shift): keeps every
    action but breaks its timing. A negative control: the audit must not repair it."""
    out = []
    for e in corpus.episodes:
        T = e.n_steps
        c = int(rng.integers(min_shift, max(min_shift + 1, T - min_shift)))
        out.append(_replace_actions(e, np.roll(e.actions, c, axis=0)))
    return corpus.with_episodes(out)


def reverse_actions(corpus: Corpus) -> Corpus:
    """Time-reversed actions within each episode: a marginal-preserving negative control."""
    return corpus.with_episodes([_replace_actions(e, e.actions[::-1].copy())
                                 for e in corpus.episodes])


def action_noise(corpus: Corpus, scale: float, rng: np.random.Generator) -> Corpus:
    """Add Gaussian noise of ``scale`` times each action dimension's corpus std."""
    sd = np.concatenate([e.actions for e in corpus.episodes]).std(axis=0)
    return corpus.with_episodes([
        _replace_actions(e, e.actions + rng.normal(size=e.actions.shape) * scale * sd)
        for e in corpus.episodes])


def _delay_episode(ep: Episode, offsets: NDArray[np.float64]) -> Episode | None:
    """a'_t = a(t + offsets[t]) by linear interpolation, trimming out-of-range steps."""
    T = ep.n_steps
    src = np.arange(T) + offsets
    ok = np.flatnonzero((src >= 0) & (src <= T - 1))
    if len(ok) < 2:
        return None
    lo, hi = int(ok[0]), int(ok[-1])
    keep = np.arange(lo, hi + 1)
    s = np.clip(src[keep], 0, T - 1)
    i0 = np.floor(s).astype(np.int64)
    i1 = np.minimum(i0 + 1, T - 1)
    w = (s - i0)[:, None]
    return ep.cut(lo, hi, (1 - w) * ep.actions[i0] + w * ep.actions[i1])


def _kept(corpus: Corpus, eps: list[Episode | None], what: str) -> Corpus:
    """The delayed corpus; like a label shift, a delay that drops all episodes or more than
    half of them (too short for it) is refused."""
    kept = [e for e in eps if e is not None]
    n, dropped = len(eps), len(eps) - len(kept)
    if n and dropped * 2 > n:
        raise CorpusError(f"{what} drops {dropped} of {n} episodes (too short for it)")
    return corpus.with_episodes(kept)


def fractional_delay(corpus: Corpus, delay: float) -> Corpus:
    """A label shift by a non-integer number of frames (interpolated actions)."""
    eps = [_delay_episode(e, np.full(e.n_steps, float(delay))) for e in corpus.episodes]
    return _kept(corpus, eps, f"a delay of {float(delay):+g} frames")


def jittered_delay(corpus: Corpus, mean: float, amplitude: float, rng: np.random.Generator,
                   kind: str = "sine", period_steps: float = 40.0) -> Corpus:
    """A time-varying label shift around ``mean`` frames: sinusoidal (random phase) or a slow
    random walk, with peak deviation ``amplitude``."""
    if kind not in ("sine", "random"):
        raise ConfigError(f"kind must be 'sine' or 'random', got {kind!r}")
    eps: list[Episode | None] = []
    for e in corpus.episodes:
        t = np.arange(e.n_steps, dtype=np.float64)
        if kind == "sine":
            dev = np.sin(2 * np.pi * t / period_steps + rng.uniform(0, 2 * np.pi))
        else:
            walk = np.cumsum(rng.normal(size=e.n_steps))
            kernel = np.ones(int(max(period_steps // 4, 1)))
            walk = np.convolve(walk - walk.mean(), kernel / kernel.size, mode="same")
            dev = walk / max(np.abs(walk).max(), 1e-12)
        eps.append(_delay_episode(e, mean + amplitude * dev))
    return _kept(corpus, eps, f"a delay of {mean:+g} ± {amplitude:g} frames")


def mix_sessions(parts: Mapping[str, Corpus]) -> Corpus:
    """Concatenate corpora as named sessions of one corpus."""
    if not parts:
        raise ConfigError("mix_sessions needs at least one part")
    first = next(iter(parts.values()))
    eps = []
    for sid, c in parts.items():
        for e in c.episodes:
            eps.append(replace(e, episode_id=f"{sid}/{e.episode_id}", session=sid))
    return first.with_episodes(eps)
