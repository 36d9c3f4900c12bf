"""The audit's fits from per-shift statistics equal the row-by-row fits they replace: the ridge
fit (in memory and shard by shard) and the gripper's state-conditioned model, each against a
per-shift refit on that shift's own rows kept here as the oracle, on several corpora, shifts,
channels, segments and the sub-frame grid (scores to 1e-9 relative)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from actsync_ros import load
from actsync_ros.core import Corpus, build_design, label_shift
from actsync_ros.core.action_models import group_corpus
from actsync_ros.core.channels import ActionGroup, label_shift_channels
from actsync_ros.core.conditioned import MAX_FEATURES, ConditionedEstimator, _poly, _standardise
from actsync_ros.core.config import AuditConfig
from actsync_ros.core.design import ShiftDesign, action_changes, demo_split, shift_grid
from actsync_ros.core.estimators import RidgeHuberEstimator, huber
from actsync_ros.core.evidence import combine
from actsync_ros.core.finegrid import fine_column
from actsync_ros.core.stats import RidgeParams, fit_design, fit_sharded
from actsync_ros.core.synthetic import synthetic_corpus
from actsync_ros.data import sample_path
from actsync_ros.eval.reference import reference_scores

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


# --- the ridge fit --------------------------------------------------------------------------

def _std(x: np.ndarray, rows: np.ndarray) -> np.ndarray:
    if not rows.any():
        return x - 0.0
    mu, sd = x[rows].mean(axis=0), x[rows].std(axis=0)
    return (x - mu) / np.where(sd > 1e-12, sd, 1.0)


def ridge_oracle(design: ShiftDesign, max_shift: int, p: RidgeParams
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ridge estimator refit on each shift's own rows: the combined scores, the C x S
    component curves, and split 0's held-out loss per episode (C x E x S)."""
    shifts = shift_grid(max_shift)
    moving = design.motion_mask(p.motion_percentile)
    lt, ln = design.local_t, design.ep_len
    min_local = 1 if p.target else 0
    comps, evidence = [], None
    for k in range(p.n_splits):
        train = demo_split(design.n_episodes, p.train_frac, p.seed, k)[design.episode]
        a = _std(action_changes(design) if p.target else design.actions, train)
        y = _std(design.deltas, train & moving)
        cov, usable = [], moving
        if p.state_covariate:
            cov.append(_std(design.states, train))
        if p.velocity:
            usable = moving & (lt >= 1)
            v = np.zeros_like(y)
            v[1:] = y[:-1]
            cov.append(v)
        models = [True] + ([False] if p.submodel else [])   # with covariates, actions only
        curves = np.full((len(models), len(shifts)), np.nan)
        per = np.zeros((len(models), design.n_episodes, len(shifts)))
        for j, r in enumerate(shifts):
            ok = usable & (lt + r - p.action_lags >= min_local) & (lt + r < ln)
            t_rows, v_rows = np.flatnonzero(ok & train), np.flatnonzero(ok & ~train)
            for c, full in enumerate(models):
                def X(rows: np.ndarray, full: bool = full, r: int = int(r), a: np.ndarray = a,
                      cov: list[np.ndarray] = cov) -> np.ndarray:
                    cols = [a[rows + r - lag] for lag in range(p.action_lags + 1)]
                    return np.concatenate(cols + ([m[rows] for m in cov] if full else []),
                                          axis=1)
                width = X(t_rows[:1], True).shape[1]
                if len(t_rows) <= width + 1 or len(v_rows) == 0:
                    per[c, :, j] = np.nan
                    continue
                Xt, Yt = X(t_rows), y[t_rows]
                xm, ym = Xt.mean(axis=0), Yt.mean(axis=0)
                W = np.linalg.solve((Xt - xm).T @ (Xt - xm) + p.alpha * np.eye(Xt.shape[1]),
                                    (Xt - xm).T @ (Yt - ym))
                e = y[v_rows] - ((X(v_rows) - xm) @ W + ym)
                curves[c, j] = huber(e, p.delta)
                q = np.minimum(np.abs(e), p.delta)
                rows_loss = (q * (np.abs(e) - q / 2)).sum(axis=1)
                per[c, :, j] = np.bincount(design.episode[v_rows], weights=rows_loss,
                                           minlength=design.n_episodes)
        comps.append(curves)
        if k == 0:
            evidence = per
    components = np.mean(np.stack(comps), axis=0)
    return combine(components[None])[0], components, evidence


def _arm(c: Corpus) -> Corpus:
    return group_corpus(c, ActionGroup("arm", tuple(range(6)), (), ("robot0_eef_pos",)))


def _sub_frame(c: Corpus) -> Corpus:
    """The state re-gridded half a period after each command (the sub-frame grid's column)."""
    eps = []
    for e in c.episodes:
        s = {k: np.asarray(v, dtype=float) for k, v in e.states.items()}
        sub = {k: np.stack([v, np.vstack([(v[1:] + v[:-1]) / 2, v[-1:]])], axis=1)
               for k, v in s.items()}
        eps.append(dataclasses.replace(e, substates=sub))
    return fine_column(c.with_episodes(eps), 1)


