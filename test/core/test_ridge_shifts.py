"""The all-shifts ridge statistics (every shift's Gram blocks, the solves, the held-out losses)
against a plain per-shift fit on the valid rows of each shift."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from actsync_ros.core.corpus import Corpus, Episode
from actsync_ros.core.design import ShiftDesign, build_design
from actsync_ros.core.stats import FitSpec, _shift_gram, _row_losses, _solve


def _ridge_scores_all_shifts(d, a, z, y, tr, va, shifts, lags, alpha, delta, with_submodel,
                             min_local, lagged=None):
    """Held-out scores of every shift from `core.stats`'s passes on given rows."""
    pr = SimpleNamespace(design=d, a_std=a, z_std=z, y_std=y, tr=tr, min_local=min_local)
    q = z.shape[1]
    spec = FitSpec(shifts=shifts, exponents=None, motion_sd=None, threshold=None,
                   target=min_local == 1, lags=lags, state_covariate=False, velocity=q > 0,
                   submodel=with_submodel and q > 0)
    M, s, n = _shift_gram(pr, spec, lagged)
    base = (np.zeros(q), np.zeros(y.shape[1]), np.zeros((q, q)), np.zeros((q, y.shape[1])))
    sol = _solve(M, s, n, base, 0, a.shape[1] * (lags + 1), q, y.shape[1], alpha,
                 spec.submodel)
    loss, loss_sub, counts = _row_losses(pr, va, spec, sol, delta)
    nv = counts.sum(axis=0)
    scored = sol.ok & (nv > 0)

    def curve(x):
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(scored, np.nansum(x, axis=0) / (nv * y.shape[1]), np.nan)

    return curve(loss), None if loss_sub is None else curve(loss_sub)


def _huber_mean(e: np.ndarray, delta: float) -> float:
    a = np.abs(e)
    return float(np.mean(np.where(a <= delta, 0.5 * a ** 2, delta * (a - 0.5 * delta))))


def _per_shift(d: ShiftDesign, a, z, y, tr, va, shifts, lags, alpha, delta, actions_only,
               min_local):
    out = np.full(len(shifts), np.nan)
    for j, r in enumerate(shifts):
        def rows_ok(rows, r=int(r)):
            lo = d.local_t[rows] + r - lags
            return rows[(lo >= min_local) & (d.local_t[rows] + r < d.ep_len[rows])]

        def feats(rows, r=int(r)):
            cols = [a[rows + r - k] for k in range(lags + 1)]
            if not actions_only:
                cols.append(z[rows])
            return np.concatenate(cols, axis=1)

        t, v = rows_ok(tr), rows_ok(va)
        p = a.shape[1] * (lags + 1) + z.shape[1]
        if len(t) <= p + 1 or len(v) == 0:
            continue
        X, Y = feats(t), y[t]
        xm, ym = X.mean(axis=0), Y.mean(axis=0)
        W = np.linalg.solve((X - xm).T @ (X - xm) + alpha * np.eye(X.shape[1]),
                            (X - xm).T @ (Y - ym))
        out[j] = _huber_mean(y[v] - ((feats(v) - xm) @ W + ym), delta)
    return out


@pytest.mark.parametrize("lagged", [False, True])
@pytest.mark.parametrize("lags,min_local,q", [(0, 0, 0), (0, 1, 2), (2, 0, 1), (1, 1, 3)])
def test_all_shift_scores_equal_a_per_shift_fit(lags, min_local, q, lagged):
    """Both ways of summing the shifted actions' blocks (gathered shift by shift, lagged
    sums of every shift at once) give the per-shift fit's scores."""
    rng = np.random.default_rng(lags * 10 + min_local + q)
    eps = tuple(Episode(states={"s": rng.normal(size=(T + 1, 3))},
                        actions=rng.normal(size=(T, 2)))
                for T in (6, 9, 14, 25, 31, 40, 12, 8))
    d = build_design(Corpus(eps, ("s",), 0.05, (), {}))
    a = rng.normal(size=(d.n_rows, 2))
    z = rng.normal(size=(d.n_rows, q))
    y = rng.normal(size=(d.n_rows, 3))
    rows = np.flatnonzero(rng.random(d.n_rows) < 0.85)
    m = rng.random(len(rows)) < 0.6
    tr, va = rows[m], rows[~m]
    shifts = np.arange(-38, 39)  # the outer shifts leave too few rows: NaN in both
    full, sub = _ridge_scores_all_shifts(d, a, z, y, tr, va, shifts, lags, 0.01, 1.0,
                                         with_submodel=True, min_local=min_local,
                                         lagged=lagged)
    want = _per_shift(d, a, z, y, tr, va, shifts, lags, 0.01, 1.0, False, min_local)
    assert np.array_equal(np.isnan(full), np.isnan(want))
    assert np.isfinite(want).sum() >= 5 and np.isnan(want).any()
    np.testing.assert_allclose(full, want, rtol=1e-10)
    if q == 0:
        assert sub is None
    else:
        want_a = _per_shift(d, a, z, y, tr, va, shifts, lags, 0.01, 1.0, True, min_local)
        assert sub is not None
        ok = np.isfinite(want) & np.isfinite(want_a)
        np.testing.assert_allclose(sub[ok], want_a[ok], rtol=1e-10)
