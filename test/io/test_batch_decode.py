"""The batch decoder against rosbags' own deserializer: the same numbers, bit for bit, for every
supported type and field, in all four containers, including messages whose layout differs from
their topic's first message; and ``read_bag`` gives the same corpus either way."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from actsync_ros.io import bags as bags_mod
from actsync_ros.io.bags import open_bag, read_bag, read_errors
from actsync_ros.io.bags_write import BagWriter
from actsync_ros.io.msgtypes import MSG_TYPES, header_ns, values_of
from actsync_ros.io.rawdecode import BatchDecoder

CONTAINERS = ["mcap", "sqlite3", "bare-mcap", "ros1"]
SUFFIX = {"mcap": "", "sqlite3": "", "bare-mcap": ".mcap", "ros1": ".bag"}
TOPICS = {
    "/pose": "geometry_msgs/msg/PoseStamped",
    "/twist": "geometry_msgs/msg/TwistStamped",
    "/joints": "sensor_msgs/msg/JointState",
    "/array": "std_msgs/msg/Float64MultiArray",
    "/array32": "std_msgs/msg/Float32MultiArray",
    "/scalar": "std_msgs/msg/Float64",
    "/scalar32": "std_msgs/msg/Float32",
    "/traj": "trajectory_msgs/msg/JointTrajectory",
}


def _varied(w: BagWriter, topic: str, typ: str, i: int, rng: np.random.Generator) -> object:
    """Messages whose layout changes now and then: other frame ids, joint lists in another
    order or of another length, empty positions, arrays with dimensions, trajectories with
    no or two points."""
    T = w.typestore.types
    ros1 = w.ros1
    sec, nsec = 100 + i // 10, (i % 10) * 100_000_000 + i
    stamp = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
    frame = ["base", "", "a_much_longer_frame_id"][i % 7 % 3]
    hdr = (T["std_msgs/msg/Header"](seq=i, stamp=stamp, frame_id=frame) if ros1
           else T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame))
    if typ == "sensor_msgs/msg/JointState":
        k = 5 if i % 23 == 22 else 3
        names = [f"j{j}" for j in range(k)]
        if i % 11 == 10:
            names = names[::-1]
        pos = rng.normal(size=k) if i % 17 != 16 else np.empty(0)
        return T[typ](header=hdr, name=names, position=pos, velocity=rng.normal(size=k),
                      effort=np.empty(0))
    if typ in ("std_msgs/msg/Float64MultiArray", "std_msgs/msg/Float32MultiArray"):
        n = 4 if i % 13 else 6
        dims = [T["std_msgs/msg/MultiArrayDimension"](label="x" * (i % 3), size=n, stride=n)
                ] if i % 5 == 0 else []
        dt = np.float32 if "32" in typ else np.float64
        return T[typ](layout=T["std_msgs/msg/MultiArrayLayout"](dim=dims, data_offset=0),
                      data=rng.normal(size=n).astype(dt))
    if typ == "std_msgs/msg/Float32":
        return T[typ](data=float(np.float32(rng.normal())))
    if typ == "trajectory_msgs/msg/JointTrajectory":
        pts = [T["trajectory_msgs/msg/JointTrajectoryPoint"](
            positions=rng.normal(size=3), velocities=rng.normal(size=3 if i % 3 else 0),
            accelerations=np.empty(0), effort=np.empty(0),
            time_from_start=T["builtin_interfaces/msg/Duration"](sec=0, nanosec=j))
            for j in range(0 if i % 19 == 0 else (2 if i % 7 == 0 else 1))]
        return T[typ](header=hdr, joint_names=["a", "b", "c"], points=pts)
    msg = w.message(typ, sec * 1_000_000_000 + nsec, rng.normal(size=7))
    if MSG_TYPES[typ].header:
        msg.header = hdr
    return msg


@pytest.fixture(scope="module", params=CONTAINERS)
def varied_bag(request, tmp_path_factory) -> tuple[str, Path]:
    container = request.param
    path = tmp_path_factory.mktemp(container) / ("b" + SUFFIX[container])
    rng = np.random.default_rng(3)
    with BagWriter(path, container) as w:
        for t, typ in TOPICS.items():
            w.add_topic(t, typ)
        for i in range(400):
            for t, typ in TOPICS.items():
                w.write(t, 1_000_000_000 + i * 1_000_000, _varied(w, t, typ, i, rng))
    return container, path


def test_batch_decoding_equals_rosbags_for_every_type_and_field(varied_bag):
    container, path = varied_bag
    with open_bag(path) as bag:
        reference: dict[str, list[object]] = {t: [] for t in TOPICS}
        for conn, _, raw in bag.raw_messages(list(TOPICS)):
            reference[conn.topic].append(bag.deserialize(raw, conn.msgtype))
        batches = list(bag.batches(list(TOPICS)))
        for topic, typ in TOPICS.items():
            mine = [b for b in batches if b.topic == topic]
            assert sum(len(b.log_ns) for b in mine) == len(reference[topic]) == 400
            info = MSG_TYPES[typ]
            for name, fld in info.fields.items():
                dec = BatchDecoder(bag.typestore, typ, fld, bag.backend.ros1, info.header,
                                   read_errors())
                seen, base, one_by_one = 0, 0, 0
                for b in mine:
                    d = dec.decode(b)
                    one_by_one += d.fallback
                    for rows, vals, names in zip(d.rows, d.values, d.names):
                        for r, v in zip(rows, vals):
                            msg = reference[topic][base + r]
                            want = values_of(msg, fld)
                            assert want.shape == v.shape and np.array_equal(want, v), \
                                (container, topic, name, base + r)
                            if info.header:
                                assert d.stamp_ns[r] == header_ns(msg)
                            if info.names_path:
                                assert names == tuple(getattr(msg, info.names_path))
                            seen += 1
                    base += len(b.log_ns)
                assert seen == 400
                # most messages share their group's layout: the batch path did the work
                assert one_by_one < 200, (container, topic, name, one_by_one)


@pytest.mark.parametrize("spill", [False, True])
def test_read_bag_gives_the_reference_corpus(varied_bag, monkeypatch, spill):
    """The whole reader, batch-decoded (and, with ``spill``, its state streamed through a
    temporary file in small blocks) against every message deserialized by rosbags."""
    container, path = varied_bag
    if spill:
        monkeypatch.setattr(bags_mod._Growing, "SPILL_BYTES", 2048)
    cfg = {"min_steps": 5, "min_s": 0.01, "block_s": 0.05}
    fast = read_bag(path, state_topic="/joints:position_or_velocity,/pose", action_topic="/twist",
                    config=cfg)
    ref = read_bag(path, state_topic="/joints:position_or_velocity,/pose",
                   action_topic="/twist", config=cfg, decode="rosbags")
    assert len(fast.episodes) == len(ref.episodes) > 0
    for a, b in zip(fast.episodes, ref.episodes):
        assert np.array_equal(a.actions, b.actions)
        assert np.array_equal(a.timestamps, b.timestamps)
        assert a.states.keys() == b.states.keys()
        for k in a.states:
            assert np.array_equal(a.states[k], b.states[k]), k
    mine, theirs = fast.meta["bags"][0].pop("decoding"), ref.meta["bags"][0].pop("decoding")
    assert fast.meta == ref.meta
    n_joints = 400   # every message of /joints: the reference decodes them all one by one
    assert theirs["decoded_one_by_one"] >= n_joints
    assert 0 < mine["decoded_one_by_one"] < theirs["decoded_one_by_one"] // 2
    streams = fast.meta["bags"][0]["streams"]
    assert streams["/joints"]["malformed"] > 0    # the 5-joint messages are counted


def _sqlite_bag(path: Path, rounds: int, topics: tuple[str, ...], step_ns: int,
                seed: int) -> Path:
    """A sqlite3 bag declaring every topic of TOPICS, with ``rounds`` varied messages on each
    of ``topics``, one round every ``step_ns``."""
    rng = np.random.default_rng(seed)
    with BagWriter(path, "sqlite3") as w:
        for t, typ in TOPICS.items():
            w.add_topic(t, typ)
        for i in range(rounds):
            for t in topics:
                w.write(t, 10 ** 9 + i * step_ns, _varied(w, t, TOPICS[t], i, rng))
    return path


def test_sqlite_blocks_are_bounded_by_bytes_down_to_one_message(tmp_path, monkeypatch):
    """The sqlite3 fast path sizes each block from the bytes of the last one, down to a single
    message (large messages never make SQLite build one huge value): one message per block
    reads the same corpus as the default blocks, and as rosbags."""
    from actsync_ros.io import bag_sources

    path = _sqlite_bag(tmp_path / "b", 120, ("/pose", "/twist"), 50_000_000, 3)
    seen: list[int] = []
    blocks = bag_sources._sqlite_batch

    def counted(*args):
        batch, end = blocks(*args)
        seen.append(len(batch.log_ns))
        return batch, end

    cfg = {"min_steps": 5, "min_s": 0.01, "block_s": 0.05}
    whole = read_bag(path, state_topic="/pose", action_topic="/twist", config=cfg)
    monkeypatch.setattr(bag_sources, "SQLITE_BLOCK_BYTES", 1)
    monkeypatch.setattr(bag_sources, "SQLITE_FIRST_ROWS", 1)
    monkeypatch.setattr(bag_sources, "_sqlite_batch", counted)
    single = read_bag(path, state_topic="/pose", action_topic="/twist", config=cfg)
    ref = read_bag(path, state_topic="/pose", action_topic="/twist", config=cfg,
                   decode="rosbags")
    assert seen and max(seen) == 1 and sum(seen) == 240
    assert len(single.episodes) == len(whole.episodes) == len(ref.episodes) > 0
    for a, b, c in zip(single.episodes, whole.episodes, ref.episodes):
        assert np.array_equal(a.actions, b.actions) and np.array_equal(a.actions, c.actions)
        for k in a.states:
            assert np.array_equal(a.states[k], b.states[k])
            assert np.array_equal(a.states[k], c.states[k])
    assert single.meta["bags"][0]["streams"] == whole.meta["bags"][0]["streams"]


def _per_topic(items) -> dict[str, list[tuple[int, bytes]]]:
    out: dict[str, list[tuple[int, bytes]]] = {}
    for topic, ns, data in items:
        out.setdefault(topic, []).append((int(ns), bytes(data)))
    return out


@pytest.mark.parametrize("rows,block_bytes", [(1, 1), (8, 600), (64, 16 << 20)])
def test_sqlite_blocks_keep_rosbags_order_where_many_rows_share_a_log_time(
        tmp_path, monkeypatch, rows, block_bytes):
    """Runs of 40 messages logged at the same nanosecond (two topics interleaved), read in
    blocks smaller than a run, of a few rows, and of the default size: every topic's
    messages, their log times and bytes, in rosbags' order."""
    from actsync_ros.io import bag_sources

    path = tmp_path / "b"
    rng = np.random.default_rng(5)
    with BagWriter(path, "sqlite3") as w:
        for t in ("/pose", "/twist"):
            w.add_topic(t, TOPICS[t])
        for i in range(300):
            ns = 10 ** 9 + (i // 40) * 10 ** 7
            topic = "/pose" if rng.random() < 0.6 else "/twist"
            w.write(topic, ns, _varied(w, topic, TOPICS[topic], i, rng))
    monkeypatch.setattr(bag_sources, "SQLITE_FIRST_ROWS", rows)
    monkeypatch.setattr(bag_sources, "SQLITE_BLOCK_BYTES", block_bytes)
    with open_bag(path) as bag:
        fast = _per_topic((b.topic, b.log_ns[i], b.buf[b.starts[i]:b.starts[i] + b.sizes[i]])
                          for b in bag.batches(["/pose", "/twist"]) for i in range(len(b.log_ns)))
        ref = _per_topic((c.topic, ns, raw) for c, ns, raw in bag.raw_messages(["/pose",
                                                                                "/twist"]))
    assert fast == ref
    assert sum(map(len, fast.values())) == 300


def test_sqlite_bag_opened_from_its_metadata_as_rosbags_opens_it(tmp_path):
    """Topics, message counts, start time and type store of a sqlite3 bag as open_bag gives
    them (from metadata.yaml and the stored definitions) equal those of rosbags' reader."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    path = _sqlite_bag(tmp_path / "b", 30, tuple(TOPICS)[:5], 10 ** 6, 6)
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        topics: dict[str, tuple[str, int]] = {}
        for c in r.connections:
            topics[c.topic] = (c.msgtype, topics.get(c.topic, ("", 0))[1] + c.msgcount)
        want = (topics, r.start_time, r.typestore.fielddefs)
    with open_bag(path) as bag:
        assert (bag.topics(), bag.start_ns, bag.typestore.fielddefs) == want
    assert want[0]["/traj"] == (TOPICS["/traj"], 0) and want[0]["/pose"][1] == 30
