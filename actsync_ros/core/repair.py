"""Deterministic relabelling: repair (r) and injected label shifts (k) are the same operation,
pairing step t with the action at t + offset and trimming steps where that is out of range."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .corpus import Corpus, Episode
from .errors import CorpusError

__all__ = ["Relabel", "relabel_indices", "relabel_episode", "repair", "label_shift"]


class Relabel(NamedTuple):
    keep: NDArray[np.int64]    # step indices kept (states, observations, rewards, ...)
    source: NDArray[np.int64]  # action index each kept step takes its label from


def relabel_indices(n_steps: int, offset: int) -> Relabel:
    """Steps t with 0 <= t + offset < n_steps, labelled by a_{t+offset}."""
    t = np.arange(max(0, -offset), min(n_steps, n_steps - offset), dtype=np.int64)
    return Relabel(t, t + offset)


def relabel_episode(ep: Episode, offset: int) -> Episode:
    idx = relabel_indices(ep.n_steps, int(offset))
    if len(idx.keep) == 0:
        raise CorpusError(f"episode {ep.episode_id or '?'} ({ep.n_steps} steps) is too short "
                          f"for a shift of {offset}")
    lo, hi = int(idx.keep[0]), int(idx.keep[-1])
    states = {}
    for k, v in ep.states.items():
        end = hi + 2 if v.shape[0] > ep.n_steps else hi + 1
        states[k] = v[lo:end]
    ts = None if ep.timestamps is None else ep.timestamps[idx.keep]
    return Episode(states=states, actions=ep.actions[idx.source], episode_id=ep.episode_id,
                   session=ep.session, timestamps=ts)


def repair(corpus: Corpus, shift: int) -> Corpus:
    """Replace each label by a_{t+shift}, keeping the steps where that is valid."""
    return corpus.with_episodes([relabel_episode(e, shift) for e in corpus.episodes])


def label_shift(corpus: Corpus, k: int) -> Corpus:
    """Inject the contract's label shift k: a_t <- a_{t+k}. Undone by ``repair(., -k)`` up to
    trimming."""
    return repair(corpus, k)
