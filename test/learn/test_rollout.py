"""Rollouts in a real robosuite Lift environment rebuilt from env_args."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from actsync_ros.learn.bc import Policy, load_bc_dataset
from actsync_ros.learn.errors import LearnError
from actsync_ros.learn.rollout import RolloutPool, env_features, make_env, reseed, rollout

from .conftest import lift_env_args


@pytest.fixture(scope="module")
def env():  # type: ignore[no-untyped-def]
    e = make_env(lift_env_args())
    yield e
    e.close()


def _still_policy(dim: int) -> Policy:
    """Always outputs zero motion with the gripper open: never lifts the cube."""
    w = np.zeros((7, dim), dtype=np.float32)
    b = np.zeros(7, dtype=np.float32)
    b[6] = -1.0
    return Policy((w,), (b,), np.zeros(dim), np.ones(dim), 0.0)


def test_an_env_seed_fixes_the_scene(env) -> None:  # type: ignore[no-untyped-def]
    def start(seed: int) -> np.ndarray:
        reseed(env, seed)
        return env_features(env.reset())

    a, b, a2 = start(11), start(12), start(11)
    np.testing.assert_array_equal(a, a2)
    assert not np.allclose(a[9:12], b[9:12])  # the cube sits elsewhere


def test_features_match_the_dataset_layout(env, lift_file: Path) -> None:  # type: ignore[no-untyped-def]
    ds = load_bc_dataset(lift_file)
    reseed(env, 0)
    assert env_features(env.reset(), ds.obs_keys).shape == (ds.obs[0].shape[1],)


def test_a_failing_policy_runs_the_whole_horizon(env) -> None:  # type: ignore[no-untyped-def]
    r = rollout(env, _still_policy(19), env_seed=3, horizon=15)
    assert (r.env_seed, r.success, r.steps) == (3, False, 15)


def test_the_step_hook_sees_every_step_in_order(env) -> None:  # type: ignore[no-untyped-def]
    seen: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    r = rollout(env, _still_policy(19), env_seed=3, horizon=6,
                on_step=lambda o, a, n: seen.append((env_features(o), a, env_features(n))))
    assert r.steps == len(seen) == 6 and all(a[6] == -1.0 for _, a, _ in seen)
    for (_, _, after), (before, _, _) in zip(seen, seen[1:]):
        np.testing.assert_array_equal(after, before)  # each step starts where the last ended


def test_parallel_rollouts_equal_serial_ones(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    pol = Policy((rng.normal(size=(7, 19)).astype(np.float32) * 0.3,),
                 (np.zeros(7, np.float32),), np.zeros(19), np.ones(19), 0.0)
    pol.save(tmp_path / "p.npz")
    seeds = [5, 6, 7]
    with RolloutPool(lift_env_args(), horizon=12, workers=1) as pool:
        serial = sorted(pool.run(tmp_path / "p.npz", seeds))
    with RolloutPool(lift_env_args(), horizon=12, workers=2) as pool:
        parallel = sorted(pool.run(tmp_path / "p.npz", seeds))
    assert serial == parallel and [r.env_seed for r in serial] == seeds


def test_unknown_environment_is_one_clear_error() -> None:
    with pytest.raises(LearnError, match="robosuite could not build 'NoSuchTask'"):
        make_env({"env_name": "NoSuchTask", "type": 1, "env_kwargs": {"robots": ["Panda"]}})


def test_non_robosuite_env_args_are_refused() -> None:
    with pytest.raises(LearnError, match="not a robosuite environment"):
        make_env({"env_name": "Lift", "type": 2, "env_kwargs": {}})


def test_missing_observation_is_named() -> None:
    with pytest.raises(LearnError, match="no observation 'object'"):
        env_features({"robot0_eef_pos": np.zeros(3)}, ("robot0_eef_pos", "object"))


def test_zero_workers_is_refused() -> None:
    with pytest.raises(LearnError, match="workers must be >= 1"):
        RolloutPool(lift_env_args(), horizon=5, workers=0)
