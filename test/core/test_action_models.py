"""Action models (delta / target / auto), dimension groups, the search range in seconds and
the decision ladder for absolute targets."""
from __future__ import annotations

import numpy as np
import pytest

from actsync_ros.core import AuditConfig, ConfigError, Corpus, Episode, audit
from actsync_ros.core.action_models import (action_groups, expected_frames, group_of,
                                            resolve_max_shift, target_compatible)
from actsync_ros.core.estimators import RidgeHuberEstimator
from actsync_ros.core.repair import label_shift
from actsync_ros.core.synthetic import synthetic_corpus

KEY = "observation.state"


def _smooth(rng: np.random.Generator, T: int, d: int) -> np.ndarray:
    x = np.cumsum(rng.normal(size=(T, d)), axis=0)
    k = np.ones(9) / 9
    return np.stack([np.convolve(x[:, j], k, mode="same") for j in range(d)], axis=1) * 0.05


def target_corpus(n: int = 40, seed: int = 0, names: list[str] | None = None,
                  lags: dict[int, int] | None = None, period: float | None = 1 / 30,
                  T: int = 120) -> Corpus:
    """Absolute joint targets; each joint follows its target as a first-order system,
    joint j ``lags[j]`` frames late (default 0): Δs_t = 0.6 (a_{t-lag} - s_t)."""
    rng = np.random.default_rng(seed)
    names = names or ["shoulder", "elbow", "wrist"]
    d = len(names)
    lags = lags or {}
    eps = []
    for i in range(n):
        a = _smooth(rng, T + 20, d)
        s = np.zeros((T + 20, d))
        s[0] = a[0]
        for t in range(T + 19):
            for j in range(d):
                src = max(t - lags.get(j, 0), 0)
                s[t + 1, j] = s[t, j] + 0.6 * (a[src, j] - s[t, j]) + rng.normal(0, 1e-4)
        eps.append(Episode({KEY: s[20:]}, a[20:], f"episode_{i:06d}"))
    meta = {"state_names": tuple(names), "action_names": tuple(names)}
    return Corpus(tuple(eps), (KEY,), period, ("synthetic",), meta)


def test_group_names():
    assert group_of("kLeftHandIndex") == "hands"
    assert group_of("right_gripper") == "gripper"
    assert group_of("kRightElbow") == "arms"


def test_target_model_recovers_injected_shifts_and_auto_chooses_it():
    c = target_corpus()
    assert target_compatible(c)[0]
    for k in (-4, -1, 0, 2, 5):
        r = audit(label_shift(c, k))
        assert r.action_model == "target", r.action_model_reason
        assert r.action_model_reason.startswith("auto: target")
        assert r.shift == -k and r.confidence >= 0.10


def test_delta_data_keeps_the_delta_model_and_its_scores():
    c = synthetic_corpus(40, seed=3)
    r = audit(c)
    assert r.action_model == "delta" and "not named" in r.action_model_reason
    r_delta = audit(c, action_model="delta")
    assert [s.score for s in r.scores] == [s.score for s in r_delta.scores]
    # the estimator's default is the unchanged delta model
    from actsync_ros.core import build_design

    d = build_design(c)
    a = RidgeHuberEstimator(velocity_covariate=True).fit(d, 10)
    b = RidgeHuberEstimator(velocity_covariate=True, action_model="delta").fit(d, 10)
    np.testing.assert_array_equal(a.scores_, b.scores_)


def test_groups_by_name_each_audited_arms_on_top():
    names = ["shoulder", "elbow", "wrist", "hand_index", "hand_thumb"]
    c = target_corpus(names=names, lags={3: 4, 4: 4})
    groups = action_groups(c)
    assert [(g.name, g.action_dims) for g in groups] == [("arms", (0, 1, 2)),
                                                         ("hands", (3, 4))]
    r = audit(c)
    assert r.shift == 0
    ch = {x["name"]: x for x in r.to_dict()["channels"]}
    assert ch["arms"]["shift"] == 0 and ch["hands"]["shift"] == -4
    assert ch["hands"]["action_dims"] == [3, 4] and ch["arms"]["state_keys"] == [KEY]


