"""The state-conditioned shift model of gripper channels.

A gripper command is an absolute open/close target, not a change: what the fingers do at a
step depends on the command *and* on where they are (a finger already open does not move on
"open"; one closed on the object does not move on "close") and on how fast they already move
(the finger servo accelerates for a few steps). The delta model of the arm (the change from
the command alone) therefore fits a gripper badly, and its motion filter keeps the fast steps
of a closing and drops the still steps around it, which are the ones that date the command.

This model regresses the state change s_{t+1} - s_t on the shifted command a_{t+r} and on the
current state s_t and previous change s_t - s_{t-1}, with the command interacting with them:
the features are [1, a_{t+r}] x (a polynomial of degree 2 in [s_t, s_t - s_{t-1}]), a
different servo law for each command, smooth in the state. Every step with an observed
previous change is used (no motion filter): a step before a command change is as telling as
one after it. As in the ridge estimator, the fit is made on a demo-level training split and
each shift is scored by the held-out Huber loss (lower is better); ``baseline_`` is the same
model without the command, so the coupling says how much the command explains.

On the bundled Lift sample (25 demos, one closing each) the arm's delta ridge puts the clean
gripper at -7 (confidence 0.07), and with a state covariate at -2; this model gives 0
(confidence 0.14) and recovers injected gripper label shifts of -6..6 exactly (confidence
0.13-0.17; ``benchmarks/channels.py`` records the cases).
It dates the first frame at which a command reaches the state, which is the latency at the
control rate; with a latency that is not a whole number of frames it can round up.
"""
from __future__ import annotations

from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from .design import ShiftDesign, demo_split, shift_grid
from .errors import ConfigError
from .stats import (_huber_rows_inplace, _outer_and_sum, check_fit_params, end_sums,
                    mean_huber as huber)

__all__ = ["ConditionedEstimator", "command_changes"]

FloatArray = NDArray[np.float64]
#: held-out predictions of this many numbers are made at a time (a cache-sized block)
_CACHE = 1 << 16
#: above this many features the state polynomial drops to degree 1 (a wide state would make
#: the quadratic terms outnumber the steps)
MAX_FEATURES = 600


def _standardise(x: FloatArray, rows: NDArray[np.bool_]) -> FloatArray:
    if not rows.any():
        return np.zeros_like(x)
    xr = x[rows]
    mu = xr.mean(axis=0)
    sd = xr.std(axis=0)
    out: FloatArray = (x - mu) / np.where(sd > 1e-12, sd, 1.0)
    return out


def _poly(z: FloatArray, degree: int) -> FloatArray:
    """[1, z, the products z_i z_j (i <= j)] for degree 2; [1, z] for degree 1."""
    cols = [np.ones((len(z), 1)), z]
    if degree >= 2:
        i, j = np.triu_indices(z.shape[1])
        cols.append(z[:, i] * z[:, j])
    return np.concatenate(cols, axis=1)


def command_changes(design: ShiftDesign) -> NDArray[np.bool_]:
    """Rows whose command differs from the previous step's (within an episode)."""
    a = design.actions
    out = np.zeros(design.n_rows, dtype=bool)
    if design.n_rows > 1:
        out[1:] = np.any(a[1:] != a[:-1], axis=1)
    out &= design.local_t >= 1
    return out


def _near(events: NDArray[np.bool_], design: ShiftDesign, reach: int) -> NDArray[np.bool_]:
    """Rows within ``reach`` steps of an event of the same episode."""
    idx = np.flatnonzero(events)
    if idx.size == 0:
        return np.zeros(design.n_rows, dtype=bool)
    start = idx - design.local_t[idx]
    lo = np.maximum(idx - reach, start)
    hi = np.minimum(idx + reach + 1, start + design.ep_len[idx])
    cover = np.zeros(design.n_rows + 1, dtype=np.int64)
    np.add.at(cover, lo, 1)
    np.add.at(cover, hi, -1)
    out: NDArray[np.bool_] = np.cumsum(cover[:-1]) > 0
    return out


