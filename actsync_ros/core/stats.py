"""The ridge audit as a map-reduce over shards of a corpus (``engine/`` runs the maps).

`RidgeHuberEstimator` fits every shift on one design held in memory. Every quantity it
needs is a sum over rows, so the same fit can be computed shard by shard (a shard is a
subset of the corpus's episodes, in collection order) where the files are, with only small
arrays travelling:

1. ``maxima``: per column, the largest magnitude (what the design's unit taming decides on);
2. ``delta_moments``: count, mean and squared deviations of the observed state changes
   (their standard deviation scales the motion values);
3. ``motion_summary``, ``motion_cells``, ``motion_values``: the motion percentile of the
   whole corpus, exactly (the two order statistics numpy's percentile interpolates
   between, found by histogram rounds that narrow the range until few values are left,
   which then travel; one scalar per step never has to);
4. ``train_moments``: per column moments of the training rows (the standardisation);
5. ``gram``: per shift, the Gram matrix and sums of [shifted actions, covariates, target]
   over the valid training rows (p x p, a few hundred numbers per shift), solved once;
6. ``huber``: per shift, the Huber loss summed over the valid held-out rows.

`fit_sharded` drives the passes through a caller's ``run(fn, args_per_shard)``; with one
shard it is the estimator's own fit to floating-point noise (sums taken in another order),
and any sharding gives the same result to that noise. The demo-level split is taken over
the corpus's episodes in collection order (`demo_split`), so it does not depend on the
sharding either.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import reduce
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .corpus import Corpus
from .design import ShiftDesign, action_changes, build_design, column_maxima, demo_split
from .errors import ConfigError, CorpusError
from .evidence import EpisodeLosses
from .estimators import _huber_rows_inplace, _huber_sum, _valid_rows, combine_curves

__all__ = ["Moments", "FitSpec", "Standard", "Solution", "ShardFit", "fit_sharded",
           "maxima", "delta_moments", "motion_values", "train_moments", "gram", "huber",
           "percentile_of", "percentile_exact", "motion_summary", "motion_cells",
           "motion_between", "RunShards"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

#: ``run(fn, args)``: for shard i, ``fn(shard_corpus_i, *args[i])``, results in shard order
RunShards = Callable[[Callable[..., Any], Sequence[tuple[Any, ...]]], list[Any]]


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
    exponents: tuple[IntArray, IntArray]      # unit taming of actions, states
    motion_sd: FloatArray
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
class ShardFit:
    """The estimator's fitted attributes, as `RidgeHuberEstimator.fit` sets them."""

    shifts_: IntArray
    scores_: FloatArray
    components_: FloatArray
    component_baselines_: FloatArray
    baseline_: float | None
    n_pairs: int
    episode_losses_: EpisodeLosses | None = None   # held-out rows only (no training rows)


# --- per-shard passes (pure functions of one shard and small arguments) -----------------

def maxima(corpus: Corpus) -> tuple[FloatArray, FloatArray]:
    return column_maxima(corpus)


def _design(corpus: Corpus, exponents: tuple[IntArray, IntArray],
            motion_sd: FloatArray | None) -> ShiftDesign:
    return build_design(corpus, exponents=exponents,
                        motion_sd=np.ones(1) if motion_sd is None else motion_sd,
                        require_delta=False)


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
    """One shard's standardised rows for one fit, exactly as `_score_split` forms them."""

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

    def actions_at(self, rows: IntArray, r: int, lags: int) -> FloatArray:
        cols = [self.a_std[rows + r - lag] for lag in range(lags + 1)]
        return cols[0] if len(cols) == 1 else np.concatenate(cols, axis=1)


def train_moments(corpus: Corpus, spec: FitSpec, train_ep: BoolArray
                  ) -> tuple[Moments, Moments | None, Moments, IntArray]:
    """Moments of the training rows (actions or their changes, states, moving state
    changes) and the row counts: pairs at shift 0, usable train / held-out rows, baseline
    train / held-out rows."""
    d = _design(corpus, spec.exponents, spec.motion_sd)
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


