import pytest

from actsync_ros.core import (ESTIMATORS, ConfigError, RidgeHuberEstimator, ShiftEstimator,
                              build_design, label_shift, make_estimator, select_shift)


@pytest.mark.parametrize("name", sorted(set(ESTIMATORS) - {"random"}))
def test_every_estimator_finds_a_clear_shift(clean_corpus, name):
    design = build_design(label_shift(clean_corpus, 3))
    est = make_estimator(name).fit(design, 6)
    assert isinstance(est, ShiftEstimator)
    assert select_shift(est.shifts_, est.scores_).shift == -3  # type: ignore[union-attr]


def test_extra_covariates_keep_the_interface_and_the_answer(clean_corpus):
    design = build_design(label_shift(clean_corpus, -2))
    est = RidgeHuberEstimator(action_lags=2, state_covariate=True).fit(design, 6)
    assert select_shift(est.shifts_, est.scores_).shift == 2  # type: ignore[union-attr]


def test_estimator_parameters_are_validated_in_fit(clean_corpus):
    est = RidgeHuberEstimator(alpha=-1)
    with pytest.raises(ConfigError, match="alpha must be >= 0"):
        est.fit(build_design(clean_corpus), 3)
    with pytest.raises(ConfigError, match="does not take"):
        make_estimator("correlation", alpha=1.0)
