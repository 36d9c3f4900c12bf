"""core.stats: the ridge fit computed shard by shard is the estimator's own fit, for any
sharding, and the motion cut is numpy's percentile bit for bit with few values travelling."""
from __future__ import annotations

import numpy as np
import pytest

from actsync_ros.core.config import AuditConfig
from actsync_ros.core.corpus import Corpus, Episode
from actsync_ros.core.design import build_design, shift_grid
from actsync_ros.core.estimators import RidgeHuberEstimator
from actsync_ros.core.perturb import label_shift
from actsync_ros.core.stats import (fit_sharded, merge_all, Moments, motion_values,
                                    percentile_exact)
from actsync_ros.core.synthetic import synthetic_corpus


def _runner(shards: list[Corpus]):  # type: ignore[no-untyped-def]
    def run(fn, args):  # type: ignore[no-untyped-def]
        return [fn(s, *a) for s, a in zip(shards, args)]
    return run


def _shards(c: Corpus, cuts: list[int]) -> list[Corpus]:
    out, i = [], 0
    for k in cuts:
        out.append(c.subset(c.episodes[i:i + k]))
        i += k
    return out


@pytest.fixture(scope="module")
def corpus() -> Corpus:
    return label_shift(synthetic_corpus(40, seed=4), 1)


@pytest.mark.parametrize("extra", [{}, {"action_model": "target"},
                                   {"velocity_covariate": False},
                                   {"state_covariate": True, "action_lags": 1, "n_splits": 2}])
def test_any_sharding_gives_the_estimators_scores(corpus, extra):  # type: ignore[no-untyped-def]
    params = {**AuditConfig().estimator_params(), **extra}
    est = RidgeHuberEstimator(**params).fit(build_design(corpus), 5)
    for cuts in ([40], [7, 13, 20], [1] * 40):
        f = fit_sharded(_runner(_shards(corpus, cuts)), cuts, shift_grid(5), params,
                        motion_limit=11)
        assert np.max(np.abs(f.scores_ - est.scores_) / np.abs(est.scores_)) < 1e-12
        assert np.allclose(f.component_baselines_, est.component_baselines_, rtol=1e-12)
        assert int(np.argmin(f.scores_)) == int(np.argmin(est.scores_))


def _quantised(c: Corpus) -> Corpus:
    """States on a coarse grid: many motion values tie exactly."""
    eps = [Episode(states={k: np.round(np.asarray(v) * 50) / 50 for k, v in e.states.items()},
                   actions=e.actions, episode_id=e.episode_id) for e in c.episodes]
    return c.with_episodes(eps)


@pytest.mark.parametrize("quantise", [False, True])
def test_motion_cut_is_numpys_percentile_exactly(corpus, quantise):  # type: ignore[no-untyped-def]
    c = _quantised(corpus) if quantise else corpus
    shards = _shards(c, [5, 1, 14, 20])
    exps = (np.zeros(c.episodes[0].actions.shape[1], dtype=np.int64),
            np.zeros(3, dtype=np.int64))
    sd = np.array([0.01, 0.02, 0.015])
    allv = np.concatenate([motion_values(s, exps, sd) for s in shards])
    run = _runner(shards)
    for p in (60.0, 0.1, 50.0, 99.9, 37.3):
        for limit, bins in ((1 << 18, 4096), (3, 2), (40, 7)):
            got = percentile_exact(run, len(shards), exps, sd, p, limit=limit, bins=bins)
            assert got == float(np.percentile(allv, p))


def test_moments_merge_like_one_pass():
    rng = np.random.default_rng(1)
    x = rng.normal(3.0, 2.0, size=(500, 4))
    m = merge_all([Moments.of(x[:1]), Moments.of(x[1:300]), Moments.of(x[300:300]),
                   Moments.of(x[300:])])
    assert m.n == 500
    assert np.allclose(m.mean, x.mean(axis=0), rtol=1e-14)
    assert np.allclose(m.std(), x.std(axis=0), rtol=1e-13)
