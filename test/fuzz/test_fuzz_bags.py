"""Fuzzing the bag readers: ROS 1 ``.bag``, ROS 2 bag directories (sqlite3 and MCAP storage) and
bare ``.mcap`` files, each audited through the real command line.

Two families of cases per container:

- structural: hypothesis draws a small bag (state and command types, rates, lengths) and
  malformations of its content (wrong types, NaN/inf, huge values, empty arrays, inconsistent
  lengths, out-of-order and duplicate stamps, zero stamps, missing or empty topics, odd
  periods, JointState name lists that change, a ``/actsync/recording`` topic with wrong
  types); the bag is written with the project's writer (``io/bags_write.py``, rosbags);
- bytes: a copy of a valid bag written once per session, with bytes flipped, zeroed, set,
  inserted or cut at hypothesis-chosen offsets (of the storage file, or of a bag directory's
  metadata.yaml).

The property is the contract's (test/fuzz/promise.py): exit 0, 2 or 3 only, one stderr line on
exit 2, no traceback, no warning, the input unchanged. ``ACTSYNC_FUZZ_EXAMPLES`` sets the
examples per property (each property runs once per container); the tally goes to
``ACTSYNC_FUZZ_REPORT`` under the reader names ros1, ros2-sqlite3, ros2-mcap and mcap.
"""
from __future__ import annotations

import json
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from actsync_ros.io.bags import RECORDING_TOPIC
from actsync_ros.io.bags_write import BagWriter

from .promise import check, fuzz_examples, record

POSE, TWIST = "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TwistStamped"
JOINTS, ARRAY = "sensor_msgs/msg/JointState", "std_msgs/msg/Float64MultiArray"
TRAJ, STRING, F64 = ("trajectory_msgs/msg/JointTrajectory", "std_msgs/msg/String",
                     "std_msgs/msg/Float64")
STATE_TYPES = (POSE, JOINTS, ARRAY)
COMMAND_TYPES = (TWIST, TRAJ, ARRAY, JOINTS)
#: container -> (reader name in the tally, file or directory name)
CONTAINERS = {"ros1": ("ros1", "in.bag"), "sqlite3": ("ros2-sqlite3", "in_bag"),
              "mcap": ("ros2-mcap", "in_bag"), "bare-mcap": ("mcap", "in.mcap")}
TOPIC_ARGS = ["--state-topic", "/s", "--action-topic", "/a"]


def _settings(default: int) -> settings:
    return settings(max_examples=fuzz_examples(default), deadline=None, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow, HealthCheck.data_too_large])


@contextmanager
def _case_dir() -> Iterator[Path]:
    d = Path(tempfile.mkdtemp(prefix="actsync_fuzz_bag_"))
    try:
        yield d
    finally:
        shutil.rmtree(d, ignore_errors=True)


def _storage(path: Path) -> Path:
    """The file holding the messages: the bag itself, or the .db3/.mcap of a bag directory."""
    if path.is_file():
        return path
    return next(p for p in sorted(path.iterdir()) if p.suffix in (".db3", ".mcap"))


# --- building messages ------------------------------------------------------------------------

def _header(w: BagWriter, stamp_ns: int) -> Any:
    return w.message(POSE, stamp_ns, [0.0, 0.0, 0.0]).header


def _message(w: BagWriter, typ: str, stamp_ns: int, v: np.ndarray, names: list[str] | None,
             empty: bool, points: int) -> Any:
    """A message of ``typ`` carrying ``v``; ``empty`` leaves its value field empty."""
    T = w.typestore.types
    if typ == POSE:
        vv = np.resize(v, 7) if v.size else np.zeros(7)
        return w.message(POSE, stamp_ns, vv if v.size >= 7 else vv[:3])
    if typ == TWIST:
        return w.message(TWIST, stamp_ns, np.resize(v, 6) if v.size else np.zeros(6))
    if typ == ARRAY:
        return w.message(ARRAY, stamp_ns, np.empty(0) if empty else v)
    if typ == JOINTS:
        nm = names if names is not None else [f"j{i}" for i in range(v.size)]
        pos = np.empty(0) if empty else v
        return T[JOINTS](header=_header(w, stamp_ns), name=nm, position=pos,
                         velocity=np.empty(0), effort=np.empty(0))
    dur = T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0)
    with np.errstate(over="ignore"):  # huge values may overflow to inf: that is the point
        pts = [T["trajectory_msgs/msg/JointTrajectoryPoint"](
            positions=np.empty(0) if empty else v * (k + 1), velocities=np.empty(0),
            accelerations=np.empty(0), effort=np.empty(0), time_from_start=dur)
            for k in range(points)]
    return T[TRAJ](header=_header(w, stamp_ns), joint_names=[f"j{i}" for i in range(v.size)],
                   points=pts)


