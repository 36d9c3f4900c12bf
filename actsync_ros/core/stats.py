"""The one ridge fit of the audit, from per-shift statistics, in memory or shard by shard.

For a shift r the ridge fit from [shifted actions, covariates] to the state change needs
only sums over its valid training rows: the Gram matrix and sums of
X = [a_{t+r}, .., a_{t+r-lags}, covariates z_t, target y_t]. `gram` gets them for every shift
in one pass over a shard's rows: the covariates' and target's block is the same for every
shift less the few rows a shift leaves without a pair (prefix to every shift), and the
shifted actions' blocks are lagged products of the training rows' actions with themselves and
with [z, y] (one gather of the shifted actions per shift, a zero row where unpaired). Then
(2K+1) small solves (`_solve`), and the held-out Huber loss of each shift, per episode
(`huber`), which is O(K N d).

Every quantity is a sum over rows, so the same fit runs on one design in memory
(`fit_design`, what `RidgeHuberEstimator` and the audit use) or shard by shard where the
files are (`fit_sharded`, what ``engine/`` drives through a caller's ``run(fn, args)``),
with only these statistics travelling (kilobytes per shard):

1. ``maxima``: per column, the largest magnitude (what the design's unit taming decides on);
2. ``delta_moments``: count, mean and squared deviations of the observed state changes
   (their standard deviation scales the motion values);
3. ``motion_summary``, ``motion_cells``, ``motion_values``: the motion percentile of the
   whole corpus, exactly (the two order statistics numpy's percentile interpolates
   between, found by histogram rounds that narrow the range until few values are left,
   which then travel; one scalar per step never has to);
4. ``train_moments``: per column moments of the training rows (the standardisation);
5. ``gram``: per shift, the Gram matrix and sums over the valid training rows (p x p);
6. ``huber``: per shift and episode, the Huber loss summed over the valid held-out rows.

The in-memory fit is the sharded one on a single shard (its design already built, its
motion cut numpy's percentile); any sharding gives the same result to floating-point
noise (sums taken in another order). The demo-level split is taken over the corpus's
episodes in collection order (`demo_split`), so it does not depend on the sharding either.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import reduce
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .config import AuditConfig
from .corpus import Corpus
from .design import (ShiftDesign, action_changes, build_design, column_maxima, demo_split,
                     tame_exponents)
from .errors import ConfigError, CorpusError
from .evidence import EpisodeLosses, combine

__all__ = ["Moments", "FitSpec", "Standard", "Solution", "RidgeParams", "RidgeFit", "ShardFit",
           "fit_sharded", "fit_design", "maxima", "delta_moments", "motion_values",
           "train_moments", "gram", "huber", "training_losses", "percentile_of",
           "percentile_exact", "motion_summary", "motion_cells", "motion_between", "RunShards",
           "mean_huber", "combine_curves", "check_fit_params", "merge_all"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

#: ``run(fn, args)``: for shard i, ``fn(shard_i, *args[i])``, results in shard order; a shard
#: is a corpus (built into a design where it runs) or a design already built
RunShards = Callable[[Callable[..., Any], Sequence[tuple[Any, ...]]], list[Any]]


# --- parameters -------------------------------------------------------------------------

def check_fit_params(alpha: float, delta: float, n_splits: int) -> None:
    """The parameters every split-and-score estimator shares: ridge ``alpha`` >= 0, Huber
    ``delta`` > 0, at least one split."""
    if not alpha >= 0:
        raise ConfigError(f"alpha must be >= 0, got {alpha}")
    if not delta > 0:
        raise ConfigError(f"delta must be > 0, got {delta}")
    if int(n_splits) < 1:
        raise ConfigError(f"n_splits must be >= 1, got {n_splits}")


@dataclass(frozen=True)
class RidgeParams:
    """The ridge fit's parameters, checked once when built (`from_config` takes them from an
    `AuditConfig`; the defaults are `RidgeHuberEstimator`'s keywords)."""

    alpha: float = 0.01                 # ridge penalty on standardised inputs
    delta: float = 1.0                  # Huber delta on standardised state changes
    motion_percentile: float | None = 60.0  # keep steps at or above it (None/0: every step)
    train_frac: float = 0.7             # demo-level train share
    seed: int | None = 0                # seed of the demo-level splits
    n_splits: int = 1                   # held-out scores averaged over this many splits
    action_lags: int = 0                # earlier actions a_{t+r-1..} as covariates
    state_covariate: bool = False       # the current state s_t as a covariate
    velocity_covariate: bool = False    # the previous state change as a covariate
    ensemble: bool = True               # with it: averaged with the actions-only model
    action_model: str = "delta"         # delta | target (core/action_models.py)

    def __post_init__(self) -> None:
        check_fit_params(self.alpha, self.delta, self.n_splits)
        if int(self.action_lags) < 0:
            raise ConfigError(f"action_lags must be >= 0, got {self.action_lags}")
        if self.action_model not in ("delta", "target"):
            raise ConfigError(f"action_model must be delta or target, got {self.action_model!r}")
        pct = self.motion_percentile
        if pct is not None and float(pct) > 0 and not float(pct) < 100:
            raise ConfigError(f"motion_percentile must lie in [0, 100), got {pct}")
        if not 0.0 < float(self.train_frac) < 1.0:
            raise ConfigError(f"train_frac must lie strictly between 0 and 1, got "
                              f"{self.train_frac}")
        for name in ("alpha", "delta", "train_frac"):
            object.__setattr__(self, name, float(getattr(self, name)))
        for name in ("n_splits", "action_lags"):
            object.__setattr__(self, name, int(getattr(self, name)))

    @classmethod
    def from_config(cls, config: AuditConfig, action_model: str = "delta") -> RidgeParams:
        """The ridge parameters of an audit configuration, under one action model."""
        return cls(alpha=config.alpha, delta=config.huber_delta,
                   motion_percentile=config.motion_percentile, train_frac=config.train_frac,
                   seed=config.seed, n_splits=config.n_splits,
                   action_lags=config.action_lags, state_covariate=config.state_covariate,
                   velocity_covariate=config.velocity_covariate, ensemble=config.ensemble,
                   action_model="target" if action_model == "target" else "delta")

    @property
    def target(self) -> bool:
        return self.action_model == "target"

    @property
    def velocity(self) -> bool:
        """Whether the previous state change is a covariate (always under ``target``)."""
        return self.velocity_covariate or self.target

    @property
    def submodel(self) -> bool:
        """Whether the actions-only sub-model is scored beside the full model."""
        return self.velocity_covariate and self.ensemble and not self.target


