"""Scripted generation: robomimic-layout files that robomimic itself loads and rebuilds."""
from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from actsync_ros.sim.env import OBS_KEYS, SimError
from actsync_ros.sim.generate import POST_SUCCESS_STEPS, generate_dataset, iter_expert_episode


@pytest.fixture(scope="module")
def lift_file(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("gen") / "lift.hdf5"
    report = generate_dataset("Lift", 4, out, seed=5, workers=1, progress=False)
    return out, report


def test_generated_file_has_robomimic_layout(lift_file: tuple[Path, dict]) -> None:
    path, report = lift_file
    assert report["n_demos"] == 4 and 0 < report["success_rate"] <= 1
    assert report["demos_per_min"] > 0 and report["episode_length"]["median"] > 20
    with h5py.File(path, "r") as f:
        data = f["data"]
        assert sorted(data.keys()) == ["demo_0", "demo_1", "demo_2", "demo_3"]
        env_args = json.loads(data.attrs["env_args"])
        assert env_args["env_name"] == "Lift" and env_args["type"] == 1
        assert env_args["env_kwargs"]["control_freq"] == 20
        assert env_args["env_kwargs"]["controller_configs"]["body_parts"]["right"]["type"] \
            == "OSC_POSE"
        total = 0
        for name in data:
            g = data[name]
            T = g["actions"].shape[0]
            total += T
            assert g["actions"].shape == (T, 7) and np.abs(g["actions"][()]).max() <= 1.0
            assert set(g["obs"].keys()) == set(OBS_KEYS) == set(g["next_obs"].keys())
            np.testing.assert_array_equal(g["obs/robot0_eef_pos"][1:],
                                          g["next_obs/robot0_eef_pos"][:-1])
            assert g["states"].shape[0] == T
            rewards = g["rewards"][()]
            assert rewards[-1] == 1.0 and rewards.sum() >= POST_SUCCESS_STEPS
            assert list(g["dones"][()]) == [0] * (T - 1) + [1]
        assert data.attrs["total"] == total
        assert len(f["mask/train"]) + len(f["mask/valid"]) == 4


def test_sequence_dataset_loads_generated_file(lift_file: tuple[Path, dict]) -> None:
    import robomimic.utils.obs_utils as ObsUtils
    from robomimic.utils.dataset import SequenceDataset

    keys = ("robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos", "object")
    ObsUtils.initialize_obs_utils_with_obs_specs({"obs": {"low_dim": list(keys)}})
    ds = SequenceDataset(
        hdf5_path=str(lift_file[0]), obs_keys=keys, dataset_keys=("actions", "rewards", "dones"),
        load_next_obs=True, frame_stack=1, seq_length=1, pad_frame_stack=True,
        pad_seq_length=True, get_pad_mask=False, goal_mode=None, hdf5_cache_mode=None,
        hdf5_use_swmr=False, hdf5_normalize_obs=False, filter_by_attribute=None)
    assert len(ds) == lift_file[1]["n_samples"]
    item = ds[0]
    assert item["actions"].shape == (1, 7)
    assert item["obs"]["robot0_eef_pos"].shape == (1, 3)
    assert item["next_obs"]["object"].shape[-1] == 10


def test_env_args_rebuild_the_environment(lift_file: tuple[Path, dict]) -> None:
    # robomimic 0.3.0's EnvRobosuite imports mujoco_py, which robosuite 1.5 no longer uses, so
    # the environment is rebuilt the way it does it: robosuite.make(env_name, **env_kwargs)
    import robosuite

    with h5py.File(lift_file[0], "r") as f:
        meta = json.loads(f["data"].attrs["env_args"])
        state0 = f["data/demo_0/states"][0]
        obs0 = f["data/demo_0/obs/robot0_eef_pos"][0]
    env = robosuite.make(meta["env_name"], **meta["env_kwargs"])
    env.reset()
    env.sim.set_state_from_flattened(state0)
    env.sim.forward()
    obs = env._get_observations(force_update=True)
    np.testing.assert_allclose(obs["robot0_eef_pos"], obs0, atol=1e-9)
    env.close()


def test_episode_stops_fifteen_steps_after_success() -> None:
    steps = list(iter_expert_episode("Lift", seed=3))
    succ = [s["success"] for s in steps]
    first = succ.index(True)
    assert len(steps) == first + POST_SUCCESS_STEPS + 1
    assert [s["time"] for s in steps[:3]] == pytest.approx([0.0, 0.05, 0.1])
    s0 = steps[0]
    assert s0["action"].shape == (7,) and s0["state"].ndim == 1
    assert set(s0["obs"]) == set(OBS_KEYS)


def test_same_seed_same_episode_with_fresh_or_reused_env() -> None:
    from actsync_ros.sim.env import make_env

    env = make_env("Lift")
    list(iter_expert_episode("Lift", seed=1, env=env))
    reused = [s["action"] for s in iter_expert_episode("Lift", seed=2, env=env)]
    fresh = [s["action"] for s in iter_expert_episode("Lift", seed=2)]
    np.testing.assert_array_equal(np.stack(reused), np.stack(fresh))


@pytest.mark.parametrize("task", ["Can", "Square"])
def test_pick_and_place_experts_succeed(task: str, tmp_path: Path) -> None:
    report = generate_dataset(task, 1, tmp_path / f"{task}.hdf5", seed=0, progress=False)
    assert report["n_demos"] == 1 and report["attempts"] <= 4


def test_unknown_task_and_bad_counts_are_refused(tmp_path: Path) -> None:
    with pytest.raises(SimError, match="unknown task 'Stack'"):
        generate_dataset("Stack", 1, tmp_path / "x.hdf5", progress=False)
    with pytest.raises(SimError, match="--demos must be at least 1"):
        generate_dataset("Lift", 0, tmp_path / "x.hdf5", progress=False)
    assert not (tmp_path / "x.hdf5").exists()
