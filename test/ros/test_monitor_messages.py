"""The node on the messages real robots publish, configured from a params file, over real
DDS: a mobile base (Odometry stamped by the robot's clock, unstamped Twist commands on the
receive time) and an arm taking multi-point JointTrajectory targets against JointState. The
commands of both reach the node two periods late; each session must find +2. Types whose
Python package is missing (tf2_msgs, control_msgs) stop the node with one line naming it."""
from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from .conftest import await_subscribers, running_monitor, settle

rclpy = pytest.importorskip("rclpy")

PERIOD, LATE, SECONDS = 0.05, 2, 22.0
ARM = [f"arm_joint_{i}" for i in range(1, 6)]
BIN = Path(sys.executable).parent
PARAMS = """actsync_monitor:
  ros__parameters:
    sessions: ["base", "arm"]
    window_s: 12.0
    audit_period_s: 1.0
    max_shift: 6
    base.state_topic: /mm/odom
    base.state_type: nav_msgs/msg/Odometry
    base.command_topic: /mm/cmd_vel
    base.command_type: geometry_msgs/msg/Twist
    base.control_period_s: 0.05
    arm.state_topic: /mm/joint_states
    arm.state_type: sensor_msgs/msg/JointState
    arm.command_topic: /mm/joint_trajectory
    arm.command_type: trajectory_msgs/msg/JointTrajectory
    arm.control_period_s: 0.05
    arm.action_model: target
"""