def _params_of(params: RidgeParams | dict[str, Any]) -> RidgeParams:
    if isinstance(params, RidgeParams):
        return params
    known = {f.name for f in dataclasses.fields(RidgeParams)}
    unknown = sorted(set(params) - known)
    if unknown:
        raise ConfigError(f"the ridge fit does not take parameter(s) {', '.join(unknown)}")
    return RidgeParams(**params)


# --- losses -----------------------------------------------------------------------------

def _row_sums(x: FloatArray) -> FloatArray:
    """Sums over the last axis: einsum's loop, several times faster than ``sum(axis=-1)`` on
    the narrow rows here (a dozen columns)."""
    out: FloatArray = np.einsum("...j->...", x)
    return out


def _huber_sum(e: FloatArray, delta: float) -> FloatArray:
    """Huber loss summed over the last axis: with q = min(|e|, delta), q * (|e| - q / 2)."""
    a = np.abs(e)
    q = np.minimum(a, delta)
    a -= 0.5 * q
    a *= q
    return _row_sums(a)


def _huber_rows_inplace(e: FloatArray, delta: float) -> FloatArray:
    """``_huber_sum`` of a scratch array, overwriting it (one temporary fewer)."""
    np.abs(e, out=e)
    q = np.minimum(e, delta)
    q *= 0.5
    e -= q
    q *= 2.0
    e *= q
    return _row_sums(e)


def mean_huber(residual: FloatArray, delta: float) -> float:
    """Mean Huber loss over all residual elements."""
    return float(_huber_sum(np.asarray(residual, dtype=np.float64), delta).sum() / residual.size)


def combine_curves(curves: FloatArray) -> FloatArray:
    """One score curve from several models' curves: each divided by its lowest finite value
    (so each counts as relative excess loss), then averaged. A single curve is returned as is."""
    out: FloatArray = combine(np.asarray(curves, dtype=np.float64)[None])[0]
    return out


def _valid_rows(design: ShiftDesign, rows: IntArray, shifts: IntArray, lags: int,
                min_local: int) -> BoolArray:
    """S x N: whether a_{t+r-lags} .. a_{t+r} all lie inside row t's episode (and at or after
    local step ``min_local``)."""
    t = design.local_t[rows]
    lowest = (min_local + lags) - t                 # the shifts row t admits, per row
    highest = design.ep_len[rows] - 1 - t
    r = shifts[:, None]
    out: BoolArray = (r >= lowest[None, :]) & (r <= highest[None, :])
    return out


# --- records ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Moments:
    """Count, mean and summed squared deviations per column; shards merge exactly (Chan)."""

    n: int
    mean: FloatArray
    m2: FloatArray

    @classmethod
    def of(cls, x: FloatArray) -> Moments:
        d = x.shape[1] if x.ndim == 2 else 0
        if x.shape[0] == 0:
            return cls(0, np.zeros(d), np.zeros(d))
        mu = x.mean(axis=0)
        dev = x - mu
        return cls(int(x.shape[0]), mu, (dev * dev).sum(axis=0))

    def merge(self, other: Moments) -> Moments:
        if other.n == 0:
            return self
        if self.n == 0:
            return other
        n = self.n + other.n
        d = other.mean - self.mean
        mean = self.mean + d * (other.n / n)
        m2 = self.m2 + other.m2 + d * d * (self.n * other.n / n)
        return Moments(n, mean, m2)

    def std(self) -> FloatArray:
        out: FloatArray = np.sqrt(self.m2 / self.n) if self.n else np.zeros_like(self.m2)
        return out

    def scale(self) -> tuple[FloatArray, FloatArray]:
        """What the estimator standardises with: the mean and the standard deviation (1 where
        it is below 1e-12; zeros and ones when there are no rows)."""
        if self.n == 0:
            return np.zeros_like(self.mean), np.ones_like(self.mean)
        sd = self.std()
        return self.mean, np.where(sd > 1e-12, sd, 1.0)


def merge_all(parts: Sequence[Moments]) -> Moments:
    return reduce(Moments.merge, parts)


@dataclass(frozen=True)
class FitSpec:
    """What one fit of the ridge estimator needs on every shard, apart from its split."""

    shifts: IntArray
    exponents: tuple[IntArray, IntArray] | None   # unit taming of actions, states (None:
    motion_sd: FloatArray | None                  # the shard is a design already built)
    threshold: float | None                   # motion cut (None: every observed step)
    target: bool                              # action model target: a_t - a_{t-1}
    lags: int
    state_covariate: bool
    velocity: bool                            # the previous state change as a covariate
    submodel: bool                            # also the actions-only sub-model


@dataclass(frozen=True)
class Standard:
    a_mu: FloatArray
    a_sd: FloatArray
    s_mu: FloatArray | None
    s_sd: FloatArray | None
    y_mu: FloatArray
    y_sd: FloatArray


@dataclass(frozen=True)
class Solution:
    ok: BoolArray
    W: FloatArray          # S x p x dy
    c0: FloatArray         # S x dy
    Wa: FloatArray | None
    c0a: FloatArray | None
    W0: FloatArray | None  # the coupling baseline (covariates only)
    zm0: FloatArray | None
    ym0: FloatArray | None


