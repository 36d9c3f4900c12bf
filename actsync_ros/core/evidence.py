"""Per-episode evidence of a shift fit: the sub-frame estimate, its interval and stability.

The ridge fit (``RidgeHuberEstimator(per_episode=True)``) leaves, per episode and shift, the
Huber loss its rows have under the training fit (`EpisodeLosses`). From it:

- the held-out score curve of any reweighting of the held-out episodes, so resampling whole
  episodes (a bootstrap over demonstrations, the unit the split is taken over) gives the
  spread of the integer pick (``stability``) and of the sub-frame estimate (the interval);
- the sub-frame estimate: on the control-rate curve the vertex of the parabola through the
  best shift and its two neighbours; on a finer grid (the state re-gridded at fractions of a
  frame, `fine_curve`) the best point of that grid refined the same way;
- per-episode costs for the change-point search (``core/segments.py``).

The resampling keeps the fit fixed and resamples the episodes it is scored on: it measures
how much the verdict depends on which demonstrations were held out, not the fit's own noise,
and ``RESOLUTION`` widens the interval by what the grid itself cannot resolve.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = ["EpisodeLosses", "Subframe", "held_out_curves", "combine", "vertex", "subframe",
           "pick_counts", "episode_costs", "RESOLUTION", "N_RESAMPLES"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: resamples of the held-out episodes per audit
N_RESAMPLES = 200

#: half-width added to the resampled interval for what each grid cannot resolve, in frames:
#: on the control-rate grid the parabola vertex is biased by up to about a quarter frame
#: (measured on the fractional-delay probe, REPORT.md), on a grid of n_sub points per frame
#: half a grid step
RESOLUTION = {"control": 0.3}


class EpisodeLosses(NamedTuple):
    """``loss``: C x E x S summed Huber loss (C model components, E episodes, S shifts; NaN
    for a shift that could not be fit); ``rows``: E x S valid rows; ``held_out``: E, the
    episodes the score is taken on; ``dy``: target width (the loss is per element). The
    sums cover the held-out rows; ``training``, when known, gives the evidence of every
    episode (the training rows added, scored by the same fit)."""

    loss: FloatArray
    rows: FloatArray
    held_out: NDArray[np.bool_]
    dy: float
    training: Callable[[], EpisodeLosses] | None = None

    def complete(self) -> EpisodeLosses:
        """Every episode's evidence (the held-out episodes' alone when unknown)."""
        return self if self.training is None else self.training()


class Subframe(NamedTuple):
    shift_subframe: float | None
    interval: tuple[float, float] | None
    stability: float | None
    method: str
    resolution: float


def held_out_curves(el: EpisodeLosses, weights: FloatArray) -> FloatArray:
    """B x C x S component score curves for B weightings (B x E) of the episodes."""
    num = np.einsum("be,ces->bcs", weights, np.nan_to_num(el.loss, nan=0.0))
    den = (weights @ el.rows)[:, None, :] * el.dy
    bad = ~np.isfinite(el.loss).all(axis=1)                           # C x S: not fit
    with np.errstate(invalid="ignore", divide="ignore"):
        out = num / den
    out[:, bad] = np.nan
    out[~np.isfinite(out)] = np.nan
    return np.asarray(out, dtype=np.float64)


def combine(curves: FloatArray, mins: FloatArray | None = None) -> FloatArray:
    """(..., C, S) component curves as one curve per leading index: each component divided by
    ``mins`` (its own lowest value when None), then averaged (one component: as is)."""
    if curves.shape[-2] == 1 and mins is None:
        return np.asarray(curves[..., 0, :], dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        if mins is None:
            m = np.nanmin(np.where(np.isfinite(curves), curves, np.inf), axis=-1,
                          keepdims=True)
            m = np.where(np.isfinite(m), m, np.nan)
        else:
            m = mins[..., :, None]
        out = np.mean(curves / m, axis=-2)
    return np.asarray(out, dtype=np.float64)


def _picks(values: FloatArray, curves: FloatArray) -> IntArray:
    """`_pick` of every row of ``curves`` (B x S); -1 where a row has no finite value."""
    order = np.array(sorted(range(len(values)),
                            key=lambda j: (abs(float(values[j])), float(values[j]))))
    c = np.where(np.isfinite(curves), curves, np.inf)[:, order]
    j = np.argmin(c, axis=1)
    out: IntArray = np.where(np.isfinite(c[np.arange(len(c)), j]), order[j], -1)
    return out


def _vertices(values: FloatArray, curves: FloatArray, picks: IntArray | None = None
              ) -> FloatArray:
    """`vertex` of every row of ``curves`` (B x S), around ``picks`` (default: each row's
    own best point); NaN where a row has no finite value."""
    B, S = curves.shape
    j = _picks(values, curves) if picks is None else picks
    out = np.full(B, np.nan)
    has = j >= 0
    out[has] = values[j[has]]
    inner = has & (j > 0) & (j < S - 1)
    b = np.flatnonzero(inner)
    if b.size and S > 1:
        step = float(values[1] - values[0])
        lo, mid, hi = curves[b, j[b] - 1], curves[b, j[b]], curves[b, j[b] + 1]
        den = lo - 2.0 * mid + hi
        good = np.isfinite(lo) & np.isfinite(hi) & (den > 0)
        with np.errstate(invalid="ignore", divide="ignore"):
            off = np.clip(0.5 * (lo - hi) / den, -0.5, 0.5)
        out[b[good]] += step * off[good]
    return out


def vertex(values: FloatArray, curve: FloatArray, j: int | None = None) -> float | None:
    """The minimum of the parabola through the best point of an evenly spaced curve (or
    point ``j``) and its two neighbours, kept within half a step of that point (the point
    itself at an edge or next to a missing value); None when no value is finite."""
    picks = None if j is None else np.array([j], dtype=np.int64)
    v = float(_vertices(values, np.asarray(curve, dtype=np.float64)[None, :], picks)[0])
    return None if np.isnan(v) else v


def _resample_weights(held_out: NDArray[np.bool_], n: int, seed: int | None) -> FloatArray:
    from .design import make_rng

    idx = np.flatnonzero(held_out)
    E = len(held_out)
    if idx.size == 0:
        return np.zeros((n, E))
    rng = make_rng(seed, 7919)
    draws = rng.integers(0, idx.size, size=(n, idx.size))
    # every resample's counts in one pass: resample b counts episode e in cell b * E + e
    cells = (np.arange(n)[:, None] * E + idx[draws]).ravel()
    return np.bincount(cells, minlength=n * E).reshape(n, E).astype(np.float64)


def _resampled_picks(shifts: IntArray, curves: FloatArray) -> IntArray:
    """Per resample (B x C x S component curves), the index of the shift it picks (-1: none)."""
    return _picks(shifts.astype(np.float64), combine(curves))


def pick_counts(shifts: IntArray, el: EpisodeLosses, n_resamples: int = N_RESAMPLES,
                seed: int | None = 0) -> IntArray:
    """Per shift, how many of ``n_resamples`` resamples of the held-out episodes pick it (the
    same resamples as `subframe`'s interval)."""
    w = _resample_weights(el.held_out, n_resamples, seed)
    picks = _resampled_picks(shifts, held_out_curves(el, w))
    return np.bincount(picks[picks >= 0], minlength=len(shifts)).astype(np.int64)


def subframe(shifts: IntArray, shift: int, el: EpisodeLosses,
             fine: list[tuple[float, EpisodeLosses]] | None = None,
             n_resamples: int = N_RESAMPLES, seed: int | None = 0) -> Subframe:
    """The sub-frame repair shift, its 95 % interval and the stability of the integer pick.

    ``el`` is the control-rate fit's evidence. ``fine``, when the state was sampled faster
    than the commands, holds one fit per fraction o of a frame the state was re-gridded at
    (o = 0 first): a repair shift r at fraction o is the real shift r - o."""
    w = _resample_weights(el.held_out, n_resamples, seed)
    full = el.held_out.astype(np.float64)[None, :]
    base = held_out_curves(el, w)                                     # B x C x S
    picks = _resampled_picks(shifts, base)
    stability = (float(np.mean((picks >= 0) & (shifts[np.maximum(picks, 0)] == shift)))
                 if len(picks) else None)
    if fine:
        values, curves_full, curves_b = _fine(shifts, fine, w, full)
        n_sub = len(fine)
        res = 0.5 / n_sub
        method = f"fine grid of 1/{n_sub} frame (state re-gridded between commands)"
    else:
        # The vertex is taken on the first component alone: with the previous state change
        # as a covariate (the arm's momentum), that model absorbs the robot's own response
        # lag, and its curve is centred on the logging delay; the actions-only model of the
        # ensemble leans by up to a frame toward the response lag (measured on the scripted
        # robosuite datasets: median error 0.18/0.03/0.07 frame on Lift/Can/Square against
        # 0.35/0.30/0.26 for the combined curve, docs in README "Sub-frame resolution").
        # The parabola is centred on the integer pick (of the combined curve, resample by
        # resample), so the sub-frame shift stays within half a frame of `shift`.
        values = shifts.astype(np.float64)
        curves_full = held_out_curves(el, full)[0, 0]
        curves_b = base[:, 0]
        res = RESOLUTION["control"]
        method = "parabola through the control-rate scores"
        at = np.flatnonzero(shifts == shift)
        point = vertex(values, curves_full, int(at[0])) if at.size else None
        if point is None:
            return Subframe(None, None, stability, method, res)
        return _interval(point, _vertices(values, curves_b, picks), stability, method, res)
    point = vertex(values, curves_full)
    if point is None:
        return Subframe(None, None, stability, method, res)
    vs = _vertices(values, curves_b)
    return _interval(point, vs, stability, method, res)


def _interval(point: float, vs: FloatArray, stability: float | None, method: str,
              res: float) -> Subframe:
    """The 95 % percentile interval of the resampled estimates ``vs``, holding ``point``,
    widened by ``res`` on each side."""
    vs = vs[np.isfinite(vs)]
    if vs.size == 0:
        return Subframe(point, None, stability, method, res)
    lo, hi = np.percentile(vs, [2.5, 97.5])
    lo, hi = min(float(lo), point) - res, max(float(hi), point) + res
    return Subframe(point, (lo, hi), stability, method, res)


def _fine(shifts: IntArray, fine: list[tuple[float, EpisodeLosses]], w: FloatArray,
          full: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The fine grid r - o over all fractions o, sorted, with the whole held-out curve and
    the resampled curves, every component divided by its lowest value over the whole grid."""
    parts_full = [held_out_curves(el, full)[0] for _, el in fine]      # each C x S
    parts_b = [held_out_curves(el, w) for _, el in fine]               # each B x C x S
    c_full = np.concatenate(parts_full, axis=1)                        # C x (n S)
    c_b = np.concatenate(parts_b, axis=2)                              # B x C x (n S)
    values = np.concatenate([shifts.astype(np.float64) - o for o, _ in fine])
    order = np.argsort(values, kind="stable")
    with np.errstate(invalid="ignore"):
        mins = np.nanmin(np.where(np.isfinite(c_full), c_full, np.inf), axis=1)
        bmins = np.nanmin(np.where(np.isfinite(c_b), c_b, np.inf), axis=2)
    return (values[order], combine(c_full[None, :, order], mins[None, :])[0],
            combine(c_b[:, :, order], bmins))


def episode_costs(el: EpisodeLosses) -> FloatArray:
    """E x S: per episode, its relative loss at each shift (each component divided by that
    component's lowest whole-corpus held-out score, averaged) times its number of rows, so
    that costs add over episodes; +inf where a shift could not be fit, 0 for an episode
    without rows."""
    whole = held_out_curves(el, np.ones((1, el.rows.shape[0])))[0]   # C x S, all episodes
    with np.errstate(invalid="ignore", divide="ignore"):
        m = np.nanmin(np.where(np.isfinite(whole), whole, np.inf), axis=1)   # C
        per_row = el.loss / (el.rows[None] * el.dy) / m[:, None, None]       # C x E x S
        rel = np.mean(per_row, axis=0)                                        # E x S
    n = el.rows.max(axis=1)
    cost = np.where(el.rows > 0, rel * n[:, None], 0.0)
    cost[:, ~np.isfinite(el.loss).all(axis=(0, 1))] = np.inf
    cost[~np.isfinite(cost)] = np.inf
    return np.asarray(cost, dtype=np.float64)
