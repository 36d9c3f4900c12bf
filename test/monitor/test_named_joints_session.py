"""The node's session logic on JointState streams without DDS: the joints are matched by
name (a 9-joint state in another order, 7-joint absolute targets), the target model is
chosen, and relative shifts of the commands move the estimate exactly."""
from __future__ import annotations

import pytest

from actsync_ros.monitor.session import SessionMonitor
from test.joint_streams import ARM, FINGERS, JOINT_STATE, JointMsg, joint_streams

from .streams import session_monitor

BASE = 2


def _monitor() -> SessionMonitor:
    return session_monitor(**{"arm.state_type": JOINT_STATE, "arm.command_type": JOINT_STATE,
                              "window_s": 70.0, "max_shift": 10})


def _audit(msgs: list[JointMsg]) -> dict:  # type: ignore[type-arg]
    mon = _monitor()
    for m in msgs:
        assert mon.ingest(m.role, m.stamp, m.value, 0.0, 0.0, names=m.names)
    res = mon.evaluate(1.0, msgs[-1].stamp)
    assert res.report is not None, res.message
    return res.report


def test_the_session_matches_joints_by_name_and_picks_the_target_model():
    r = _audit(joint_streams(31, BASE, n_ep=7, sub=4))
    assert r["action_model"] == "target" and r["shift"] == BASE
    assert r["input_meta"]["joints"] == {"matched": list(ARM), "state_only": list(FINGERS),
                                         "command_only": []}


@pytest.mark.parametrize("k", [-5, -4, -3, -2, -1, 1, 2, 3, 4, 5])
def test_relative_shifts_move_the_live_estimate_exactly(k):  # type: ignore[no-untyped-def]
    # the label of tick j is the target of tick j + k: stamped k periods earlier
    r = _audit(joint_streams(31, BASE - k, n_ep=7, sub=4))
    assert r["action_model"] == "target" and r["shift"] == BASE - k


def test_a_message_naming_other_joints_is_counted_and_dropped():
    mon = _monitor()
    msgs = joint_streams(3, BASE, n_ep=1, steps=(40, 41), sub=2)
    first = next(m for m in msgs if m.role == "state")
    assert mon.ingest("state", 1.0, first.value, 0.0, 0.0, names=first.names)
    swapped = first.names[::-1]
    assert mon.ingest("state", 1.01, first.value[::-1], 0.0, 0.0, names=swapped)
    other = (*first.names[:-1], "panda_hand_joint")
    assert not mon.ingest("state", 1.02, first.value, 0.0, 0.0, names=other)
    assert mon.counts["state"].wrong_length == 1
    t, x = mon.state.window(-1e9)
    assert (x[0] == x[1]).all()   # the reordered message holds the same joints in order


def test_velocity_commands_are_never_targets():
    mon = _monitor()
    for m in joint_streams(31, BASE, n_ep=7, sub=4):
        mon.ingest(m.role, m.stamp, m.value, 0.0, 0.0, names=m.names,
                   fallback=m.role == "command")
    res = mon.evaluate(1.0, 0.0)
    assert res.report is not None and res.report["action_model"] == "delta"
    assert res.report["input_meta"]["action_quantity"] == "velocity"
