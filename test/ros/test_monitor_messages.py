"""The node on the messages real robots publish, configured from a params file, over real
DDS: a mobile base (Odometry stamped by the robot's clock, unstamped Twist commands on the
receive time) and an arm taking multi-point JointTrajectory targets against JointState in one
node; in another, an arm whose tool pose is only in TF (base -> link static on /tf_static,
link -> wrist -> tool on /tf, composed live) against TwistStamped commands, and a ros2_control
trajectory controller's JointTrajectoryControllerState alone (feedback the state, reference
the commands). The commands of all four reach the node two periods late; each session must
find +2. A TF session configured wrongly stops the node with one line."""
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
CTRL = [f"ctrl_joint_{i}" for i in range(1, 5)]
CTRL_TYPE = "control_msgs/msg/JointTrajectoryControllerState"
BIN = Path(sys.executable).parent
SESSIONS = {
    "base": """    base.state_topic: /mm/odom
    base.state_type: nav_msgs/msg/Odometry
    base.command_topic: /mm/cmd_vel
    base.command_type: geometry_msgs/msg/Twist
    base.control_period_s: 0.05
""",
    "arm": """    arm.state_topic: /mm/joint_states
    arm.state_type: sensor_msgs/msg/JointState
    arm.command_topic: /mm/joint_trajectory
    arm.command_type: trajectory_msgs/msg/JointTrajectory
    arm.control_period_s: 0.05
    arm.action_model: target
""",
    "tool": """    tool.state_topic: /tf:base->tool
    tool.state_type: tf2_msgs/msg/TFMessage
    tool.command_topic: /mm/arm_cmd
    tool.command_type: geometry_msgs/msg/TwistStamped
    tool.control_period_s: 0.05
""",
    "ctrl": """    ctrl.state_topic: /mm/arm_controller/controller_state
    ctrl.state_type: control_msgs/msg/JointTrajectoryControllerState
    ctrl.command_topic: /mm/arm_controller/controller_state
    ctrl.command_type: control_msgs/msg/JointTrajectoryControllerState
    ctrl.state_field: feedback
    ctrl.command_field: reference
    ctrl.control_period_s: 0.05
    ctrl.action_model: target
"""}
#: one node per group, each from its own params file; the base's commands are unstamped (the
#: node's receive time), so it shares its node with no other load than the arm's
GROUPS = {"base": ("base", "arm"), "arm": ("base", "arm"), "tool": ("tool", "ctrl"),
          "ctrl": ("tool", "ctrl")}
#: what each session's publisher sends
TOPICS = {"base": ("odom", "cmd"), "arm": ("js", "traj"), "tool": ("tf", "arm_cmd"),
          "ctrl": ("ctrl",)}


def _params(sessions: tuple[str, ...]) -> str:
    names = ", ".join(f'"{s}"' for s in sessions)
    return ("actsync_monitor:\n  ros__parameters:\n"
            f"    sessions: [{names}]\n    window_s: 12.0\n    audit_period_s: 1.0\n"
            "    max_shift: 6\n" + "".join(SESSIONS[s] for s in sessions))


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