_SYN = label_shift(synthetic_corpus(80, seed=11, min_len=60, max_len=140), 3)
_CORPORA = {
    "synthetic": lambda: _SYN,
    "arm channel of the sample": lambda: _arm(_sample()),
    "arm channel shifted": lambda: _arm(label_shift_channels(_sample(), {tuple(range(6)): -2})),
    "segment": lambda: _SYN.subset(_SYN.episodes[20:61]),
    "sub-frame column": lambda: _sub_frame(_SYN),
}
_PARAMS = {
    "audit default": RidgeParams.from_config(AuditConfig()),
    "target": RidgeParams.from_config(AuditConfig(), "target"),
    "paper": RidgeParams(),
    "lags, state, two splits": RidgeParams(action_lags=2, state_covariate=True, n_splits=2,
                                           velocity_covariate=True, seed=4),
    "no motion cut": RidgeParams(motion_percentile=None, alpha=0.5, delta=0.4),
}


@pytest.mark.parametrize("params", list(_PARAMS), ids=list(_PARAMS))
@pytest.mark.parametrize("corpus", list(_CORPORA), ids=list(_CORPORA))
def test_ridge_scores_from_lagged_statistics_equal_the_per_shift_refit(corpus, params):
    design = build_design(_CORPORA[corpus]())
    p = _PARAMS[params]
    K = 6
    fit = fit_design(design, shift_grid(K), p)
    scores, components, per = ridge_oracle(design, K, p)
    assert np.isfinite(fit.scores_).all()
    assert _rel(fit.scores_, scores) < 1e-9
    assert _rel(fit.components_.ravel(), components.ravel()) < 1e-9
    got = fit.episode_losses_.loss
    held = fit.episode_losses_.held_out
    assert _rel(got[:, held].ravel(), per[:, held].ravel()) < 1e-9
    assert np.all(got[:, ~held] == 0.0)


@pytest.mark.parametrize("params", ["audit default", "target", "lags, state, two splits"])
def test_a_widened_fit_joined_to_the_narrower_one_equals_the_whole_fit(params):
    """A search that widens its range fits only the shifts it adds: joined to the narrower
    fit, the scores, curves and per-episode evidence (training rows included) are those of
    fitting the whole range at once."""
    design = build_design(_CORPORA["synthetic"]())
    p = _PARAMS[params]
    narrow = fit_design(design, shift_grid(3), p)
    joined = fit_design(design, shift_grid(8), p, known=narrow)
    whole = fit_design(design, shift_grid(8), p)
    assert np.array_equal(joined.shifts_, whole.shifts_)
    assert _rel(joined.scores_, whole.scores_) < 1e-9
    assert _rel(joined.components_.ravel(), whole.components_.ravel()) < 1e-9
    assert np.array_equal(joined.component_baselines_, whole.component_baselines_)
    for a, b in ((joined.episode_losses_, whole.episode_losses_),
                 (joined.episode_losses_.complete(), whole.episode_losses_.complete())):
        assert np.array_equal(a.rows, b.rows) and np.array_equal(a.held_out, b.held_out)
        some = b.loss != 0
        assert np.array_equal(a.loss == 0, ~some) and some.any()
        assert _rel(a.loss[some], b.loss[some]) < 1e-9


@pytest.mark.parametrize("corpus", ["synthetic", "segment", "sub-frame column"])
def test_default_ridge_scores_equal_the_reference_implementation(corpus):
    c = _CORPORA[corpus]()
    cfg = AuditConfig(max_shift=8)
    est = RidgeHuberEstimator(**cfg.estimator_params()).fit(build_design(c), 8)
    assert _rel(est.scores_, reference_scores(c, cfg)) < 1e-9


def test_sharded_fit_equals_the_in_memory_fit_and_sends_statistics_only():
    c = _SYN
    p = RidgeParams.from_config(AuditConfig())
    shards = [c.subset(c.episodes[i:i + 20]) for i in range(0, c.n_episodes, 20)]
    sent: list[int] = []

    def run(fn, args):  # type: ignore[no-untyped-def]
        out = [fn(s, *a) for s, a in zip(shards, args)]
        sent.extend(_nbytes(o) for o in out)
        return out

    local = fit_design(build_design(c), shift_grid(10), p)
    sharded = fit_sharded(run, [s.n_episodes for s in shards], shift_grid(10), p)
    assert _rel(sharded.scores_, local.scores_) < 1e-9
    assert _rel(sharded.components_.ravel(), local.components_.ravel()) < 1e-9
    rows_bytes = sum(s.n_samples for s in shards) * 8 * 10 // len(shards)
    assert max(sent) < rows_bytes


def _nbytes(x: object) -> int:
    if isinstance(x, np.ndarray):
        return int(x.nbytes)
    if isinstance(x, (tuple, list)):
        return sum(_nbytes(v) for v in x)
    if dataclasses.is_dataclass(x):
        return sum(_nbytes(getattr(x, f.name)) for f in dataclasses.fields(x))
    return 8
