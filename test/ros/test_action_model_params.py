"""`<session>.action_model` and `<session>.expected_shift_s`: a JointState stream of absolute
joint targets is audited with the target model, and judged relative to a declared offset."""
from __future__ import annotations

import math

import numpy as np
import pytest

from actsync_ros.core import ConfigError
from actsync_ros.monitor.config import parse_parameters
from actsync_ros.monitor.session import OK, WARN, SessionMonitor

from ..monitor.streams import PERIOD, Event, session_monitor


def joint_targets(seed: int, seconds: float, lead: int = 0) -> list[Event]:
    """Three joints follow smooth absolute targets as first-order systems (100 Hz state,
    20 Hz commands); the command logged at tick j is the target of tick j + lead."""
    rng = np.random.default_rng(seed)
    n = int(round(seconds / PERIOD))
    x = np.cumsum(rng.normal(size=(n + 40, 3)), axis=0)
    k = np.ones(9) / 9
    a = np.stack([np.convolve(x[:, j], k, mode="same") for j in range(3)], axis=1) * 0.05
    s = a[0].copy()
    out: list[Event] = []
    for j in range(n):
        t = j * PERIOD
        nxt = s + 0.6 * (a[j] - s) + rng.normal(0, 1e-5, 3)
        for i in range(5):
            out.append(Event(t + i * PERIOD / 5, "state", s + (nxt - s) * i / 5))
        out.append(Event(t, "command", a[min(max(j + lead, 0), len(a) - 1)].copy()))
        s = nxt
    out.sort(key=lambda e: (e.stamp, e.role != "state"))
    return out


def joint_monitor(**extra: object) -> SessionMonitor:
    return session_monitor(**{"arm.state_type": "sensor_msgs/msg/JointState",
                              "arm.command_type": "sensor_msgs/msg/JointState", **extra})


def _run(mon: SessionMonitor, lead: int):  # type: ignore[no-untyped-def]
    for e in joint_targets(5, 10.0, lead=lead):
        mon.ingest(e.role, e.stamp, e.value, 0.0, 0.0)
    return mon.evaluate(0.0, 0.0)


def test_defaults_keep_the_delta_model_and_frames():
    mon = session_monitor()
    assert mon.session.action_model == "auto" and math.isnan(mon.session.expected_shift_s)
    cfg = mon.config.audit_config_for(mon.session)
    assert cfg.max_shift == 8 and cfg.max_shift_s is None and cfg.expected_shift_s is None


@pytest.mark.parametrize("lead", [2, -3])
def test_target_commands_are_audited_with_the_target_model(lead: int) -> None:
    res = _run(joint_monitor(**{"arm.action_model": "target"}), lead)
    assert res.report is not None and res.report["action_model"] == "target"
    assert res.report["shift"] == -lead
    # no declared offset: never a clean or repair verdict for targets
    assert res.report["decision"] in ("inspect", "warn") and res.level == WARN


def test_declared_expected_shift_makes_the_verdict_relative() -> None:
    mon = joint_monitor(**{"arm.action_model": "target", "arm.expected_shift_s": -2 * PERIOD})
    res = _run(mon, 2)
    assert res.report is not None and res.report["expected_shift"] == -2
    assert res.report["decision"] == "clean" and res.level == OK


@pytest.mark.parametrize("change, match", [
    ({"arm.action_model": "absolute"}, r"arm.action_model must be auto, delta or target"),
    ({"arm.expected_shift_s": math.inf}, r"arm.expected_shift_s expects a finite number, got inf"),
    ({"arm.expected_shift_s": "soon"}, r"expected_shift_s expects a finite number, got .soon."),
])
def test_bad_values_are_rejected(change: dict[str, object], match: str) -> None:
    base = {"sessions": ["arm"], "arm.state_topic": "/s", "arm.command_topic": "/c",
            "arm.state_type": "sensor_msgs/msg/JointState",
            "arm.command_type": "sensor_msgs/msg/JointState"}
    with pytest.raises(ConfigError, match=match):
        parse_parameters(base | change)
