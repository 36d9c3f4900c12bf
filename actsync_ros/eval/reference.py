"""A straightforward per-shift reference of the default ridge audit: Python loops over shifts
and episodes, scikit-learn's Ridge. Used to check the fast engine's scores and to time it."""
from __future__ import annotations

import numpy as np
from sklearn.linear_model import Ridge

from ..core.config import AuditConfig
from ..core.corpus import Corpus
from ..core.design import demo_split

__all__ = ["reference_scores"]


def _huber(e: np.ndarray, delta: float) -> float:
    a = np.abs(e)
    return float(np.mean(np.where(a <= delta, 0.5 * a ** 2, delta * (a - 0.5 * delta))))


def reference_scores(corpus: Corpus, config: AuditConfig | None = None) -> np.ndarray:
    cfg = config or AuditConfig()
    K = cfg.max_shift
    acts = [np.asarray(e.actions, dtype=float) for e in corpus.episodes]
    deltas = []
    for e in corpus.episodes:
        s = e.state_matrix(corpus.state_keys)
        nd = e.n_deltas
        deltas.append(s[1:nd + 1] - s[:nd])
    all_d = np.concatenate(deltas)
    sd = all_d.std(axis=0)
    sd[sd == 0] = 1.0
    motion = [np.linalg.norm(d / sd, axis=1) for d in deltas]
    thr = np.percentile(np.concatenate(motion), cfg.motion_percentile)
    train = demo_split(len(acts), cfg.train_frac, cfg.seed, 0)
    a_train = np.concatenate([a for a, tr in zip(acts, train) if tr])
    a_mu, a_sd = a_train.mean(axis=0), a_train.std(axis=0)
    a_sd[a_sd <= 1e-12] = 1.0
    y_train = np.concatenate([d[m >= thr] for d, m, tr in zip(deltas, motion, train) if tr])
    y_mu, y_sd = y_train.mean(axis=0), y_train.std(axis=0)
    y_sd[y_sd <= 1e-12] = 1.0
    vel = cfg.velocity_covariate  # the previous state change as a covariate
    both = vel and cfg.ensemble    # and the actions-only model on the same rows
    scores, scores_a = [], []
    for r in range(-K, K + 1):
        parts: dict[bool, tuple[list[np.ndarray], list[np.ndarray]]] = {True: ([], []),
                                                                         False: ([], [])}
        for a, d, m, tr in zip(acts, deltas, motion, train):
            xs, ys = parts[bool(tr)]
            for t in range(len(d)):
                if 0 <= t + r < len(a) and m[t] >= thr and (t >= 1 or not vel):
                    x = (a[t + r] - a_mu) / a_sd
                    if vel:
                        x = np.concatenate([x, (d[t - 1] - y_mu) / y_sd])
                    xs.append(x)
                    ys.append((d[t] - y_mu) / y_sd)
        (xt, yt), (xv, yv) = parts[True], parts[False]
        if len(xt) <= len(xt[0] if xt else a_mu) + 1 or not xv:
            scores.append(np.nan)
            scores_a.append(np.nan)
            continue
        xt_, xv_ = np.array(xt), np.array(xv)
        model = Ridge(alpha=cfg.alpha).fit(xt_, np.array(yt))
        scores.append(_huber(np.array(yv) - model.predict(xv_), cfg.huber_delta))
        if both:
            na = len(a_mu)
            model_a = Ridge(alpha=cfg.alpha).fit(xt_[:, :na], np.array(yt))
            scores_a.append(_huber(np.array(yv) - model_a.predict(xv_[:, :na]),
                                   cfg.huber_delta))
    if not both:
        return np.array(scores)
    full, only_a = np.array(scores), np.array(scores_a)
    return (full / np.nanmin(full) + only_a / np.nanmin(only_a)) / 2
