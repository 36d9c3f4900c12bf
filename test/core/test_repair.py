import numpy as np
import pytest

from actsync_ros.core import (CorpusError, action_noise, audit, fractional_delay,
                              jittered_delay, label_shift, make_rng, relabel_indices, repair)


def test_repair_of_a_label_shift_equals_the_oracle_exactly(clean_corpus):
    for k in (-4, 3):
        fixed = repair(label_shift(clean_corpus, k), -k)
        for got, orig in zip(fixed.episodes, clean_corpus.episodes):
            T = orig.n_steps
            lo, hi = abs(k), T - abs(k)
            np.testing.assert_array_equal(got.actions, orig.actions[lo:hi])
            s = orig.states["robot0_eef_pos"]
            np.testing.assert_array_equal(got.states["robot0_eef_pos"], s[lo:hi + 1])


def test_relabel_indices_follow_the_sign_convention():
    idx = relabel_indices(10, 3)
    assert list(idx.keep) == list(range(0, 7)) and list(idx.source) == list(range(3, 10))
    idx = relabel_indices(10, -2)
    assert list(idx.keep) == list(range(2, 10)) and list(idx.source) == list(range(0, 8))


def test_repair_refuses_shift_longer_than_episode(clean_corpus):
    with pytest.raises(CorpusError, match="too short"):
        repair(clean_corpus, 1000)


def test_integer_fractional_delay_equals_label_shift(clean_corpus):
    small = clean_corpus.subset(clean_corpus.episodes[:5])
    a = fractional_delay(small, 2.0)
    b = label_shift(small, 2)
    for x, y in zip(a.episodes, b.episodes):
        np.testing.assert_allclose(x.actions, y.actions)


def test_fractional_delay_estimate_is_within_one_frame(clean_corpus):
    r = audit(fractional_delay(clean_corpus, 2.5))
    assert r.shift in (-2, -3)


def test_noise_and_jitter_keep_the_estimate_near_the_truth(clean_corpus):
    noisy = action_noise(label_shift(clean_corpus, 4), 0.2, make_rng(1))
    assert audit(noisy).shift == -4
    jit = jittered_delay(clean_corpus, 4.0, 1.0, make_rng(2))
    assert abs(audit(jit).shift + 4) <= 1


def test_a_relabelling_that_drops_most_episodes_is_refused_with_the_count(clean_corpus):
    from actsync_ros.core.repair import check_shift_keeps, kept_steps

    assert kept_steps(10, 10**30) == 0 and len(relabel_indices(10, -(10**30)).keep) == 0
    assert check_shift_keeps([10, 10, 3], 5) == 1  # one of three dropped: allowed
    with pytest.raises(CorpusError, match="drops 2 of 3 episodes"):
        check_shift_keeps([10, 3, 3], 5)
    lengths = sorted(e.n_steps for e in clean_corpus.episodes)
    k = lengths[len(lengths) // 2] + 1
    with pytest.raises(CorpusError, match="more than half"):
        repair(clean_corpus, k)
    with pytest.raises(CorpusError, match="drops all 150 episodes"):
        repair(clean_corpus, -(10**30))
    with pytest.raises(CorpusError, match="drops 150 of 150 episodes"):
        fractional_delay(clean_corpus, 1e6)
