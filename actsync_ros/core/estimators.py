"""Shift estimators: each scores every candidate repair shift r (lower is better).

They follow scikit-learn's conventions: keyword parameters stored in ``__init__``, validation
in ``fit``, which returns ``self``; learned attributes end in ``_``:

- ``shifts_``: the searched shifts, ``scores_``: one score per shift (NaN when not finite),
- ``baseline_``: the score of a model that ignores the actions (None if not meaningful), used
  to measure action-state coupling.
"""
from __future__ import annotations

from typing import ClassVar, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from .design import ShiftDesign, make_rng, shift_grid
from .errors import ConfigError
from .evidence import EpisodeLosses
from .stats import RidgeParams, check_fit_params, combine_curves, fit_design, mean_huber

__all__ = ["ShiftEstimator", "RidgeHuberEstimator", "InSampleLagEstimator",
           "CorrelationEstimator", "VoteEstimator", "RandomEstimator", "ESTIMATORS",
           "make_estimator", "huber", "check_fit_params", "combine_curves"]

FloatArray = NDArray[np.float64]


@runtime_checkable
class ShiftEstimator(Protocol):
    name: ClassVar[str]
    shifts_: NDArray[np.int64]
    scores_: FloatArray
    baseline_: float | None

    def fit(self, design: ShiftDesign, max_shift: int) -> ShiftEstimator: ...


def huber(residual: FloatArray, delta: float) -> float:
    """Mean Huber loss over all residual elements."""
    return mean_huber(residual, delta)


def _scale(x: FloatArray) -> tuple[FloatArray, FloatArray]:
    if x.shape[0] == 0:  # no rows to standardise on (e.g. none above the motion cut)
        return np.zeros(x.shape[1:]), np.ones(x.shape[1:])
    mu = x.mean(axis=0)
    sd = x.std(axis=0)
    return mu, np.where(sd > 1e-12, sd, 1.0)


def _features(design: ShiftDesign, a_std: FloatArray, s_std: FloatArray | None,
              rows: NDArray[np.int64], r: int, lags: int,
              v_std: FloatArray | None = None) -> FloatArray:
    """Inputs for delta rows ``rows`` at shift r: a_{t+r}, a_{t+r-1}, ..., optionally s_t and
    the previous state change s_t - s_{t-1}."""
    cols = [a_std[rows + r - lag] for lag in range(lags + 1)]
    if s_std is not None:
        cols.append(s_std[rows])
    if v_std is not None:
        cols.append(v_std[rows])
    return cols[0] if len(cols) == 1 else np.concatenate(cols, axis=1)


class _Base:
    name: ClassVar[str] = ""

    def _check_common(self, design: ShiftDesign, max_shift: int) -> NDArray[np.int64]:
        shifts = shift_grid(max_shift)
        if design.n_rows == 0:
            raise ConfigError("the design has no rows")
        return shifts


class RidgeHuberEstimator(_Base):
    """The paper's default: ridge from shifted actions to next-step state changes, fit on a
    demo-level train split, scored by held-out Huber error on high-motion steps.

    ``action_lags`` and ``state_covariate`` add covariates (earlier actions, the current
    state) without changing the interface; absolute position-target actions need them.
    ``n_splits`` > 1 averages the score over that many seeded demo-level splits.

    ``action_model`` picks what the shifted regressor is (``core/action_models.py``):
    ``delta`` (the actions themselves, the paper's model) or ``target`` (absolute position
    targets: the change of the target a_{t+r} - a_{t+r-1}, always with the previous state
    change as the arm's momentum, no ensemble).
    """

    name: ClassVar[str] = "ridge"
    baseline_: float | None

    def __init__(self, alpha: float = 0.01, delta: float = 1.0, motion_percentile: float = 60.0,
                 train_frac: float = 0.7, seed: int | None = 0, n_splits: int = 1,
                 action_lags: int = 0, state_covariate: bool = False,
                 velocity_covariate: bool = False, ensemble: bool = True,
                 action_model: str = "delta", per_episode: bool = False) -> None:
        self.alpha = alpha
        self.delta = delta
        self.motion_percentile = motion_percentile
        self.train_frac = train_frac
        self.seed = seed
        self.n_splits = n_splits
        self.action_lags = action_lags
        self.state_covariate = state_covariate
        self.velocity_covariate = velocity_covariate
        self.ensemble = ensemble
        self.action_model = action_model
        self.per_episode = per_episode

    def _params(self) -> RidgeParams:
        """The keywords as the ridge fit's checked parameter record."""
        return RidgeParams(alpha=self.alpha, delta=self.delta,
                           motion_percentile=self.motion_percentile,
                           train_frac=self.train_frac, seed=self.seed, n_splits=self.n_splits,
                           action_lags=self.action_lags, state_covariate=self.state_covariate,
                           velocity_covariate=self.velocity_covariate, ensemble=self.ensemble,
                           action_model=self.action_model)

    def _validate(self) -> None:
        self._params()

    def fit(self, design: ShiftDesign, max_shift: int) -> RidgeHuberEstimator:
        params = self._params()
        shifts = self._check_common(design, max_shift)
        fit = fit_design(design, shifts, params)
        self.fit_ = fit
        self.components_ = fit.components_                 # C x S
        self.component_baselines_ = fit.component_baselines_
        self.scores_ = fit.scores_
        self.shifts_ = fit.shifts_
        self.baseline_ = fit.baseline_
        self.episode_losses_: EpisodeLosses | None = (fit.episode_losses_ if self.per_episode
                                                      else None)
        return self


