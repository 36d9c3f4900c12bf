"""Audit settings: every value is checked for type and range, and the error names the setting,
what it expects and what it got (issue 10)."""
from __future__ import annotations

import math
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from actsync_ros.core import AuditConfig, ConfigError
from actsync_ros.core.config import AUDIT_RULES, check_number
from test.fuzz.promise import check

REFUSED = [
    ("alpha", math.inf, "alpha expects a finite number >= 0, got inf"),
    ("alpha", -0.1, "alpha expects a finite number >= 0, got -0.1"),
    ("alpha", math.nan, "alpha expects a finite number"),
    ("alpha", True, "alpha expects a finite number >= 0, got True"),
    ("alpha", "0.1", "alpha expects a finite number >= 0, got '0.1'"),
    ("motion_percentile", -5, "motion_percentile expects a finite number >= 0 and < 100, "
                              "got -5"),
    ("motion_percentile", 100, "motion_percentile expects"),
    ("huber_delta", 0, "huber_delta expects a finite number > 0"),
    ("min_pairs", True, "min_pairs expects an integer >= 0, got True"),
    ("min_episodes", 1, "min_episodes expects an integer >= 2, got 1"),
    ("max_shift", 2.5, "max_shift expects an integer >= 1"),
    ("max_shift", math.inf, "max_shift expects an integer"),
    ("max_shift", [3], "max_shift expects an integer >= 1 and <= 100000, got [3]"),
    ("seed", -1, "seed expects an integer >= 0, got -1"),
    ("n_splits", 10**9, "n_splits expects an integer >= 1 and <= 1000"),
    ("tau", 1.0, "tau expects a finite number >= 0 and < 1, got 1.0"),
    ("train_frac", 0, "train_frac expects a finite number > 0 and < 1"),
    ("min_coupling", math.nan, "min_coupling expects a finite number <= 1"),
    ("ensemble", 1, "ensemble expects true or false, got 1"),
    ("state_covariate", "yes", "state_covariate expects true or false"),
    ("estimator", 5, "estimator expects a non-empty string, got 5"),
    ("action_model", "magic", "action_model expects one of auto, delta, target"),
    ("max_shift_s", -1.0, "max_shift_s expects a finite number > 0"),
]


@pytest.mark.parametrize("name,value,message", REFUSED)
def test_bad_value_is_refused_naming_setting_expectation_and_value(name, value, message):
    with pytest.raises(ConfigError, match="^" + message.replace("[", r"\[").replace("(", r"\(")
                       .replace("]", r"\]").replace(")", r"\)").replace(".", r"\.")):
        AuditConfig.from_mapping({name: value})
    with pytest.raises(ConfigError, match=name):
        AuditConfig(**{name: value})


def test_integral_floats_and_numpy_numbers_are_accepted():
    cfg = AuditConfig.from_mapping({"max_shift": 8.0, "alpha": np.float32(0.5),
                                    "min_pairs": np.int64(10), "ensemble": np.bool_(False)})
    assert (cfg.max_shift, cfg.alpha, cfg.min_pairs, cfg.ensemble) == (8, 0.5, 10, False)
    assert type(cfg.max_shift) is int and type(cfg.min_pairs) is int


def test_optional_settings_accept_null():
    cfg = AuditConfig.from_mapping({"max_shift_s": None, "expected_shift": None})
    assert cfg.max_shift_s is None and cfg.expected_shift is None


def test_every_field_has_a_rule():
    assert {f.name for f in fields(AuditConfig)} == set(AUDIT_RULES)


def test_unknown_keys_of_any_type_are_one_error():
    with pytest.raises(ConfigError, match="unknown audit setting"):
        AuditConfig.from_mapping({1: 2, "alpah": 0.1, None: 3})  # type: ignore[dict-item]
    with pytest.raises(ConfigError, match="must be a mapping"):
        AuditConfig.from_mapping([("alpha", 1.0)])  # type: ignore[arg-type]


def test_shared_number_check_bounds():
    assert check_number("gap_s", 2, lo=0, lo_open=True) == 2.0
    with pytest.raises(ConfigError, match="gap_s expects a finite number > 0, got 'x'"):
        check_number("gap_s", "x", lo=0, lo_open=True)
    with pytest.raises(ConfigError, match=r"gap_s expects a finite number > 0, got \[1\]"):
        check_number("gap_s", [1], lo=0, lo_open=True)


@pytest.mark.parametrize("text,match", [
    ("audit:\n  alpha: .inf\n", "alpha expects a finite number >= 0, got inf"),
    ("audit:\n  motion_percentile: -5\n", "motion_percentile expects"),
    ("audit:\n  min_pairs: true\n", "min_pairs expects an integer >= 0, got True"),
    ("audit:\n  tau: .nan\n", "tau expects a finite number"),
    ("audit:\n  max_shift: 1e400\n", "max_shift expects an integer"),
    ("audit:\n  max_shift: 2001-02-30\n", "not valid YAML"),
    ("audit:\n  max_shift: " + "1" * 5000 + "\n", "not valid YAML"),
    ('"\\r": 1\naudit: {}\n', "unknown section(s) '\\r'"),
    ("0: 1\naudit: {}\n", "unknown section(s) 0"),
    ('audit:\n  "a\\nb": 1\n', "unknown audit setting(s) 'a\\nb'"),
])
def test_config_file_values_are_one_line_errors(tmp_path: Path, clean_file: Path, text: str,
                                                match: str):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(text)
    out = check(["audit", str(clean_file), "--config", str(cfg)], reads=[clean_file, cfg])
    assert not out.broken and out.code == 2, str(out)
    assert match in out.stderr


@pytest.mark.parametrize("settings", [{"motion_percentile": 99.9999}, {"alpha": 1e300},
                                      {"huber_delta": 1e-300}, {"train_frac": 1e-9}])
def test_extreme_accepted_settings_audit_without_warnings(settings):
    import warnings

    from actsync_ros import audit
    from actsync_ros.core.synthetic import synthetic_corpus

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        report = audit(synthetic_corpus(12, seed=1, min_len=30, max_len=40), **settings)
    assert report.decision in ("abstain", "warn", "clean", "inspect")


def test_frames_override_seconds_in_one_mapping_and_over_a_base():
    # given together (the shipped config file): seconds where the period is known, frames else
    both = AuditConfig.from_mapping({"max_shift": 4, "max_shift_s": 0.3})
    assert (both.max_shift, both.max_shift_s, both.max_shift_cap_s) == (4, 0.3, None)
    frames_only = AuditConfig.from_mapping({"max_shift": 4})
    assert (frames_only.max_shift, frames_only.max_shift_s, frames_only.max_shift_cap_s) == \
        (4, None, None)
    over = AuditConfig.from_mapping({"max_shift": 4}, base=AuditConfig())
    assert (over.max_shift_s, over.max_shift_cap_s) == (None, None)
    seconds = AuditConfig.from_mapping({"max_shift_s": 0.3})
    assert (seconds.max_shift_s, seconds.max_shift_cap_s) == (0.3, None)
    base = AuditConfig.from_mapping({"expected_shift_s": 0.1})
    frames = AuditConfig.from_mapping({"expected_shift": 2}, base=base)
    assert (frames.expected_shift, frames.expected_shift_s) == (2, None)
    with pytest.raises(ConfigError, match="not both"):
        AuditConfig.from_mapping({"expected_shift": 2, "expected_shift_s": 0.1})
