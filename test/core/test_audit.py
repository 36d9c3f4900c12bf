import numpy as np
import pytest

from actsync_ros.core import (AuditConfig, ConfigError, CorpusError, Episode, audit,
                              circular_shift, label_shift, make_rng, mix_sessions,
                              reverse_actions, select_shift)
from actsync_ros.core.synthetic import synthetic_corpus


@pytest.mark.parametrize("k", range(-6, 7))
def test_label_shift_k_is_recovered_as_repair_shift_minus_k(clean_corpus, k):
    report = audit(label_shift(clean_corpus, k))
    assert report.shift == -k
    assert report.decision == ("clean" if k == 0 else "repair")


@pytest.mark.parametrize("lag", [0.0, 0.5])
def test_exact_recovery_with_lagged_robot_response(lag):
    c = synthetic_corpus(120, seed=3, lag=lag)
    clean = audit(c).shift
    for k in (-3, 2, 5):
        assert audit(label_shift(c, k)).shift == clean - k


def test_clean_corpus_decides_clean_with_no_reasons(clean_corpus):
    report = audit(clean_corpus)
    assert (report.shift, report.decision, report.reasons) == (0, "clean", ())
    assert report.confidence >= 0.10


@pytest.mark.parametrize("control", ["circular", "reversed"])
def test_marginal_preserving_negative_controls_abstain(clean_corpus, control):
    bad = (circular_shift(clean_corpus, make_rng(5)) if control == "circular"
           else reverse_actions(clean_corpus))
    report = audit(bad)
    assert report.decision == "abstain"
    assert report.reasons


def test_sessions_with_different_shifts_abstain_and_are_named(clean_corpus):
    eps = clean_corpus.episodes
    mixed = mix_sessions({"operator_a": label_shift(clean_corpus.subset(eps[:75]), 3),
                          "operator_b": clean_corpus.subset(eps[75:])})
    report = audit(mixed)
    assert report.decision == "abstain"
    assert not report.sessions_agree
    assert {s.id: s.shift for s in report.sessions} == {"operator_a": -3, "operator_b": 0}
    assert "operator_a" in report.reasons[0] and "operator_b" in report.reasons[0]


def test_homogeneous_sessions_agree_and_repair(clean_corpus):
    eps = clean_corpus.episodes
    shifted = label_shift(clean_corpus, 2)
    mixed = mix_sessions({"a": shifted.subset(shifted.episodes[:75]),
                          "b": shifted.subset(shifted.episodes[75:])})
    report = audit(mixed)
    assert report.sessions_agree and report.shift == -2 and report.decision == "repair"
    assert len(eps) == report.n_episodes


def test_small_corpus_is_inspect_or_warn_never_repair(clean_corpus):
    small = label_shift(clean_corpus.subset(clean_corpus.episodes[:40]), 3)
    report = audit(small)
    assert report.shift == -3 and report.decision == "inspect"
    tiny = label_shift(clean_corpus.subset(clean_corpus.episodes[:8]), 3)
    assert audit(tiny).decision in ("warn", "abstain")


def test_estimate_on_search_boundary_abstains(clean_corpus):
    report = audit(label_shift(clean_corpus, 4), max_shift=4)
    assert report.shift == -4 and report.decision == "abstain"
    assert "at the search edge" in report.reasons[0] and "--max-shift-s" in report.reasons[0]


def test_single_episode_abstains_for_too_little_data(clean_corpus):
    # 140 steps: too short to cut into two pieces of 4 x the search range (20)
    report = audit(clean_corpus.subset(clean_corpus.episodes[:1]), max_shift=20)
    assert report.decision == "abstain" and "too little usable data" in report.reasons[0]


