"""Bags with a gripper topic: one channel per command topic, each audited apart."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from actsync_ros.core import audit
from actsync_ros.io.bags import read_bag
from test.builders import sample_bag

POSE, TWIST = "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TwistStamped"
F64, ARRAY = "std_msgs/msg/Float64", "std_msgs/msg/Float64MultiArray"
PERIOD = 0.05


def _bag(path: Path, arm_late: float, grip_late: float, n_ep: int = 12) -> Path:
    """An arm whose position integrates its twist command and a gripper whose width servos
    toward an open/close target (one step per 20 Hz tick, state logged at 100 Hz); the arm
    commands are stamped ``arm_late`` s and the gripper commands ``grip_late`` s after the
    tick they act at."""
    rng = np.random.default_rng(4)
    msgs: list[tuple[float, str, np.ndarray]] = []
    t0 = 10.0
    for _ in range(n_ep):
        n = int(rng.integers(120, 150))
        a = np.zeros((n, 6))
        for t in range(1, n):
            a[t] = 0.85 * a[t - 1] + 0.25 * rng.normal(size=6)
        g = np.where((np.arange(n) + int(rng.integers(0, 30))) % 40 < 20, 1.0, -1.0)
        pos = np.zeros((n + 1, 3))
        width = np.zeros(n + 1)
        width[0] = 0.04
        for t in range(n):
            pos[t + 1] = pos[t] + 0.01 * np.tanh(a[t, :3])
            target = 0.0 if g[t] > 0 else 0.08
            width[t + 1] = width[t] + 0.35 * (target - width[t])
        for j in range(n):
            tick = t0 + j * PERIOD
            msgs.append((tick + arm_late, "/arm/cmd", a[j]))
            msgs.append((tick + grip_late, "/arm/gripper_cmd", np.array([g[j]])))
        for i in range(5 * n + 1):
            u = i / 5
            j = min(int(u), n - 1)
            f = u - j
            ts = t0 + u * PERIOD
            p = pos[j] + f * (pos[j + 1] - pos[j]) + rng.normal(0, 2e-6, 3)
            w = width[j] + f * (width[j + 1] - width[j])
            msgs.append((ts, "/arm/pose", p))
            msgs.append((ts, "/arm/fingers", np.array([w / 2, -w / 2])))
        t0 += n * PERIOD + 2.0
    return sample_bag(path, "mcap", {"/arm/cmd": TWIST, "/arm/gripper_cmd": F64,
                                     "/arm/pose": POSE, "/arm/fingers": ARRAY}, msgs)


CONFIG = {"state": [{"topic": "/arm/pose", "field": "position", "key": "eef_pos"}],
          "obs": [{"topic": "/arm/fingers", "field": "data", "key": "gripper_qpos"}],
          "action": {"topic": "/arm/cmd", "field": "linear+angular"},
          "gripper": {"topic": "/arm/gripper_cmd", "field": "data"}}


def test_gripper_topic_is_its_own_channel_with_its_own_latency(tmp_path):
    corpus = read_bag(_bag(tmp_path / "b", arm_late=0.15, grip_late=0.05), config=CONFIG)
    assert corpus.meta["channels"] == ("/arm/cmd=0-5:eef_pos;"
                                       "/arm/gripper_cmd=6:gripper_qpos")
    r = audit(corpus)
    ch = {c["name"]: c for c in r.channels}
    assert list(ch) == ["/arm/cmd", "/arm/gripper_cmd"]
    assert ch["/arm/cmd"]["shift"] == 3 and r.shift == 3
    assert ch["/arm/gripper_cmd"]["shift"] == 1
    assert ch["/arm/gripper_cmd"]["action_model"] == "conditioned"
    assert ch["/arm/gripper_cmd"]["state_keys"] == ["gripper_qpos"]


def test_bag_without_gripper_topic_has_no_channels(tmp_path):
    cfg = {k: v for k, v in CONFIG.items() if k != "gripper"}
    corpus = read_bag(_bag(tmp_path / "b", 0.0, 0.0, n_ep=3), config=cfg)
    assert "channels" not in corpus.meta and audit(corpus).channels == ()
