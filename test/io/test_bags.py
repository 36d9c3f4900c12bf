"""Bags written with rosbags' writers in all four containers, read back into corpora whose
audit finds the known command-stamp latency in frames and in seconds."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from actsync_ros.core import audit
from actsync_ros.core.errors import ConfigError
from actsync_ros.io import ReaderError, load
from actsync_ros.io.bags import BagConfig, read_bag
from test.builders import sample_bag

REPO = Path(__file__).resolve().parents[2]
CONTAINERS = ("mcap", "sqlite3", "ros1", "bare-mcap")
POSE, TWIST = "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TwistStamped"
JOINTS, ARRAY = "sensor_msgs/msg/JointState", "std_msgs/msg/Float64MultiArray"
TRAJ, F64 = "trajectory_msgs/msg/JointTrajectory", "std_msgs/msg/Float64"


def _ou(rng: np.random.Generator, n: int, dim: int) -> np.ndarray:
    x = np.zeros((n, dim))
    x[0] = rng.normal(size=dim) * 0.3
    for t in range(1, n):
        x[t] = 0.85 * x[t - 1] + 0.4 * np.sqrt(0.15) * rng.normal(size=dim)
    return np.clip(x, -1, 1)


def synth(seed: int = 0, n_ep: int = 12, period: float = 0.05, state_hz: float = 100.0,
          latency_s: float = 0.15, gap_s: float = 2.0, dim: int = 6, sdim: int = 3,
          lo: int = 120, hi: int = 150):
    """Episodes of a plant whose state moves at a constant rate within each control period,
    driven by command j applied at t_j; the command is stamped t_j + latency_s."""
    rng = np.random.default_rng(seed)
    states, cmds, t0 = [], [], 10.0
    for _ in range(n_ep):
        n = int(rng.integers(lo, hi))
        a = _ou(rng, n, dim)
        vel = 0.02 * np.tanh(1.5 * a[:, :sdim] if dim >= sdim else np.resize(a, (n, sdim)))
        knots = np.vstack([rng.uniform(-0.1, 0.1, sdim), np.zeros((n, sdim))])
        knots[1:] = knots[0] + np.cumsum(vel, axis=0)
        for j in range(n):
            cmds.append((t0 + j * period + latency_s, a[j]))
        ts = np.arange(t0, t0 + n * period, 1.0 / state_hz)
        u = (ts - t0) / period
        j = np.minimum(u.astype(int), n - 1)
        pos = knots[j] + (u - j)[:, None] * (knots[j + 1] - knots[j])
        pos = pos + rng.normal(0, 2e-5, pos.shape)
        states.extend(zip(ts, pos))
        t0 += n * period + gap_s
    return states, cmds


def write(path: Path, container: str, streams: dict[str, tuple[str, list, bool]]) -> Path:
    """streams: topic -> (type, [(t, values)], header stamps equal the log time?); for a
    headerless type the log time is the sample time."""
    return sample_bag(path, container, {topic: typ for topic, (typ, _, _) in streams.items()},
                      [(t, topic, v, *stamp) for topic, (_, samples, _) in streams.items()
                       for t, v, *stamp in samples])  # (log time, values[, header stamp])


def _name(container: str) -> str:
    return {"ros1": "b.bag", "bare-mcap": "b.mcap"}.get(container, "b")


@pytest.mark.parametrize("container", CONTAINERS)
def test_latency_found_in_frames_and_seconds_in_every_container(tmp_path, container):
    st, cm = synth(seed=1, latency_s=0.15)
    bag = write(tmp_path / _name(container), container,
                {"/arm/eef_pose": (POSE, st, True), "/arm/cmd": (TWIST, cm, True)})
    corpus = load(bag, state_topic="/arm/eef_pose", action_topic="/arm/cmd")
    rep = audit(corpus)
    assert corpus.n_episodes == 12
    assert (rep.shift, rep.period_s) == (3, 0.05)
    assert rep.to_dict()["shift_s"] == pytest.approx(0.15)
    rec = corpus.meta["bags"][0]
    assert rec["time_source"] == {"/arm/eef_pose": "header", "/arm/cmd": "header"}
    assert rec["streams"]["/arm/cmd"]["kept"] == len(cm)


def test_early_stamps_give_a_negative_shift_and_topics_are_picked_by_type(tmp_path):
    st, cm = synth(seed=2, latency_s=-0.10)
    bag = write(tmp_path / "b", "mcap", {"/s": (POSE, st, True), "/c": (TWIST, cm, True)})
    rep = audit(read_bag(bag))
    assert (rep.shift, rep.to_dict()["shift_s"]) == (-2, pytest.approx(-0.10))


def test_joint_states_and_headerless_array_commands_use_log_time(tmp_path):
    st, cm = synth(seed=3, period=0.1, state_hz=250.0, latency_s=0.2, dim=4, sdim=4)
    bag = write(tmp_path / "b.bag", "ros1",
                {"/joint_states": (JOINTS, st, True), "/cmd": (ARRAY, cm, False)})
    corpus = read_bag(bag, state_topic="/joint_states", action_topic="/cmd")
    rep = audit(corpus)
    assert (rep.shift, rep.period_s) == (2, 0.1)
    assert corpus.state_keys == ("joint_pos",)
    assert corpus.meta["bags"][0]["time_source"] == {"/joint_states": "header", "/cmd": "log"}


def test_trajectory_commands_and_array_state_at_other_rates(tmp_path):
    st, cm = synth(seed=4, period=0.04, state_hz=300.0, latency_s=0.08, dim=3, sdim=3)
    bag = write(tmp_path / "b", "sqlite3",
                {"/state": (ARRAY, st, False), "/traj": (TRAJ, cm, True)})
    rep = audit(read_bag(bag, state_topic="/state", action_topic="/traj"))
    assert (rep.shift, rep.period_s) == (2, 0.04)


def test_dirty_streams_are_cleaned_and_counted_without_changing_the_verdict(tmp_path):
    st, cm = synth(seed=5, latency_s=0.10)
    st = list(st)
    st[100] = (st[100][0], np.full(3, np.nan))          # a NaN state
    st.insert(200, st[200])                              # a duplicate stamp
    st[300] = (st[300][0], st[300][1], st[300][0] - 0.013)  # a stamp that goes backwards
    cm = [c for i, c in enumerate(cm) if i not in (40, 41, 90)]  # dropped commands
    bag = write(tmp_path / "b", "mcap", {"/p": (POSE, st, True), "/c": (TWIST, cm, True)})
    corpus = read_bag(bag)
    counts = corpus.meta["bags"][0]["streams"]["/p"]
    assert (counts["non_finite"], counts["duplicates"], counts["out_of_order"]) == (1, 1, 1)
    assert corpus.meta["bags"][0]["commands_filled"] == 3
    assert audit(corpus).shift == 2


def test_gripper_topic_is_appended_to_the_action(tmp_path):
    st, cm = synth(seed=6, n_ep=3, latency_s=0.0)
    grip = [(t, np.array([1.0 if i % 50 < 25 else -1.0])) for i, (t, _) in enumerate(cm)]
    bag = write(tmp_path / "b", "mcap", {"/p": (POSE, st, True), "/c": (TWIST, cm, True),
                                         "/g": (F64, grip, False)})
    corpus = read_bag(bag, config={"gripper": "/g"})
    e = corpus.episodes[0]
    assert e.actions.shape[1] == 7
    np.testing.assert_array_equal(e.actions[:, :6], np.stack([a for _, a in cm[:e.n_steps]]))
    np.testing.assert_array_equal(e.actions[:, 6], [g[0] for _, g in grip[:e.n_steps]])


def test_marker_topic_and_blocks_split_one_continuous_recording(tmp_path):
    st, cm = synth(seed=7, n_ep=1, lo=1300, hi=1301, latency_s=0.05)
    marks = [(cm[0][0] + 10.0, np.array([0.0]))]
    bag = write(tmp_path / "b", "mcap", {"/p": (POSE, st, True), "/c": (TWIST, cm, True)})
    blocks = read_bag(bag, config={"block_steps": 200})
    assert [e.n_steps for e in blocks.episodes][:6] == [200] * 6
    assert audit(blocks).shift == 1
    bag2 = write(tmp_path / "b2", "mcap", {"/p": (POSE, st, True), "/c": (TWIST, cm, True),
                                           "/mark": (F64, marks, False)})
    marked = read_bag(bag2, config={"episode_topic": "/mark", "block_steps": 1000})
    assert [e.n_steps for e in marked.episodes] == [200, 1100 - 1 - 1]


def test_several_bags_are_several_sessions(tmp_path):
    paths = []
    for i in range(2):
        st, cm = synth(seed=10 + i, n_ep=6, latency_s=0.10)
        paths.append(write(tmp_path / f"day{i}", "mcap",
                           {"/p": (POSE, st, True), "/c": (TWIST, cm, True)}))
    corpus = load(*paths)
    assert corpus.sessions == ("day0", "day1")
    assert [r["session"] for r in corpus.meta["bags"]] == ["day0", "day1"]
    assert corpus.period_s == 0.05


def test_missing_topic_lists_the_topics_present_with_types(tmp_path):
    st, cm = synth(seed=8, n_ep=2)
    bag = write(tmp_path / "b", "mcap", {"/p": (POSE, st, True), "/c": (TWIST, cm, True)})
    with pytest.raises(ReaderError, match=r"no topic /nope \(topics present: /c \(geometry_msgs"
                                          r"/msg/TwistStamped\), /p \(geometry_msgs/msg/Pose"):
        read_bag(bag, state_topic="/nope")
    with pytest.raises(ReaderError, match="state topic /c has type geometry_msgs/msg/Twist"):
        read_bag(bag, state_topic="/c", action_topic="/c")
    with pytest.raises(ReaderError, match="has no field 'speed'; choose one of position"):
        read_bag(bag, state_topic="/p:speed")


def test_ambiguous_topics_must_be_chosen(tmp_path):
    st, cm = synth(seed=9, n_ep=2)
    bag = write(tmp_path / "b", "mcap", {"/p": (POSE, st, True), "/q": (POSE, st, True),
                                         "/c": (TWIST, cm, True)})
    with pytest.raises(ReaderError, match=r"several state topics could be meant \(/p, /q\); "
                                          r"choose one with --state-topic"):
        read_bag(bag)
    assert read_bag(bag, state_topic="/p,/q:orientation").state_keys == ("p_eef_pos", "q_eef_quat")


def test_topics_example_config_is_valid_and_typos_are_errors():
    doc = yaml.safe_load((REPO / "config" / "topics.example.yaml").read_text())
    cfg = BagConfig.from_mapping(doc["bags"])
    assert cfg.state[0].key == "robot0_eef_pos" and cfg.gripper is not None
    assert cfg.gap_s == 0.5
    with pytest.raises(ConfigError, match="bags: unknown setting.*gap_secs"):
        BagConfig.from_mapping({"gap_secs": 1.0})
    with pytest.raises(ConfigError, match="bags.gap_s expects a finite number > 0"):
        BagConfig.from_mapping({"gap_s": 0})
