"""record-sim: robosuite demos recorded as a bag with late command stamps; convert --repair
recovers the expert's own actions and MuJoCo states."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from actsync_ros.io.bags import bag_topics
from actsync_ros.sim.record import TOPICS, record_sim

ACTSYNC = str(Path(sys.executable).parent / "actsync")
# default audit model (momentum covariate averaged with the actions-only model); few demos,
# so the data thresholds are lowered to let a test-sized recording be repaired
AUDIT = "audit:\n  repair_min_episodes: 8\n  low_data_episodes: 4\n  min_episodes: 2\n"


def actsync(*args: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run([ACTSYNC, *map(str, args)], capture_output=True, text=True,
                          timeout=300)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    d = tmp_path_factory.mktemp("rec")
    return record_sim("Lift", 10, d / "lift_200ms", latency_s=0.2, seed=3, progress=False)


def test_bag_has_the_realistic_topics_and_rates(recorded):
    topics = bag_topics(recorded.path)
    assert {t: typ for t, (typ, _) in topics.items()} == TOPICS
    ticks = sum(len(d.actions) for d in recorded.demos)
    assert topics["/robot0/cmd"][1] == topics["/robot0/gripper_cmd"][1] == ticks
    assert topics["/robot0/eef_pose"][1] == 5 * ticks + len(recorded.demos)  # 100 Hz
    assert topics["/sim/state"][1] == ticks + len(recorded.demos)


def test_latency_200ms_is_found_and_repaired_to_the_oracle(recorded, tmp_path):
    cfg = tmp_path / "audit.yaml"
    cfg.write_text(AUDIT)
    rep = json.loads(actsync("audit", recorded.path, "--config", cfg, "--json", "-").stdout)
    assert (rep["shift"], rep["shift_s"], rep["n_episodes"]) == (4, pytest.approx(0.2), 10)
    out = tmp_path / "lift.hdf5"
    r = actsync("convert", recorded.path, "-o", out, "--repair", "--config", cfg)
    assert r.returncode == 0, r.stderr
    again = json.loads(actsync("audit", out, "--config", cfg, "--json", "-").stdout)
    assert again["shift"] == 0 and again["decision"] == "clean"
    with h5py.File(out) as f:
        env = json.loads(f["data"].attrs["env_args"])
        assert env["env_name"] == "Lift" and env["env_kwargs"]["control_freq"] == 20
        for i, demo in enumerate(recorded.demos):
            g = f[f"data/demo_{i}"]
            n = g["actions"].shape[0]
            assert n == len(demo.actions) - 8  # 4 stamped-late steps lost at each end
            # the oracle: the expert's true actions and states, trimmed by the shift
            np.testing.assert_array_equal(g["actions"][()], demo.actions[4:4 + n])
            np.testing.assert_array_equal(g["states"][()], demo.states[4:4 + n])
            assert set(g["obs"]) == {"robot0_eef_pos", "robot0_eef_quat", "robot0_joint_pos",
                                     "robot0_gripper_qpos", "object", "timestamp"}


def test_record_sim_refuses_a_rate_that_is_not_a_multiple_of_the_control_rate(tmp_path):
    r = actsync("record-sim", "--task", "Lift", "--demos", "1", "--state-hz", "90",
                "-o", tmp_path / "x")
    assert r.returncode == 2 and "--state-hz must be a multiple of the 20 Hz" in r.stderr
    assert not list(tmp_path.iterdir())