_RECORDINGS = [
    None, "not json", "[1, 2]", '{"bags": 3}', '{"env_args": [1]}',
    '{"bags": {"gap_s": "x"}}', '{"bags": {"min_steps": true}}', '{"bags": {"gap_s": -1}}',
    '{"bags": {"state": [{"topic": 5, "field": []}]}}', '{"bags": {"nope": 1}}',
    '{"bags": {"action": {"topic": "/missing"}}}', '{"bags": {"block_steps": 0}}',
    '{"bags": {"gap_s": 1e-9}}', '{"bags": {"min_steps": 1000000}}',
    '{"bags": {"use_log_time": "yes"}}', '{"bags": {"episode_topic": "/s"}}',
    '{"bags": {"sim_state_topic": "/a"}}', '{"bags": {"gripper": "/s"}}',
    '{"env_args": {"env_name": "Lift", "env_kwargs": {"control_freq": "fast"}}}',
    '{"bags": {"session": null, "obs": "/a"}}', "{" * 5000, '"just a string"',
]


@st.composite
def bag_specs(draw: st.DrawFn) -> dict[str, Any]:
    """A small bag and the malformations of its content."""
    state = draw(st.sampled_from(STATE_TYPES))
    command = draw(st.sampled_from(COMMAND_TYPES))
    return {
        "seed": draw(st.integers(0, 2**16)),
        "state": state, "command": command,
        "state_dim": draw(st.integers(0, 8)), "cmd_dim": draw(st.integers(0, 8)),
        "n_cmd": draw(st.integers(0, 90)), "episodes": draw(st.integers(1, 3)),
        "period": draw(st.sampled_from([0.05, 0.05, 0.01, 0.2, 0.6, 2.0, 1e-3, 1e-6, 1e-8])),
        "sub": draw(st.integers(1, 4)),
        "gap": draw(st.sampled_from([0.0, 1.0, 0.3])),
        "nan": draw(st.sampled_from([0.0, 0.0, 0.05, 1.0])),
        "huge": draw(st.sampled_from([0.0, 0.0, 1e150, 1e308])),
        "empty": draw(st.sampled_from([0.0, 0.0, 0.1, 1.0])),
        "ragged": draw(st.sampled_from([0.0, 0.0, 0.1, 0.5])),
        "shuffle": draw(st.sampled_from([0.0, 0.0, 0.1, 1.0])),
        "dups": draw(st.sampled_from([0.0, 0.0, 0.2])),
        "zero_stamps": draw(st.sampled_from([0.0, 0.0, 0.3, 1.0])),
        "names": draw(st.sampled_from(["same", "same", "reordered", "renamed", "empty"])),
        "points": draw(st.sampled_from([1, 1, 0, 2])),
        "missing": draw(st.sampled_from([None] * 12 + ["/s", "/a", "/s-empty", "/a-empty"])),
        "recording": (draw(st.sampled_from(_RECORDINGS)) if draw(st.integers(0, 3)) == 0
                      else None),
        "pick": draw(st.booleans()),
        "stamp_base": draw(st.sampled_from([10, 1_700_000_000, 2**31 - 2000])),
    }