class InSampleLagEstimator(RidgeHuberEstimator):
    """Least-squares lag score fit and scored on the same (motion-filtered) rows: the paper's
    in-sample linear baseline. No split, so it cannot tell a held-out fit from memorisation."""

    name: ClassVar[str] = "insample"

    def fit(self, design: ShiftDesign, max_shift: int) -> InSampleLagEstimator:
        self._validate()
        shifts = self._check_common(design, max_shift)
        moving = design.motion_mask(self.motion_percentile)
        lags = int(self.action_lags)
        a_mu, a_sd = _scale(design.actions)
        a_std = (design.actions - a_mu) / a_sd
        y_mu, y_sd = _scale(design.deltas[moving])
        y_std = (design.deltas - y_mu) / y_sd
        scores = np.full(len(shifts), np.nan)
        for j, r in enumerate(shifts):
            rows = np.flatnonzero(design.pair_mask(int(r), lags) & moving)
            X = _features(design, a_std, None, rows, int(r), lags)
            if len(rows) <= X.shape[1] + 1:
                continue
            X1 = np.column_stack([X, np.ones(len(rows))])
            W, *_ = np.linalg.lstsq(X1, y_std[rows], rcond=None)
            scores[j] = float(np.mean((y_std[rows] - X1 @ W) ** 2))
        rows0 = design.pair_mask(0, lags) & moving
        self.shifts_ = shifts
        self.scores_ = scores
        self.baseline_ = float(np.mean(y_std[rows0] ** 2)) if rows0.any() else None
        return self


def _abs_corr(x: FloatArray, y: FloatArray) -> FloatArray:
    """|Pearson correlation| between every column of x and every column of y."""
    xc = x - x.mean(axis=0)
    yc = y - y.mean(axis=0)
    nx = np.sqrt((xc * xc).sum(axis=0))
    ny = np.sqrt((yc * yc).sum(axis=0))
    denom = np.outer(np.where(nx > 0, nx, np.inf), np.where(ny > 0, ny, np.inf))
    out: FloatArray = np.abs(xc.T @ yc) / denom
    return out


class CorrelationEstimator(_Base):
    """Pooled lag correlation: score(r) = 1 - mean over state dimensions of the largest
    |correlation| with any action dimension at that lag."""

    name: ClassVar[str] = "correlation"

    def __init__(self, motion_percentile: float | None = None) -> None:
        self.motion_percentile = motion_percentile

    def fit(self, design: ShiftDesign, max_shift: int) -> CorrelationEstimator:
        shifts = self._check_common(design, max_shift)
        moving = design.motion_mask(self.motion_percentile)
        scores = np.full(len(shifts), np.nan)
        for j, r in enumerate(shifts):
            rows = np.flatnonzero(design.pair_mask(int(r)) & moving)
            if len(rows) < 3:
                continue
            c = _abs_corr(design.actions[rows + r], design.deltas[rows])
            scores[j] = 1.0 - float(c.max(axis=0).mean())
        self.shifts_, self.scores_, self.baseline_ = shifts, scores, 1.0
        return self


class VoteEstimator(_Base):
    """Per-demonstration correlation vote: each episode picks its best lag by correlation;
    score(r) = 1 - share of episodes voting for r."""

    name: ClassVar[str] = "vote"

    def __init__(self, motion_percentile: float | None = None) -> None:
        self.motion_percentile = motion_percentile

    def fit(self, design: ShiftDesign, max_shift: int) -> VoteEstimator:
        shifts = self._check_common(design, max_shift)
        moving = design.motion_mask(self.motion_percentile)
        votes = np.zeros(len(shifts))
        order = np.argsort(np.abs(shifts), kind="stable")
        for ep in range(design.n_episodes):
            in_ep = design.episode == ep
            best, best_j = -np.inf, -1
            for j in order:
                r = int(shifts[j])
                rows = np.flatnonzero(design.pair_mask(r) & moving & in_ep)
                if len(rows) < 3:
                    continue
                c = float(_abs_corr(design.actions[rows + r], design.deltas[rows])
                          .max(axis=0).mean())
                if c > best:
                    best, best_j = c, int(j)
            if best_j >= 0:
                votes[best_j] += 1
        n = max(votes.sum(), 1.0)
        self.shifts_, self.scores_ = shifts, 1.0 - votes / n
        self.baseline_ = None
        return self


class RandomEstimator(_Base):
    """Uniformly random scores: the chance baseline of the paper's Table II."""

    name: ClassVar[str] = "random"

    def __init__(self, seed: int | None = 0) -> None:
        self.seed = seed

    def fit(self, design: ShiftDesign, max_shift: int) -> RandomEstimator:
        shifts = self._check_common(design, max_shift)
        self.shifts_ = shifts
        self.scores_ = make_rng(self.seed, 99).uniform(size=len(shifts))
        self.baseline_ = None
        return self


ESTIMATORS: dict[str, type[_Base]] = {
    cls.name: cls for cls in (RidgeHuberEstimator, InSampleLagEstimator, CorrelationEstimator,
                              VoteEstimator, RandomEstimator)
}


def make_estimator(name: str, **params: object) -> ShiftEstimator:
    """An estimator by its report name; ``params`` are passed to its constructor."""
    if name not in ESTIMATORS:
        raise ConfigError(f"unknown estimator {name!r}; choose one of {', '.join(ESTIMATORS)}")
    cls = ESTIMATORS[name]
    import inspect

    accepted = set(inspect.signature(cls.__init__).parameters) - {"self"}
    unknown = sorted(set(params) - accepted)
    if unknown:
        raise ConfigError(f"estimator {name!r} does not take parameter(s) {', '.join(unknown)}")
    est: ShiftEstimator = cls(**params)  # type: ignore[assignment]
    return est
