"""Behaviour cloning: dataset loading from real HDF5, deterministic training, the policy."""
from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from actsync_ros.io import DemoRecord, write_demos
from actsync_ros.learn.bc import (BCBudget, Policy, load_bc_dataset, minibatch_indices,
                                  train_bc)
from actsync_ros.learn.errors import LearnError

ENV_ARGS = {"env_name": "Lift", "type": 1, "env_kwargs": {"control_freq": 20}}


def _demos(n: int = 3, T: int = 20, object_key: str = "object") -> list[DemoRecord]:
    rng = np.random.default_rng(0)
    out = []
    for _ in range(n):
        obs = {"robot0_eef_pos": rng.normal(size=(T, 3)),
               "robot0_eef_quat": rng.normal(size=(T, 4)),
               "robot0_gripper_qpos": rng.normal(size=(T, 2)),
               object_key: rng.normal(size=(T, 10))}
        out.append(DemoRecord(obs, obs, rng.uniform(-1, 1, size=(T, 7))))
    return out


def test_dataset_concatenates_the_low_dim_keys_in_order(tmp_path: Path) -> None:
    demos = _demos()
    write_demos(tmp_path / "d.hdf5", demos, ENV_ARGS)
    ds = load_bc_dataset(tmp_path / "d.hdf5")
    assert ds.task == "Lift" and ds.env_args == ENV_ARGS
    assert len(ds.obs) == 3 and ds.obs[0].shape == (20, 19)
    o = demos[1].obs
    want = np.concatenate([o["robot0_eef_pos"], o["robot0_eef_quat"], o["robot0_gripper_qpos"],
                           o["object"]], axis=1)
    np.testing.assert_allclose(ds.obs[1], want)
    np.testing.assert_allclose(ds.actions[2], demos[2].actions)
    assert len(ds.sha256) == 64


def test_dataset_accepts_robosuites_object_state_name(tmp_path: Path) -> None:
    write_demos(tmp_path / "d.hdf5", _demos(object_key="object-state"), ENV_ARGS)
    assert load_bc_dataset(tmp_path / "d.hdf5").obs[0].shape == (20, 19)


def test_dataset_without_env_args_is_refused(tmp_path: Path) -> None:
    write_demos(tmp_path / "d.hdf5", _demos(), ENV_ARGS)
    with h5py.File(tmp_path / "d.hdf5", "a") as f:
        del f["data"].attrs["env_args"]
    with pytest.raises(LearnError, match="no env_args attribute"):
        load_bc_dataset(tmp_path / "d.hdf5")


def test_dataset_with_bad_env_args_is_refused(tmp_path: Path) -> None:
    write_demos(tmp_path / "d.hdf5", _demos(), ENV_ARGS)
    with h5py.File(tmp_path / "d.hdf5", "a") as f:
        f["data"].attrs["env_args"] = "{not json"
    with pytest.raises(LearnError, match="not JSON"):
        load_bc_dataset(tmp_path / "d.hdf5")


def test_dataset_missing_an_observation_is_refused(tmp_path: Path) -> None:
    write_demos(tmp_path / "d.hdf5", _demos(object_key="cube_pos"), ENV_ARGS)
    with pytest.raises(LearnError, match="no obs/object"):
        load_bc_dataset(tmp_path / "d.hdf5")


def test_non_robomimic_file_is_refused(tmp_path: Path) -> None:
    with h5py.File(tmp_path / "x.hdf5", "w") as f:
        f.create_dataset("y", data=[1])
    with pytest.raises(LearnError, match="not a RoboMimic low-dim dataset"):
        load_bc_dataset(tmp_path / "x.hdf5")


def test_minibatch_order_is_seeded_and_visits_every_sample_each_epoch() -> None:
    a = minibatch_indices(10, steps=5, batch=4, seed=3)
    assert a.shape == (5, 4)
    np.testing.assert_array_equal(a, minibatch_indices(10, 5, 4, 3))
    assert sorted(a.ravel()[:10]) == list(range(10))
    assert not np.array_equal(a, minibatch_indices(10, 5, 4, 4))


def _linear_task(n: int = 400) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(1)
    x = rng.normal(size=(n, 5)) * [1, 10, 0.1, 1, 3] + 4
    w = rng.normal(size=(5, 2)) * 0.1
    return x, np.tanh((x - 4) / [1, 10, 0.1, 1, 3] @ w)


def test_training_fits_and_the_numpy_policy_reproduces_it(tmp_path: Path) -> None:
    x, y = _linear_task()
    budget = BCBudget(hidden=32, steps=400, batch=64, lr=3e-3)
    pol = train_bc(x, y, budget, seed=0)
    assert np.mean((pol.act(x) - y) ** 2) < 0.1 * np.var(y)
    assert pol.final_loss < 0.1 * np.var(y)
    pol.save(tmp_path / "p.npz")
    again = Policy.load(tmp_path / "p.npz")
    np.testing.assert_array_equal(again.act(x[:7]), pol.act(x[:7]))


def test_same_seed_same_data_gives_bit_identical_weights() -> None:
    x, y = _linear_task(100)
    budget = BCBudget(hidden=16, steps=50, batch=32)
    a, b, c = (train_bc(x, y, budget, seed=s) for s in (7, 7, 8))
    for wa, wb in zip(a.weights, b.weights):
        np.testing.assert_array_equal(wa, wb)
    assert not np.array_equal(a.weights[0], c.weights[0])


def test_policy_actions_are_clipped_to_the_action_range() -> None:
    pol = Policy((np.array([[100.0]], dtype=np.float32),), (np.zeros(1, np.float32),),
                 np.zeros(1), np.ones(1), 0.0)
    assert pol.act(np.array([5.0]))[0] == 1.0 and pol.act(np.array([-5.0]))[0] == -1.0


@pytest.mark.parametrize("field,value,msg", [("steps", 0, "steps must be a positive"),
                                             ("hidden", -1, "hidden must be a positive"),
                                             ("lr", 0.0, "lr must be > 0")])
def test_bad_budget_is_refused(field: str, value: float, msg: str) -> None:
    with pytest.raises(LearnError, match=msg):
        BCBudget(**{field: value})


def test_mismatched_training_arrays_are_refused() -> None:
    with pytest.raises(LearnError, match="matching"):
        train_bc(np.zeros((5, 3)), np.zeros((4, 2)), BCBudget(steps=1), seed=0)


def test_budget_round_trips_as_json() -> None:
    b = BCBudget(hidden=8)
    assert BCBudget(**json.loads(json.dumps(b.to_dict()))) == b
