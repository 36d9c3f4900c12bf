"""Scripted Lift demos that re-grasp the cube: the gripper opens and closes several times per
episode, and the arm and gripper channels, shifted apart, are both recovered exactly."""
from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from actsync_ros import audit, load
from actsync_ros.core.channels import label_shift_channels
from actsync_ros.sim.env import SimError
from actsync_ros.sim.generate import generate_dataset

ARM, GRIPPER = tuple(range(6)), (6,)


@pytest.fixture(scope="module")
def regrasp(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("regrasp") / "lift_regrasp.hdf5"
    report = generate_dataset("Lift", 4, out, seed=2, workers=2, progress=False, regrasps=3)
    return out, report


def test_regrasping_expert_opens_and_closes_several_times(regrasp):
    path, report = regrasp
    assert report["regrasps"] == 3 and report["n_demos"] == 4
    with h5py.File(path, "r") as f:
        for name in f["data"]:
            g = f["data"][name]
            cmd = g["actions"][:, 6]
            closes = int(np.sum((cmd[1:] > 0) & (cmd[:-1] < 0)))
            opens = int(np.sum((cmd[1:] < 0) & (cmd[:-1] > 0)))
            assert closes >= 4 and opens >= 3, name  # three re-grasps, then the final one
            assert 150 <= len(cmd) <= 400 and g["rewards"][-1] == 1.0
            width = g["obs/robot0_gripper_qpos"][:, 0] - g["obs/robot0_gripper_qpos"][:, 1]
            assert width.max() > 0.07 and width.min() < 0.05  # the fingers really open/close


@pytest.mark.parametrize("arm, grip", [(0, 0), (0, 3), (2, -2)])
def test_arm_and_gripper_shifted_apart_are_both_recovered_exactly(regrasp, arm, grip):
    corpus = load(regrasp[0])
    assert corpus.meta["channels"] == "arm=0-5:robot0_eef_pos;gripper=6:robot0_gripper_qpos"
    report = audit(label_shift_channels(corpus, {ARM: arm, GRIPPER: grip}))
    ch = {c["name"]: c for c in report.channels}
    assert (ch["arm"]["shift"], ch["gripper"]["shift"]) == (-arm, -grip)
    assert report.shift == -arm  # the top level is the arm's
    assert ch["gripper"]["decision"] != "abstain", ch["gripper"]["reasons"]


def test_regrasps_is_refused_where_it_does_not_apply(tmp_path):
    with pytest.raises(SimError, match="--regrasps is available for the Lift task only"):
        generate_dataset("Can", 1, tmp_path / "x.hdf5", progress=False, regrasps=2)
    with pytest.raises(SimError, match="--regrasps must be at least 0"):
        generate_dataset("Lift", 1, tmp_path / "x.hdf5", progress=False, regrasps=-1)
    assert not list(tmp_path.iterdir())
