"""Echoes: state dimensions that copy a command instead of measuring the robot.

Some recorders log, as the "state" of a part they cannot measure (a hand without encoders),
the command they last sent; some exporters build the actions from the state after recording
(``a_t = s_{t+1}``). Either way a state dimension equals an action dimension at some lag, to
within float rounding: ``s_t == a_{t-lag}``. Such a pair fits every shift model perfectly at
that lag and says nothing about the robot's timing, so it must not be scored as evidence.

A state dimension is an echo of an action dimension at ``lag`` (``-K..K``) when it equals it on
at least ``ECHO_SHARE`` of the steps where that command changes (steps where the command holds
still are left out: a resting joint matches a resting target by chance). Candidates are screened
on a few hundred evenly spread steps, then checked on every step.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .corpus import Corpus

__all__ = ["Echo", "ECHO_SHARE", "find_echoes", "without_echoes", "echo_entries",
           "echo_note", "only_echoes_reason", "in_channel"]

#: the share of command changes an echo must copy
ECHO_SHARE = 0.9
#: the fewest command changes that can show an echo
_MIN_CHANGES = 20
#: steps per lag the screen compares every state dimension with every action dimension on
_SCREEN = 384
#: float tolerance: relative, and absolute against the command's own scale
_RTOL = 1e-5
_ATOL = 1e-6


class Echo(NamedTuple):
    """State dimension ``state_dim`` (of the corpus's state features side by side) equals
    action dimension ``action_dim`` ``lag`` steps earlier: ``s_t == a_{t-lag}``."""

    state_dim: int
    action_dim: int
    lag: int


class _Stacked(NamedTuple):
    """Every episode's state (features side by side), actions and where each command changes,
    stacked; with each episode's first row and length in the state and action stacks."""

    s: NDArray[np.float64]
    a: NDArray[np.float64]
    changed: NDArray[np.bool_]
    s_start: NDArray[np.int64]
    s_len: NDArray[np.int64]
    a_start: NDArray[np.int64]
    a_len: NDArray[np.int64]


def _stacked(corpus: Corpus) -> _Stacked:
    ss = [e.state_matrix(corpus.state_keys) for e in corpus.episodes]
    aa = [np.asarray(e.actions, dtype=np.float64) for e in corpus.episodes]
    s_len = np.array([len(x) for x in ss], dtype=np.int64)
    a_len = np.array([len(x) for x in aa], dtype=np.int64)
    a = np.concatenate(aa)
    a_start = np.cumsum(a_len) - a_len
    changed = np.zeros(a.shape, dtype=bool)   # a_t != a_(t-1), never at an episode's start
    np.not_equal(a[1:], a[:-1], out=changed[1:])
    changed[a_start[a_len > 0]] = False
    return _Stacked(np.concatenate(ss), a, changed, np.cumsum(s_len) - s_len, s_len, a_start,
                    a_len)


def _aligned(st: _Stacked, lag: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The rows of the stacks that pair s_t with a_{t-lag}, episode after episode: state
    rows and action rows."""
    lo = max(0, lag)
    n = np.maximum(np.minimum(st.s_len, st.a_len + lag) - lo, 0)
    ep = np.repeat(np.arange(len(n)), n)
    within = np.arange(int(n.sum()), dtype=np.int64) - np.repeat(np.cumsum(n) - n, n)
    return st.s_start[ep] + lo + within, st.a_start[ep] + (lo - lag) + within


def _lag_scales(st: _Stacked, abs_a: NDArray[np.float64], max_lag: int
                ) -> dict[int, NDArray[np.float64]]:
    """Per lag in ``-max_lag..max_lag``, the largest magnitude of each action column over the
    action rows that lag pairs (`_aligned`): local rows [max(0, -lag), min(s_len - lag,
    a_len)) of every episode. Rows K <= j < min(s_len - K, a_len) are paired at every lag:
    their maximum is taken once, the few rows near each episode's ends lag by lag."""
    K = int(max_lag)
    a_len, s_len = st.a_len, st.s_len
    ep = np.repeat(np.arange(len(a_len)), a_len)
    j = np.arange(int(a_len.sum()), dtype=np.int64) - np.repeat(st.a_start, a_len)
    core_end = np.maximum(K, np.minimum(s_len - K, a_len))[ep]
    core = (j >= K) & (j < core_end)
    width = abs_a.shape[1]
    body = abs_a[:-1]
    inner = body[core].max(axis=0) if core.any() else np.zeros(width)
    edge = np.flatnonzero(~core)
    je, se, ae, vals = j[edge], s_len[ep[edge]], a_len[ep[edge]], body[edge]
    out: dict[int, NDArray[np.float64]] = {}
    for lag in range(-K, K + 1):
        used = (je >= max(0, -lag)) & (je < np.minimum(se - lag, ae))
        out[lag] = np.maximum(inner, vals[used].max(axis=0)) if used.any() else inner
    return out


def _tolerance(a: NDArray[np.float64], scale: NDArray[np.float64]) -> NDArray[np.float64]:
    """How far a state value may be from the command ``a`` and still equal it."""
    tol: NDArray[np.float64] = _ATOL * scale + _RTOL * np.abs(a)
    return tol


def _close(s: NDArray[np.float64], a: NDArray[np.float64], scale: NDArray[np.float64]
           ) -> NDArray[np.bool_]:
    close: NDArray[np.bool_] = np.abs(s - a) <= _tolerance(a, scale)
    return close


class _Screen(NamedTuple):
    """The screened rows of every lag's aligned pairs, lag after lag: the lags (those with
    any pair), their state and action rows in the stacks, and how many rows each has."""

    lags: NDArray[np.int64]
    s_rows: NDArray[np.int64]
    a_rows: NDArray[np.int64]
    sizes: NDArray[np.int64]


def _screen(st: _Stacked, lags: Sequence[int]) -> _Screen:
    """For each lag, ``_SCREEN`` of its aligned pairs evenly spread (all of them when there
    are fewer): the pairs ``np.linspace(0, total - 1, m)`` truncated to integers picks, found
    for every lag at once without laying out the other pairs. The arithmetic is
    linspace's own (``k * step``, the last exactly ``total - 1``), so the rows are the same;
    they are distinct (the step is 1 or above), as ``np.unique`` of them would leave them."""
    lag = np.asarray(lags, dtype=np.int64)
    lo = np.maximum(lag, 0)
    n = np.maximum(np.minimum(st.s_len[None, :], st.a_len[None, :] + lag[:, None])
                   - lo[:, None], 0)
    total = n.sum(axis=1)
    has = total > 0
    lag, lo, n, total = lag[has], lo[has], n[has], total[has]
    m = np.minimum(total, _SCREEN)
    of = np.repeat(np.arange(len(lag)), m)
    first = np.cumsum(m) - m
    k = np.arange(int(m.sum()), dtype=np.float64) - np.repeat(first, m)
    step = (total - 1) / np.maximum(m - 1, 1)
    rows = (k * step[of]).astype(np.int64)
    last = first + m - 1
    rows[last] = total - 1
    # the episode of each row: one search over every lag's pair counts laid end to end
    # (the rows of lag l offset by the pairs of the lags before it)
    base = np.cumsum(total) - total
    ends = (np.cumsum(n, axis=1) + base[:, None]).ravel()
    flat = np.searchsorted(ends, rows + base[of], side="right")
    ep = flat - of * n.shape[1]
    within = rows - (ends[flat] - base[of] - n.ravel()[flat])
    return _Screen(lag, st.s_start[ep] + lo[of] + within,
                   st.a_start[ep] + (lo[of] - lag[of]) + within, m)


def find_echoes(corpus: Corpus, max_lag: int) -> tuple[Echo, ...]:
    """The state dimensions that echo a command at a lag in ``-max_lag..max_lag``: for each
    echoed state dimension the best-matching command (then the smallest lag). `CorpusError`
    for a corpus the search cannot use (``Corpus.validate``)."""
    if not corpus.episodes:
        return ()
    corpus.validate(max_lag)
    found: dict[int, tuple[float, int, int]] = {}  # state dim -> (-share, |lag|, action dim)
    lags: dict[int, int] = {}
    st = _stacked(corpus)
    abs_a = np.vstack([np.abs(st.a), np.zeros((1, st.a.shape[1]))])
    small = abs_a.max(axis=0) <= 1.0    # columns whose scale is 1 whatever the rows
    scr = _screen(st, sorted(range(-max_lag, max_lag + 1), key=lambda r: (abs(r), -r)))
    if not len(scr.lags):
        return ()
    largest = None if small.all() else _lag_scales(st, abs_a, max_lag)
    plan: list[tuple[int, NDArray[np.float64], tuple[NDArray[np.int64], ...] | None]] = [
        (lag, np.ones(st.a.shape[1]) if largest is None else np.maximum(largest[lag], 1.0), None)
        for lag in scr.lags.tolist()]
    # every lag's screened rows compared in one pass, laid out rows last (long inner loops):
    # dims (state, action, row)
    s_t = np.ascontiguousarray(st.s.T).take(scr.s_rows, axis=1)
    a_t = np.ascontiguousarray(st.a.T).take(scr.a_rows, axis=1)
    scale = np.repeat(np.array([sc for _, sc, _ in plan]), scr.sizes, axis=0).T
    tol = _tolerance(a_t, scale)
    starts = np.cumsum(scr.sizes) - scr.sizes
    counts = np.empty((len(scr.sizes), len(s_t), len(a_t)), dtype=np.int64)
    gap = np.empty_like(a_t)
    for j, s_j in enumerate(s_t):        # _close's test, one state dimension at a time
        np.subtract(s_j[None, :], a_t, out=gap)
        np.abs(gap, out=gap)
        counts[:, j, :] = np.add.reduceat(gap <= tol, starts, axis=1).T
    shares = counts / scr.sizes[:, None, None]
    for (lag, sc, aligned), share_at in zip(plan, shares):
        for j, i in zip(*np.nonzero(share_at >= ECHO_SHARE / 2)):
            if aligned is None:
                aligned = _aligned(st, lag)
            rs, ra = aligned
            m = st.changed[ra, i]
            if m.sum() < _MIN_CHANGES:
                continue
            share = float(_close(st.s[rs[m], j], st.a[ra[m], i], sc[i]).mean())
            key = (-share, abs(lag), int(i))
            if share >= ECHO_SHARE and (int(j) not in found or key < found[int(j)]):
                found[int(j)] = key
                lags[int(j)] = lag
    return tuple(Echo(j, found[j][2], lags[j]) for j in sorted(found))


def without_echoes(corpus: Corpus, echoes: Sequence[Echo]) -> Corpus | None:
    """The corpus with its echoed state dimensions left out, and the commands they copy when
    names say the command's joint has no measured state left; None when no state is left
    (the state is only a copy of the commands)."""
    if not echoes:
        return corpus
    first = corpus.episodes[0]
    widths = [int(np.asarray(first.states[k]).reshape(len(first.states[k]), -1).shape[1])
              for k in corpus.state_keys]
    drop_s = {e.state_dim for e in echoes}
    offsets = np.cumsum([0, *widths])
    cols = {k: [j for j in range(w) if int(offsets[n]) + j not in drop_s]
            for n, (k, w) in enumerate(zip(corpus.state_keys, widths))}
    keys = tuple(k for k in corpus.state_keys if cols[k])
    if not keys:
        return None
    kept_s = [int(offsets[n]) + j for n, k in enumerate(corpus.state_keys) for j in cols[k]]
    width_a = int(first.actions.shape[1])
    s_names, a_names = corpus.meta.get("state_names"), corpus.meta.get("action_names")
    measured = ({s_names[j] for j in kept_s}
                if isinstance(s_names, (list, tuple)) and len(s_names) == int(offsets[-1])
                else None)
    kept_a = list(range(width_a))
    if measured is not None and isinstance(a_names, (list, tuple)) and len(a_names) == width_a:
        echoed = {e.action_dim for e in echoes}
        kept_a = [i for i in kept_a if i not in echoed or a_names[i] in measured]
    if not kept_a:
        return None

    def cut(arrays: Any, lead: int) -> Any:
        """The kept columns of each selected feature (``lead`` leading axes: rows, and the
        sub-steps of ``substates``); other features untouched."""
        if arrays is None:
            return None
        out = {k: v for k, v in arrays.items() if k not in corpus.state_keys}
        for k in keys:
            if k in arrays:
                v = np.asarray(arrays[k])
                out[k] = v.reshape(*v.shape[:lead], -1)[..., cols[k]]
        return out

    eps = tuple(dataclasses.replace(e, states=cut(e.states, 1), actions=e.actions[:, kept_a],
                                    substates=cut(e.substates, 2))
                for e in corpus.episodes)
    meta = dict(corpus.meta)
    for key, names, kept, width in (("state_names", s_names, kept_s, int(offsets[-1])),
                                    ("action_names", a_names, kept_a, width_a)):
        if isinstance(names, (list, tuple)) and len(names) == width:
            meta[key] = tuple(names[i] for i in kept)
        else:
            meta.pop(key, None)
    return dataclasses.replace(corpus, episodes=eps, state_keys=keys, meta=meta)


def echo_entries(echoes: Sequence[Echo]) -> list[dict[str, Any]]:
    """The report's ``echo``: one entry per lag, dimensions in the corpus's own numbering."""
    out = []
    for lag in sorted({e.lag for e in echoes}, key=lambda r: (abs(r), r)):
        same = [e for e in echoes if e.lag == lag]
        out.append({"state_dims": [e.state_dim for e in same],
                    "action_dims": [e.action_dim for e in same], "lag": int(lag)})
    return out


def _copy_of(lag: int) -> str:
    if lag > 0:
        return (f"the command {lag} step(s) earlier (s_t = a_(t-{lag}))")
    if lag < 0:
        return f"the command {-lag} step(s) later (s_t = a_(t+{-lag}))"
    return "the command of the same step (s_t = a_t)"


def echo_note(echoes: Sequence[Echo]) -> str:
    """A reason line for echoes left out of a fit that goes on with the measured state."""
    parts = "; ".join(
        f"state dims {', '.join(map(str, e['state_dims']))} equal {_copy_of(e['lag'])}"
        for e in echo_entries(echoes))
    return (f"echo: {parts}: these dimensions copy the command instead of measuring the robot "
            f"and are left out of the fit")


def only_echoes_reason(echoes: Sequence[Echo]) -> str:
    """The abstain reason of a state made only of echoes."""
    lags = sorted({e.lag for e in echoes}, key=abs)
    later = [r for r in lags if r > 0]
    why = "; ".join(_copy_of(r) for r in lags)
    made = (f", or the actions were made from the state after recording "
            f"(a_t = s_(t+{later[0]})), not logged" if later else "")
    return (f"the state is a copy of the command: every state dimension equals {why}{made}; "
            f"an echo is not a measurement, so there is no timing to audit")


def in_channel(entries: Sequence[dict[str, Any]], name: str, action_dims: Sequence[int],
               state_dims: Sequence[int]) -> list[dict[str, Any]]:
    """A channel's ``echo`` entries renumbered into the whole corpus's dimensions (state dims
    only when the channel names its columns of the single state feature)."""
    return [{"channel": name,
             "state_dims": [state_dims[j] if state_dims else j for j in e["state_dims"]],
             "action_dims": [action_dims[i] for i in e["action_dims"]], "lag": e["lag"]}
            for e in entries]