def _write_spec(path: Path, container: str, spec: dict[str, Any]) -> None:
    rng = np.random.default_rng(spec["seed"])
    period, sub = spec["period"], spec["sub"]
    sdim, cdim = spec["state_dim"], spec["cmd_dim"]
    msgs: list[tuple[int, str, str, np.ndarray, bool, list[str] | None, int]] = []
    t0 = float(spec["stamp_base"])
    n_per = max(spec["n_cmd"] // spec["episodes"], 0)
    for _ in range(spec["episodes"]):
        a = np.cumsum(rng.normal(0, 0.2, (n_per, cdim)), axis=0)
        pos = rng.normal(0, 0.1, sdim)
        for j in range(n_per):
            msgs.append((int((t0 + j * period) * 1e9), "/a", spec["command"], a[j], False,
                         None, spec["points"]))
            for k in range(sub):
                msgs.append((int((t0 + (j + k / sub) * period) * 1e9), "/s", spec["state"],
                             pos.copy(), False, None, 1))
                pos = pos + 0.01 * np.tanh(np.resize(a[j], sdim)) / sub if cdim else pos
        t0 += n_per * period + spec["gap"] + period
    out = []
    base_names = [f"j{i}" for i in range(sdim)]
    for ns, topic, typ, v, _, _, pts in msgs:
        v = np.asarray(v, dtype=np.float64).copy()
        if v.size and rng.random() < spec["nan"]:
            v[rng.integers(v.size)] = rng.choice([np.nan, np.inf, -np.inf])
        if v.size and spec["huge"] and rng.random() < 0.3:
            with np.errstate(over="ignore"):
                v = v * spec["huge"]
        if rng.random() < spec["ragged"]:
            v = np.resize(v, max(v.size + int(rng.integers(-2, 3)), 0))
        empty = bool(rng.random() < spec["empty"])
        names: list[str] | None = None
        if typ == JOINTS:
            names = [f"j{i}" for i in range(v.size)]
            if v.size == len(base_names) and rng.random() < 0.3:
                if spec["names"] == "reordered":
                    names, v = base_names[::-1], v[::-1].copy()
                elif spec["names"] == "renamed":
                    names = [f"k{i}" for i in range(v.size)]
                elif spec["names"] == "empty":
                    names = []
        stamp = 0 if rng.random() < spec["zero_stamps"] else ns
        if rng.random() < spec["dups"] and out:
            stamp = out[-1][2]
        out.append((ns, topic, stamp, typ, v, empty, names, pts))
    if spec["shuffle"]:
        idx = np.arange(len(out))
        k = int(len(out) * spec["shuffle"] * 0.2)
        if k:
            sel = rng.choice(len(out), size=min(k * 2, len(out)), replace=False)
            idx[sel] = idx[rng.permutation(sel)]
        stamps = [out[i][2] for i in idx]  # header stamps out of order, log times in order
        out = [(o[0], o[1], s, *o[3:]) for o, s in zip(out, stamps)]
    missing = spec["missing"]
    topics = {"/s": spec["state"], "/a": spec["command"]}
    if missing in ("/s", "/a"):
        topics.pop(missing)
    if spec["recording"] is not None:
        topics[RECORDING_TOPIC] = STRING
    with BagWriter(path, container) as w:
        for topic, typ in topics.items():
            w.add_topic(topic, typ)
        if spec["recording"] is not None:
            w.write(RECORDING_TOPIC, int((spec["stamp_base"] - 1) * 1e9),
                    w.string(spec["recording"]))
        for ns, topic, stamp, typ, v, empty, names, pts in out:
            if topic not in topics or missing == f"{topic}-empty":
                continue
            w.write(topic, ns, _message(w, typ, stamp, v, names, empty, pts))


@pytest.mark.parametrize("container", list(CONTAINERS))
@_settings(15)
@given(spec=bag_specs())
def test_structurally_malformed_bags_keep_the_promise(container: str, spec: dict[str, Any]
                                                      ) -> None:
    reader, name = CONTAINERS[container]
    with _case_dir() as d:
        path = d / name
        _write_spec(path, container, spec)
        argv = ["audit", path, *([] if spec["pick"] else TOPIC_ARGS)]
        out = record(reader, check(argv, reads=[path]))
    assert not out.broken, f"{out}\nspec: {spec}"


# --- byte-level mutations of valid bags -------------------------------------------------------

def _plant(w: BagWriter, with_joints: bool) -> None:
    """3 episodes of 40 commands (20 Hz twists) and 100 Hz poses (and joint states)."""
    rng = np.random.default_rng(7)
    w.add_topic("/s", POSE)
    w.add_topic("/a", TWIST)
    if with_joints:
        w.add_topic("/j", JOINTS)
    w.add_topic(RECORDING_TOPIC, STRING)
    w.write(RECORDING_TOPIC, 9 * 10**9, w.string(json.dumps(
        {"bags": {"gap_s": 0.5}, "env_args": {"env_name": "Lift", "type": 1}})))
    t0 = 10.0
    for _ in range(3):
        a = np.clip(np.cumsum(rng.normal(0, 0.3, (40, 6)), axis=0) * 0.3, -1, 1)
        p = rng.uniform(-0.1, 0.1, 3)
        for j in range(40):
            for k in range(5):
                t = t0 + j * 0.05 + k * 0.01
                ns = int(round(t * 1e9))
                w.write("/s", ns, w.message(POSE, ns, p))
                if with_joints:
                    w.write("/j", ns, w.message(JOINTS, ns, np.r_[p, p]))
                p = p + 0.004 * np.tanh(1.5 * a[j, :3])
            ns = int(round((t0 + j * 0.05 + 0.1) * 1e9))
            w.write("/a", ns, w.message(TWIST, ns, a[j]))
        t0 += 40 * 0.05 + 1.0


@pytest.fixture(scope="module")
def base_bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One valid bag per container, written once per session; cases mutate copies."""
    root = tmp_path_factory.mktemp("fuzz_bags")
    out = {}
    for container, (_, name) in CONTAINERS.items():
        (root / container).mkdir()
        out[container] = root / container / name
        with BagWriter(out[container], container) as w:
            _plant(w, with_joints=container in ("ros1", "sqlite3"))
    return out


@st.composite
def mutations(draw: st.DrawFn) -> list[tuple[str, float, int, int]]:
    """(kind, offset as a fraction of the size, value, length) edits, applied in order."""
    kind = st.sampled_from(["flip", "zero", "ones", "set", "insert", "delete", "truncate",
                            "u64", "u32"])
    return draw(st.lists(st.tuples(kind, st.floats(0.0, 1.0), st.integers(0, 255),
                                   st.integers(1, 64)), min_size=1, max_size=4))


def _mutate(data: bytes, edits: list[tuple[str, float, int, int]]) -> bytes:
    b = bytearray(data)
    for kind, frac, value, n in edits:
        if not b:
            break
        k = min(int(frac * len(b)), len(b) - 1)
        if kind == "flip":
            b[k] ^= 1 << (value % 8)
        elif kind == "zero":
            b[k:k + n] = bytes(len(b[k:k + n]))
        elif kind == "ones":
            b[k:k + n] = b"\xff" * len(b[k:k + n])
        elif kind == "set":
            b[k] = value
        elif kind == "insert":
            b[k:k] = bytes([value]) * n
        elif kind == "delete":
            del b[k:k + n]
        elif kind == "truncate":
            del b[k:]
        elif kind == "u64":  # a huge little-endian length
            b[k:k + 8] = (2**63 + value * 2**40).to_bytes(8, "little")
        else:
            b[k:k + 4] = (2**32 - 1 - value).to_bytes(4, "little")
    return bytes(b)


@pytest.mark.parametrize("container", list(CONTAINERS))
@_settings(15)
@given(edits=mutations(), meta=st.booleans(), pick=st.booleans())
def test_byte_mutated_bags_keep_the_promise(base_bags: dict[str, Path], container: str,
                                            edits: list[tuple[str, float, int, int]],
                                            meta: bool, pick: bool) -> None:
    reader, name = CONTAINERS[container]
    src = base_bags[container]
    with _case_dir() as d:
        path = d / name
        if src.is_dir():
            shutil.copytree(src, path)
            target = path / "metadata.yaml" if meta and (path / "metadata.yaml").exists() \
                else _storage(path)
        else:
            shutil.copyfile(src, path)
            target = path
        target.write_bytes(_mutate(target.read_bytes(), edits))
        argv = ["audit", path, *([] if pick else TOPIC_ARGS)]
        out = record(reader, check(argv, reads=[path]))
    assert not out.broken, f"{out}\nedits: {edits} on {target.name}"