def test_unnamed_dims_are_grouped_by_their_own_delay():
    # three arm joints answer at once; six "hand" joints answer 6 frames late and wander, so
    # all nine together are not confident; names q0..q8 do not say which is which
    import dataclasses

    names = [f"q{i}" for i in range(9)]
    c = target_corpus(n=40, names=names, lags={i: 6 for i in range(3, 9)})
    rng = np.random.default_rng(1)
    eps = []
    for e in c.episodes:
        s = e.states[KEY].copy()
        s[:, 3:] += np.cumsum(rng.normal(0, 0.02, size=(len(s), 6)), axis=0)
        eps.append(dataclasses.replace(e, states={KEY: s}))
    c = c.subset(eps)
    for k in (0, 2):
        r = audit(label_shift(c, k))
        assert r.shift == -k
        assert r.channels[0]["action_dims"] == [0, 1, 2]
        assert r.channels[1]["action_dims"] == [3, 4, 5, 6, 7, 8]
        assert any("grouped by their own response delay" in x for x in r.reasons)


def test_max_shift_in_seconds_and_frames_override():
    cfg = AuditConfig()
    assert resolve_max_shift(cfg, 1 / 30) == 15 and resolve_max_shift(cfg, 0.05) == 10
    assert resolve_max_shift(cfg, None) == 10
    c = target_corpus(n=20)
    r = audit(c)
    assert r.max_shift == 15 and r.max_shift_s == pytest.approx(0.5)
    r = audit(c, max_shift=8)
    assert r.max_shift == 8 and r.max_shift_s == pytest.approx(8 / 30)
    assert audit(c, max_shift_s=0.2).max_shift == 6


def test_target_ladder_never_repairs_without_a_declared_offset():
    c = target_corpus(n=110)
    r = audit(c)
    assert r.shift == 0 and r.decision == "inspect"
    assert "--expected-shift" in r.reasons[0]
    r = audit(label_shift(c, 3))
    assert r.decision == "inspect" and r.repair_shift == -3


def test_target_ladder_is_relative_to_the_expected_shift():
    c = target_corpus(n=110)
    assert audit(c, expected_shift=0).decision == "clean"
    r = audit(label_shift(c, 3), expected_shift=0)
    assert r.decision == "repair" and r.repair_shift == -3 and r.expected_shift == 0
    # a robot known to answer 2 frames late: an estimate of -2 is clean, -5 repairs by -3
    late = label_shift(c, 2)
    assert audit(late, expected_shift=-2).decision == "clean"
    r = audit(late, expected_shift_s=-2 / 30)
    assert r.expected_shift == -2 and r.decision == "clean"
    r = audit(label_shift(c, 5), expected_shift=-2)
    assert r.decision == "repair" and r.repair_shift == -3
    assert r.reasons[0].startswith("relative to the expected shift -2 (estimate -5)")
    small = c.subset(c.episodes[:40])
    assert audit(label_shift(small, 3), expected_shift=0).decision == "inspect"


def test_config_checks():
    with pytest.raises(ConfigError, match="action_model expects one of"):
        AuditConfig(action_model="absolute")
    with pytest.raises(ConfigError, match="not both"):
        AuditConfig(expected_shift=1, expected_shift_s=0.1)
    with pytest.raises(ConfigError, match="max_shift_s"):
        AuditConfig.from_mapping({"max_shift_s": float("nan")})
    with pytest.raises(ConfigError, match="needs a known control period"):
        expected_frames(AuditConfig(expected_shift_s=0.1), None)
    with pytest.raises(ConfigError, match="needs the ridge estimator"):
        audit(target_corpus(n=10), action_model="target", estimator="correlation")
    assert AuditConfig.from_mapping({"max_shift": 7}).max_shift_s is None