def _yaw(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


#: base -> link: a fixed mount, sent once on /tf_static
MOUNT_XYZ, MOUNT_YAW = np.array([0.1, -0.2, 0.4]), 0.6


def _tool_chain(pos: np.ndarray, t: float) -> tuple[np.ndarray, float, np.ndarray]:
    """link -> wrist (translation, yaw) and wrist -> tool (translation) whose composition with
    the mount puts the tool at ``pos`` in base: the wrist turns and the tool slides on their
    own, the wrist's translation makes up the rest."""
    yaw = 0.5 * np.sin(0.7 * t)
    d = np.array([0.15 + 0.05 * np.cos(1.1 * t), 0.0, -0.1])
    w = _yaw(MOUNT_YAW).T @ (pos - MOUNT_XYZ) - _yaw(yaw) @ d
    return w, yaw, d


def _transform(parent: str, child: str, t: float, xyz: np.ndarray, yaw: float = 0.0):
    from geometry_msgs.msg import TransformStamped

    tf = TransformStamped()
    _stamp(tf, t)
    tf.header.frame_id, tf.child_frame_id = parent, child
    tf.transform.translation.x, tf.transform.translation.y, tf.transform.translation.z = \
        map(float, xyz)
    tf.transform.rotation.z, tf.transform.rotation.w = float(np.sin(yaw / 2)), \
        float(np.cos(yaw / 2))
    return tf


def _controller_state(t: float, reference: np.ndarray, feedback: np.ndarray):
    from control_msgs.msg import JointTrajectoryControllerState

    m = JointTrajectoryControllerState()
    _stamp(m, t)
    m.joint_names = list(CTRL)
    m.reference.positions = [float(x) for x in reference]
    m.feedback.positions = [float(x) for x in feedback]
    m.error.positions = [float(x) for x in reference - feedback]
    m.speed_scaling_factor = 1.0
    return m


def _stamp(msg, t: float) -> None:
    msg.header.stamp.sec = int(t)
    msg.header.stamp.nanosec = int(round((t - int(t)) * 1e9)) % 1_000_000_000


def _publish(helper, sessions: tuple[str, ...]) -> None:
    from geometry_msgs.msg import Twist, TwistStamped
    from nav_msgs.msg import Odometry
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from sensor_msgs.msg import JointState
    from tf2_msgs.msg import TFMessage
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from actsync_ros.ros.messages import message_class

    qos = QoSProfile(depth=200)
    kinds = {k for s in sessions for k in TOPICS[s]}
    topics = {"odom": (Odometry, "/mm/odom"), "cmd": (Twist, "/mm/cmd_vel"),
              "js": (JointState, "/mm/joint_states"),
              "traj": (JointTrajectory, "/mm/joint_trajectory"), "tf": (TFMessage, "/tf"),
              "arm_cmd": (TwistStamped, "/mm/arm_cmd"),
              "ctrl": (message_class(CTRL_TYPE), "/mm/arm_controller/controller_state")}
    pub = {k: helper.create_publisher(cls, topic, qos) for k, (cls, topic) in topics.items()
           if k in kinds}
    if "tf" in kinds:
        pub["tf_static"] = helper.create_publisher(TFMessage, "/tf_static", QoSProfile(
            depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    n = int(SECONDS / PERIOD)
    a, pos, goal, q = _plants(7, n + 10)
    ta, tool, cgoal, cq = _plants(11, n + 10)   # the TF arm and the controller
    cgoal, cq = cgoal[:, :len(CTRL)], cq[:, :len(CTRL)]
    events = []   # (publish time from start, what, tick)
    for k in range(n):
        events += [(k * PERIOD, "odom", k, 0), (k * PERIOD + PERIOD / 2, "odom", k, 1),
                   (k * PERIOD, "js", k, 0), (k * PERIOD + PERIOD / 2, "js", k, 1),
                   (k * PERIOD, "tf", k, 0), (k * PERIOD + PERIOD / 2, "tf", k, 1),
                   (k * PERIOD, "ctrl", k, 0),
                   ((k + LATE) * PERIOD, "cmd", k, 0), ((k + LATE) * PERIOD, "arm_cmd", k, 0)]
        if k % 5 == 0:
            events.append(((k + LATE) * PERIOD, "traj", k, 0))
    events = sorted((e for e in events if e[1] in kinds), key=lambda e: (e[0], e[1]))
    await_subscribers(pub)
    clock = helper.get_clock()
    t0 = clock.now().nanoseconds * 1e-9 + 0.2
    if "tf" in kinds:
        pub["tf_static"].publish(TFMessage(transforms=[
            _transform("base", "link", t0, MOUNT_XYZ, MOUNT_YAW)]))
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
        elif what == "tf":    # the tool's pose only through the chain, with a frame beside it
            p = tool[k] + half * 0.5 * (tool[k + 1] - tool[k])
            w, yaw, d = _tool_chain(p, stamp)
            m = TFMessage(transforms=[_transform("link", "wrist", stamp, w, yaw),
                                      _transform("wrist", "tool", stamp, d),
                                      _transform("odom", "base_footprint", stamp, p)])
        elif what == "arm_cmd":   # stamped when it was sent: LATE periods after its tick
            m = TwistStamped()
            _stamp(m, t0 + (k + LATE) * PERIOD)
            tw = m.twist
            tw.linear.x, tw.linear.y, tw.linear.z = map(float, ta[k, :3])
            tw.angular.x, tw.angular.y, tw.angular.z = map(float, ta[k, 3:])
        elif what == "ctrl":      # the target it holds was set LATE ticks before its stamp
            m = _controller_state(stamp, cgoal[max(k - LATE, 0)], cq[k])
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
def runs(tmp_path_factory):
    """The collector of each group's run, started when a test first needs it."""
    done = {}

    def get(session: str):
        group = GROUPS[session]
        if group not in done:
            params = tmp_path_factory.mktemp("params") / "robots.yaml"
            params.write_text(_params(group))
            with running_monitor([], "robot_publisher", ["--ros-args", "--params-file",
                                                         str(params)]) as r:
                _publish(r.helper, group)
                settle(r)   # trajectories are several rows each: the statuses after the end
            done[group] = r.collector
        return done[group]

    return get


@pytest.mark.parametrize("session", ["base", "arm", "tool", "ctrl"])
def test_latency_is_found_live(runs, session) -> None:
    run = runs(session)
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


_TF_STATE = ("    s.state_type: tf2_msgs/msg/TFMessage\n"
             "    s.command_topic: /arm/cmd\n"
             "    s.command_type: geometry_msgs/msg/TwistStamped\n")


@pytest.mark.parametrize("session, words", [
    ("    s.state_topic: /tf\n" + _TF_STATE, ("s.state_topic", "/tf:BASE->TIP")),
    ("    s.state_topic: /tf:base->base\n" + _TF_STATE, ("two different frames",)),
    ("    s.state_topic: /tf:base->tool\n    s.state_field: pose\n" + _TF_STATE,
     ("s.state_field", "/tf:BASE->TIP:orientation")),
    ("    s.state_topic: /tf:base->tool\n    s.state_type: geometry_msgs/msg/PoseStamped\n"
     "    s.command_topic: /arm/cmd\n    s.command_type: geometry_msgs/msg/TwistStamped\n",
     ("names a TF chain", "tf2_msgs/msg/TFMessage")),
    ("    s.state_topic: /arm/pose\n    s.state_type: geometry_msgs/msg/PoseStamped\n"
     "    s.command_topic: /tf\n    s.command_type: tf2_msgs/msg/TFMessage\n",
     ("s.command_type", "a TF chain is a state")),
], ids=["no-chain", "same-frame", "state-field", "tf-topic-other-type", "tf-commands"])
def test_bad_tf_session_is_one_line(tmp_path, session, words) -> None:
    _one_line(_node_exit(tmp_path, session), *words)
