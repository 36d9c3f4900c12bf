"""The messages real robots publish, in every container, with a known latency: Odometry with
unstamped Twist commands, the tool pose through a TF chain, a ros2_control controller state
alone (ROS 2 and ROS 1 layouts), and multi-point trajectories against JointState."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from actsync_ros.core import audit
from actsync_ros.io import ReaderError
from actsync_ros.io.bags import read_bag
from actsync_ros.io.bags_write import BagWriter
from test.builders import write_bag
from test.conftest import run_cli

CONTAINERS = ("mcap", "sqlite3", "ros1")
PERIOD, SUB = 0.05, 5
ODOM, TWIST = "nav_msgs/msg/Odometry", "geometry_msgs/msg/Twist"
TWIST_S, TF = "geometry_msgs/msg/TwistStamped", "tf2_msgs/msg/TFMessage"
CTRL = "control_msgs/msg/JointTrajectoryControllerState"
TRAJ, JOINTS = "trajectory_msgs/msg/JointTrajectory", "sensor_msgs/msg/JointState"
ARM = [f"arm_joint_{i}" for i in range(1, 6)]


def _name(container: str, stem: str) -> str:
    return f"{stem}.bag" if container == "ros1" else stem


def _ou(rng: np.random.Generator, n: int, dim: int) -> np.ndarray:
    x = np.zeros((n, dim))
    for t in range(1, n):
        x[t] = 0.85 * x[t - 1] + 0.4 * np.sqrt(0.15) * rng.normal(size=dim)
    return np.clip(x, -1, 1)


def velocity_plant(seed: int, n_ep: int = 14):
    """Episodes of (command times, 6-d twists, state times at SUB x the command rate, 3-d
    positions moving linearly through each period as the command says)."""
    rng = np.random.default_rng(seed)
    out, t0 = [], 10.0
    for _ in range(n_ep):
        n = int(rng.integers(130, 160))
        a = _ou(rng, n, 6)
        knots = np.vstack([rng.uniform(-0.1, 0.1, 3), np.zeros((n, 3))])
        knots[1:] = knots[0] + np.cumsum(0.02 * np.tanh(1.5 * a[:, :3]), axis=0)
        ts = t0 + np.arange(n * SUB) * PERIOD / SUB
        u = (ts - t0) / PERIOD
        j = np.minimum(u.astype(int), n - 1)
        pos = knots[j] + (u - j)[:, None] * (knots[j + 1] - knots[j])
        out.append((t0 + np.arange(n) * PERIOD, a, ts, pos + rng.normal(0, 2e-5, pos.shape)))
        t0 += n * PERIOD + 2.0
    return out


def target_plant(seed: int, n_ep: int = 14, dim: int = 5):
    """Episodes of absolute joint targets (one per period) followed by joints that move 35 %
    of the way to the target each period, sampled at SUB x the command rate."""
    rng = np.random.default_rng(seed)
    out, t0 = [], 10.0
    for _ in range(n_ep):
        n = int(rng.integers(130, 160))
        a = np.cumsum(rng.normal(0, 0.03, (n, dim)), axis=0)
        knots = np.zeros((n + 1, dim))
        for k in range(n):
            knots[k + 1] = knots[k] + 0.35 * (a[k] - knots[k])
        ts = t0 + np.arange(n * SUB) * PERIOD / SUB
        u = (ts - t0) / PERIOD
        j = np.minimum(u.astype(int), n - 1)
        q = knots[j] + (u - j)[:, None] * (knots[j + 1] - knots[j])
        out.append((t0 + np.arange(n) * PERIOD, a, ts, q + rng.normal(0, 1e-5, q.shape),
                    knots))
        t0 += n * PERIOD + 2.0
    return out


def ns(t: float) -> int:
    return int(round(t * 1e9))


def odom_bag(path: Path, container: str, late: int, nan_every: int = 0) -> Path:
    def messages(w: BagWriter) -> list[tuple[float, str, object]]:
        msgs = []
        for tc, a, ts, pos in velocity_plant(3):
            for i, (t, p) in enumerate(zip(ts, pos)):
                if nan_every and i % nan_every == 7:
                    p = np.full(3, np.nan)
                msgs.append((t, "/odom", w.message(ODOM, ns(t), p)))
            # unstamped: the log time is all the bag has, and it is `late` periods late
            msgs += [(t + late * PERIOD, "/cmd_vel", w.message(TWIST, 0, v))
                     for t, v in zip(tc, a)]
        return msgs

    return write_bag(path, container, {"/odom": ODOM, "/cmd_vel": TWIST}, messages)


def _rz(angle: float) -> list[float]:
    return [0.0, 0.0, float(np.sin(angle / 2)), float(np.cos(angle / 2))]


def tf_bag(path: Path, container: str, late: int, extra: bool = False) -> Path:
    """base -> link (static, turned 90 degrees about z) -> wrist (moving) -> tool (fixed
    offset); the commands are TwistStamped on /arm/cmd."""
    def messages(w: BagWriter) -> list[tuple[float, str, object]]:
        eps = velocity_plant(4)
        t0 = eps[0][2][0] - 0.5
        msgs = [(t0, "/tf_static", w.tf_message([(ns(t0), "base", "link",
                                                  [0.1, 0.0, 0.2, *_rz(np.pi / 2)])]))]
        for tc, a, ts, pos in eps:
            for t, p in zip(ts, pos):
                tr = [(ns(t), "link", "wrist", list(p)), (ns(t), "wrist", "tool", [0, 0, 0.05])]
                if extra:
                    tr.append((ns(t), "map", "odom", [1.0, 2.0, 0.0]))
                msgs.append((t, "/tf", w.tf_message(tr)))
            msgs += [(t + late * PERIOD, "/arm/cmd", w.message(TWIST_S, ns(t + late * PERIOD), v))
                     for t, v in zip(tc, a)]
        return msgs

    return write_bag(path, container, {"/tf": TF, "/tf_static": TF, "/arm/cmd": TWIST_S},
                     messages)


def controller_bag(path: Path, container: str, lag: int, bad_every: int = 0) -> Path:
    """One topic: the message of tick k carries the feedback of tick k and the target of
    tick k - lag (logged lag ticks late)."""
    with BagWriter(path, container) as w:
        w.add_topic("/arm_controller/controller_state", CTRL)
        for tc, a, _, _, knots in target_plant(5):
            for k in range(lag, len(tc)):
                names = ARM if not (bad_every and k % bad_every == 3) else ARM[:-1]
                m = w.controller_state(ns(tc[k]), names, a[k - lag], knots[k])
                w.write("/arm_controller/controller_state", ns(tc[k]), m)
    return path


def trajectory_bag(path: Path, container: str, late: int, per_msg: int = 5,
                   every: int = 5) -> Path:
    """JointState at SUB x the command rate; the targets sent as trajectories of
    ``per_msg`` points, one message every ``every`` periods, stamped `late` periods late (with
    ``per_msg > every`` each trajectory's last points are replaced by the next one's)."""
    def messages(w: BagWriter) -> list[tuple[float, str, object]]:
        msgs = []
        for tc, a, ts, q, _ in target_plant(6):
            msgs += [(t, "/joint_states", w.message(JOINTS, ns(t), v, names=ARM))
                     for t, v in zip(ts, q)]
            for k in range(0, len(tc) - per_msg + 1, every):
                t = tc[k] + late * PERIOD
                pts = [(i * PERIOD, a[k + i]) for i in range(per_msg)]
                msgs.append((t, "/arm_controller/joint_trajectory", w.trajectory(ns(t), ARM, pts)))
        return msgs

    return write_bag(path, container, {"/joint_states": JOINTS,
                                       "/arm_controller/joint_trajectory": TRAJ}, messages)


def _audit(bag: Path, *flags: str) -> dict:
    r = run_cli("audit", str(bag), "--json", "-", *flags)
    assert r.returncode in (0, 1, 3), r.stderr
    return json.loads(r.stdout)


@pytest.mark.parametrize("container", CONTAINERS)
def test_odometry_and_unstamped_twist_with_and_without_flags(tmp_path, container):
    bag = odom_bag(tmp_path / _name(container, "odom"), container, late=2)
    corpus = read_bag(bag, state_topic="/odom", action_topic="/cmd_vel")
    rec = corpus.meta["bags"][0]
    assert rec["time_source"] == {"/odom": "header", "/cmd_vel": "log"}
    assert rec["decoding"]["decoded_one_by_one"] == 0
    assert corpus.state_keys == ("base_pos",)
    rep = audit(corpus).to_dict()
    assert rep["shift"] == 2 and abs(rep["shift_subframe"] - 2) <= 0.1
    picked = read_bag(bag)   # the bag's one obvious pair
    assert picked.meta["bags"][0]["state_topics"] == ["/odom"]
    assert picked.meta["bags"][0]["action_topic"] == "/cmd_vel"


def test_odometry_with_nan_is_counted_and_skipped(tmp_path):
    bag = odom_bag(tmp_path / "odom", "mcap", late=2, nan_every=50)
    corpus = read_bag(bag)
    st = corpus.meta["bags"][0]["streams"]["/odom"]
    assert st["non_finite"] > 0 and st["kept"] == st["received"] - st["non_finite"]
    assert audit(corpus).shift == 2


@pytest.mark.parametrize("container", CONTAINERS)
def test_tool_pose_from_a_three_hop_tf_chain(tmp_path, container):
    bag = tf_bag(tmp_path / _name(container, "tf"), container, late=3)
    corpus = read_bag(bag, state_topic="/tf:base->tool", action_topic="/arm/cmd")
    rec = corpus.meta["bags"][0]
    assert rec["tf"]["tool_pos"]["chain"] == ["base->link (static)", "link->wrist",
                                              "wrist->tool"]
    assert rec["decoding"]["decoded_one_by_one"] == 0
    # the composed position: the static turn maps the link's (x, y) to the base's (-y, x)
    eps = velocity_plant(4)
    first = corpus.episodes[0].states["tool_pos"][0]
    t = corpus.episodes[0].timestamps[0] + read_bag_origin(bag)
    tc, _, ts, pos = eps[0]
    p = pos[int(np.argmin(np.abs(ts - t)))]
    want = np.array([0.1 - p[1], p[0], 0.2 + p[2] + 0.05])
    assert np.allclose(first, want, atol=1e-3)
    rep = audit(corpus).to_dict()
    assert rep["shift"] == 3 and abs(rep["shift_subframe"] - 3) <= 0.1
    pose = read_bag(bag, state_topic="/tf:base->tool:pose", action_topic="/arm/cmd")
    q = pose.episodes[0].states["tool_pose"][0, 3:]
    assert np.allclose(np.abs(q), np.abs(_rz(np.pi / 2)), atol=1e-9)
    # the chain walked backwards: the base in the tool's frame
    back = read_bag(bag, state_topic="/tf:tool->base", action_topic="/arm/cmd")
    assert back.meta["bags"][0]["tf"]["base_pos"]["chain"] == [
        "wrist->tool (inverted)", "link->wrist (inverted)", "base->link (inverted) (static)"]
    got = back.episodes[0].states["base_pos"][0]
    assert np.allclose(got, [-p[0], 0.1 - p[1], -p[2] - 0.25], atol=1e-3)


def read_bag_origin(bag: Path) -> float:
    from actsync_ros.io.bags import open_bag

    with open_bag(bag) as b:
        return b.start_ns * 1e-9


def test_tf_chain_with_a_missing_or_disconnected_frame_is_one_line(tmp_path):
    bag = tf_bag(tmp_path / "tf.bag", "ros1", late=1, extra=True)
    with pytest.raises(ReaderError, match=r"no frame 'gripper'.*frames seen: base, link, map, "
                                          r"odom, tool, wrist"):
        read_bag(bag, state_topic="/tf:base->gripper", action_topic="/arm/cmd")
    with pytest.raises(ReaderError, match=r"'base' and 'odom' are not connected"):
        read_bag(bag, state_topic="/tf:base->odom", action_topic="/arm/cmd")
    r = run_cli("audit", str(bag), "--state-topic", "/tf:base->gripper", "--action-topic",
                "/arm/cmd")
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "frames seen" in r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize("container", CONTAINERS)
def test_controller_state_alone_gives_target_and_feedback(tmp_path, container):
    got = {}
    for lag in (1, 3):
        bag = controller_bag(tmp_path / _name(container, f"ctrl{lag}"), container, lag)
        rep = _audit(bag)   # no flags: the one topic is both
        assert rep["action_model"] == "target"
        rec = rep["input_meta"]["bags"][0]
        assert rec["state_features"] == {"arm_controller_joint_pos": {
            "topic": "/arm_controller/controller_state", "field": "feedback", "type": CTRL}}
        assert rec["action_topic"] == "/arm_controller/controller_state"
        got[lag] = rep["shift"]
    assert got == {1: 1, 3: 3}


def test_controller_state_flags_and_mismatched_joint_counts(tmp_path):
    bag = controller_bag(tmp_path / "ctrl", "sqlite3", 2, bad_every=40)
    corpus = read_bag(bag, state_topic="/arm_controller/controller_state:feedback",
                      action_topic="/arm_controller/controller_state:reference")
    st = corpus.meta["bags"][0]["streams"]["/arm_controller/controller_state"]
    assert st["malformed"] > 0 and st["kept"] == st["received"] - st["malformed"]
    assert corpus.meta["state_names"] == ARM
    assert audit(corpus).shift == 2


@pytest.mark.parametrize("container", CONTAINERS)
def test_multi_point_trajectories_become_a_stream_of_targets(tmp_path, container):
    bag = trajectory_bag(tmp_path / _name(container, "traj"), container, late=2)
    corpus = read_bag(bag)
    rec = corpus.meta["bags"][0]
    assert rec["action_topic"] == "/arm_controller/joint_trajectory"
    assert rec["time_source"]["/arm_controller/joint_trajectory"] == "header + time_from_start"
    assert rec["period_s"] == pytest.approx(PERIOD)
    rep = audit(corpus, action_model="target").to_dict()   # absolute joint targets
    assert rep["shift"] == 2 and abs(rep["shift_subframe"] - 2) <= 0.1


def test_a_newer_trajectory_replaces_the_rest_of_the_older_one(tmp_path):
    """Trajectories of 8 points every 5 periods: points 5..7 of each are replaced by the next
    trajectory, whose points hold other targets; what is kept is one target per tick."""
    bag = trajectory_bag(tmp_path / "t", "mcap", 2, per_msg=8, every=5)
    corpus = read_bag(bag)
    st = corpus.meta["bags"][0]["streams"]["/arm_controller/joint_trajectory"]
    ticks = sum(len(range(0, len(tc) - 8 + 1, 5)) * 5 + 3 for tc, *_ in target_plant(6))
    assert st["kept"] == st["received"] == ticks
    assert corpus.meta["bags"][0]["period_s"] == pytest.approx(PERIOD)
    assert audit(corpus, action_model="target").shift == 2


@pytest.mark.parametrize("container", ["mcap", "sqlite3"])
@pytest.mark.parametrize("make", [odom_bag, tf_bag, controller_bag, trajectory_bag])
def test_batch_decoder_matches_rosbags_one_by_one(tmp_path, make, container):
    """Each robot kind's bag read by the batch path (straight from the MCAP chunks, or the
    sqlite3 blocks with the bag opened from its metadata) and by rosbags message by message:
    the same episodes, bit for bit, and the same bag record but for how it was decoded."""
    bag = make(tmp_path / "b", container, 2)
    flags = {"state_topic": "/tf:base->tool", "action_topic": "/arm/cmd"} \
        if make is tf_bag else {}
    fast, ref = read_bag(bag, **flags), read_bag(bag, decode="rosbags", **flags)
    assert fast.meta["bags"][0]["decoding"]["decoded_one_by_one"] == 0
    assert ref.meta["bags"][0]["decoding"]["decoded_one_by_one"] > 0
    assert fast.n_episodes == ref.n_episodes > 0
    for a, b in zip(fast.episodes, ref.episodes):
        assert np.array_equal(a.actions, b.actions)
        for k in fast.state_keys:
            assert np.array_equal(a.states[k], b.states[k])
        assert (a.substates is None) == (b.substates is None)
        for k in a.substates or {}:
            assert np.array_equal(a.substates[k], b.substates[k])
    rec, ref_rec = (dict(c.meta["bags"][0]) for c in (fast, ref))
    rec.pop("decoding"), ref_rec.pop("decoding")
    assert rec == ref_rec
    assert {k: v for k, v in fast.meta.items() if k != "bags"} == \
        {k: v for k, v in ref.meta.items() if k != "bags"}