def _plants(seed: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Base: twist commands and positions moving as they say (two samples a period); arm:
    absolute targets and joints moving 35 % of the way to them each period."""
    rng = np.random.default_rng(seed)
    a = np.zeros((n, 6))
    for t in range(1, n):
        a[t] = 0.85 * a[t - 1] + 0.4 * np.sqrt(0.15) * rng.normal(size=6)
    pos = np.vstack([np.zeros(3), np.cumsum(0.02 * np.tanh(1.5 * a[:, :3]), axis=0)])
    goal = np.cumsum(rng.normal(0, 0.03, (n, 5)), axis=0)
    q = np.zeros((n + 1, 5))
    for k in range(n):
        q[k + 1] = q[k] + 0.35 * (goal[k] - q[k])
    return a, pos, goal, q


def _stamp(msg, t: float) -> None:
    msg.header.stamp.sec = int(t)
    msg.header.stamp.nanosec = int(round((t - int(t)) * 1e9)) % 1_000_000_000


def _publish(helper) -> None:
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    qos = QoSProfile(depth=200)
    pub = {"odom": helper.create_publisher(Odometry, "/mm/odom", qos),
           "cmd": helper.create_publisher(Twist, "/mm/cmd_vel", qos),
           "js": helper.create_publisher(JointState, "/mm/joint_states", qos),
           "traj": helper.create_publisher(JointTrajectory, "/mm/joint_trajectory", qos)}
    n = int(SECONDS / PERIOD)
    a, pos, goal, q = _plants(7, n + 10)
    events = []   # (publish time from start, what, tick)
    for k in range(n):
        events += [(k * PERIOD, "odom", k, 0), (k * PERIOD + PERIOD / 2, "odom", k, 1),
                   (k * PERIOD, "js", k, 0), (k * PERIOD + PERIOD / 2, "js", k, 1),
                   ((k + LATE) * PERIOD, "cmd", k, 0)]
        if k % 5 == 0:
            events.append(((k + LATE) * PERIOD, "traj", k, 0))
    events.sort(key=lambda e: (e[0], e[1]))
    await_subscribers(pub)
    clock = helper.get_clock()
    t0 = clock.now().nanoseconds * 1e-9 + 0.2
    start = time.monotonic() + 0.2
    for at, what, k, half in events:
        delay = start + at - time.monotonic()
        if delay > 0.002:
            time.sleep(delay)
        stamp = t0 + k * PERIOD + half * PERIOD / 2   # the robot's clock: when it happened
        if what == "odom":
            m = Odometry()
            _stamp(m, stamp)
            p = pos[k] + half * 0.5 * (pos[k + 1] - pos[k])
            m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z = map(float, p)
            m.pose.pose.orientation.w = 1.0
        elif what == "cmd":   # no header: the node takes the receive time
            m = Twist()
            m.linear.x, m.linear.y, m.linear.z = map(float, a[k, :3])
            m.angular.x, m.angular.y, m.angular.z = map(float, a[k, 3:])
        elif what == "js":
            m = JointState()
            _stamp(m, stamp)
            m.name = list(ARM)
            m.position = [float(x) for x in q[k] + half * 0.5 * (q[k + 1] - q[k])]
        else:   # the next five targets in one message, stamped when it is sent
            m = JointTrajectory()
            _stamp(m, t0 + (k + LATE) * PERIOD)
            m.joint_names = list(ARM)
            for i in range(5):
                pt = JointTrajectoryPoint()
                pt.positions = [float(x) for x in goal[k + i]]
                pt.time_from_start.nanosec = int(round(i * PERIOD * 1e9))
                m.points.append(pt)
        pub[what].publish(m)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    params = tmp_path_factory.mktemp("params") / "robots.yaml"
    params.write_text(PARAMS)
    with running_monitor([], "robot_publisher", ["--ros-args", "--params-file",
                                                 str(params)]) as r:
        _publish(r.helper)
        settle(r)   # trajectories are several rows each: the statuses after the end only
    return r.collector


@pytest.mark.parametrize("session", ["base", "arm"])
def test_latency_is_found_live(run, session) -> None:
    hist = run.history(session)
    assert hist, f"no status for {session}"
    audited = [v for _, _, v in hist if v.get("decision", "none") != "none"]
    assert audited, hist[-1]
    last = audited[-1]
    assert last["shift_frames"] == str(LATE), last
    # unstamped Twist: the receive time; everything else: its header stamps
    want = "receive" if session == "base" else "header"
    reports = [json.loads(r) for r in run.reports]
    details = [r["details"] for r in reports if r.get("session") == session and "details" in r]
    assert details, reports[-1:]
    d = details[-1]
    assert (d["command_stamp_source"], d["state_stamp_source"]) == (want, "header")


def _node_exit(tmp_path: Path, session: str) -> subprocess.CompletedProcess[str]:
    params = tmp_path / "p.yaml"
    params.write_text(f"actsync_monitor:\n  ros__parameters:\n    sessions: [\"s\"]\n{session}")
    return subprocess.run([str(BIN / "actsync"), "monitor", "--ros-args", "--params-file",
                           str(params)], capture_output=True, text=True, timeout=120)


def _one_line(r: subprocess.CompletedProcess[str], *words: str) -> None:
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert all(w in lines[0] for w in words), lines[0]


def test_controller_state_without_its_package_is_one_line(tmp_path) -> None:
    try:
        __import__("control_msgs.msg")
        pytest.skip("control_msgs is installed here")
    except ImportError:
        pass
    ctrl = "control_msgs/msg/JointTrajectoryControllerState"
    r = _node_exit(tmp_path, "    s.state_topic: /c/controller_state\n"
                             f"    s.state_type: {ctrl}\n"
                             "    s.command_topic: /c/controller_state\n"
                             f"    s.command_type: {ctrl}\n")
    _one_line(r, "control_msgs", "not installed")


def test_tf_state_live_says_to_use_bags(tmp_path) -> None:
    r = _node_exit(tmp_path, "    s.state_topic: /tf\n    s.state_type: tf2_msgs/msg/TFMessage\n"
                             "    s.command_topic: /arm/cmd\n"
                             "    s.command_type: geometry_msgs/msg/TwistStamped\n")
    _one_line(r, "tf2_msgs/msg/TFMessage", "--state-topic /tf:BASE->TIP")
