"""Monitor parameters -> frozen config: the contract's example works, mistakes are errors."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest
import yaml

from actsync_ros.core import ConfigError
from actsync_ros.monitor.config import (GLOBAL_DEFAULTS, SESSION_DEFAULTS, MonitorConfig,
                                        parse_parameters)

ROOT = Path(__file__).resolve().parents[2]


def _example() -> dict[str, Any]:
    doc = yaml.safe_load((ROOT / "config" / "monitor.yaml").read_text())
    return dict(doc["actsync_monitor"]["ros__parameters"])


def test_documented_example_parses() -> None:
    cfg = parse_parameters(_example())
    assert isinstance(cfg, MonitorConfig)
    (arm,) = cfg.sessions
    assert (arm.name, arm.state_topic, arm.command_type, arm.control_period_s) == (
        "arm", "/arm/eef_pose", "geometry_msgs/msg/TwistStamped", 0.05)
    assert (cfg.window_s, cfg.audit_period_s, cfg.max_shift, cfg.tau) == (30.0, 2.0, 10, 0.1)
    with pytest.raises(AttributeError):
        cfg.window_s = 1.0  # type: ignore[misc]


def test_integer_values_for_float_parameters_are_accepted() -> None:
    cfg = parse_parameters(_example() | {"window_s": 20, "arm.control_period_s": 0})
    assert cfg.window_s == 20.0 and cfg.sessions[0].control_period_s == 0.0


@pytest.mark.parametrize("change, match", [
    ({"arm.state_topc": "/x"}, r"unknown parameter arm.state_topc; per-session parameters"),
    ({"windw_s": 3.0}, r"unknown parameter windw_s; known:"),
    ({"gripper.state_topic": "/g"}, r"names session 'gripper', which is not listed"),
    ({"window_s": -1.0}, r"window_s must be > 0, got -1.0"),
    ({"window_s": "long"}, r"parameter window_s expects a finite number, got 'long'"),
    ({"max_shift": 2.5}, r"parameter max_shift expects an integer >= 1 and <= 100000, got 2.5"),
    ({"tau": 1.5}, r"tau expects a finite number >= 0 and < 1, got 1.5"),
    ({"estimator": "magic"}, r"estimator must be one of"),
    ({"arm.state_type": "sensor_msgs/msg/Imu"}, r"unsupported message type .sensor_msgs/msg/Imu"),
    ({"arm.state_field": "velocity"}, r"'velocity' is not a field of geometry_msgs/msg/Pose"),
    ({"arm.state_qos": "fast"}, r"arm.state_qos must be sensor_data or reliable"),
    ({"arm.control_period_s": -0.1}, r"control_period_s must be >= 0"),
    ({"arm.command_topic": "/arm/eef_pose"}, r"state_topic and command_topic are the same"),
    ({"sessions": "arm"}, r"sessions expects a non-empty list of names"),
    ({"sessions": ["arm", "arm"]}, r"lists a name twice"),
    ({"sessions": ["arm", "2nd"]}, r"session name '2nd' must start with a letter"),
    ({"block_steps": 5}, r"block_steps \(5\) must exceed max_shift \(10\)"),
    ({"change_confirm": 2}, r"change_confirm is gone: .* set change_threshold instead"),
    ({"change_threshold": 0.0}, r"change_threshold must be > 0"),
    ({"change_drift": -0.1}, r"change_drift must be >= 0"),
    ({"audit_worker": 1}, r"audit_worker expects true or false, got 1"),
])
def test_invalid_parameters_are_rejected(change: dict[str, Any], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        parse_parameters(_example() | change)


def test_missing_sessions_or_topics_are_named() -> None:
    params = _example()
    with pytest.raises(ConfigError, match=r"parameter sessions is missing"):
        parse_parameters({k: v for k, v in params.items() if k != "sessions"})
    with pytest.raises(ConfigError, match=r"session arm lacks parameter\(s\) arm.command_topic"):
        parse_parameters({k: v for k, v in params.items() if k != "arm.command_topic"})


def test_node_parameters_of_rclpy_are_ignored() -> None:
    assert parse_parameters(_example() | {"use_sim_time": True,
                                          "qos_overrides./x.depth": 3}).sessions


def test_auto_block_length_scales_with_the_window() -> None:
    cfg = parse_parameters(_example())
    assert cfg.blocks_for(0.05) == 100          # 30 s / 0.05 s = 600 steps -> capped at 100
    assert parse_parameters(_example() | {"window_s": 8.0}).blocks_for(0.05) == 40  # 4 * K


def test_the_audit_settings_are_the_cores_nested_not_redeclared() -> None:
    import dataclasses

    from actsync_ros.core import AuditConfig
    from actsync_ros.monitor.config import AUDIT_PARAMETERS, GLOBAL_DEFAULTS, LIVE_AUDIT

    own = {f.name for f in dataclasses.fields(MonitorConfig)}
    assert not own & set(AUDIT_PARAMETERS)
    # the live window differs from a dataset's audit in these settings only
    differs = {f.name for f in dataclasses.fields(AuditConfig)
               if getattr(LIVE_AUDIT, f.name) != getattr(AuditConfig(), f.name)}
    assert differs == {"low_data_episodes", "max_shift_s", "n_splits"}
    for key in AUDIT_PARAMETERS:
        assert GLOBAL_DEFAULTS[key] == getattr(LIVE_AUDIT, key)
    assert parse_parameters(_example()).audit.n_splits == 3
    cfg = parse_parameters(_example() | {"max_shift": 7, "tau": 0.2, "seed": 3, "n_splits": 1})
    assert isinstance(cfg.audit, AuditConfig)
    assert (cfg.audit.max_shift, cfg.audit.tau, cfg.audit.seed) == (7, 0.2, 3)
    assert cfg.audit.n_splits == 1
    assert cfg.audit.max_shift_s is None and cfg.audit.low_data_episodes == 2
    with pytest.raises(ConfigError, match=r"parameter n_splits expects"):
        parse_parameters(_example() | {"n_splits": 0})
    with pytest.raises(ConfigError, match=r"parameter tau expects"):
        parse_parameters(_example() | {"tau": -0.5})


def test_the_defaults_listed_in_the_yaml_are_the_configs() -> None:
    """config/monitor.yaml shows the further settings commented out with their defaults: they
    must be the defaults the node runs with (the change detector's were measured)."""
    import re

    from actsync_ros.monitor.config import GLOBAL_DEFAULTS

    text = (ROOT / "config" / "monitor.yaml").read_text()
    listed = dict(re.findall(r"^\s*#\s*([a-z_]+):\s*([^\s#]+)", text, flags=re.M))
    shown = {k: yaml.safe_load(v) for k, v in listed.items() if k in GLOBAL_DEFAULTS}
    assert {"change_drift", "change_threshold", "change_settle_s", "audit_worker"} <= set(shown)
    for key, value in shown.items():
        assert value == GLOBAL_DEFAULTS[key], key
    for key in ("window_s", "audit_period_s", "max_shift", "tau"):
        assert _example()[key] == GLOBAL_DEFAULTS[key], key


def test_every_parameter_has_a_rule_and_audit_ones_are_the_audits() -> None:
    from actsync_ros.core.config import AUDIT_RULES
    from actsync_ros.monitor.config import _RULES

    assert set(GLOBAL_DEFAULTS) | set(SESSION_DEFAULTS) | {"state_topic", "state_type",
                                                           "command_topic", "command_type"} \
        <= set(_RULES)
    assert all(_RULES[k] is AUDIT_RULES[k] for k in ("max_shift", "tau", "estimator", "seed"))
    assert math.isnan(parse_parameters(_example() | {"arm.expected_shift_s": math.nan})
                      .sessions[0].expected_shift_s)
