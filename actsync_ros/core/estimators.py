"""Shift estimators: each scores every candidate repair shift r (lower is better).

They follow scikit-learn's conventions: keyword parameters stored in ``__init__``, validation
in ``fit``, which returns ``self``; learned attributes end in ``_``:

- ``shifts_``: the searched shifts, ``scores_``: one score per shift (NaN when not finite),
- ``baseline_``: the score of a model that ignores the actions (None if not meaningful), used
  to measure action-state coupling.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import ClassVar, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from .design import ShiftDesign, action_changes, demo_split, make_rng, shift_grid
from .errors import ConfigError
from .evidence import EpisodeLosses, combine

__all__ = ["ShiftEstimator", "RidgeHuberEstimator", "InSampleLagEstimator",
           "CorrelationEstimator", "VoteEstimator", "RandomEstimator", "ESTIMATORS",
           "make_estimator", "huber"]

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
    return float(_huber_sum(np.asarray(residual, dtype=np.float64), delta).sum() / residual.size)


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


def _huber_rows_inplace(e: FloatArray, delta: float) -> FloatArray:
    """``_huber_sum`` of a scratch array, overwriting it (one temporary fewer)."""
    np.abs(e, out=e)
    q = np.minimum(e, delta)
    q *= 0.5
    e -= q
    q *= 2.0
    e *= q
    out: FloatArray = _row_sums(e)
    return out


def _huber_sum(e: FloatArray, delta: float) -> FloatArray:
    """Huber loss summed over the last axis: with q = min(|e|, delta), q * (|e| - q / 2)."""
    a = np.abs(e)
    q = np.minimum(a, delta)
    a -= 0.5 * q
    a *= q
    out: FloatArray = _row_sums(a)
    return out


def _row_sums(x: FloatArray) -> FloatArray:
    """Sums over the last axis: einsum's loop, several times faster than ``sum(axis=-1)`` on
    the narrow rows here (a dozen columns)."""
    out: FloatArray = np.einsum("...j->...", x)
    return out


def _with_covariates(n: int, pa: int, z: FloatArray) -> FloatArray:
    """An n x (pa + q) scratch design: pa columns for the shifted actions (written per
    shift), then the covariates ``z`` (the same for every shift), so each shift's prediction
    is one product."""
    X = np.empty((n, pa + z.shape[1]))
    X[:, pa:] = z
    return X


def _gather_shifted(A: FloatArray, Al: FloatArray, a_pad: FloatArray,
                    rows: NDArray[np.int64], valid: NDArray[np.bool_], shift: int,
                    lags: int, zero: int) -> None:
    """Write a_{t+shift-lag} for every row t and lag 0..lags into A's lag blocks (the zero
    row of ``a_pad`` where ``valid`` is False), through the contiguous buffer ``Al``
    (``Al`` may be ``A`` itself when there is one block and nothing beside it)."""
    da = Al.shape[1]
    for lag in range(lags + 1):
        idx = np.where(valid, rows + (shift - lag), zero)
        np.take(a_pad, idx, axis=0, out=Al, mode="clip")
        if Al is not A:
            A[:, lag * da:(lag + 1) * da] = Al


def _ridge_scores_all_shifts(design: ShiftDesign, a_std: FloatArray, z_std: FloatArray,
                             y_std: FloatArray, tr: NDArray[np.int64], va: NDArray[np.int64],
                             shifts: NDArray[np.int64], lags: int, alpha: float, delta: float,
                             with_submodel: bool = False, min_local: int = 0,
                             per_episode: dict[str, FloatArray] | None = None
                             ) -> tuple[FloatArray, FloatArray | None]:
    """Held-out Huber score of a ridge fit from [shifted actions, covariates z] to y, for all
    shifts: per shift, the sufficient statistics of its valid training rows (one Gram matrix
    of [A, Z, Y]), then one batched solve, then the Huber loss on its valid held-out rows.
    Equivalent to fitting each shift separately on its valid rows. Working one shift at a time
    keeps every temporary small (cache-sized), which is what makes this fast.

    ``per_episode``, when given, is filled with the same losses summed per episode (E x S
    arrays ``loss`` and, with the submodel, ``loss_sub``; ``rows``, the valid rows) over the
    held-out rows, and ``training``, a function giving the same sums over the training rows
    under the training fit (computed only when asked: the change-point search needs every
    episode's evidence only when the held-out episodes already suggest a change)."""
    S = len(shifts)
    if len(tr) == 0 or len(va) == 0:  # nothing to fit or to score on: no shift is scored
        return np.full(S, np.nan), (np.full(S, np.nan) if with_submodel else None)
    pa, q, dy = a_std.shape[1] * (lags + 1), z_std.shape[1], y_std.shape[1]
    p = pa + q
    m_tr = _valid_rows(design, tr, shifts, lags, min_local)                   # S x Ntr
    m_va = _valid_rows(design, va, shifts, lags, min_local)                   # S x Nva
    # Training rows: [Z, Y] per row is the same for every shift; only A moves. The [Z, Y]
    # moments of a shift are those of all training rows less its few invalid ones (rows
    # whose shifted action leaves the episode), and A is gathered with a zero row in place
    # of the invalid ones, so its cross moments need no masking.
    ZY = np.concatenate([z_std[tr], y_std[tr]], axis=1)
    A = np.empty((len(tr), pa))                # the shifted actions, rewritten per shift
    Al = A if lags == 0 else np.empty((len(tr), a_std.shape[1]))
    zy_mm = ZY.T @ ZY
    zy_s = ZY.sum(axis=0)
    da = a_std.shape[1]
    a_pad = np.empty((len(a_std) + 1, da))    # row-major: a gathered row is one memcpy
    a_pad[:-1] = a_std
    a_pad[-1] = 0.0
    zero = len(a_pad) - 1
    G = np.empty((S, p, p))
    B = np.empty((S, p, dy))
    xm = np.zeros((S, p))
    ym = np.zeros((S, dy))
    n = m_tr.sum(axis=1)
    ok = n > p + 1
    eye = alpha * np.eye(p)
    M = np.empty((p + dy, p + dy))
    s = np.empty(p + dy)
    ones = np.ones(len(tr))
    for j in range(S):
        if not ok[j]:
            G[j] = np.eye(p)
            B[j] = 0.0
            continue
        mj = m_tr[j]
        _gather_shifted(A, Al, a_pad, tr, mj, int(shifts[j]), lags, zero)
        inv = np.flatnonzero(~mj)
        M[:pa, :pa] = A.T @ A
        M[:pa, pa:] = A.T @ ZY
        M[pa:, :pa] = M[:pa, pa:].T
        s[:pa] = ones @ A
        if 2 * len(inv) > len(tr):   # mostly invalid: the valid rows directly
            Zi = ZY[np.flatnonzero(mj)]
            M[pa:, pa:] = Zi.T @ Zi
            s[pa:] = Zi.sum(axis=0)
        elif len(inv):
            Zi = ZY[inv]
            M[pa:, pa:] = zy_mm - Zi.T @ Zi
            s[pa:] = zy_s - Zi.sum(axis=0)
        else:
            M[pa:, pa:] = zy_mm
            s[pa:] = zy_s
        nj = float(n[j])
        mu = s / nj
        xm[j], ym[j] = mu[:p], mu[p:]
        C = M - nj * mu[:, None] * mu[None, :]
        G[j] = C[:p, :p] + eye
        B[j] = C[:p, p:]
    W = np.linalg.solve(G, B)                                                 # S x p x dy
    c0 = ym - np.einsum("sp,spy->sy", xm, W)
    Wa = c0a = None
    if with_submodel and q > 0:
        # The actions-only model is a sub-block of the same centred system.
        Wa = np.linalg.solve(G[:, :pa, :pa], B[:, :pa])
        c0a = ym - np.einsum("sp,spy->sy", xm[:, :pa], Wa)
    if per_episode is not None:
        E = design.n_episodes
        ep_va = design.episode[va]
        blank = np.where(ok[None, :], 0.0, np.nan) * np.ones((E, 1))
        per_episode["loss"] = blank.copy()
        if Wa is not None:
            per_episode["loss_sub"] = blank.copy()
        per_episode["rows"] = np.zeros((E, S))
        per_episode["dy"] = np.array(float(dy))
        for j in range(S):
            per_episode["rows"][:, j] += np.bincount(ep_va, weights=m_va[j], minlength=E)

        def training_rows() -> dict[str, FloatArray]:
            out: dict[str, FloatArray] = {}
            _episode_losses(out, design, a_pad, zero, z_std, y_std, tr, m_tr, shifts, lags,
                            delta, ok, W, c0, Wa, c0a)
            return out

        per_episode["training"] = training_rows  # type: ignore[assignment]
    full = np.full(S, np.nan)
    sub = np.full(S, np.nan) if Wa is not None else None
    # Held-out rows: [Av | Zv], Av gathered per shift (zero rows where invalid); the loss of
    # the invalid rows is dropped by the mask.
    Xv = _with_covariates(len(va), pa, z_std[va])
    Av = Xv[:, :pa]
    Avl = Av if lags == 0 and q == 0 else np.empty((len(va), da))
    Yv = y_std[va]
    nv = m_va.sum(axis=1)
    for j in range(S):
        if not ok[j] or nv[j] == 0:
            continue
        mj = m_va[j]
        _gather_shifted(Av, Avl, a_pad, va, mj, int(shifts[j]), lags, zero)
        pred = Xv @ W[j]
        pred += c0[j]
        pred -= Yv
        w = mj.astype(np.float64)
        h = _huber_rows_inplace(pred, delta)
        full[j] = float(w @ h) / (float(nv[j]) * dy)
        if per_episode is not None:
            per_episode["loss"][:, j] += np.bincount(ep_va, weights=w * h, minlength=E)
        if sub is not None and Wa is not None and c0a is not None:
            pred_a = Av @ Wa[j]
            pred_a += c0a[j]
            pred_a -= Yv
            h = _huber_rows_inplace(pred_a, delta)
            sub[j] = float(w @ h) / (float(nv[j]) * dy)
            if per_episode is not None:
                per_episode["loss_sub"][:, j] += np.bincount(ep_va, weights=w * h,
                                                             minlength=E)
    return full, sub


def _episode_losses(out: dict[str, FloatArray], design: ShiftDesign, a_pad: FloatArray,
                    zero: int, z_std: FloatArray, y_std: FloatArray, rows: NDArray[np.int64],
                    valid: NDArray[np.bool_], shifts: NDArray[np.int64], lags: int,
                    delta: float, ok: NDArray[np.bool_], W: FloatArray, c0: FloatArray,
                    Wa: FloatArray | None, c0a: FloatArray | None) -> None:
    """Per episode and shift, the Huber loss of the training rows under the training fit,
    and their number of valid rows (see `_ridge_scores_all_shifts`, which adds the held-out
    rows while it scores them). A shift that could not be fit is NaN for every episode."""
    E, S = design.n_episodes, len(shifts)
    ep = design.episode[rows]
    da = a_pad.shape[1]
    pa = da * (lags + 1)
    loss = np.full((E, S), np.nan)
    loss_sub = np.full((E, S), np.nan) if Wa is not None else None
    counts = np.zeros((E, S))
    X = _with_covariates(len(rows), pa, z_std[rows])   # [shifted actions | covariates]
    A = X[:, :pa]
    Al = A if lags == 0 and z_std.shape[1] == 0 else np.empty((len(rows), da))
    Y = y_std[rows]
    for j in range(S):
        mj = valid[j]
        counts[:, j] = np.bincount(ep, weights=mj, minlength=E)
        if not ok[j]:
            continue
        loss[:, j] = 0.0
        if loss_sub is not None:
            loss_sub[:, j] = 0.0
        _gather_shifted(A, Al, a_pad, rows, mj, int(shifts[j]), lags, zero)
        w = mj.astype(np.float64)
        pred = X @ W[j]
        pred += c0[j]
        pred -= Y
        loss[:, j] += np.bincount(ep, weights=w * _huber_rows_inplace(pred, delta),
                                  minlength=E)
        if loss_sub is not None and Wa is not None and c0a is not None:
            pred_a = A @ Wa[j]
            pred_a += c0a[j]
            pred_a -= Y
            loss_sub[:, j] += np.bincount(ep, weights=w * _huber_rows_inplace(pred_a, delta),
                                          minlength=E)
    out["loss"] = loss
    if loss_sub is not None:
        out["loss_sub"] = loss_sub
    out["rows"] = counts
    out["dy"] = np.array(float(y_std.shape[1]))


def _adder(held: EpisodeLosses, training: Callable[[], dict[str, FloatArray]],
           names: list[str]) -> Callable[[], EpisodeLosses]:
    """The held-out evidence completed with the training rows' (computed once, on call)."""
    done: list[EpisodeLosses] = []

    def complete() -> EpisodeLosses:
        if not done:
            t = training()
            loss = held.loss + np.stack([t[n] for n in names])
            done.append(EpisodeLosses(loss, held.rows + t["rows"], held.held_out, held.dy))
        return done[0]

    return complete


def _valid_rows(design: ShiftDesign, rows: NDArray[np.int64], shifts: NDArray[np.int64],
                lags: int, min_local: int) -> NDArray[np.bool_]:
    """S x N: whether a_{t+r-lags} .. a_{t+r} all lie inside row t's episode (and at or after
    local step ``min_local``)."""
    t = design.local_t[rows]
    lowest = (min_local + lags) - t                 # the shifts row t admits, per row
    highest = design.ep_len[rows] - 1 - t
    r = shifts[:, None]
    out: NDArray[np.bool_] = (r >= lowest[None, :]) & (r <= highest[None, :])
    return out


def check_fit_params(alpha: float, delta: float, n_splits: int) -> None:
    """The parameters every split-and-score estimator shares: ridge ``alpha`` >= 0, Huber
    ``delta`` > 0, at least one split."""
    if not alpha >= 0:
        raise ConfigError(f"alpha must be >= 0, got {alpha}")
    if not delta > 0:
        raise ConfigError(f"delta must be > 0, got {delta}")
    if int(n_splits) < 1:
        raise ConfigError(f"n_splits must be >= 1, got {n_splits}")


class _Base:
    name: ClassVar[str] = ""

    def _check_common(self, design: ShiftDesign, max_shift: int) -> NDArray[np.int64]:
        shifts = shift_grid(max_shift)
        if design.n_rows == 0:
            raise ConfigError("the design has no rows")
        return shifts


def combine_curves(curves: FloatArray) -> FloatArray:
    """One score curve from several models' curves: each divided by its lowest finite value
    (so each counts as relative excess loss), then averaged. A single curve is returned as is."""
    out: FloatArray = combine(np.asarray(curves, dtype=np.float64)[None])[0]
    return out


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

    def _validate(self) -> None:
        check_fit_params(self.alpha, self.delta, self.n_splits)
        if int(self.action_lags) < 0:
            raise ConfigError(f"action_lags must be >= 0, got {self.action_lags}")
        if self.action_model not in ("delta", "target"):
            raise ConfigError(f"action_model must be delta or target, got {self.action_model!r}")

    def fit(self, design: ShiftDesign, max_shift: int) -> RidgeHuberEstimator:
        self._validate()
        shifts = self._check_common(design, max_shift)
        moving = design.motion_mask(self.motion_percentile)
        n_splits = int(self.n_splits)
        comps: list[FloatArray] = []
        bases: list[FloatArray] = []
        self.episode_losses_: EpisodeLosses | None = None
        for k in range(n_splits):
            train_ep = demo_split(design.n_episodes, self.train_frac, self.seed, k)
            per: dict[str, FloatArray] | None = {} if self.per_episode and k == 0 else None
            c, b = self._score_split(design, shifts, moving, design.rows_of(train_ep), per)
            comps.append(np.array(c))
            bases.append(np.array(b))
            if per:
                names = ["loss"] + (["loss_sub"] if len(c) > 1 else [])
                held = EpisodeLosses(np.stack([per[n] for n in names]), per["rows"],
                                     ~train_ep, float(per["dy"]))
                self.episode_losses_ = held._replace(
                    training=_adder(held, per["training"], names))  # type: ignore[arg-type]
        # Average over splits (a shift not finite in every split is not finite).
        self.components_ = np.mean(np.stack(comps), axis=0)            # C x S
        self.component_baselines_ = np.mean(np.stack(bases), axis=0)   # C
        self.scores_ = combine_curves(self.components_)
        self.shifts_ = shifts
        self.baseline_ = (float(self.component_baselines_[0])
                          if len(self.components_) == 1 else None)
        return self

    def _score_split(self, design: ShiftDesign, shifts: NDArray[np.int64],
                     moving: NDArray[np.bool_], train_rows: NDArray[np.bool_],
                     per_episode: dict[str, FloatArray] | None = None
                     ) -> tuple[list[FloatArray], list[float]]:
        lags = int(self.action_lags)
        target = self.action_model == "target"
        raw = action_changes(design) if target else design.actions
        min_local = 1 if target else 0
        a_mu, a_sd = _scale(raw[train_rows])
        a_std = (raw - a_mu) / a_sd
        s_std = None
        if self.state_covariate:
            s_mu, s_sd = _scale(design.states[train_rows])
            s_std = (design.states - s_mu) / s_sd
        y_mu, y_sd = _scale(design.deltas[train_rows & moving])
        y_std = (design.deltas - y_mu) / y_sd
        usable = moving
        v_std = None
        if self.velocity_covariate or target:  # the previous state change must be observed
            usable = moving & (design.local_t >= 1)
            v_std = np.zeros_like(y_std)
            v_std[1:] = y_std[:-1]
        extra = [m for m in (s_std, v_std) if m is not None]
        z_std = (extra[0] if len(extra) == 1 else np.concatenate(extra, axis=1) if extra
                 else np.zeros((design.n_rows, 0)))
        tr_all = np.flatnonzero(usable & train_rows)
        va_all = np.flatnonzero(usable & ~train_rows)
        scores, sub_scores = _ridge_scores_all_shifts(
            design, a_std, z_std, y_std, tr_all, va_all, shifts, lags, self.alpha, self.delta,
            with_submodel=self.velocity_covariate and self.ensemble and not target,
            min_local=min_local, per_episode=per_episode)
        # Coupling baseline: the same model without the actions (the train mean, or a ridge
        # on the non-action covariates) on the zero-shift rows.
        ok0 = design.pair_mask(0, lags + min_local) & usable
        tr0, va0 = np.flatnonzero(ok0 & train_rows), np.flatnonzero(ok0 & ~train_rows)
        base = np.nan
        if len(va0) and len(tr0):
            extra = [m for m in (s_std, v_std) if m is not None]
            pred = np.broadcast_to(y_std[tr0].mean(axis=0), (len(va0), y_std.shape[1]))
            if extra:
                Z = np.concatenate([m[tr0] for m in extra], axis=1)
                Zv = np.concatenate([m[va0] for m in extra], axis=1)
                zm, ym0 = Z.mean(axis=0), y_std[tr0].mean(axis=0)
                G0 = (Z - zm).T @ (Z - zm) + self.alpha * np.eye(Z.shape[1])
                W0 = np.linalg.solve(G0, (Z - zm).T @ (y_std[tr0] - ym0))
                pred = (Zv - zm) @ W0 + ym0
            base = huber(y_std[va0] - pred, self.delta)
        if sub_scores is None:
            return [scores], [float(base)]
        mean_only = (huber(y_std[va0] - y_std[tr0].mean(axis=0), self.delta)
                     if len(va0) and len(tr0) else np.nan)
        return [scores, sub_scores], [float(base), float(mean_only)]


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