@dataclass(frozen=True)
class RidgeFit:
    """The ridge fit of every shift: what `RidgeHuberEstimator.fit` leaves (the same names),
    in memory or shard by shard. ``components_``: C x S score curves (the full model, and the
    actions-only sub-model with the ensemble); ``component_baselines_``: each model without
    the actions; ``episode_losses_``: per episode and shift, the held-out losses (with the
    training rows' on request, in memory)."""

    shifts_: IntArray
    scores_: FloatArray
    components_: FloatArray
    component_baselines_: FloatArray
    baseline_: float | None
    n_pairs: int
    episode_losses_: EpisodeLosses | None = None

    def gains_at(self, shift: int) -> list[float | None]:
        """Per model, the held-out gain over its action-blind baseline at ``shift``:
        1 - score / baseline (None where either is not finite)."""
        j = int(np.flatnonzero(self.shifts_ == shift)[0])
        return [float(1.0 - c[j] / b) if np.isfinite(c[j]) and np.isfinite(b) and b > 0
                else None for c, b in zip(self.components_, self.component_baselines_)]

    def coupling_at(self, shift: int) -> float | None:
        """Action-state coupling at ``shift``: the best gain any of the models shows."""
        return max((g for g in self.gains_at(shift) if g is not None), default=None)

    def explained_at(self, shift: int) -> float | None:
        """The full model's gain at ``shift`` (over the arm's own motion when the previous
        state change is a covariate): what the ``auto`` action model ranks by."""
        gains = self.gains_at(shift)
        return gains[0] if gains else None


#: the name the sharded engine's fit had
ShardFit = RidgeFit


# --- per-shard passes (pure functions of one shard and small arguments) -----------------

def maxima(corpus: Corpus) -> tuple[FloatArray, FloatArray]:
    return column_maxima(corpus)


def _design(corpus: Corpus, exponents: tuple[IntArray, IntArray],
            motion_sd: FloatArray | None) -> ShiftDesign:
    return build_design(corpus, exponents=exponents,
                        motion_sd=np.ones(1) if motion_sd is None else motion_sd,
                        require_delta=False)


def _design_of(shard: Corpus | ShiftDesign, spec: FitSpec) -> ShiftDesign:
    """A shard's design: built where it runs, with the whole corpus's taming and motion
    scale, or the design itself when the fit is in memory."""
    if isinstance(shard, ShiftDesign):
        return shard
    if spec.exponents is None:
        raise ConfigError("a corpus shard needs the corpus's unit taming (FitSpec.exponents)")
    return _design(shard, spec.exponents, spec.motion_sd)


def delta_moments(corpus: Corpus, exponents: tuple[IntArray, IntArray]) -> Moments:
    d = _design(corpus, exponents, None)
    return Moments.of(d.deltas[d.has_delta])


def motion_values(corpus: Corpus, exponents: tuple[IntArray, IntArray],
                  motion_sd: FloatArray) -> FloatArray:
    d = _design(corpus, exponents, motion_sd)
    out: FloatArray = d.motion[d.has_delta]
    return out


def _moving(d: ShiftDesign, threshold: float | None) -> BoolArray:
    if threshold is None:
        return d.has_delta.copy()
    out: BoolArray = d.has_delta & (d.motion >= threshold)
    return out


class _Prepared:
    """One shard's standardised rows for one fit: the regressor (actions, or their changes
    under ``target``), the covariates [s_t, s_t - s_{t-1}], the target, and the usable
    training and held-out rows (all, and those of the baseline at shift 0)."""

    def __init__(self, d: ShiftDesign, spec: FitSpec, train_ep: BoolArray,
                 std: Standard) -> None:
        self.min_local = 1 if spec.target else 0
        raw = action_changes(d) if spec.target else d.actions
        moving = _moving(d, spec.threshold)
        train_rows = train_ep[d.episode]
        self.a_std = (raw - std.a_mu) / std.a_sd
        s_std = None
        if spec.state_covariate and std.s_mu is not None and std.s_sd is not None:
            s_std = (d.states - std.s_mu) / std.s_sd
        self.y_std = (d.deltas - std.y_mu) / std.y_sd
        usable = moving
        v_std = None
        if spec.velocity:
            usable = moving & (d.local_t >= 1)
            v_std = np.zeros_like(self.y_std)
            v_std[1:] = self.y_std[:-1]
        extra = [m for m in (s_std, v_std) if m is not None]
        self.z_std = (extra[0] if len(extra) == 1 else np.concatenate(extra, axis=1) if extra
                      else np.zeros((d.n_rows, 0)))
        self.tr = np.flatnonzero(usable & train_rows)
        self.va = np.flatnonzero(usable & ~train_rows)
        ok0 = d.pair_mask(0, spec.lags + self.min_local) & usable
        self.tr0 = np.flatnonzero(ok0 & train_rows)
        self.va0 = np.flatnonzero(ok0 & ~train_rows)
        self.design = d


def _prepared(shard: Corpus | ShiftDesign | _Prepared, spec: FitSpec, train_ep: BoolArray,
              std: Standard) -> _Prepared:
    """A shard's rows prepared for one split's fit (a shard kept in memory may come
    prepared already: the same rows serve its three passes)."""
    if isinstance(shard, _Prepared):
        return shard
    return _Prepared(_design_of(shard, spec), spec, train_ep, std)


