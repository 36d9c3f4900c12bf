"""Matched-seed statistics on known inputs."""
from __future__ import annotations

import math

import pytest

from actsync_ros.learn.stats import clean_gate, paired_interval, recovery, sign_test


def test_eight_of_eight_positive_seeds_give_p_0_0078() -> None:
    st = sign_test([0.1, 0.2, 0.3, 0.05, 0.4, 0.1, 0.2, 0.3])
    assert (st.n_pos, st.n_neg, st.n_ties) == (8, 0, 0)
    assert st.p_value == pytest.approx(0.0078125)
    assert round(st.p_value, 4) == 0.0078


def test_sign_test_is_two_sided_and_symmetric() -> None:
    assert sign_test([-1.0] * 8).p_value == pytest.approx(0.0078125)
    # 6 of 8: 2 * (C(8,6) + C(8,7) + C(8,8)) / 2^8
    assert sign_test([1] * 6 + [-1] * 2).p_value == pytest.approx(2 * 37 / 256)


def test_sign_test_drops_ties_and_caps_p_at_one() -> None:
    st = sign_test([0, 0, 1, -1])
    assert (st.n_pos, st.n_neg, st.n_ties) == (1, 1, 2)
    assert st.p_value == 1.0
    assert sign_test([0.0, 0.0]).p_value == 1.0


def test_paired_interval_is_the_student_t_interval_of_the_mean() -> None:
    ci = paired_interval([1.0, 2.0, 3.0])
    half = 4.302652729911275 * 1.0 / math.sqrt(3)
    assert ci.mean == pytest.approx(2.0)
    assert ci.low == pytest.approx(2.0 - half)
    assert ci.high == pytest.approx(2.0 + half)


def test_paired_interval_of_one_seed_has_no_bounds() -> None:
    ci = paired_interval([0.25])
    assert ci.mean == 0.25 and ci.low is None and ci.high is None


def test_recovery_is_the_share_of_the_damage_won_back() -> None:
    assert recovery(0.8, 0.2, 0.6) == pytest.approx(2 / 3)
    assert recovery(0.8, 0.2, 0.8) == pytest.approx(1.0)
    assert recovery(0.5, 0.5, 0.9) is None  # no damage, nothing to recover
    assert recovery(0.4, 0.6, 0.9) is None


def test_clean_gate_flags_a_weak_clean_policy_as_uninterpretable() -> None:
    assert clean_gate(0.29) == "uninterpretable"
    assert clean_gate(0.30) == "ok"