def gram(corpus: Corpus, spec: FitSpec, train_ep: BoolArray, std: Standard
         ) -> tuple[FloatArray, FloatArray, IntArray, tuple[FloatArray, ...]]:
    """Per shift j: M_j = X^T X and s_j = X^T 1 over the valid training rows, with
    X = [shifted actions (lags), covariates, state change], and their count; and the
    baseline's [covariates, state change] moments over its training rows."""
    pr = _Prepared(_design(corpus, spec.exponents, spec.motion_sd), spec, train_ep, std)
    shifts, lags = spec.shifts, spec.lags
    pa = pr.a_std.shape[1] * (lags + 1)
    P = pa + pr.z_std.shape[1] + pr.y_std.shape[1]
    S = len(shifts)
    M = np.zeros((S, P, P))
    s = np.zeros((S, P))
    n = np.zeros(S, dtype=np.int64)
    if len(pr.tr):
        m_tr = _valid_rows(pr.design, pr.tr, shifts, lags, pr.min_local)
        ZY = np.concatenate([pr.z_std[pr.tr], pr.y_std[pr.tr]], axis=1)
        for j in range(S):
            mj = m_tr[j]
            rows = pr.tr[mj]
            X = np.concatenate([pr.actions_at(rows, int(shifts[j]), lags), ZY[mj]], axis=1)
            M[j] = X.T @ X
            s[j] = X.sum(axis=0)
            n[j] = len(rows)
    Z0, Y0 = pr.z_std[pr.tr0], pr.y_std[pr.tr0]
    base = (Z0.sum(axis=0), Y0.sum(axis=0), Z0.T @ Z0, Z0.T @ Y0)
    return M, s, n, base


def huber(corpus: Corpus, spec: FitSpec, train_ep: BoolArray, std: Standard, sol: Solution,
          delta: float) -> tuple[FloatArray, FloatArray, IntArray, FloatArray, FloatArray]:
    """Per shift: the Huber loss summed over the valid held-out rows (full model, actions-only
    sub-model) and their count; the baseline's and the mean-only model's summed losses; and
    per episode of the shard (3 x E x S: full, sub-model, valid rows) the same held-out sums,
    for the episode-resampling interval (`evidence.subframe`)."""
    pr = _Prepared(_design(corpus, spec.exponents, spec.motion_sd), spec, train_ep, std)
    shifts, lags = spec.shifts, spec.lags
    pa = pr.a_std.shape[1] * (lags + 1)
    q = pr.z_std.shape[1]
    S = len(shifts)
    full, sub = np.zeros(S), np.zeros(S)
    nv = np.zeros(S, dtype=np.int64)
    E = pr.design.n_episodes
    per = np.zeros((3, E, S))
    if len(pr.va):
        m_va = _valid_rows(pr.design, pr.va, shifts, lags, pr.min_local)
        for j in range(S):
            rows = pr.va[m_va[j]]
            if not sol.ok[j] or len(rows) == 0:
                continue
            ep = pr.design.episode[rows]
            per[2, :, j] = np.bincount(ep, minlength=E)
            Av = pr.actions_at(rows, int(shifts[j]), lags)
            Yv = pr.y_std[rows]
            pred = Av @ sol.W[j, :pa]
            if q:
                pred += pr.z_std[rows] @ sol.W[j, pa:]
            pred += sol.c0[j]
            pred -= Yv
            h = _huber_rows_inplace(pred, delta)
            full[j] = float(h.sum())
            per[0, :, j] = np.bincount(ep, weights=h, minlength=E)
            nv[j] = len(rows)
            if sol.Wa is not None and sol.c0a is not None:
                pred_a = Av @ sol.Wa[j]
                pred_a += sol.c0a[j]
                pred_a -= Yv
                h = _huber_rows_inplace(pred_a, delta)
                sub[j] = float(h.sum())
                per[1, :, j] = np.bincount(ep, weights=h, minlength=E)
    base = np.zeros(2)
    if len(pr.va0) and sol.ym0 is not None:
        Yv0 = pr.y_std[pr.va0]
        if sol.W0 is not None and sol.zm0 is not None:
            pred0 = (pr.z_std[pr.va0] - sol.zm0) @ sol.W0 + sol.ym0
        else:
            pred0 = np.broadcast_to(sol.ym0, Yv0.shape)
        base[0] = float(_huber_sum(Yv0 - pred0, delta).sum())
        base[1] = float(_huber_sum(Yv0 - sol.ym0, delta).sum())
    return full, sub, nv, base, per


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
                 delta: float, evidence: list[EpisodeLosses] | None = None
                 ) -> tuple[list[FloatArray], list[float], int]:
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
        ok = np.zeros(S, dtype=bool)
        sol = dataclasses.replace(sol, ok=ok)
    hub = run(huber, [(spec, t, std, sol, delta) for t in train_eps])
    full_sum = np.sum([h[0] for h in hub], axis=0)
    sub_sum = np.sum([h[1] for h in hub], axis=0)
    nv = np.sum([h[2] for h in hub], axis=0)
    bsum = np.sum([h[3] for h in hub], axis=0)
    scored = sol.ok & (nv > 0)
    if evidence is not None:
        per = np.concatenate([h[4] for h in hub], axis=1)          # 3 x E x S
        loss = per[:2] if spec.submodel else per[:1]
        loss = np.where(scored[None, None, :], loss, np.nan)
        evidence.append(EpisodeLosses(loss, per[2], ~np.concatenate(train_eps), float(dy)))
    with np.errstate(invalid="ignore", divide="ignore"):
        full = np.where(scored, full_sum / (nv * dy), np.nan)
        sub = np.where(scored, sub_sum / (nv * dy), np.nan)
    has_base = n_va0 > 0 and n_tr0 > 0
    b = float(bsum[0] / (n_va0 * dy)) if has_base else np.nan
    if not spec.submodel:
        return [full], [b], n_pairs
    mean_only = float(bsum[1] / (n_va0 * dy)) if has_base else np.nan
    return [full, sub], [b, mean_only], n_pairs


