"""Malformed bags, MCAP files and recordings: exit 2 with one line on the command line and
``ReaderError`` through the API, never a traceback; bags that read fine but hold too little
data are an ``abstain`` report (exit 0), not an error.

Every bag is written with the project's writer (rosbags underneath) and damaged on disk."""
from __future__ import annotations

import json
import random
import shutil
import sqlite3
import struct
from pathlib import Path

import numpy as np
import pytest

from actsync_ros.core import audit
from actsync_ros.core.errors import ConfigError
from actsync_ros.io import ReaderError, load
from actsync_ros.io.bags import RECORDING_TOPIC, BagConfig, read_bag
from actsync_ros.io.bags_write import BagWriter
from test.builders import write_bag
from test.fuzz.promise import check

POSE, TWIST = "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TwistStamped"
JOINTS, ARRAY = "sensor_msgs/msg/JointState", "std_msgs/msg/Float64MultiArray"
TRAJ, STRING = "trajectory_msgs/msg/JointTrajectory", "std_msgs/msg/String"
MAGIC = b"\x89MCAP0\r\n"
NAMES = {"ros1": "b.bag", "bare-mcap": "b.mcap", "mcap": "b", "sqlite3": "b"}


def _plant(n_ep: int = 3, n: int = 60, period: float = 0.05, sub: int = 5, seed: int = 0):
    """(state samples, command samples): 3-D positions driven by 6-D twists, 1 s gaps."""
    rng = np.random.default_rng(seed)
    st, cm, t0 = [], [], 10.0
    for _ in range(n_ep):
        a = np.clip(np.cumsum(rng.normal(0, 0.3, (n, 6)), axis=0) * 0.3, -1, 1)
        p = rng.uniform(-0.1, 0.1, 3)
        for j in range(n):
            cm.append((t0 + j * period, a[j]))
            for s in range(sub):
                st.append((t0 + j * period + s * period / sub, p.copy()))
                p = p + 0.02 / sub * np.tanh(1.5 * a[j, :3])
        t0 += n * period + 1.0
    return st, cm


def pose_twist_bag(path: Path, container: str = "bare-mcap", n_ep: int = 3,
                   big: int = 0) -> Path:
    """Poses on /p, twists on /c; ``big`` > 0 adds a /big array of that many floats per
    command (MCAP chunks hold 1 MiB, so this makes several chunks cheaply)."""
    st, cm = _plant(n_ep)

    def msgs(w: BagWriter) -> list[tuple[float, str, object]]:
        out = [(t, "/p", w.message(POSE, int(t * 1e9), v)) for t, v in st]
        if big:
            out += [(t, "/big", w.message(ARRAY, 0, np.full(big, t))) for t, _ in cm]
        return out + [(t, "/c", w.message(TWIST, int(t * 1e9), v)) for t, v in cm]
    topics = {"/p": POSE, "/c": TWIST, **({"/big": ARRAY} if big else {})}
    return write_bag(path, container, topics, msgs)


def storage(path: Path) -> Path:
    return path if path.is_file() else next(p for p in sorted(path.iterdir())
                                            if p.suffix in (".db3", ".mcap"))


def audit_exit_2(path: Path, *match: str, topics: bool = True) -> None:
    """``actsync audit`` exits 2 with one line containing every ``match``; the API raises
    ReaderError; the input is unchanged (``check`` asserts every promise)."""
    argv = ["audit", path, *(["--state-topic", "/p", "--action-topic", "/c"] if topics else [])]
    out = check(argv, reads=[path])
    assert not out.broken, out
    assert out.code == 2, out
    line = out.stderr.strip()
    for m in match:
        assert m in line, line
    with pytest.raises(ReaderError):
        load(path, state_topic="/p" if topics else None, action_topic="/c" if topics else None)


def mcap_records(data: bytes) -> list[tuple[int, int, int]]:
    """(offset, opcode, length) of the top-level records of an MCAP file."""
    out, pos = [], 8
    while pos < len(data) - 8:
        op, length = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
        out.append((pos, op, length))
        pos += 9 + length
    return out


# --- damaged containers -----------------------------------------------------------------------

def test_mcap_of_magic_bytes_only_exits_2(tmp_path):
    for name, data in (("magic.mcap", MAGIC), ("twice.mcap", MAGIC * 2), ("empty.mcap", b""),
                       ("head.mcap", MAGIC + b"\x01" + b"\xff" * 8)):
        p = tmp_path / name
        p.write_bytes(data)
        if data.startswith(MAGIC):
            audit_exit_2(p, "cannot read MCAP file, its structure is damaged")
        else:
            out = check(["audit", p], reads=[p])
            assert out.code == 2 and not out.broken, out


