"""Deterministic relabelling: repair (r) and injected label shifts (k) are the same operation,
pairing step t with the action at t + offset and trimming steps where that is out of range."""
from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .corpus import Corpus, Episode
from .errors import CorpusError

__all__ = ["Relabel", "relabel_indices", "relabel_episode", "repair", "label_shift",
           "kept_steps", "check_shift_keeps", "relabel_actions", "kept_range"]


class Relabel(NamedTuple):
    keep: NDArray[np.int64]    # step indices kept (states, observations, rewards, ...)
    source: NDArray[np.int64]  # action index each kept step takes its label from


def kept_steps(n_steps: int, offset: int) -> int:
    """How many steps a relabelling by ``offset`` keeps (exact for any integer offset)."""
    return max(0, min(n_steps, n_steps - offset) - max(0, -offset))


def relabel_indices(n_steps: int, offset: int) -> Relabel:
    """Steps t with 0 <= t + offset < n_steps, labelled by a_{t+offset}."""
    offset = int(offset)
    lo = min(max(0, -offset), n_steps)
    t = np.arange(lo, lo + kept_steps(n_steps, offset), dtype=np.int64)
    return Relabel(t, t + offset)


def check_shift_keeps(lengths: Sequence[int], offset: int, what: str = "episodes") -> int:
    """Refuse a relabelling that empties the data or drops more than half of it: a shift
    that long is a typo, not a repair. Returns how many are dropped."""
    n = len(lengths)
    dropped = sum(1 for T in lengths if kept_steps(int(T), int(offset)) == 0)
    if n and dropped == n:
        raise CorpusError(f"a shift of {int(offset):+d} drops all {n} {what} (each is too "
                          f"short for it: the longest has {max(lengths)} steps)")
    if dropped * 2 > n:
        raise CorpusError(f"a shift of {int(offset):+d} drops {dropped} of {n} {what} (too "
                          f"short for it), more than half")
    return dropped


def relabel_episode(ep: Episode, offset: int) -> Episode:
    idx = relabel_indices(ep.n_steps, int(offset))
    if len(idx.keep) == 0:
        raise CorpusError(f"episode {ep.episode_id or '?'} ({ep.n_steps} steps) is too short "
                          f"for a shift of {offset}")
    return ep.cut(int(idx.keep[0]), int(idx.keep[-1]), ep.actions[idx.source])


def repair(corpus: Corpus, shift: int) -> Corpus:
    """Replace each label by a_{t+shift}, keeping the steps where that is valid. Episodes too
    short for the shift are dropped; a shift that drops more than half of them is refused
    (``CorpusError``)."""
    shift = int(shift)
    lengths = [e.n_steps for e in corpus.episodes]
    check_shift_keeps(lengths, shift)
    return corpus.with_episodes([relabel_episode(e, shift) for e, T in zip(corpus.episodes,
                                                                           lengths)
                                 if kept_steps(T, shift) > 0])


def label_shift(corpus: Corpus, k: int) -> Corpus:
    """Inject the contract's label shift k: a_t <- a_{t+k}. Undone by ``repair(., -k)`` up to
    trimming."""
    return repair(corpus, k)


def kept_range(n_steps: int, offsets: NDArray[np.float64]) -> tuple[int, int]:
    """[lo, hi): the steps t whose every source t + offsets[j] (rounded outward for a real
    offset) lies inside an episode of ``n_steps`` steps (lo == hi when none does)."""
    o = np.asarray(offsets, dtype=np.float64)
    lo = max(0, int(np.ceil(-o.min() - 1e-9)))
    hi = n_steps - max(0, int(np.ceil(o.max() - 1e-9)))
    return lo, max(lo, hi)


def relabel_actions(actions: NDArray[np.float64], offsets: NDArray[np.float64]
                    ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Steps kept and their new actions: column j of step t takes a_{t + offsets[j]} (linear
    interpolation for a real offset); kept are the steps where every column's source lies
    inside the episode."""
    a = np.asarray(actions)
    T = int(a.shape[0])
    o = np.asarray(offsets, dtype=np.float64)
    lo, hi = kept_range(T, o)
    keep = np.arange(lo, hi, dtype=np.int64)
    if not keep.size:
        return keep, a[:0].copy()
    if np.all(o == np.round(o)) and np.all(o == o[0]):
        return keep, a[keep + int(o[0])]
    out = np.empty((keep.size, a.shape[1]), dtype=np.float64)
    for j in range(a.shape[1]):
        x = keep + o[j]
        i0 = np.clip(np.floor(x + 1e-9).astype(np.int64), 0, T - 1)
        f = np.clip(x - i0, 0.0, 1.0)
        i1 = np.minimum(i0 + 1, T - 1)
        out[:, j] = (1.0 - f) * a[i0, j] + f * a[i1, j]
    return keep, out.astype(a.dtype) if a.dtype.kind == "f" else out
