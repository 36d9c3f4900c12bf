"""Named dimensions in bags: JointState joint names matched between a 9-joint state and
7-joint absolute targets (another order, the fingers last), the table's field names for
poses, velocity commands, and messages that list the joints in another order. Real ROS 1 and
MCAP bags, read by the CLI and the API."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from actsync_ros.core import audit
from actsync_ros.core.perturb import label_shift
from actsync_ros.io import load
from actsync_ros.io.bags_write import BagWriter
from actsync_ros.io.lerobot_write import write_lerobot
from actsync_ros.io.msgtypes import MSG_TYPES
from test.joint_streams import (ARM, FINGERS, JOINT_STATE, STATE_JOINTS, joint_streams,
                                write_joint_bag)

TOPICS = ("--state-topic", "/robot/joint_states", "--action-topic", "/robot/joint_targets")
LATENCY = 2


@pytest.fixture(scope="module", params=["ros1", "mcap"])
def bag(request, tmp_path_factory) -> Path:  # type: ignore[no-untyped-def]
    root = tmp_path_factory.mktemp(f"joints-{request.param}")
    name = "arm.bag" if request.param == "ros1" else "arm"
    return write_joint_bag(root / name, request.param, joint_streams(17, LATENCY))


def _load(path: Path):  # type: ignore[no-untyped-def]
    return load(path, state_topic=TOPICS[1], action_topic=TOPICS[3])


def test_the_cli_matches_the_joints_by_name_and_picks_the_target_model(bag, tmp_path):  # type: ignore[no-untyped-def]
    out = tmp_path / "r.json"
    res = subprocess.run([sys.executable, "-m", "actsync_ros", "audit", str(bag), *TOPICS,
                          "--json", str(out)], capture_output=True, text=True, timeout=600)
    assert res.returncode in (0, 1), res.stderr
    r = json.loads(out.read_text())
    assert r["action_model"] == "target"
    assert r["shift"] == LATENCY and r["confidence"] >= 0.05
    joints = r["input_meta"]["joints"]
    assert joints == {"matched": list(ARM), "state_only": list(FINGERS), "command_only": []}


def test_the_audit_uses_the_matched_joints_in_the_commands_order(bag):  # type: ignore[no-untyped-def]
    c = _load(bag)
    key = c.state_keys[0]
    assert c.meta["action_names"] == c.meta["state_names"] == list(ARM)
    raw = [STATE_JOINTS.index(j) for j in ARM]
    e = c.episodes[0]
    assert e.actions.shape[1] == 7 and np.asarray(e.states[key]).shape[1] == 7
    assert e.substates is not None and np.asarray(e.substates[key]).shape[2] == 7
    # the state columns follow the commands' joints: each tracks its own target
    s = np.asarray(e.states[key])
    for i in range(7):
        corr = [abs(np.corrcoef(e.actions[:, i], s[:-1, j])[0, 1]) for j in range(7)]
        assert int(np.argmax(corr)) == i, (i, raw, corr)


@pytest.mark.parametrize("k", [-5, -4, -3, -2, -1, 1, 2, 3, 4, 5])
def test_injected_shifts_move_the_estimate_exactly(bag, k):  # type: ignore[no-untyped-def]
    r = audit(label_shift(_load(bag), k))
    assert r.action_model == "target"
    assert r.shift == LATENCY - k


def test_messages_listing_the_joints_in_another_order_are_reordered(tmp_path):  # type: ignore[no-untyped-def]
    msgs = joint_streams(5, LATENCY, n_ep=12)
    order = np.random.default_rng(1).permutation(len(STATE_JOINTS))
    mixed = [m._replace(names=tuple(np.array(m.names)[order]), value=m.value[order])
             if m.role == "state" and i % 3 == 1 else m for i, m in enumerate(msgs)]
    a = _load(write_joint_bag(tmp_path / "a.mcap", "bare-mcap", msgs))
    b = _load(write_joint_bag(tmp_path / "b.mcap", "bare-mcap", mixed))
    key = a.state_keys[0]
    for ea, eb in zip(a.episodes, b.episodes, strict=True):
        np.testing.assert_array_equal(ea.states[key], eb.states[key])
    assert a.meta["joints"] == b.meta["joints"]


def test_velocity_commands_are_never_targets(tmp_path):  # type: ignore[no-untyped-def]
    c = _load(write_joint_bag(tmp_path / "v.bag", "ros1", joint_streams(7, LATENCY, n_ep=16),
                              velocity=True))
    assert c.meta["action_quantity"] == "velocity"
    assert c.meta["joints"]["matched"] == list(ARM)
    r = audit(c)
    assert r.action_model == "delta"
    assert "velocities" in r.to_dict()["action_model_reason"]


def test_commands_naming_no_state_joint_keep_every_dimension(tmp_path):  # type: ignore[no-untyped-def]
    msgs = [m._replace(names=tuple(f"other_{n}" for n in m.names)) if m.role == "command"
            else m for m in joint_streams(9, LATENCY, n_ep=8)]
    c = _load(write_joint_bag(tmp_path / "n.mcap", "bare-mcap", msgs))
    assert c.meta["joints"]["matched"] == []
    assert c.meta["joints"]["command_only"] == [f"other_{n}" for n in ARM]
    assert "action_names" not in c.meta
    assert c.episodes[0].actions.shape[1] == 7
    assert np.asarray(c.episodes[0].states[c.state_keys[0]]).shape[1] == 9


def test_the_message_table_names_pose_and_twist_values_alike_with_and_without_header():
    for stamped, bare in (("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/Pose"),
                          ("geometry_msgs/msg/TwistStamped", "geometry_msgs/msg/Twist")):
        for fld in MSG_TYPES[stamped].fields:
            a, b = MSG_TYPES[stamped].fields[fld], MSG_TYPES[bare].fields[fld]
            assert a.names == b.names and len(a.names) == len(a.paths)
    assert MSG_TYPES["geometry_msgs/msg/PoseStamped"].fields["position"].names == \
        ("position.x", "position.y", "position.z")
    assert MSG_TYPES["geometry_msgs/msg/TwistStamped"].fields["twist"].names[3] == "angular.x"


def test_twist_commands_on_a_pose_state_keep_the_pose(tmp_path):  # type: ignore[no-untyped-def]
    from test.io.test_subframe_grid import plant, write

    c = load(write(tmp_path / "t.mcap", "bare-mcap", plant(3, 1.0, n_ep=2)))
    assert "action_names" not in c.meta and "joints" not in c.meta
    assert c.episodes[0].actions.shape[1] == 6


def test_a_joint_state_under_twist_commands_reports_no_joint_match(tmp_path):  # type: ignore[no-untyped-def]
    twist = "geometry_msgs/msg/TwistStamped"
    with BagWriter(tmp_path / "jt.mcap", "bare-mcap") as w:
        w.add_topic("/robot/joint_states", JOINT_STATE)
        w.add_topic("/robot/cmd", twist)
        for m in joint_streams(4, LATENCY, n_ep=4):
            ns = int(round(m.stamp * 1e9))
            if m.role == "state":
                w.write("/robot/joint_states", ns, w.message(JOINT_STATE, ns, m.value,
                                                             names=m.names))
            else:
                w.write("/robot/cmd", ns, w.message(twist, ns, m.value[:6]))
    c = load(tmp_path / "jt.mcap", state_topic="/robot/joint_states", action_topic="/robot/cmd")
    assert "joints" not in c.meta and "action_names" not in c.meta
    assert np.asarray(c.episodes[0].states[c.state_keys[0]]).shape[1] == 9


def test_lerobot_names_are_reported_as_the_joint_match(tmp_path):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(0)
    states = [rng.normal(size=(60, 9)) for _ in range(3)]
    actions = [rng.normal(size=(60, 7)) for _ in range(3)]
    root = write_lerobot(tmp_path / "ds", states, actions, fps=20,
                         state_names=list(STATE_JOINTS), action_names=list(ARM))
    c = load(root)
    assert c.meta["joints"] == {"matched": list(ARM), "state_only": list(FINGERS),
                                "command_only": []}
    # LeRobot keeps its features whole: the names pair its dimensions for the action models
    assert c.episodes[0].actions.shape[1] == 7
