"""robomimic's convention by replay, and forward kinematics of raw robosuite demos."""
from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

import actsync_ros
from actsync_ros.io import ReaderError
from actsync_ros.sim.generate import run_episode
from actsync_ros.sim.replay import read_raw_robosuite, replay_actions

HUMAN = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "robosuite-human-demos"
needs_human = pytest.mark.skipif(not HUMAN.is_dir(),
                                 reason=f"shared human demos not present at {HUMAN}")


def test_replay_from_states0_follows_next_observation() -> None:
    ep = run_episode("Lift", 0, seed=7)
    obs = ep.obs["robot0_eef_pos"]
    replayed = replay_actions("Lift", ep.states[0], ep.actions)["robot0_eef_pos"]
    n = len(obs) - 2
    err_t = np.abs(replayed[:n] - obs[:n]).mean()        # obs[t]: before the action
    err_next = np.abs(replayed[:n] - obs[1:n + 1]).mean()  # obs[t+1]: after it
    err_t2 = np.abs(replayed[:n] - obs[2:n + 2]).mean()
    assert err_next < 0.25 * min(err_t, err_t2)
    assert np.abs(replayed - ep.next_obs["robot0_eef_pos"]).max() < 2e-3


@needs_human
@pytest.mark.parametrize("name", ["lift", "door"])
def test_raw_human_demo_is_rebuilt_by_forward_kinematics(name: str) -> None:
    path = HUMAN / f"{name}.hdf5"
    corpus = read_raw_robosuite(path)
    with h5py.File(path, "r") as f:
        T = f["data/demo_1/actions"].shape[0]
    assert corpus.n_samples == T and corpus.period_s == pytest.approx(0.05)
    assert corpus.state_keys == ("robot0_eef_pos",)
    assert all(e.n_steps >= 60 for e in corpus.episodes)
    first, last = corpus.episodes[0], corpus.episodes[-1]
    assert first.states["robot0_eef_pos"].shape == (61, 3)  # T+1 where the next state exists
    assert last.states["robot0_eef_pos"].shape[0] == last.n_steps
    np.testing.assert_allclose(np.linalg.norm(first.states["robot0_eef_quat"], axis=1), 1.0)
    pos = np.concatenate([e.states["robot0_eef_pos"][: e.n_steps] for e in corpus.episodes])
    # the end effector moves smoothly over the table: no jumps between control steps
    assert np.abs(np.diff(pos, axis=0)).max() < 0.05
    assert 0.7 < pos[:, 2].min() and pos[:, 2].max() < 1.4


@needs_human
def test_raw_human_demo_whole_and_through_load() -> None:
    whole = read_raw_robosuite(HUMAN / "lift.hdf5", chunk=None)
    assert whole.n_episodes == 1 and whole.episodes[0].n_steps == 412
    via_load = actsync_ros.load(HUMAN / "lift.hdf5")
    assert via_load.n_episodes == 6 and via_load.episodes[0].session == "lift"


def test_raw_reader_refuses_files_without_env(tmp_path: Path) -> None:
    path = tmp_path / "raw.hdf5"
    with h5py.File(path, "w") as f:
        f.create_dataset("data/demo_1/states", data=np.zeros((5, 20)))
        f.create_dataset("data/demo_1/actions", data=np.zeros((5, 7)))
    with pytest.raises(ReaderError, match="no 'env' attribute"):
        read_raw_robosuite(path)
    with h5py.File(path, "a") as f:
        f["data"].attrs["env"] = "NoSuchEnv"
    with pytest.raises(ReaderError, match="cannot make environment 'NoSuchEnv'"):
        read_raw_robosuite(path)


def test_raw_reader_refuses_short_state_rows(tmp_path: Path) -> None:
    path = tmp_path / "raw.hdf5"
    with h5py.File(path, "w") as f:
        f.create_dataset("data/demo_1/states", data=np.zeros((5, 4)))
        f.create_dataset("data/demo_1/actions", data=np.zeros((5, 7)))
        f["data"].attrs["env"] = "Lift"
    with pytest.raises(ReaderError, match="demo_1/states has shape"):
        read_raw_robosuite(path)
