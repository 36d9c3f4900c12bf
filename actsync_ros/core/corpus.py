"""The typed corpus model: episodes of state features and actions."""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from .errors import CorpusError

__all__ = ["Episode", "Corpus"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Episode:
    """One demonstration.

    ``states`` maps a feature name to an array of shape ``(T_s, d)`` holding s_0..s_{T_s-1};
    ``actions`` has shape ``(T, d_a)``, one per control step. Usually ``T_s == T + 1`` (the last
    state is the one reached after the final action); ``T_s == T`` is accepted, in which case the
    final action has no observed state change. ``timestamps`` (seconds, length T), when known,
    are the control-step times.

    ``substates``, when the state was sampled faster than the commands (bags, the live
    node), maps a feature name to an array of shape ``(T_s, n_sub, d)``: the same feature
    re-gridded at ``j / n_sub`` of a control period after each step (``[:, 0]`` equals
    ``states``). The audit searches the latency on that finer grid.

    An episode is changed only through ``dataclasses.replace`` or :meth:`cut` (which keep
    every field they are not told to change), never rebuilt field by field: a rebuild that
    forgets ``substates`` loses the finer grid without a word.
    """

    states: Mapping[str, FloatArray]
    actions: FloatArray
    episode_id: str = ""
    session: str = "default"
    timestamps: FloatArray | None = None
    substates: Mapping[str, FloatArray] | None = None

    @property
    def n_steps(self) -> int:
        return int(self.actions.shape[0])

    @property
    def n_deltas(self) -> int:
        """Number of control steps t with an observed state change s_{t+1} - s_t."""
        first = next(iter(self.states.values()))
        return int(min(first.shape[0] - 1, self.n_steps))

    def cut(self, lo: int, hi: int, actions: FloatArray) -> Episode:
        """Control steps ``lo..hi`` (inclusive) labelled with ``actions`` (one row per step):
        states and substates keep the rows those steps see (through ``hi + 1`` where the
        episode holds the state after its final action), timestamps those of the steps, and
        every other field is kept."""
        n = self.n_steps

        def rows(v: FloatArray) -> FloatArray:
            v = np.asarray(v)
            return v[lo:hi + 2 if v.shape[0] > n else hi + 1]

        return replace(
            self, states={k: rows(v) for k, v in self.states.items()}, actions=actions,
            timestamps=None if self.timestamps is None else np.asarray(self.timestamps)[lo:hi + 1],
            substates=None if self.substates is None
            else {k: rows(v) for k, v in self.substates.items()})

    def state_matrix(self, keys: Sequence[str]) -> FloatArray:
        """The selected state features side by side, shape ``(T_s, sum d)``."""
        cols = []
        for k in keys:
            if k not in self.states:
                raise CorpusError(
                    f"episode {self.episode_id or '?'} has no state feature {k!r} "
                    f"(available: {', '.join(sorted(self.states))})")
            v = np.asarray(self.states[k], dtype=np.float64)
            cols.append(v.reshape(v.shape[0], -1))
        return np.concatenate(cols, axis=1)


@dataclass(frozen=True)
class Corpus:
    """A list of episodes audited together.

    ``state_keys`` names the features the audit regresses on; ``period_s`` is the control
    period when known; ``inputs`` lists the files the corpus was read from.

    A corpus has at least one episode, except when a reader read its inputs fine but found
    nothing usable in them: then ``meta["unusable"]`` lists why (one line per input) and the
    audit abstains with those reasons.
    """

    episodes: tuple[Episode, ...]
    state_keys: tuple[str, ...]
    period_s: float | None = None
    inputs: tuple[str, ...] = ()
    meta: Mapping[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.episodes and not self.meta.get("unusable"):
            raise CorpusError("the corpus has no episodes")
        if not self.state_keys:
            raise CorpusError("no state features selected")
        if not self.episodes:
            return
        dims = {e.actions.shape[1] if e.actions.ndim == 2 else -1 for e in self.episodes}
        if len(dims) != 1 or -1 in dims:
            raise CorpusError(f"episodes disagree on the action dimension: {sorted(dims)}")

    @property
    def n_episodes(self) -> int:
        return len(self.episodes)

    @property
    def n_samples(self) -> int:
        return int(sum(e.n_steps for e in self.episodes))

    @property
    def sessions(self) -> tuple[str, ...]:
        seen: dict[str, None] = {}
        for e in self.episodes:
            seen.setdefault(e.session, None)
        return tuple(seen)

    def subset(self, episodes: Sequence[Episode]) -> Corpus:
        return Corpus(tuple(episodes), self.state_keys, self.period_s, self.inputs, self.meta)

    def with_episodes(self, episodes: Sequence[Episode]) -> Corpus:
        return self.subset(episodes)

    def by_session(self) -> dict[str, Corpus]:
        out: dict[str, list[Episode]] = {}
        for e in self.episodes:
            out.setdefault(e.session, []).append(e)
        return {s: self.subset(eps) for s, eps in out.items()}

    def validate(self, max_shift: int) -> None:
        """Refuse corpora the search cannot use: NaN/inf values or episodes shorter than K."""
        if not self.episodes:
            return
        self._check_shapes()
        for e in self.episodes:
            if e.n_deltas <= max_shift:
                raise CorpusError(
                    f"episode {e.episode_id or '?'} has {e.n_deltas} usable steps, not more "
                    f"than the maximum shift {max_shift}: lower --max-shift or drop short "
                    f"episodes")
        if not np.isfinite(np.concatenate([e.actions for e in self.episodes])).all():
            bad = next(e for e in self.episodes if not np.isfinite(e.actions).all())
            raise CorpusError(f"episode {bad.episode_id or '?'}: actions contain NaN or inf "
                              f"values")
        for k in self.state_keys:
            for e in self.episodes:
                if k not in e.states:
                    e.state_matrix(self.state_keys)  # raises, naming what is there
            values = np.concatenate([np.ravel(e.states[k]) for e in self.episodes])
            if not np.isfinite(values).all():
                bad = next(e for e in self.episodes if not np.isfinite(e.states[k]).all())
                raise CorpusError(f"episode {bad.episode_id or '?'}: state feature {k} "
                                  f"contains NaN or inf values")

    def _check_shapes(self) -> None:
        """Numeric actions (T, d >= 1); every selected state feature present in every episode,
        numeric, one or more rows, and of one width across the corpus."""
        widths: dict[str, int] = {}
        for e in self.episodes:
            eid = e.episode_id or "?"
            a = np.asarray(e.actions)
            if a.dtype.kind not in "biuf" or a.ndim != 2 or a.shape[1] == 0:
                raise CorpusError(f"episode {eid}: actions must be a numeric (T, d) array with "
                                  f"d >= 1, got {a.dtype} of shape {a.shape}")
            for k in self.state_keys:
                if k not in e.states:
                    e.state_matrix(self.state_keys)  # raises, naming what is there
                v = np.asarray(e.states[k])
                if v.dtype.kind not in "biuf" or v.ndim == 0 or v.shape[0] == 0 or v.size == 0:
                    raise CorpusError(f"episode {eid}: state feature {k} must be a numeric "
                                      f"array with one row per step, got {v.dtype} of shape "
                                      f"{v.shape}")
                width = v.size // v.shape[0]
                if widths.setdefault(k, width) != width:
                    raise CorpusError(f"episode {eid}: state feature {k} has width {width}, "
                                      f"earlier episodes have {widths[k]}")


def make_corpus(episodes: Sequence[Episode], state_keys: Sequence[str],
                period_s: float | None = None, inputs: Sequence[str] = ()) -> Corpus:
    """Convenience constructor with list arguments."""
    return Corpus(tuple(episodes), tuple(state_keys), period_s, tuple(inputs))
