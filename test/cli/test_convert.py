"""`actsync convert` as a user runs it: bags to RoboMimic HDF5, repaired only when safe, and
nothing written for unreadable inputs."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from test.builders import sample_bag

REPO = Path(__file__).resolve().parents[2]
ACTSYNC = str(Path(sys.executable).parent / "actsync")
POSE, TWIST = "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TwistStamped"


def actsync(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([ACTSYNC, *map(str, args)], capture_output=True, text=True,
                          timeout=120)


def make_bag(path: Path, container: str = "mcap", n_ep: int = 12, latency_frames: int = 2,
             seed: int = 0) -> tuple[Path, list[np.ndarray]]:
    """100 Hz poses, 20 Hz twists stamped ``latency_frames`` periods late, 2 s gaps."""
    rng = np.random.default_rng(seed)
    period, sub, t0 = 0.05, 5, 10.0
    msgs, actions = [], []
    for _ in range(n_ep):
        n = int(rng.integers(110, 140))
        a = np.clip(np.cumsum(rng.normal(0, 0.3, (n, 6)), axis=0) * 0.3, -1, 1)
        actions.append(a)
        p = rng.uniform(-0.1, 0.1, 3)
        for j in range(n):
            msgs.append((t0 + (j + latency_frames) * period, "/arm/cmd", a[j]))
            for s in range(sub):
                msgs.append((t0 + j * period + s * period / sub, "/arm/eef_pose", p))
                p = p + 0.02 / sub * np.tanh(1.5 * a[j, :3]) + rng.normal(0, 5e-5, 3)
        t0 += n * period + 2.0
    return sample_bag(path, container, {"/arm/eef_pose": POSE, "/arm/cmd": TWIST},
                      msgs), actions


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> tuple[Path, list[np.ndarray]]:
    return make_bag(tmp_path_factory.mktemp("bags") / "day1")


def test_convert_writes_robomimic_with_obs_actions_and_timing(bag, tmp_path):
    path, actions = bag
    out = tmp_path / "demos.hdf5"
    r = actsync("convert", path, "-o", out, "--state-topic", "/arm/eef_pose",
                "--action-topic", "/arm/cmd")
    assert r.returncode == 0, r.stderr
    assert "wrote" in r.stdout and "12 demos" in r.stdout
    with h5py.File(out) as f:
        assert len([k for k in f["data"] if k.startswith("demo_")]) == 12
        g = f["data/demo_0"]
        n = g["actions"].shape[0]
        np.testing.assert_array_equal(g["actions"][()], actions[0][:n])
        assert g["obs/arm_eef_pos"].shape == (n, 3) and g["next_obs/arm_eef_pos"].shape == (n, 3)
        assert json.loads(f["data"].attrs["env_args"])["env_kwargs"]["control_freq"] == 20.0
        prov = json.loads(f["data"].attrs["actsync_provenance"])
        assert prov["operation"] == "convert" and prov["bags"][0]["period_s"] == 0.05
        # the state is named by what it is, and the topic it came from is recorded
        assert prov["bags"][0]["state_features"]["arm_eef_pos"] == {
            "topic": "/arm/eef_pose", "field": "position", "type": POSE}
    rep = json.loads(actsync("audit", out, "--json", "-").stdout)  # defaults find the state
    assert (rep["shift"], rep["shift_s"]) == (2, pytest.approx(0.10))


def test_convert_repair_writes_a_clean_corpus_when_the_decision_is_repair(bag, tmp_path):
    path, actions = bag
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("audit:\n  repair_min_episodes: 10\n  low_data_episodes: 5\n")
    out = tmp_path / "repaired.hdf5"
    r = actsync("convert", path, "-o", out, "--repair", "--config", cfg)
    assert r.returncode == 0, r.stderr
    assert "repair shift +2" in r.stdout
    rep = json.loads(actsync("audit", out, "--state-keys", "arm_eef_pos", "--config", cfg,
                             "--json", "-").stdout)
    assert rep["shift"] == 0 and rep["decision"] == "clean"
    with h5py.File(out) as f:
        a = f["data/demo_0/actions"][()]
    # the repaired label at step t is the command that drove Δs_t: a_{t+2} of the bag's step t,
    # which is the true action of that step
    np.testing.assert_array_equal(a, actions[0][2:2 + len(a)])


def test_convert_repair_refuses_with_exit_3_and_writes_nothing(bag, tmp_path):
    out = tmp_path / "no.hdf5"
    r = actsync("convert", bag[0], "-o", out, "--repair")
    assert r.returncode == 3
    assert "refused, nothing written: decision warn" in r.stderr
    assert not out.exists() and not list(tmp_path.iterdir())


@pytest.mark.parametrize("container", ["mcap", "sqlite3", "ros1", "bare-mcap"])
def test_truncated_bags_exit_2_and_nothing_is_written(tmp_path, container):
    name = {"ros1": "b.bag", "bare-mcap": "b.mcap"}.get(container, "b")
    path, _ = make_bag(tmp_path / name, container, n_ep=2)
    data = path if path.is_file() else next(p for p in path.iterdir() if p.suffix != ".yaml")
    data.write_bytes(data.read_bytes()[: data.stat().st_size // 2])
    out = tmp_path / "out.hdf5"
    r = actsync("convert", path, "-o", out)
    assert r.returncode == 2
    assert r.stderr.startswith("actsync: error: ") and "truncated" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert not out.exists() and not list(tmp_path.glob(".out.hdf5*"))


def test_corrupt_message_data_exits_2(tmp_path):
    path, _ = make_bag(tmp_path / "b.mcap", "bare-mcap", n_ep=2)
    raw = bytearray(path.read_bytes())
    mid = len(raw) // 2
    raw[mid:mid + 2000] = np.random.default_rng(0).integers(0, 256, 2000, dtype=np.uint8).tobytes()
    path.write_bytes(bytes(raw))
    r = actsync("convert", path, "-o", tmp_path / "out.hdf5")
    assert r.returncode == 2 and "cannot read MCAP file" in r.stderr
    assert not (tmp_path / "out.hdf5").exists()


def test_missing_topic_exits_2_naming_the_topics_present(bag, tmp_path):
    r = actsync("convert", bag[0], "-o", tmp_path / "o.hdf5", "--action-topic", "/cmd_vel")
    assert r.returncode == 2
    assert ("no topic /cmd_vel (topics present: /arm/cmd (geometry_msgs/msg/TwistStamped), "
            "/arm/eef_pose (geometry_msgs/msg/PoseStamped))") in r.stderr


def test_convert_accepts_any_load_format_and_never_overwrites_an_input(bag, tmp_path):
    first = tmp_path / "a.hdf5"
    assert actsync("convert", bag[0], "-o", first).returncode == 0
    again = tmp_path / "b.hdf5"
    r = actsync("convert", first, "-o", again, "--state-keys", "arm_eef_pos")
    assert r.returncode == 0, r.stderr
    with h5py.File(first) as f1, h5py.File(again) as f2:
        np.testing.assert_array_equal(f1["data/demo_3/actions"][()], f2["data/demo_3/actions"][()])
    before = first.read_bytes()
    r = actsync("convert", first, "-o", first)
    assert r.returncode == 2 and "is the input file" in r.stderr
    assert first.read_bytes() == before
    shutil.rmtree(tmp_path / "unused", ignore_errors=True)


def _robomimic(path: Path, n_steps: int | None = None, nan_at: tuple[int, int] | None = None
               ) -> Path:
    """25 synthetic demos as RoboMimic HDF5: cut to ``n_steps``, or with one NaN action."""
    from actsync_ros.core.synthetic import synthetic_corpus
    from test.conftest import write_corpus

    c = synthetic_corpus(25, seed=1)
    if n_steps is not None:
        c = c.with_episodes([e.cut(0, n_steps - 1, e.actions[:n_steps]) for e in c.episodes])
    write_corpus(path, c)
    if nan_at is not None:
        with h5py.File(path, "a") as f:
            a = f["data/demo_3/actions"][()]
            a[nan_at] = np.nan
            del f["data/demo_3/actions"]
            f["data/demo_3/actions"] = a
    return path


@pytest.mark.parametrize("case, match", [
    ("nan", "data/demo_3/actions contain NaN or inf values"),
    ("one-step", "data/demo_0 has 1 step; a demo needs at least 2")])
def test_convert_and_audit_refuse_the_same_bad_robomimic_file(tmp_path, case, match):
    src = _robomimic(tmp_path / "in.hdf5", **({"nan_at": (2, 0)} if case == "nan"
                                               else {"n_steps": 1}))
    out = tmp_path / "out.hdf5"
    for r in (actsync("convert", src, "-o", out), actsync("audit", src)):
        assert r.returncode == 2, r.stdout + r.stderr
        assert r.stderr.startswith("actsync: error: ") and match in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert not out.exists() and not list(tmp_path.glob(".out.hdf5*"))


def test_convert_of_twelve_step_demos_prints_no_numpy_warning(tmp_path):
    src = _robomimic(tmp_path / "in.hdf5", n_steps=12)
    r = actsync("convert", src, "-o", tmp_path / "out.hdf5", "--repair", "--max-shift", "3")
    a = actsync("audit", src)
    assert a.returncode == 0 and "Warning" not in a.stderr, a.stderr
    assert "Warning" not in r.stderr, r.stderr
