"""Pseudo-episodes: long recordings cut into pieces when there are too few episodes to split.

The audit scores shifts on demonstrations held out of the fit, so it needs at least
``min_episodes`` of them. A dataset of one long recording (a single teleoperation session
exported as one episode) has none to hold out. Cut into consecutive pieces, each long enough
to hold every shift of the search several times over (at least ``PIECE_RANGES`` times the
range), it can still be split; the report says so, because neighbouring pieces of one recording
are not independent demonstrations.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import numpy as np

from .corpus import Corpus, Episode, FloatArray

__all__ = ["PIECE_RANGES", "MAX_PIECES", "cut_episode", "pseudo_episodes"]

#: the shortest piece, in multiples of the search range K
PIECE_RANGES = 4
#: the most pieces one episode is cut into (longer pieces lose fewer steps at their edges)
MAX_PIECES = 10


def cut_episode(e: Episode, bounds: Sequence[int]) -> list[Episode]:
    """``e`` as consecutive pieces [bounds[i], bounds[i+1]) of its control steps, named
    ``ID[a:b]``; each keeps the state reached after its last step when the episode has it (a
    piece followed by another gets T+1 states). One piece spanning ``e`` is ``e`` itself.
    Unlike `Episode.cut` (a relabelled range that keeps the episode's own state count, as
    writers need), a piece keeps the next piece's first state, so no step's state change is
    lost at a cut."""
    if len(bounds) == 2 and bounds[0] == 0 and bounds[1] == e.n_steps:
        return [e]

    def rows(arrays: Mapping[str, FloatArray], a: int, b: int) -> dict[str, FloatArray]:
        return {k: np.asarray(v)[a:b + 1] for k, v in arrays.items()}

    out = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        out.append(dataclasses.replace(
            e, states=rows(e.states, a, b), actions=e.actions[a:b],
            substates=None if e.substates is None else rows(e.substates, a, b),
            timestamps=None if e.timestamps is None else np.asarray(e.timestamps)[a:b],
            episode_id=f"{e.episode_id or 'episode'}[{a}:{b}]"))
    return out


def pseudo_episodes(corpus: Corpus, min_episodes: int, max_shift: int) -> Corpus:
    """``corpus`` itself when it has ``min_episodes`` or more episodes (or none); else each
    episode cut into pieces of at least ``PIECE_RANGES * max_shift`` steps, with a warning in
    ``meta["warnings"]``. Unchanged when even that gives too few pieces."""
    n = corpus.n_episodes
    if n == 0 or n >= min_episodes:
        return corpus
    shortest = PIECE_RANGES * max(int(max_shift), 1)
    eps: list[Episode] = []
    for e in corpus.episodes:
        k = int(min(MAX_PIECES, e.n_steps // shortest))
        if k < 2:
            eps.append(e)
            continue
        bounds = [int(x) for x in np.linspace(0, e.n_steps, k + 1).round()]
        eps.extend(cut_episode(e, bounds))
    if len(eps) < min_episodes:
        return corpus
    size = min(x.n_steps for x in eps)
    warn = (f"{n} episode(s), fewer than the demo-level split needs ({min_episodes}): cut into "
            f"{len(eps)} pseudo-episodes of {size} or more steps (at least {PIECE_RANGES} x "
            f"the search range {max_shift}) for the split; consecutive pieces of one recording "
            f"are not independent demonstrations, so treat the confidence as optimistic")
    prior = corpus.meta.get("warnings")
    warnings = [*prior] if isinstance(prior, list) else []
    return dataclasses.replace(corpus, episodes=tuple(eps),
                               meta={**corpus.meta, "warnings": [*warnings, warn]})
