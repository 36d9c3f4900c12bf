"""Echoes: state dimensions that copy a command, found at their lag and left out of the fit."""
from __future__ import annotations

import dataclasses

import numpy as np

from actsync_ros.core import Corpus, audit
from actsync_ros.core.echo import Echo, find_echoes, without_echoes
from actsync_ros.core.perturb import label_shift
from actsync_ros.core.synthetic import synthetic_corpus


def _with_copy(c: Corpus, dims: list[int], lag: int, key: str = "copy") -> Corpus:
    """A state feature ``key`` with s_t = a_(t-lag) of the action dims (edges held)."""
    eps = []
    for e in c.episodes:
        a = e.actions[:, dims]
        t = np.clip(np.arange(e.n_steps + 1) - lag, 0, e.n_steps - 1)
        eps.append(dataclasses.replace(e, states={**e.states, key: a[t]}))
    return dataclasses.replace(c, episodes=tuple(eps), state_keys=(*c.state_keys, key))


def test_measured_states_have_no_echo():
    c = synthetic_corpus(30, seed=3)
    assert find_echoes(c, 10) == ()


def test_an_echo_is_found_at_its_lag_of_either_sign_in_the_joint_numbering():
    c = synthetic_corpus(30, seed=4)      # robot0_eef_pos: 3 state dims before the copies
    assert find_echoes(_with_copy(c, [0, 2], 1), 10) == (Echo(3, 0, 1), Echo(4, 2, 1))
    assert find_echoes(_with_copy(c, [1], -2), 10) == (Echo(3, 1, -2),)
    assert find_echoes(_with_copy(c, [1], 12), 10) == ()        # outside the search range


def test_a_command_that_never_changes_is_not_an_echo_of_a_resting_state():
    c = synthetic_corpus(30, seed=5)
    eps = [dataclasses.replace(e, actions=np.hstack([e.actions, np.full((e.n_steps, 1), 0.5)]),
                               states={**e.states, "rest": np.full((e.n_steps + 1, 1), 0.5)})
           for e in c.episodes]
    c = dataclasses.replace(c, episodes=tuple(eps), state_keys=(*c.state_keys, "rest"))
    assert find_echoes(c, 10) == ()


def test_without_echoes_drops_the_copied_columns_of_states_and_substates():
    c = _with_copy(synthetic_corpus(10, seed=6), [0, 1], 1)
    sub = [dataclasses.replace(e, substates={k: np.repeat(np.asarray(v)[:, None], 2, axis=1)
                                             for k, v in e.states.items()})
           for e in c.episodes]
    c = dataclasses.replace(c, episodes=tuple(sub))
    rest = without_echoes(c, find_echoes(c, 10))
    assert rest is not None and rest.state_keys == ("robot0_eef_pos",)
    e = rest.episodes[0]
    assert "copy" not in e.substates and e.substates["robot0_eef_pos"].shape[1:] == (2, 3)
    assert e.actions.shape[1] == 7                 # unnamed: the commands are kept
    only = dataclasses.replace(c, state_keys=("copy",))
    assert without_echoes(only, find_echoes(only, 10)) is None


def test_an_echo_does_not_pull_the_estimate_and_is_reported():
    c = label_shift(synthetic_corpus(80, seed=7), 2)
    plain = audit(c)
    rep = audit(_with_copy(c, [0, 1, 2], 1)).to_dict()
    assert plain.shift == -2
    assert rep["shift"] == plain.shift and rep["confidence"] == round(plain.confidence, 6)
    assert rep["echo"] == [{"state_dims": [3, 4, 5], "action_dims": [0, 1, 2], "lag": 1}]


def test_the_screen_picks_linspaces_rows_of_every_lag_in_one_pass():
    """The screened pairs are those ``np.linspace`` spreads over each lag's aligned pairs,
    for episodes short and long, empty lags left out."""
    from actsync_ros.core.echo import _SCREEN, _screen, _Stacked

    rng = np.random.default_rng(0)
    for trial in range(40):
        n_eps = int(rng.integers(1, 9))
        a_len = rng.integers(0 if trial % 3 else 1, 400 if trial % 2 else 40, n_eps)
        s_len = a_len + rng.integers(0, 2, n_eps)
        st = _Stacked(np.zeros((int(s_len.sum()), 1)), np.zeros((int(a_len.sum()), 1)),
                      np.zeros((int(a_len.sum()), 1), dtype=bool), np.cumsum(s_len) - s_len,
                      s_len, np.cumsum(a_len) - a_len, a_len)
        lags = sorted(range(-12, 13), key=lambda r: (abs(r), -r))
        got = _screen(st, lags)
        want_lags, want_s, want_a, want_n = [], [], [], []
        for lag in lags:
            lo = max(0, lag)
            n = np.maximum(np.minimum(s_len, a_len + lag) - lo, 0)
            total = int(n.sum())
            if total == 0:
                continue
            rows = np.unique(np.linspace(0, total - 1, min(total, _SCREEN)).astype(np.int64))
            cum = np.cumsum(n)
            ep = np.searchsorted(cum, rows, side="right")
            within = rows - (cum[ep] - n[ep])
            want_lags.append(lag)
            want_s.append(st.s_start[ep] + lo + within)
            want_a.append(st.a_start[ep] + (lo - lag) + within)
            want_n.append(len(rows))
        assert got.lags.tolist() == want_lags
        assert got.sizes.tolist() == want_n
        if want_n:
            assert np.array_equal(got.s_rows, np.concatenate(want_s))
            assert np.array_equal(got.a_rows, np.concatenate(want_a))