class ConditionedEstimator:
    """Held-out score of the state-conditioned model for every shift (see the module text).

    ``alpha`` is the ridge penalty per training row on standardised features, ``delta`` the
    Huber delta on standardised state changes, ``degree`` (1 or 2) that of the state
    polynomial; ``train_frac``, ``seed`` and ``n_splits`` make the demo-level splits as the
    ridge estimator does. Learned: ``shifts_``, ``scores_``, ``baseline_`` (the model without
    the command, at shift 0), ``degree_`` (the degree used) and ``n_informative_`` (steps
    within ``max_shift`` of a command change: the ones that can date it).
    """

    name: ClassVar[str] = "conditioned"

    def __init__(self, alpha: float = 0.01, delta: float = 0.3, degree: int = 2,
                 train_frac: float = 0.7, seed: int | None = 0, n_splits: int = 1) -> None:
        self.alpha = alpha
        self.delta = delta
        self.degree = degree
        self.train_frac = train_frac
        self.seed = seed
        self.n_splits = n_splits

    def _validate(self) -> None:
        check_fit_params(self.alpha, self.delta, self.n_splits)
        if self.degree not in (1, 2):
            raise ConfigError(f"degree must be 1 or 2, got {self.degree}")

    def fit(self, design: ShiftDesign, max_shift: int) -> ConditionedEstimator:
        self._validate()
        shifts = shift_grid(max_shift)
        if design.n_rows == 0:
            raise ConfigError("the design has no rows")
        da, ds = design.actions.shape[1], design.states.shape[1]
        degree = int(self.degree)
        n_z = 2 * ds
        if degree == 2 and (1 + da) * (1 + n_z + n_z * (n_z + 1) // 2) > MAX_FEATURES:
            degree = 1
        usable = design.has_delta & (design.local_t >= 1)
        curves, bases = [], []
        for k in range(int(self.n_splits)):
            train = demo_split(design.n_episodes, self.train_frac, self.seed, k)[design.episode]
            c, b = self._score_split(design, shifts, usable, train, degree)
            curves.append(c)
            bases.append(b)
        self.shifts_ = shifts
        self.scores_ = np.mean(np.stack(curves), axis=0)
        base = float(np.mean(bases))
        self.baseline_ = base if np.isfinite(base) else None
        self.degree_ = degree
        self.n_informative_ = int((_near(command_changes(design), design, int(max_shift))
                                   & usable).sum())
        return self

    def _score_split(self, design: ShiftDesign, shifts: NDArray[np.int64],
                     usable: NDArray[np.bool_], train: NDArray[np.bool_], degree: int
                     ) -> tuple[FloatArray, float]:
        fit_rows = usable & train
        y = _standardise(design.deltas, fit_rows)
        v = np.zeros_like(y)
        v[1:] = y[:-1]                              # the previous change (usable rows only)
        s = _standardise(design.states, fit_rows)
        a = _standardise(design.actions, train)
        Z = _poly(np.concatenate([s, v], axis=1), degree)
        return _scores_from_moments(Z, y, a, design, shifts, usable, train,
                                    float(self.alpha), float(self.delta))


def _command_block(a: FloatArray, rows: NDArray[np.int64], Z: FloatArray) -> FloatArray:
    """The features [1, a_rows] x Z_rows of the given rows (n x (1 + da) * nz)."""
    P = np.concatenate([np.ones((len(rows), 1)), a[rows]], axis=1)
    out: FloatArray = (P[:, :, None] * Z[:, None, :]).reshape(len(rows), -1)
    return out


def _scores_from_moments(Z: FloatArray, y: FloatArray, a: FloatArray, design: ShiftDesign,
                         shifts: NDArray[np.int64], usable: NDArray[np.bool_],
                         train: NDArray[np.bool_], alpha: float, delta: float
                         ) -> tuple[FloatArray, float]:
    """Every shift's held-out score, and the command-blind baseline's, from the training
    rows' moments: ridge on the centred features X_t = [1, a_{t+r}] x Z_t, then the mean
    Huber loss of the held-out rows (what fitting each shift on its own rows gives).

    The moments of a shift are those of shift 0 corrected on the few rows whose features
    differ: rows whose shifted command leaves the episode, or differs from the unshifted
    one (a gripper command holds still between its changes). Held-out predictions are
    Z_t W_0 + sum_i a_{t+r,i} Z_t W_i, with Z W computed once for every shift."""
    S, nz, dy = len(shifts), Z.shape[1], y.shape[1]
    c = 1 + a.shape[1]
    p = c * nz
    lam_floor = max(alpha, 1e-9)
    fit_rows = usable & train
    tr = np.flatnonzero(fit_rows)
    va = np.flatnonzero(usable & ~train)
    X0 = _command_block(a, tr, Z[tr])                    # every training row, shift 0
    Yt = y[tr]
    S2_0, S1_0, SY_0 = X0.T @ X0, X0.sum(axis=0), X0.T @ Yt
    ys_0 = Yt.sum(axis=0)
    local_tr, len_tr = design.local_t[tr], design.ep_len[tr]
    # the rows each shift leaves unpaired (near the episodes' ends), summed once: their
    # [x x^T (upper triangle), x, x y^T, y]
    iu = np.triu_indices(p)
    ends = end_sums(lambda rows: np.concatenate(
        [_outer_and_sum(X0[rows]), (X0[rows][:, :, None] * Yt[rows][:, None, :]).reshape(
            len(rows), -1), Yt[rows]], axis=1), len(iu[0]) + p + p * dy + dy,
        -local_tr, len_tr - 1 - local_tr, shifts)
    W = np.zeros((S, p, dy))
    G = np.zeros((S, p, p))
    B = np.zeros((S, p, dy))
    xm = np.zeros((S, p))
    ym = np.zeros((S, dy))
    fitted = np.zeros(S, dtype=bool)
    for j, r in enumerate(shifts):
        r = int(r)
        ok = (local_tr + r >= 0) & (local_tr + r < len_tr)
        n = int(ok.sum())
        if n < 3:
            continue
        keep = np.flatnonzero(ok)
        changed = keep[np.any(a[tr[keep] + r] != a[tr[keep]], axis=1)]
        if 2 * (len(tr) - n + len(changed)) > len(tr):   # most rows differ: the valid rows
            Xr = _command_block(a, tr[keep] + r, Z[tr[keep]])
            S2, S1, SY = Xr.T @ Xr, Xr.sum(axis=0), Xr.T @ y[tr[keep]]
            ys = y[tr[keep]].sum(axis=0)
        else:          # shift 0's, less the unpaired rows and corrected on the changed ones
            e = ends[j]
            S2 = np.empty((p, p))
            S2[iu] = e[:len(iu[0])]
            S2.T[iu] = e[:len(iu[0])]
            k = len(iu[0])
            S2 = S2_0 - S2
            S1 = S1_0 - e[k:k + p]
            SY = SY_0 - e[k + p:k + p + p * dy].reshape(p, dy)
            ys = ys_0 - e[k + p + p * dy:]
            if len(changed):
                Xd, Xb = X0[changed], _command_block(a, tr[changed] + r, Z[tr[changed]])
                S2 = S2 - Xd.T @ Xd + Xb.T @ Xb
                S1 = S1 - Xd.sum(axis=0) + Xb.sum(axis=0)
                SY = SY - Xd.T @ Yt[changed] + Xb.T @ Yt[changed]
        G[j], B[j], xm[j], ym[j] = _centred(S2, S1, SY, ys, n, lam_floor * n)
        fitted[j] = True
    if fitted.any():
        W[fitted] = np.linalg.solve(G[fitted], B[fitted])
    scores = np.full(S, np.nan)
    if len(va):
        Zv, yv = Z[va], y[va]
        lt, ln = design.local_t[va], design.ep_len[va]
        off = ym - np.einsum("sp,spy->sy", xm, W)                    # ym - xm W per shift
        Wz = W.reshape(S, c, nz, dy).transpose(2, 0, 1, 3).reshape(nz, S * c * dy)
        step = max(1, _CACHE // max(1, len(va) * c * dy))
        for j0 in range(0, S, step):      # a few shifts at a time: temporaries stay cached
            sl = slice(j0, min(j0 + step, S))
            nb = sl.stop - sl.start
            # Z_t W_i for every held-out row, shift of the block and command block
            ZW = (Zv @ Wz[:, sl.start * c * dy:sl.stop * c * dy]).reshape(len(va), nb, c, dy)
            r = shifts[sl][None, :]
            ok = (lt[:, None] + r >= 0) & (lt[:, None] + r < ln[:, None])    # Nv x nb
            ar = a[np.where(ok, va[:, None] + r, va[:, None])]              # Nv x nb x da
            pred = ZW[:, :, 0] + off[sl][None]
            for i in range(1, c):
                pred += ar[:, :, i - 1:i] * ZW[:, :, i]
            pred -= yv[:, None, :]
            h = _huber_rows_inplace(pred, delta)                            # Nv x nb
            h[~ok] = 0.0
            nv = ok.sum(axis=0)
            done = fitted[sl] & (nv > 0)
            scores[sl][done] = h.sum(axis=0)[done] / (nv[done] * dy)
    # the command-blind baseline: the Z block of the shift-0 moments, every usable row
    base = float("nan")
    if len(tr) >= 3 and len(va):
        Gb, Bb, xb, yb = _centred(S2_0[:nz, :nz], S1_0[:nz], SY_0[:nz], ys_0, len(tr),
                                  lam_floor * len(tr))
        Wb = np.linalg.solve(Gb, Bb)
        base = huber(y[va] - ((Z[va] - xb) @ Wb + yb), delta)
    return scores, base


def _centred(S2: FloatArray, S1: FloatArray, SY: FloatArray, ys: FloatArray, n: int,
             lam: float) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The ridge system of centred features from uncentred moments (sum x x^T, sum x,
    sum x y^T, sum y over n rows): G (with the penalty), the right-hand side, and the
    feature and target means."""
    xm, ym = S1 / n, ys / n
    G = S2 - n * np.outer(xm, xm)
    G[np.diag_indices_from(G)] += lam
    return G, SY - n * np.outer(xm, ym), xm, ym