def test_single_long_episode_is_cut_into_pseudo_episodes_keeping_every_field(clean_corpus):
    import dataclasses

    from actsync_ros.core.pseudo import pseudo_episodes

    e = clean_corpus.episodes[0]
    sub = {k: np.repeat(np.asarray(v)[:, None], 2, axis=1) for k, v in e.states.items()}
    e = dataclasses.replace(e, substates=sub, timestamps=np.arange(e.n_steps) * 0.05)
    one = clean_corpus.subset([e])
    cut = pseudo_episodes(one, 2, 5)
    assert cut.n_episodes == 7 and sum(p.n_steps for p in cut.episodes) == e.n_steps
    first, last = cut.episodes[0], cut.episodes[-1]
    assert first.episode_id.endswith("[0:20]") and first.n_steps == 20
    k = next(iter(e.states))
    np.testing.assert_array_equal(first.states[k], np.asarray(e.states[k])[:21])
    np.testing.assert_array_equal(first.substates[k][:, 1], np.asarray(e.states[k])[:21])
    np.testing.assert_array_equal(last.timestamps, e.timestamps[120:])
    assert "cut into 7 pseudo-episodes" in cut.meta["warnings"][0]
    assert pseudo_episodes(clean_corpus, 2, 5) is clean_corpus
    report = audit(one, max_shift=5)
    assert report.n_episodes == 7 and report.decision != "abstain"
    assert "pseudo-episodes" in report.to_dict()["input_meta"]["warnings"][0]


def test_report_dict_has_every_contract_field(clean_corpus):
    d = audit(clean_corpus).to_dict()
    for key in ("schema", "inputs", "estimator", "max_shift", "n_episodes", "n_samples",
                "period_s", "shift", "shift_s", "confidence", "decision", "reasons", "scores",
                "sessions", "sessions_agree"):
        assert key in d
    assert d["schema"] == "actsync.audit/1"
    assert [s["shift"] for s in d["scores"]] == list(range(-10, 11))
    assert d["shift_s"] == 0.0 and d["period_s"] == 0.05


def test_nan_actions_are_refused(clean_corpus):
    e = clean_corpus.episodes[0]
    a = e.actions.copy()
    a[5, 1] = np.nan
    bad = clean_corpus.with_episodes([Episode(e.states, a, "demo_0"), *clean_corpus.episodes[1:]])
    with pytest.raises(CorpusError, match="NaN"):
        audit(bad)


def test_episodes_shorter_than_max_shift_are_refused(clean_corpus):
    with pytest.raises(CorpusError, match="not more than the maximum shift"):
        audit(clean_corpus, max_shift=200)


def test_unknown_setting_is_a_config_error(clean_corpus):
    with pytest.raises(ConfigError, match="unknown audit setting"):
        audit(clean_corpus, alpah=0.1)
    with pytest.raises(ConfigError, match="unknown estimator"):
        audit(clean_corpus, estimator="magic")


def test_ties_break_toward_smaller_absolute_shift():
    shifts = np.arange(-3, 4)
    scores = np.array([1.0, 0.5, 2.0, 3.0, 0.5, 0.5, 1.0])
    sel = select_shift(shifts, scores)
    assert sel is not None and sel.shift == 1
    scores = np.array([0.5, 1.0, 2.0, 0.5, 3.0, 1.0, 0.5])
    assert select_shift(shifts, scores).shift == 0  # type: ignore[union-attr]
    assert select_shift(shifts, np.full(7, np.nan)) is None


def test_confidence_is_relative_gap_of_two_lowest_finite_scores():
    sel = select_shift(np.arange(-2, 3), np.array([np.nan, 0.8, 0.6, 1.0, np.nan]))
    assert sel is not None and sel.shift == 0
    assert sel.confidence == pytest.approx((0.8 - 0.6) / 0.8)


def test_config_file_matches_dataclass_defaults():
    import yaml

    from test.conftest import ROOT

    doc = yaml.safe_load((ROOT / "config" / "audit.yaml").read_text())
    assert AuditConfig.from_mapping(doc["audit"]) == AuditConfig()


def test_held_out_demos_without_motion_abstain_instead_of_failing():
    # the live monitor met this: a window whose held-out blocks are all below the motion cut
    from dataclasses import replace

    from actsync_ros.core.design import demo_split

    c = synthetic_corpus(10, seed=4)
    cfg = AuditConfig()
    train = demo_split(c.n_episodes, cfg.train_frac, cfg.seed, 0)
    eps = [e if train[i] else replace(e, states={k: np.repeat(v[:1], len(v), axis=0)
                                                  for k, v in e.states.items()})
           for i, e in enumerate(c.episodes)]
    report = audit(replace(c, episodes=tuple(eps)), config=cfg)
    assert report.decision == "abstain"
    assert report.reasons == ("no shift could be scored: the training or the held-out demos "
                              "of the split have too few high-motion steps",)