@pytest.mark.parametrize("what", ["body", "record", "first 4 KiB of its records"])
def test_zeroed_middle_chunk_exits_2(tmp_path, what):
    p = pose_twist_bag(tmp_path / "b.mcap", n_ep=4, big=1500)
    data = bytearray(p.read_bytes())
    chunks = [r for r in mcap_records(bytes(data)) if r[1] == 0x06]
    assert len(chunks) >= 3
    pos, _, length = chunks[len(chunks) // 2]
    records = pos + 9 + 32 + 4 + 8  # uncompressed chunk: compression name ""
    start, stop = {"body": (pos + 9, pos + 9 + length), "record": (pos, pos + 9 + length),
                   "first 4 KiB of its records": (records, records + 4096)}[what]
    data[start:stop] = bytes(stop - start)
    p.write_bytes(bytes(data))
    audit_exit_2(p, str(p), "truncated or corrupt")


@pytest.mark.parametrize("field", ["record", "chunk_records", "summary", "chunk_index"])
def test_huge_declared_mcap_lengths_are_refused_before_allocating(tmp_path, field):
    p = pose_twist_bag(tmp_path / "b.mcap")
    data = bytearray(p.read_bytes())
    recs = mcap_records(bytes(data))
    chunk = next(r for r in recs if r[1] == 0x06)
    if field == "record":  # the chunk's own length
        struct.pack_into("<Q", data, chunk[0] + 1, 2**64 - 1)
    elif field == "chunk_records":  # the first message record inside the chunk
        clen = struct.unpack_from("<I", data, chunk[0] + 9 + 28)[0]
        struct.pack_into("<Q", data, chunk[0] + 9 + 32 + clen + 8 + 1, 2**63 + 5)
    elif field == "summary":  # footer's summary offset into the middle of a record
        struct.pack_into("<Q", data, len(data) - 37 + 9, chunk[0] + 3)
    else:  # a chunk index's compressed size
        idx = next(r for r in recs if r[1] == 0x08)
        body = idx[0] + 9
        mlen = struct.unpack_from("<I", data, body + 32)[0]
        off = body + 32 + 4 + mlen + 8
        nlen = struct.unpack_from("<I", data, off)[0]
        struct.pack_into("<Q", data, off + 4 + nlen, 2**62)
    p.write_bytes(bytes(data))
    audit_exit_2(p, "cannot read MCAP file, its structure is damaged")


def _raw_error(path: Path, ros1: bool) -> type[BaseException] | None:
    """What rosbags itself raises reading every message of ``path`` (None: reads fine)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_JAZZY)
    try:
        with AnyReader([path], default_typestore=store) as r:
            for c, _, raw in r.messages():
                r.deserialize(raw, c.msgtype)
    except BaseException as err:  # noqa: BLE001 - classifying what the library raises
        return type(err)
    return None


def _mutate(data: bytes, rng: random.Random) -> bytes:
    b = bytearray(data)
    for _ in range(rng.randint(1, 4)):
        k, op = rng.randrange(len(b)), rng.random()
        if op < .4:
            b[k] = rng.randrange(256)
        elif op < .6:
            b[k:k + 8] = bytes(8)
        elif op < .8:
            b[k:k + 8] = b"\xff" * 8
        elif op < .9:
            b[k:k] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 16)))
        else:
            del b[k:]
    return bytes(b)


@pytest.mark.parametrize("container,error", [
    ("ros1", "AssertionError"), ("sqlite3", "CorruptError"), ("bare-mcap", "MemoryError"),
    ("bare-mcap", "OverflowError"), ("ros1", "UnicodeDecodeError")])
def test_mutations_that_crash_the_library_exit_2(tmp_path, container, error):
    """The first seeded random mutation on which rosbags raises ``error`` (a non-rosbags
    exception) reads as a ReaderError naming the file, exit 2."""
    base = pose_twist_bag(tmp_path / NAMES[container], container)
    orig = storage(base).read_bytes()
    rng = random.Random(f"{container}-{error}")
    work = tmp_path / "work"
    for _ in range(3000):
        shutil.rmtree(work, ignore_errors=True)
        if base.is_dir():
            shutil.copytree(base, work)
            target, dest = work, work / storage(base).name
        else:
            work.mkdir()
            target = dest = work / base.name
        dest.write_bytes(_mutate(orig, rng))
        err = _raw_error(target, container == "ros1")
        if err is not None and err.__name__ == error:
            break
    else:
        pytest.fail(f"no mutation of a {container} bag made rosbags raise {error}")
    # decoded message by message through rosbags, the damage is a ReaderError naming the file
    with pytest.raises(ReaderError, match="truncated or corrupt"):
        read_bag(target, state_topic="/p", action_topic="/c", decode="rosbags")
    # the batch decoder reads only the bytes it needs (a damaged frame id does not stop it):
    # it refuses the same way, or reads the numbers, keeping every promise either way
    out = check(["audit", target, "--state-topic", "/p", "--action-topic", "/c"],
                reads=[target])
    assert not out.broken, out
    assert out.code in (0, 2), out
    if out.code == 2:
        assert str(target) in out.stderr and "truncated or corrupt" in out.stderr, out.stderr


@pytest.mark.parametrize("where", ["database", "database and metadata"])
def test_sqlite3_bag_whose_message_type_is_swapped_exits_2(tmp_path, where):
    """The twists of /c are declared as trajectories: in the database's topic table only
    (metadata.yaml still says twist), or in both."""
    p = pose_twist_bag(tmp_path / "b", "sqlite3")
    con = sqlite3.connect(storage(p))
    con.execute("UPDATE topics SET type=? WHERE name='/c'", (TRAJ,))
    con.commit()
    con.close()
    if where != "database":
        meta = p / "metadata.yaml"
        meta.write_text(meta.read_text().replace(TWIST, TRAJ))
    audit_exit_2(p, str(p), *(["the bag lists 180 message(s) on /c", "disagree"]
                              if where == "database" else []))


# --- malformed content ------------------------------------------------------------------------

@pytest.mark.parametrize("container", ["ros1", "sqlite3", "mcap", "bare-mcap"])
def test_empty_arrays_and_trajectories_without_points_exit_2(tmp_path, container):
    st, cm = _plant(2)

    def empty_state(w: BagWriter) -> list[tuple[float, str, object]]:
        return ([(t, "/p", w.message(ARRAY, 0, [])) for t, _ in st]
                + [(t, "/c", w.message(TWIST, int(t * 1e9), v)) for t, v in cm])

    p = write_bag(tmp_path / ("s" + NAMES[container]), container, {"/p": ARRAY, "/c": TWIST},
            empty_state)
    audit_exit_2(p, "all 600 message(s) on state topic /p have an empty or inconsistent data "
                    "field")

    def no_points(w: BagWriter) -> list[tuple[float, str, object]]:
        T = w.typestore.types

        def traj(t: float) -> object:
            m = w.message(TRAJ, int(t * 1e9), [0.0, 1.0])
            return T[TRAJ](header=m.header, joint_names=["a", "b"], points=[])
        return ([(t, "/p", w.message(POSE, int(t * 1e9), v)) for t, v in st]
                + [(t, "/c", traj(t)) for t, _ in cm])

    p = write_bag(tmp_path / ("t" + NAMES[container]), container, {"/p": POSE, "/c": TRAJ},
                  no_points)
    audit_exit_2(p, "command topic /c have an empty or inconsistent positions field")


def test_empty_state_field_exits_2_and_names_the_field(tmp_path):
    st, cm = _plant(2)

    def msgs(w: BagWriter) -> list[tuple[float, str, object]]:
        T = w.typestore.types

        def js(t: float, v: np.ndarray) -> object:
            m = w.message(JOINTS, int(t * 1e9), v)
            return T[JOINTS](header=m.header, name=["a", "b", "c"], position=np.empty(0),
                             velocity=np.asarray(v, dtype=np.float64), effort=np.empty(0))
        return ([(t, "/p", js(t, v)) for t, v in st]
                + [(t, "/c", w.message(TWIST, int(t * 1e9), v)) for t, v in cm])

    p = write_bag(tmp_path / "b.mcap", "bare-mcap", {"/p": JOINTS, "/c": TWIST}, msgs)
    audit_exit_2(p, "state topic /p have an empty or inconsistent position field",
                 "choose another topic or field")
    # the velocity field holds the values: choosing it reads fine
    assert read_bag(p, state_topic="/p:velocity", action_topic="/c").state_keys == ("p_joint_vel",)


def test_tiny_command_period_exits_2(tmp_path):
    st, cm = _plant(2)

    def msgs(w: BagWriter) -> list[tuple[float, str, object]]:
        out = [(t, "/p", w.message(POSE, int(t * 1e9), v)) for t, v in st]
        return out + [(t, "/c", w.message(TWIST, 10_000_000_000 + i * 100, v))  # 100 ns apart
                      for i, (t, v) in enumerate(cm)]

    p = write_bag(tmp_path / "b.mcap", "bare-mcap", {"/p": POSE, "/c": TWIST}, msgs)
    audit_exit_2(p, "stamped less than 1e-06 s apart", "use_log_time")


@pytest.mark.parametrize("doc,match", [
    ("not json {", "is not JSON"),
    ("[" * 100000, "is not JSON"),
    ("[1, 2]", "expected a JSON object, got list"),
    ('{"bags": [1, 2]}', "'bags' must be a JSON object, got list"),
    ('{"env_args": "lift"}', "'env_args' must be a JSON object, got str"),
    ('{"bags": {"gap_s": "half a second"}}', "bags.gap_s expects a finite number > 0"),
    ('{"bags": {"gap_s": [1]}}', "bags.gap_s expects a finite number > 0"),
    ('{"bags": {"min_steps": true}}', "bags.min_steps expects an integer >= 1"),
    ('{"bags": {"state": 5}}', "bags.state[0]: expected a topic name or a mapping"),
    ('{"bags": {"block_steps": 2.5}}', "bags.block_steps expects an integer >= 1"),
])
def test_recording_topic_with_wrong_types_exits_2(tmp_path, doc, match):
    st, cm = _plant(2)

    def msgs(w: BagWriter) -> list[tuple[float, str, object]]:
        out: list[tuple[float, str, object]] = [(1.0, RECORDING_TOPIC, w.string(doc))]
        out += [(t, "/p", w.message(POSE, int(t * 1e9), v)) for t, v in st]
        return out + [(t, "/c", w.message(TWIST, int(t * 1e9), v)) for t, v in cm]

    p = write_bag(tmp_path / "b.mcap", "bare-mcap", {RECORDING_TOPIC: STRING, "/p": POSE,
                                               "/c": TWIST}, msgs)
    audit_exit_2(p, RECORDING_TOPIC, match, topics=False)


def test_bag_settings_refuse_wrong_types():
    with pytest.raises(ConfigError, match="bags.min_steps expects an integer >= 1"):
        BagConfig.from_mapping({"min_steps": True})
    with pytest.raises(ConfigError, match="bags.gap_s expects a finite number > 0"):
        BagConfig.from_mapping({"gap_s": float("nan")})
    assert BagConfig.from_mapping({"gap_s": 1}).gap_s == 1.0


def test_joint_state_name_order_changes_are_reordered_and_new_names_are_counted(tmp_path):
    st, cm = _plant(3)
    names = ["j0", "j1", "j2"]

    def msgs(w: BagWriter) -> list[tuple[float, str, object]]:
        out = []
        for i, (t, v) in enumerate(st):
            if i % 3 == 1:  # same joints listed in reverse order
                out.append((t, "/p", w.message(JOINTS, int(t * 1e9), v[::-1], names[::-1])))
            elif i % 50 == 2:  # a different joint set: not comparable, counted as malformed
                out.append((t, "/p", w.message(JOINTS, int(t * 1e9), v, ["x", "y", "z"])))
            else:
                out.append((t, "/p", w.message(JOINTS, int(t * 1e9), v, names)))
        return out + [(t, "/c", w.message(TWIST, int(t * 1e9), v)) for t, v in cm]

    p = write_bag(tmp_path / "b.bag", "ros1", {"/p": JOINTS, "/c": TWIST}, msgs)
    corpus = read_bag(p, state_topic="/p", action_topic="/c")
    counts = corpus.meta["bags"][0]["streams"]["/p"]
    assert counts["malformed"] == sum(1 for i in range(len(st)) if i % 50 == 2 and i % 3 != 1)
    ep = corpus.episodes[0]
    kept = [s for i, s in enumerate(st) if not (i % 50 == 2 and i % 3 != 1)]
    src_t = np.array([s[0] for s in kept]) - st[0][0]  # bag time starts at the first message
    src_x = np.stack([s[1] for s in kept])
    # every state row is the in-order source at the grid: the reversed messages were reordered
    want = np.stack([np.interp(ep.timestamps, src_t, src_x[:, j]) for j in range(3)], 1)
    np.testing.assert_allclose(ep.states["p_joint_pos"][:-1], want, atol=1e-9)


# --- read fine, nothing usable ----------------------------------------------------------------

def _sparse_trajectory_bag(path: Path, container: str) -> Path:
    """A 59 s recording: 100 Hz joint states, 8 trajectory commands (a real Franka log's
    shape): valid, but no control-rate episode."""
    rng = np.random.default_rng(3)

    def msgs(w: BagWriter) -> list[tuple[float, str, object]]:
        out = [(t, "/joint_states", w.message(JOINTS, int(t * 1e9), rng.normal(size=7)))
               for t in np.arange(1.0, 60.0, 0.01)]
        return out + [(t, "/arm/command", w.message(TRAJ, int(t * 1e9), rng.normal(size=7)))
                      for t in np.linspace(2.0, 58.0, 8)]
    return write_bag(path, container, {"/joint_states": JOINTS, "/arm/command": TRAJ}, msgs)


@pytest.mark.parametrize("container", ["ros1", "mcap"])
def test_valid_but_insufficient_bag_is_an_abstain_report(tmp_path, container):
    p = _sparse_trajectory_bag(tmp_path / NAMES[container], container)
    rep_path = tmp_path / "rep.json"
    out = check(["audit", p, "--json", rep_path], reads=[p], writes=[rep_path])
    assert not out.broken and out.code == 0, out
    rep = json.loads(rep_path.read_text())
    assert rep["decision"] == "abstain" and rep["n_episodes"] == 0
    assert len(rep["reasons"]) == 1
    assert rep["reasons"][0].startswith(f"nothing usable: {p}: no episode of at least 20 steps")
    assert "8 usable commands" in rep["reasons"][0]
    assert "decision: ABSTAIN" in out.stdout
    # the API: a corpus with no episodes saying why; the audit abstains with that reason
    corpus = load(p)
    assert corpus.n_episodes == 0 and corpus.state_keys == ("joint_pos",)
    assert corpus.meta["bags"][0]["n_episodes"] == 0
    report = audit(corpus)
    assert report.decision == "abstain" and report.reasons == tuple(rep["reasons"])
    # nothing to convert is an error (no empty file), naming the reason
    dest = tmp_path / "o.hdf5"
    out = check(["convert", p, "-o", dest], reads=[p], writes=[dest])
    assert not out.broken and out.code == 2 and "nothing to convert" in out.stderr, out


def test_too_few_usable_messages_abstain_but_missing_topics_stay_errors(tmp_path):
    st, cm = _plant(2)

    def msgs(w: BagWriter) -> list[tuple[float, str, object]]:
        out = [(t, "/p", w.message(POSE, int(t * 1e9), v)) for t, v in st]
        return out + [(t, "/c", w.message(TWIST, int(t * 1e9), v * np.nan)) for t, v in cm[:-1]] \
            + [(cm[-1][0], "/c", w.message(TWIST, int(cm[-1][0] * 1e9), cm[-1][1]))]

    p = write_bag(tmp_path / "b.mcap", "bare-mcap", {"/p": POSE, "/c": TWIST}, msgs)
    out = check(["audit", p, "--json", "-"], reads=[p])
    assert not out.broken and out.code == 0, out
    rep = json.loads(out.stdout)
    assert rep["decision"] == "abstain"
    assert "command topic /c has 1 usable message(s) of 120 (119 non-finite)" in \
        rep["reasons"][0]
    out = check(["audit", p, "--action-topic", "/nope"], reads=[p])
    assert out.code == 2 and "no topic /nope" in out.stderr and not out.broken, out


def test_a_1khz_bag_is_audited_with_defaults(tmp_path):
    """Episode lengths and blocks are floored in seconds (min_s, block_s): at 1 kHz the default
    200-step blocks (0.2 s) would be shorter than the 0.5 s shift search and exit 2."""
    rng = np.random.default_rng(0)

    def msgs(w: BagWriter) -> list[tuple[float, str, object]]:
        out: list[tuple[float, str, object]] = []
        t0 = 10.0
        for _ in range(2):
            a = np.cumsum(rng.normal(0, 0.1, (1500, 6)), 0)
            p = np.zeros(3)
            for j in range(1500):
                t = t0 + j * 1e-3
                out.append((t, "/c", w.message(TWIST, int(round(t * 1e9)), a[j])))
                out.append((t, "/p", w.message(POSE, int(round(t * 1e9)), p)))
                p = p + 1e-4 * np.tanh(a[j, :3])
            t0 += 3.0
        return out

    p = write_bag(tmp_path / "k.mcap", "bare-mcap", {"/p": POSE, "/c": TWIST}, msgs)
    out = check(["audit", p, "--json", "-"], reads=[p])
    assert out.code == 0 and not out.broken, out
    rep = json.loads(out.stdout)
    assert rep["n_episodes"] == 2 and rep["period_s"] == 0.001
    corpus = load(p)
    assert all(e.n_steps >= 1000 for e in corpus.episodes)
    assert corpus.meta["bags"][0]["block_steps"] == 5000
    assert corpus.meta["bags"][0]["min_steps"] == 1000


def test_every_bag_setting_has_a_rule():
    from dataclasses import fields

    from actsync_ros.io.bags.config import _RULES

    assert {f.name for f in fields(BagConfig)} == set(_RULES)