def train_moments(shard: Corpus | ShiftDesign, spec: FitSpec, train_ep: BoolArray
                  ) -> tuple[Moments, Moments | None, Moments, IntArray]:
    """Moments of the training rows (actions or their changes, states, moving state
    changes) and the row counts: pairs at shift 0, usable train / held-out rows, baseline
    train / held-out rows."""
    d = _design_of(shard, spec)
    moving = _moving(d, spec.threshold)
    train_rows = train_ep[d.episode]
    raw = action_changes(d) if spec.target else d.actions
    a = Moments.of(raw[train_rows])
    s = Moments.of(d.states[train_rows]) if spec.state_covariate else None
    y = Moments.of(d.deltas[train_rows & moving])
    usable = moving & (d.local_t >= 1) if spec.velocity else moving
    ok0 = d.pair_mask(0, spec.lags + (1 if spec.target else 0)) & usable
    counts = np.array([(d.pair_mask(0) & moving).sum(), (usable & train_rows).sum(),
                       (usable & ~train_rows).sum(), (ok0 & train_rows).sum(),
                       (ok0 & ~train_rows).sum()], dtype=np.int64)
    return a, s, y, counts


#: shifts gathered together: at most this many numbers per block of shifted actions
_BLOCK = 1 << 21


def _shift_blocks(S: int, rows: int, width: int) -> list[slice]:
    """Consecutive shifts in blocks whose gathered actions stay within ``_BLOCK`` numbers."""
    step = max(1, _BLOCK // max(1, rows * width))
    return [slice(j, min(j + step, S)) for j in range(0, S, step)]


def _gather_block(a_pad: FloatArray, rows: IntArray, valid: BoolArray, shifts: IntArray,
                  lags: int) -> FloatArray:
    """B x N x (lags + 1) da: a_{t+r-lag} of every row t for each shift r of the block and
    every lag (the zero row of ``a_pad`` where ``valid`` is False)."""
    zero = len(a_pad) - 1
    cols = [np.take(a_pad, np.where(valid, rows[None, :] + (shifts[:, None] - lag), zero),
                    axis=0, mode="clip") for lag in range(lags + 1)]
    return cols[0] if lags == 0 else np.concatenate(cols, axis=2)


def _shift_gram(pr: _Prepared, spec: FitSpec) -> tuple[FloatArray, FloatArray, IntArray]:
    """Per shift j: M_j = X^T X and s_j = X^T 1 over the valid training rows, with
    X = [a_{t+r}, .., a_{t+r-lags}, z_t, y_t], and their count. [z, y] is the same for every
    shift, so its block is that of every training row less the few rows the shift leaves
    unpaired (whose shifted action leaves the episode); the shifted actions are gathered
    for a block of shifts at once, with a zero row in place of the unpaired ones, so their
    blocks are batched products that need no mask."""
    shifts, lags = spec.shifts, spec.lags
    S, da = len(shifts), pr.a_std.shape[1]
    pa = da * (lags + 1)
    tr = pr.tr
    ZY = np.concatenate([pr.z_std[tr], pr.y_std[tr]], axis=1)
    P = pa + ZY.shape[1]
    M = np.zeros((S, P, P))
    s = np.zeros((S, P))
    n = np.zeros(S, dtype=np.int64)
    if len(tr) == 0:
        return M, s, n
    valid = _valid_rows(pr.design, tr, shifts, lags, pr.min_local)       # S x Ntr
    n[:] = valid.sum(axis=1)
    a_pad = _zero_padded(pr.a_std)
    ones = np.ones(len(tr))
    for blk in _shift_blocks(S, len(tr), pa):
        A = _gather_block(a_pad, tr, valid[blk], shifts[blk], lags)       # B x Ntr x pa
        At = A.transpose(0, 2, 1)
        M[blk, :pa, :pa] = np.matmul(At, A)
        M[blk, :pa, pa:] = np.matmul(At, ZY)
        s[blk, :pa] = np.matmul(ones, A)
    M[:, pa:, :pa] = M[:, :pa, pa:].transpose(0, 2, 1)
    # the [z, y] block: every training row's, less each shift's unpaired rows
    unpaired = ~valid
    n_bad = unpaired.sum(axis=1)
    M[:, pa:, pa:] = ZY.T @ ZY
    s[:, pa:] = ZY.sum(axis=0)
    some = np.flatnonzero(n_bad > 0)
    if len(some):
        U = unpaired[some].astype(np.float64)                             # few ones per row
        qy = ZY.shape[1]
        outer = (ZY[:, :, None] * ZY[:, None, :]).reshape(len(tr), qy * qy)
        M[some, pa:, pa:] -= (U @ outer).reshape(len(some), qy, qy)
        s[some, pa:] -= U @ ZY
    for j in np.flatnonzero(2 * n_bad > len(tr)):   # mostly unpaired: the paired rows directly
        Zi = ZY[valid[j]]
        M[j, pa:, pa:] = Zi.T @ Zi
        s[j, pa:] = Zi.sum(axis=0)
    return M, s, n


def _zero_padded(a: FloatArray) -> FloatArray:
    """``a`` with a zero row after its last (what an unpaired row gathers)."""
    out = np.empty((len(a) + 1, a.shape[1]))    # row-major: a gathered row is one memcpy
    out[:-1] = a
    out[-1] = 0.0
    return out


def gram(shard: Corpus | ShiftDesign, spec: FitSpec, train_ep: BoolArray, std: Standard
         ) -> tuple[FloatArray, FloatArray, IntArray, tuple[FloatArray, ...]]:
    """Per shift j: M_j = X^T X and s_j = X^T 1 over the valid training rows, with
    X = [shifted actions (lags), covariates, state change], and their count; and the
    baseline's [covariates, state change] moments over its training rows."""
    pr = _prepared(shard, spec, train_ep, std)
    M, s, n = _shift_gram(pr, spec)
    Z0, Y0 = pr.z_std[pr.tr0], pr.y_std[pr.tr0]
    base = (Z0.sum(axis=0), Y0.sum(axis=0), Z0.T @ Z0, Z0.T @ Y0)
    return M, s, n, base


def _gather_shifted(A: FloatArray, Al: FloatArray, a_pad: FloatArray, rows: IntArray,
                    valid: BoolArray, shift: int, lags: int, zero: int) -> None:
    """Write a_{t+shift-lag} for every row t and lag 0..lags into A's lag blocks (the zero
    row of ``a_pad`` where ``valid`` is False), through the contiguous buffer ``Al``
    (``Al`` may be ``A`` itself when there is one block and nothing beside it)."""
    da = Al.shape[1]
    for lag in range(lags + 1):
        idx = np.where(valid, rows + (shift - lag), zero)
        np.take(a_pad, idx, axis=0, out=Al, mode="clip")
        if Al is not A:
            A[:, lag * da:(lag + 1) * da] = Al


def _row_losses(pr: _Prepared, rows: IntArray, spec: FitSpec, sol: Solution, delta: float
                ) -> tuple[FloatArray, FloatArray | None, FloatArray]:
    """Per episode and shift (E x S), the Huber loss of the given rows under the fit (full
    model, actions-only sub-model) and their number of valid rows. A shift that could not
    be fit is NaN for every episode."""
    d = pr.design
    shifts, lags = spec.shifts, spec.lags
    E, S = d.n_episodes, len(shifts)
    da = pr.a_std.shape[1]
    pa, q = da * (lags + 1), pr.z_std.shape[1]
    blank = np.where(sol.ok[None, :], 0.0, np.nan) * np.ones((E, 1))
    loss = blank.copy()
    loss_sub = blank.copy() if sol.Wa is not None else None
    counts = np.zeros((E, S))
    if len(rows) == 0:
        return loss, loss_sub, counts
    valid = _valid_rows(d, rows, shifts, lags, pr.min_local)
    ep = d.episode[rows]
    a_pad = _zero_padded(pr.a_std)
    zero = len(a_pad) - 1
    X = np.empty((len(rows), pa + q))            # [shifted actions | covariates]
    X[:, pa:] = pr.z_std[rows]
    A = X[:, :pa]
    Al = A if lags == 0 and q == 0 else np.empty((len(rows), da))
    Y = pr.y_std[rows]
    for j in range(S):
        mj = valid[j]
        counts[:, j] = np.bincount(ep, weights=mj, minlength=E)
        if not sol.ok[j] or not mj.any():
            continue
        _gather_shifted(A, Al, a_pad, rows, mj, int(shifts[j]), lags, zero)
        w = mj.astype(np.float64)
        pred = X @ sol.W[j]
        pred += sol.c0[j]
        pred -= Y
        loss[:, j] += np.bincount(ep, weights=w * _huber_rows_inplace(pred, delta), minlength=E)
        if loss_sub is not None and sol.Wa is not None and sol.c0a is not None:
            pred_a = A @ sol.Wa[j]
            pred_a += sol.c0a[j]
            pred_a -= Y
            loss_sub[:, j] += np.bincount(ep, weights=w * _huber_rows_inplace(pred_a, delta),
                                          minlength=E)
    return loss, loss_sub, counts


def huber(shard: Corpus | ShiftDesign, spec: FitSpec, train_ep: BoolArray, std: Standard,
          sol: Solution, delta: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per episode of the shard and shift, the Huber loss summed over the valid held-out
    rows (2 x E x S: full model, actions-only sub-model; NaN for a shift that could not be
    fit) and their count (E x S); and the baseline's and the mean-only model's summed
    losses over the baseline's held-out rows."""
    pr = _prepared(shard, spec, train_ep, std)
    loss, loss_sub, counts = _row_losses(pr, pr.va, spec, sol, delta)
    per = np.stack([loss, loss if loss_sub is None else loss_sub])
    base = np.zeros(2)
    if len(pr.va0) and sol.ym0 is not None:
        Yv0 = pr.y_std[pr.va0]
        if sol.W0 is not None and sol.zm0 is not None:
            pred0 = (pr.z_std[pr.va0] - sol.zm0) @ sol.W0 + sol.ym0
        else:
            pred0 = np.broadcast_to(sol.ym0, Yv0.shape)
        base[0] = float(_huber_sum(Yv0 - pred0, delta).sum())
        base[1] = float(_huber_sum(Yv0 - sol.ym0, delta).sum())
    return per, counts, base


def training_losses(shard: Corpus | ShiftDesign, spec: FitSpec, train_ep: BoolArray,
                    std: Standard, sol: Solution, delta: float
                    ) -> tuple[FloatArray, FloatArray]:
    """`huber`'s per-episode sums over the training rows instead (2 x E x S, E x S): with
    the held-out ones, every episode's evidence for the change-point search."""
    pr = _prepared(shard, spec, train_ep, std)
    loss, loss_sub, counts = _row_losses(pr, pr.tr, spec, sol, delta)
    return np.stack([loss, loss if loss_sub is None else loss_sub]), counts


# --- the reduction ----------------------------------------------------------------------

def percentile_of(values: Sequence[FloatArray], percentile: float) -> float:
    """The motion cut of the whole corpus from every shard's motion values."""
    return float(np.percentile(np.concatenate(values), percentile))


def motion_summary(corpus: Corpus, exponents: tuple[IntArray, IntArray],
                   motion_sd: FloatArray) -> tuple[int, float, float]:
    v = motion_values(corpus, exponents, motion_sd)
    if v.size == 0:
        return 0, np.inf, -np.inf
    return int(v.size), float(v.min()), float(v.max())


def motion_cells(corpus: Corpus, exponents: tuple[IntArray, IntArray], motion_sd: FloatArray,
                 lo: float, hi: float, edges: FloatArray) -> IntArray:
    """Counts of the motion values in [lo, hi] per cell [lo, e_0), [e_0, e_1), .., [e_m, hi]."""
    v = motion_values(corpus, exponents, motion_sd)
    v = v[(v >= lo) & (v <= hi)]
    out: IntArray = np.bincount(np.searchsorted(edges, v, side="right"),
                                minlength=len(edges) + 1).astype(np.int64)
    return out


def motion_between(corpus: Corpus, exponents: tuple[IntArray, IntArray],
                   motion_sd: FloatArray, lo: float, hi: float) -> FloatArray:
    v = motion_values(corpus, exponents, motion_sd)
    out: FloatArray = v[(v >= lo) & (v <= hi)]
    return out


def _lerp(a: float, b: float, t: float) -> float:
    """numpy's percentile interpolation (``numpy.lib.function_base._lerp``), same operations."""
    a64, b64, t64 = np.float64(a), np.float64(b), np.float64(t)
    diff = b64 - a64
    if t64 >= 0.5:
        return float(b64 - diff * (1 - t64))
    return float(a64 + diff * t64)


def _order_statistic(run: RunShards, n_shards: int, exponents: tuple[IntArray, IntArray],
                     motion_sd: FloatArray, k: int, n: int, lo: float, hi: float, limit: int,
                     bins: int) -> float:
    """The k-th smallest (0-based) of the n motion values, all of which lie in [lo, hi]: each
    round keeps the one histogram cell that holds it (a strict part of the range), until at
    most ``limit`` values are left or the range is one value."""
    below, inside = 0, n          # values < lo; values in [lo, hi]
    while inside > limit and lo < hi:
        edges = np.unique(np.linspace(lo, hi, bins + 1)[1:-1])
        edges = edges[(edges > lo) & (edges <= hi)]
        if edges.size == 0:       # lo and hi are neighbours: split between them
            edges = np.array([hi])
        counts = np.sum(run(motion_cells, [(exponents, motion_sd, lo, hi, edges)] * n_shards),
                        axis=0)
        cum = np.cumsum(counts)
        c = int(np.searchsorted(cum, k - below, side="right"))
        new_lo = lo if c == 0 else float(edges[c - 1])
        new_hi = hi if c >= len(edges) else float(np.nextafter(edges[c], -np.inf))
        below += int(cum[c - 1]) if c > 0 else 0
        inside = int(counts[c])
        lo, hi = new_lo, new_hi
    if lo == hi:
        return lo
    vals = np.sort(np.concatenate(run(motion_between,
                                      [(exponents, motion_sd, lo, hi)] * n_shards)))
    return float(vals[k - below])


def percentile_exact(run: RunShards, n_shards: int, exponents: tuple[IntArray, IntArray],
                     motion_sd: FloatArray, percentile: float, limit: int = 1 << 18,
                     bins: int = 4096) -> float:
    """``np.percentile`` (linear) of every shard's motion values, bit for bit, with at most
    ``limit`` values travelling: the two order statistics it interpolates between are found
    by histogram rounds over a shrinking range, then the few values left are gathered."""
    summ = run(motion_summary, [(exponents, motion_sd)] * n_shards)
    n = int(sum(x[0] for x in summ))
    if n == 0:
        raise CorpusError("no episode has an observed state change")
    q = np.true_divide(percentile, 100)
    virtual = (n - 1) * q
    if virtual >= n - 1:
        k_lo = k_hi = n - 1
        gamma = np.float64(0.0)
    else:
        k_lo = int(np.floor(virtual))
        k_hi = k_lo + 1
        gamma = virtual - np.float64(k_lo)
    lo = min(x[1] for x in summ)
    hi = max(x[2] for x in summ)
    a = _order_statistic(run, n_shards, exponents, motion_sd, k_lo, n, lo, hi, limit, bins)
    b = a if k_hi == k_lo else _order_statistic(run, n_shards, exponents, motion_sd, k_hi, n,
                                                lo, hi, limit, bins)
    return _lerp(a, b, float(gamma))


def _solve(M: FloatArray, s: FloatArray, n: IntArray, base: tuple[FloatArray, ...],
           n0: int, pa: int, q: int, dy: int, alpha: float, submodel: bool) -> Solution:
    S, P = M.shape[0], M.shape[1]
    p = P - dy
    ok = n > p + 1
    G = np.empty((S, p, p))
    B = np.empty((S, p, dy))
    xm = np.zeros((S, p))
    ym = np.zeros((S, dy))
    eye = alpha * np.eye(p)
    for j in range(S):
        if not ok[j]:
            G[j] = np.eye(p)
            B[j] = 0.0
            continue
        nj = float(n[j])
        mu = s[j] / nj
        xm[j], ym[j] = mu[:p], mu[p:]
        C = M[j] - nj * mu[:, None] * mu[None, :]
        G[j] = C[:p, :p] + eye
        B[j] = C[:p, p:]
    W = np.linalg.solve(G, B)
    c0 = ym - np.einsum("sp,spy->sy", xm, W)
    Wa = c0a = None
    if submodel and q > 0:
        Wa = np.linalg.solve(G[:, :pa, :pa], B[:, :pa])
        c0a = ym - np.einsum("sp,spy->sy", xm[:, :pa], Wa)
    W0 = zm0 = ym0 = None
    if n0 > 0:
        zs, ys, ZZ, ZY = base
        ym0 = ys / n0
        if q:
            zm0 = zs / n0
            G0 = ZZ - n0 * np.outer(zm0, zm0) + alpha * np.eye(q)
            W0 = np.linalg.solve(G0, ZY - n0 * np.outer(zm0, ym0))
    return Solution(ok, W, c0, Wa, c0a, W0, zm0, ym0)


def _split_masks(n_eps: Sequence[int], train: BoolArray) -> list[BoolArray]:
    ends = np.cumsum(n_eps)
    return [train[e - k:e] for k, e in zip(n_eps, ends)]


def _score_split(run: RunShards, spec: FitSpec, train_eps: list[BoolArray], alpha: float,
                 delta: float, evidence: list[EpisodeLosses] | None = None,
                 with_training: bool = False) -> tuple[list[FloatArray], list[float], int]:
    S = len(spec.shifts)
    tm = run(train_moments, [(spec, t) for t in train_eps])
    a_mu, a_sd = merge_all([x[0] for x in tm]).scale()
    s_mu = s_sd = None
    if spec.state_covariate:
        s_mu, s_sd = merge_all([x[1] for x in tm]).scale()
    y_mu, y_sd = merge_all([x[2] for x in tm]).scale()
    counts = np.sum([x[3] for x in tm], axis=0)
    n_pairs, n_tr, n_va, n_tr0, n_va0 = (int(c) for c in counts)
    std = Standard(a_mu, a_sd, s_mu, s_sd, y_mu, y_sd)
    dy = len(y_mu)
    pa = len(a_mu) * (spec.lags + 1)
    q = (len(s_mu) if s_mu is not None else 0) + (dy if spec.velocity else 0)
    grams = run(gram, [(spec, t, std) for t in train_eps])
    M = np.sum([g[0] for g in grams], axis=0)
    s = np.sum([g[1] for g in grams], axis=0)
    n = np.sum([g[2] for g in grams], axis=0)
    base = tuple(np.sum([g[3][i] for g in grams], axis=0) for i in range(4))
    sol = _solve(M, s, n, base, n_tr0, pa, q, dy, alpha, spec.submodel)
    if n_tr == 0 or n_va == 0:
        sol = dataclasses.replace(sol, ok=np.zeros(S, dtype=bool))
    hub = run(huber, [(spec, t, std, sol, delta) for t in train_eps])
    per = np.concatenate([h[0] for h in hub], axis=1)              # 2 x E x S
    rows = np.concatenate([h[1] for h in hub], axis=0)             # E x S
    bsum = np.sum([h[2] for h in hub], axis=0)
    nv = rows.sum(axis=0)
    scored = sol.ok & (nv > 0)
    loss = per[:2] if spec.submodel else per[:1]
    if evidence is not None:
        held = EpisodeLosses(loss, rows, ~np.concatenate(train_eps), float(dy))
        if with_training:
            held = held._replace(training=_with_training(held, run, spec, train_eps, std, sol,
                                                         delta))
        evidence.append(held)
    with np.errstate(invalid="ignore", divide="ignore"):
        curves = np.where(scored[None, :], np.nansum(loss, axis=1) / (nv * dy), np.nan)
    has_base = n_va0 > 0 and n_tr0 > 0
    b = float(bsum[0] / (n_va0 * dy)) if has_base else np.nan
    if not spec.submodel:
        return [curves[0]], [b], n_pairs
    mean_only = float(bsum[1] / (n_va0 * dy)) if has_base else np.nan
    return [curves[0], curves[1]], [b, mean_only], n_pairs


def _with_training(held: EpisodeLosses, run: RunShards, spec: FitSpec,
                   train_eps: list[BoolArray], std: Standard, sol: Solution, delta: float
                   ) -> Callable[[], EpisodeLosses]:
    """The held-out evidence completed with the training rows' (computed once, on call:
    the change-point search needs every episode's evidence only when the held-out episodes
    already suggest a change)."""
    done: list[EpisodeLosses] = []

    def complete() -> EpisodeLosses:
        if not done:
            parts = run(training_losses, [(spec, t, std, sol, delta) for t in train_eps])
            loss = np.concatenate([p[0] for p in parts], axis=1)[:len(held.loss)]
            rows = np.concatenate([p[1] for p in parts], axis=0)
            done.append(EpisodeLosses(held.loss + loss, held.rows + rows, held.held_out,
                                      held.dy))
        return done[0]

    return complete


def _fit_splits(run: RunShards, n_eps: Sequence[int], spec: FitSpec, params: RidgeParams,
                with_training: bool) -> RidgeFit:
    """Every split's fit and scores through ``run``, averaged over the splits."""
    total = int(sum(n_eps))
    comps: list[FloatArray] = []
    bases: list[FloatArray] = []
    n_pairs = 0
    evidence: list[EpisodeLosses] = []
    seed = None if params.seed is None else int(params.seed)
    for k in range(params.n_splits):
        train = demo_split(total, params.train_frac, seed, k)
        c, b, n_pairs = _score_split(run, spec, _split_masks(n_eps, train), params.alpha,
                                     params.delta, evidence if k == 0 else None,
                                     with_training)
        comps.append(np.array(c))
        bases.append(np.array(b))
    # Average over splits (a shift not finite in every split is not finite).
    components = np.mean(np.stack(comps), axis=0)
    baselines = np.mean(np.stack(bases), axis=0)
    return RidgeFit(shifts_=spec.shifts, scores_=combine_curves(components),
                    components_=components, component_baselines_=baselines,
                    baseline_=float(baselines[0]) if len(components) == 1 else None,
                    n_pairs=n_pairs, episode_losses_=evidence[0] if evidence else None)


def _spec(params: RidgeParams, shifts: IntArray, exponents: tuple[IntArray, IntArray] | None,
          motion_sd: FloatArray | None, threshold: float | None) -> FitSpec:
    return FitSpec(shifts=shifts, exponents=exponents, motion_sd=motion_sd,
                   threshold=threshold, target=params.target, lags=params.action_lags,
                   state_covariate=params.state_covariate, velocity=params.velocity,
                   submodel=params.submodel)


def _cut(pct: float | None) -> float | None:
    """The motion percentile, or None when every observed step is kept."""
    return None if pct is None or float(pct) <= 0 else float(pct)


def fit_design(design: ShiftDesign, shifts: IntArray, params: RidgeParams | dict[str, Any]
               ) -> RidgeFit:
    """The ridge fit of every shift on one design in memory: `fit_sharded` on a single
    shard whose design is already built, its motion cut numpy's percentile of its rows
    (`ShiftDesign.motion_mask`). The evidence completes with the training rows on call."""
    p = _params_of(params)
    if design.n_rows == 0:
        raise ConfigError("the design has no rows")
    pct = _cut(p.motion_percentile)
    threshold = (None if pct is None
                 else float(np.percentile(design.motion[design.has_delta], pct)))

    prepared: dict[tuple[int, int], _Prepared] = {}

    def run(fn: Callable[..., Any], args: Sequence[tuple[Any, ...]]) -> list[Any]:
        if fn is train_moments:
            return [fn(design, *a) for a in args]
        out = []
        for spec_, train_ep, std, *rest in args:   # one split's rows prepared once
            key = (id(train_ep), id(std))
            if key not in prepared:
                prepared[key] = _Prepared(design, spec_, train_ep, std)
            out.append(fn(prepared[key], spec_, train_ep, std, *rest))
        return out

    return _fit_splits(run, [design.n_episodes], _spec(p, shifts, None, None, threshold), p,
                       with_training=True)


def fit_sharded(run: RunShards, n_eps: Sequence[int], shifts: IntArray,
                params: RidgeParams | dict[str, Any], motion_limit: int = 4096,
                motion_bins: int = 512) -> RidgeFit:
    """`fit_design` on the concatenation of the shards (``n_eps`` episodes each, in
    collection order), computed with ``run`` pass by pass. The motion cut is found in
    histogram rounds of ``motion_bins`` cells until at most ``motion_limit`` motion values
    are left to travel (`percentile_exact`): a few kilobytes per shard, whatever its size.
    ``params``: a `RidgeParams`, or its fields by name."""
    p = _params_of(params)
    mx = run(maxima, [() for _ in n_eps])
    a_big = np.max([m[0] for m in mx], axis=0)
    s_big = np.max([m[1] for m in mx], axis=0)
    exps = (tame_exponents(a_big), tame_exponents(s_big))
    dm = merge_all(run(delta_moments, [(exps,) for _ in n_eps]))
    if dm.n == 0:
        raise CorpusError("no episode has an observed state change")
    sd = dm.std()
    sd = np.where(sd > 0, sd, 1.0)
    pct = _cut(p.motion_percentile)
    threshold = (None if pct is None
                 else percentile_exact(run, len(n_eps), exps, sd, pct, limit=motion_limit,
                                       bins=motion_bins))
    return _fit_splits(run, n_eps, _spec(p, shifts, exps, sd, threshold), p,
                       with_training=False)


# --- passes over a part streamed from disk ----------------------------------------------

def gram_rows(shard: Corpus | ShiftDesign, spec: FitSpec, train_ep: BoolArray, std: Standard
              ) -> tuple[FloatArray, FloatArray, IntArray, tuple[FloatArray, ...]]:
    """`gram` in the memory of a few copies of the training rows, and faster. The shifted
    actions of every shift are gathered for a block of training rows at once (within
    ``_BLOCK`` numbers), so their products with [z, y, 1] are one product per block;
    each shift's [z, y] block is every training row's less the rows that shift leaves
    unpaired, taken from those rows (a few per episode) instead of from every row's outer
    product (N x q^2 numbers: 0.5 GB for the 83k training rows of a 262k-frame part with a
    14-d state change and its velocity). The same sums, added in another order."""
    pr = _prepared(shard, spec, train_ep, std)
    shifts, lags = spec.shifts, spec.lags
    S, da = len(shifts), pr.a_std.shape[1]
    pa = da * (lags + 1)
    tr = pr.tr
    qz = pr.z_std.shape[1]
    ZY1 = np.empty((len(tr), qz + pr.y_std.shape[1] + 1))     # [z, y, 1] of the training rows
    ZY1[:, :qz] = pr.z_std[tr]
    ZY1[:, qz:-1] = pr.y_std[tr]
    ZY1[:, -1] = 1.0
    ZY = ZY1[:, :-1]
    P = pa + ZY.shape[1]
    M = np.zeros((S, P, P))
    s = np.zeros((S, P))
    n = np.zeros(S, dtype=np.int64)
    if len(tr):
        valid = _valid_rows(pr.design, tr, shifts, lags, pr.min_local)   # S x Ntr
        n[:] = valid.sum(axis=1)
        a_pad = _zero_padded(pr.a_std)
        zero = len(a_pad) - 1
        offsets = (shifts[:, None] - np.arange(lags + 1)[None, :]).ravel()   # shift, lag
        paired = np.repeat(valid.T, lags + 1, axis=1)                         # Ntr x S(L+1)
        cross = np.zeros((S * pa, ZY1.shape[1]))
        own = np.zeros((S, pa, pa))
        step = max(1, _BLOCK // max(1, S * pa))
        for c in range(0, len(tr), step):
            rows = tr[c:c + step]
            idx = np.where(paired[c:c + step], rows[:, None] + offsets[None, :], zero)
            W = np.take(a_pad, idx, axis=0).reshape(len(rows), S * pa)   # shifted actions
            cross += W.T @ ZY1[c:c + step]
            for j in range(S):
                Aj = W[:, j * pa:(j + 1) * pa]
                own[j] += Aj.T @ Aj
        cross3 = cross.reshape(S, pa, -1)
        M[:, :pa, :pa] = own
        M[:, :pa, pa:] = cross3[:, :, :-1]
        s[:, :pa] = cross3[:, :, -1]
        M[:, pa:, :pa] = M[:, :pa, pa:].transpose(0, 2, 1)
        every = ZY.T @ ZY
        every_sum = ZY.sum(axis=0)
        for j in range(S):
            bad = np.flatnonzero(~valid[j])
            if 2 * len(bad) > len(tr):   # mostly unpaired: the paired rows directly
                Zi = ZY[valid[j]]
                M[j, pa:, pa:] = Zi.T @ Zi
                s[j, pa:] = Zi.sum(axis=0)
            else:
                Zb = ZY[bad]
                M[j, pa:, pa:] = every - Zb.T @ Zb
                s[j, pa:] = every_sum - Zb.sum(axis=0)
    Z0, Y0 = pr.z_std[pr.tr0], pr.y_std[pr.tr0]
    base = (Z0.sum(axis=0), Y0.sum(axis=0), Z0.T @ Z0, Z0.T @ Y0)
    return M, s, n, base
