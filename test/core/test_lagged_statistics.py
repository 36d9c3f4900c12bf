"""The audit's fits from per-shift statistics equal the row-by-row fits they replace: the
gripper's state-conditioned model against a per-shift refit kept here as the oracle, on
several corpora, shifts and channel layouts (scores to 1e-9 relative)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from actsync_ros import load
from actsync_ros.core import Corpus, build_design, label_shift
from actsync_ros.core.action_models import group_corpus
from actsync_ros.core.channels import ActionGroup, label_shift_channels
from actsync_ros.core.conditioned import MAX_FEATURES, ConditionedEstimator, _poly, _standardise
from actsync_ros.core.design import ShiftDesign, demo_split, shift_grid
from actsync_ros.core.estimators import huber
from actsync_ros.core.synthetic import synthetic_corpus
from actsync_ros.data import sample_path

GRIP = ActionGroup("gripper", (6,), (), ("robot0_gripper_qpos",))


def _held_out_oracle(X: np.ndarray, Y: np.ndarray, train: np.ndarray, alpha: float,
                     delta: float) -> float:
    Xt, Yt = X[train], Y[train]
    if len(Xt) < 3 or not (~train).any():
        return float("nan")
    xm, ym = Xt.mean(axis=0), Yt.mean(axis=0)
    Xc = Xt - xm
    lam = max(alpha, 1e-9) * len(Xt)
    W = np.linalg.solve(Xc.T @ Xc + lam * np.eye(X.shape[1]), Xc.T @ (Yt - ym))
    return huber(Y[~train] - ((X[~train] - xm) @ W + ym), delta)


def conditioned_oracle(design: ShiftDesign, max_shift: int, alpha: float = 0.01,
                       delta: float = 0.3, seed: int = 0, n_splits: int = 1
                       ) -> tuple[np.ndarray, float]:
    """The conditioned model refit on each shift's own rows (the computation it replaces)."""
    da, ds = design.actions.shape[1], design.states.shape[1]
    n_z = 2 * ds
    degree = 2 if (1 + da) * (1 + n_z + n_z * (n_z + 1) // 2) <= MAX_FEATURES else 1
    usable = design.has_delta & (design.local_t >= 1)
    shifts = shift_grid(max_shift)
    curves, bases = [], []
    for k in range(n_splits):
        train = demo_split(design.n_episodes, 0.7, seed, k)[design.episode]
        fit_rows = usable & train
        y = _standardise(design.deltas, fit_rows)
        v = np.zeros_like(y)
        v[1:] = y[:-1]
        s = _standardise(design.states, fit_rows)
        a = _standardise(design.actions, train)
        Z = _poly(np.concatenate([s, v], axis=1), degree)
        scores = np.full(len(shifts), np.nan)
        for j, r in enumerate(shifts):
            ok = usable & (design.local_t + r >= 0) & (design.local_t + r < design.ep_len)
            rows = np.flatnonzero(ok)
            A = np.concatenate([np.ones((len(rows), 1)), a[rows + int(r)]], axis=1)
            X = (A[:, :, None] * Z[rows][:, None, :]).reshape(len(rows), -1)
            scores[j] = _held_out_oracle(X, y[rows], train[rows], alpha, delta)
        rows0 = np.flatnonzero(usable)
        bases.append(_held_out_oracle(Z[rows0], y[rows0], train[rows0], alpha, delta))
        curves.append(scores)
    return np.mean(np.stack(curves), axis=0), float(np.mean(bases))


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    assert np.array_equal(np.isnan(a), np.isnan(b))
    f = np.isfinite(a)
    return float(np.max(np.abs(a[f] - b[f]) / np.abs(b[f]))) if f.any() else 0.0


def _sample() -> Corpus:
    return load(sample_path())


def _synthetic_grip(shift: int) -> Corpus:
    c = synthetic_corpus(60, seed=5, min_len=60, max_len=120)
    c = dataclasses.replace(c, state_keys=("robot0_eef_pos", "robot0_gripper_qpos"))
    return group_corpus(label_shift_channels(c, {(6,): shift}) if shift else c, GRIP)


def _continuous_grip() -> Corpus:
    """A gripper command that changes at every step (a continuous target): no row's shifted
    command equals its own, so every shift is fit on its rows directly."""
    c = synthetic_corpus(40, seed=9, min_len=50, max_len=90)
    rng = np.random.default_rng(3)
    eps = [dataclasses.replace(e, actions=np.concatenate(
        [e.actions[:, :6], e.actions[:, 6:] + 0.1 * rng.normal(size=(e.n_steps, 1))], axis=1))
        for e in c.episodes]
    c = dataclasses.replace(c.with_episodes(eps),
                            state_keys=("robot0_eef_pos", "robot0_gripper_qpos"))
    return group_corpus(c, GRIP)


def _two_dim_command() -> Corpus:
    """Two command dims against the gripper state (the arm's last dim rides along)."""
    c = dataclasses.replace(synthetic_corpus(50, seed=2, min_len=60, max_len=100),
                            state_keys=("robot0_eef_pos", "robot0_gripper_qpos"))
    return group_corpus(label_shift(c, -2), ActionGroup("gripper", (5, 6), (),
                                                        ("robot0_gripper_qpos",)))


@pytest.mark.parametrize("make, max_shift, kw", [
    (lambda: group_corpus(_sample(), GRIP), 10, {}),
    (lambda: group_corpus(label_shift_channels(_sample(), {(6,): 3}), GRIP), 6, {}),
    (lambda: _synthetic_grip(0), 10, {}),
    (lambda: _synthetic_grip(-4), 8, {"n_splits": 2, "seed": 3}),
    (_continuous_grip, 5, {"alpha": 0.1}),
    (_two_dim_command, 4, {"delta": 1.0}),
    (lambda: group_corpus(_sample(), ActionGroup("all", tuple(range(7)))), 3, {}),
])
def test_conditioned_scores_from_statistics_equal_the_per_shift_refit(make, max_shift, kw):
    design = build_design(make())
    est = ConditionedEstimator(**kw).fit(design, max_shift)
    scores, base = conditioned_oracle(design, max_shift, **kw)
    assert np.isfinite(est.scores_).sum() >= len(est.scores_) - 1
    assert _rel(est.scores_, scores) < 1e-9
    assert est.baseline_ is not None and abs(est.baseline_ - base) <= 1e-9 * abs(base)