def fit_sharded(run: RunShards, n_eps: Sequence[int], shifts: IntArray, params: dict[str, Any],
                motion_limit: int = 1 << 18) -> ShardFit:
    """`RidgeHuberEstimator(**params).fit` on the concatenation of the shards (``n_eps``
    episodes each, in collection order), computed with ``run`` pass by pass; at most
    ``motion_limit`` motion values travel (`percentile_exact`)."""
    alpha = float(params.get("alpha", 0.01))
    delta = float(params.get("delta", 1.0))
    pct = params.get("motion_percentile", 60.0)
    train_frac = float(params.get("train_frac", 0.7))
    seed = params.get("seed", 0)
    n_splits = int(params.get("n_splits", 1))
    lags = int(params.get("action_lags", 0))
    target = params.get("action_model", "delta") == "target"
    velocity_cov = bool(params.get("velocity_covariate", False))
    ensemble = bool(params.get("ensemble", True))
    if not alpha >= 0 or not delta > 0 or n_splits < 1 or lags < 0:
        raise ConfigError(f"invalid ridge parameters: alpha {alpha}, delta {delta}, "
                          f"n_splits {n_splits}, action_lags {lags}")
    mx = run(maxima, [() for _ in n_eps])
    a_big = np.max([m[0] for m in mx], axis=0)
    s_big = np.max([m[1] for m in mx], axis=0)
    from .design import tame_exponents

    exps = (tame_exponents(a_big), tame_exponents(s_big))
    dm = merge_all(run(delta_moments, [(exps,) for _ in n_eps]))
    if dm.n == 0:
        raise CorpusError("no episode has an observed state change")
    sd = dm.std()
    sd = np.where(sd > 0, sd, 1.0)
    threshold: float | None = None
    if pct is not None and float(pct) > 0:
        if not 0 <= float(pct) < 100:
            raise ConfigError(f"motion_percentile must lie in [0, 100), got {pct}")
        threshold = percentile_exact(run, len(n_eps), exps, sd, float(pct), limit=motion_limit)
    spec = FitSpec(shifts=shifts, exponents=exps, motion_sd=sd, threshold=threshold,
                   target=target, lags=lags,
                   state_covariate=bool(params.get("state_covariate", False)),
                   velocity=velocity_cov or target,
                   submodel=velocity_cov and ensemble and not target)
    total = int(sum(n_eps))
    comps: list[FloatArray] = []
    bases: list[FloatArray] = []
    n_pairs = 0
    evidence: list[EpisodeLosses] = []
    for k in range(n_splits):
        train = demo_split(total, train_frac, None if seed is None else int(seed), k)
        c, b, n_pairs = _score_split(run, spec, _split_masks(n_eps, train), alpha, delta,
                                     evidence if k == 0 else None)
        comps.append(np.array(c))
        bases.append(np.array(b))
    components = np.mean(np.stack(comps), axis=0)
    baselines = np.mean(np.stack(bases), axis=0)
    return ShardFit(shifts_=shifts, scores_=combine_curves(components), components_=components,
                    component_baselines_=baselines,
                    baseline_=float(baselines[0]) if len(components) == 1 else None,
                    n_pairs=n_pairs, episode_losses_=evidence[0] if evidence else None)
