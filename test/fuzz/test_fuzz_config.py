"""Fuzzing settings files: random YAML mappings, wrong types, odd YAML spellings and binary
bytes given to `actsync audit --config`, checked against the contract's promise
(test/fuzz/promise.py); the same mappings through the Python API raise only ConfigError."""
from __future__ import annotations

import functools
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import fields
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from actsync_ros.core import AuditConfig, ConfigError
from actsync_ros.core.synthetic import synthetic_corpus
from actsync_ros.io import demos_from_corpus, write_demos

from .promise import check, fuzz_examples, record

ENV_ARGS = {"env_name": "Lift", "type": 1, "env_kwargs": {"control_freq": 20}}
AUDIT_KEYS = [f.name for f in fields(AuditConfig)]
BAG_KEYS = ["state", "obs", "action", "gripper", "sim_state_topic", "episode_topic", "gap_s",
            "block_steps", "min_steps", "use_log_time", "session"]
SETTINGS = settings(max_examples=fuzz_examples(150), deadline=None, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow, HealthCheck.data_too_large])


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("fuzz_config") / "demo.hdf5"
    write_demos(path, demos_from_corpus(synthetic_corpus(6, seed=2, min_len=24, max_len=30)),
                ENV_ARGS)
    return path


@contextmanager
def _case_dir() -> Iterator[Path]:
    d = Path(tempfile.mkdtemp(prefix="actsync_fuzz_cfg_"))
    try:
        yield d
    finally:
        shutil.rmtree(d, ignore_errors=True)


scalars = (st.none() | st.booleans() | st.integers(-10**30, 10**30)
           | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=10))
values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=3)
                      | st.dictionaries(st.text(max_size=6) | st.integers(), inner, max_size=3),
                      max_leaves=8)
#: YAML spellings that resolve to surprising types (1.1 booleans, sexagesimal, dates, tags)
YAML_SCALARS = [".inf", "-.inf", ".nan", "true", "yes", "off", "~", "null", "1e400", "1e3",
                "0x10", "0o17", "1_000", "1:30", "2001-02-30", "2001-12-14t21:59:43.10-05:00",
                "!!binary aGVsbG8=", "!!python/object:os.system x", "!!float 1", "!!int 0x1",
                "[1, 2]", "{a: 1}", "'12'", "-5", "0", "1" * 5000, "&a [*a]", "*nope", "|",
                "\"\\x00\"", "!!set {a, b}", "!!timestamp 2020-01-01", "10.0", "3"]


@st.composite
def config_text(draw: st.DrawFn) -> bytes:
    kind = draw(st.sampled_from(["mapping", "mapping", "spelling", "spelling", "binary",
                                 "text", "structure"]))
    if kind == "mapping":
        audit = draw(st.dictionaries(st.sampled_from(AUDIT_KEYS) | st.text(max_size=8),
                                     values, max_size=4))
        doc: Any = {"audit": audit}
        if draw(st.booleans()):
            doc["bags"] = draw(st.dictionaries(st.sampled_from(BAG_KEYS), values, max_size=3))
        if draw(st.integers(0, 5)) == 0:
            doc[draw(st.text(max_size=6) | st.integers())] = draw(values)
        return yaml.safe_dump(doc, allow_unicode=True).encode("utf-8", "surrogatepass")
    if kind == "spelling":
        key = draw(st.sampled_from(AUDIT_KEYS))
        return f"audit:\n  {key}: {draw(st.sampled_from(YAML_SCALARS))}\n".encode()
    if kind == "binary":
        return draw(st.binary(max_size=200))
    if kind == "text":
        return draw(st.text(max_size=200)).encode("utf-8", "surrogatepass")
    depth = draw(st.integers(1, 5000))
    return draw(st.sampled_from([
        "[" * depth, "audit: " + "[" * depth, "a: &a [*a, *a]\naudit: *a\n",
        "audit:\n  tau: 0.2\naudit:\n  tau: 0.3\n", "- audit\n- bags\n", "audit: 3\n",
        "audit: [1, 2]\n", "bags: x\n", "{? [1, 2] : 3}\n", "audit: {? [1] : 2}\n",
        "\ufeffaudit:\n  tau: 0.2\n", "%YAML 1.1\n---\naudit: {}\n", "--- 1\n--- 2\n",
        "audit:\n\ttau: 0.2\n"])).encode()


ARGS = st.sampled_from([[], ["--json", "-"], ["--max-shift", "4"], ["--tau", "0.2"]])


@SETTINGS
@given(text=config_text(), extra=ARGS)
def test_fuzz_config_file(base: Path, text: bytes, extra: list[str]) -> None:
    with _case_dir() as d:
        cfg = d / "settings.yaml"
        cfg.write_bytes(text)
        outcome = record("config", check(["audit", str(base), "--config", str(cfg), *extra],
                                         reads=[base, cfg]))
        assert not outcome.broken, str(outcome)


@SETTINGS
@given(section=st.dictionaries(st.sampled_from(AUDIT_KEYS), values, min_size=1, max_size=3))
def test_fuzz_audit_settings_api_raises_only_config_error(section: dict[str, Any]) -> None:
    try:
        AuditConfig.from_mapping(section)
    except ConfigError as err:
        assert "\n" not in str(err)


def _valid_value(name: str) -> st.SearchStrategy[Any]:
    """Values the rule of ``name`` accepts, extremes included (kept cheap: few splits/lags)."""
    from actsync_ros.core.config import AUDIT_RULES

    rule = AUDIT_RULES[name]
    if rule.kind == "bool":
        return st.booleans()
    if rule.kind == "str":
        return st.sampled_from(rule.choices or ("ridge", "insample", "correlation", "vote",
                                                "random"))
    caps = {"n_splits": 4, "action_lags": 12, "max_shift": 14, "min_episodes": 12,
            "min_pairs": 400, "low_data_episodes": 40, "repair_min_episodes": 40}
    hi = caps.get(name, rule.hi)
    if rule.kind == "int":
        return st.integers(int(rule.lo) if rule.lo is not None else -50,
                           int(hi) if hi is not None else 2**70)
    return st.floats(rule.lo, hi, exclude_min=rule.lo_open, exclude_max=rule.hi_open,
                     allow_nan=False)


@settings(max_examples=fuzz_examples(100), deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_fuzz_valid_settings_audit_cleanly(data: st.DataObject) -> None:
    """Any combination of accepted values audits without a warning or an undocumented error
    (extremes such as motion_percentile 99.999 or alpha 1e300 included)."""
    import warnings

    from actsync_ros import audit
    from actsync_ros.core import CoreError

    names = data.draw(st.lists(st.sampled_from(
        [n for n in AUDIT_KEYS if n not in ("expected_shift", "expected_shift_s")]),
        min_size=1, max_size=5, unique=True))
    section = {n: data.draw(_valid_value(n), label=n) for n in names}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            audit(_small_corpus(), config=AuditConfig.from_mapping(section))
        except CoreError as err:
            assert "\n" not in str(err)


@functools.lru_cache(maxsize=1)
def _small_corpus() -> Any:
    return synthetic_corpus(12, seed=4, min_len=30, max_len=40)
