"""A tiny real robosuite Lift dataset in RoboMimic layout (env_args built as robomimic does)."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from actsync_ros.io import DemoRecord, write_demos

from ..conftest import built_once

OBS = ("robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos", "object")


def lift_env_args() -> dict[str, Any]:
    """``data.attrs['env_args']`` for Lift the way robomimic serialises a robosuite env."""
    import robosuite
    from robosuite.controllers import load_composite_controller_config

    kwargs = {"robots": ["Panda"],
              "controller_configs": load_composite_controller_config(robot="Panda"),
              "has_renderer": False, "has_offscreen_renderer": False, "ignore_done": True,
              "use_object_obs": True, "use_camera_obs": False, "control_freq": 20,
              "horizon": 400, "reward_shaping": False}
    return {"env_name": "Lift", "env_version": robosuite.__version__, "type": 1,
            "env_kwargs": kwargs}


def record_lift_demos(n_demos: int, steps: int, seed: int) -> tuple[list[DemoRecord],
                                                                     dict[str, Any]]:
    """Smooth random-walk actions in a real Lift env: states respond to the actions, which is
    all a BC and audit smoke test needs (the policies are not expected to succeed)."""
    from actsync_ros.learn.rollout import make_env, reseed

    env_args = lift_env_args()
    env = make_env(env_args)
    rng = np.random.default_rng(seed)
    demos = []
    for i in range(n_demos):
        reseed(env, seed * 1000 + i)
        o = env.reset()
        obs: dict[str, list[np.ndarray]] = {k: [] for k in OBS}
        nxt: dict[str, list[np.ndarray]] = {k: [] for k in OBS}
        acts, a = [], np.zeros(7)
        for _ in range(steps):
            a = np.clip(0.85 * a + 0.35 * rng.normal(size=7), -1, 1)
            for k in OBS:
                obs[k].append(np.asarray(o["object-state" if k == "object" else k]))
            o, _, _, _ = env.step(a)
            for k in OBS:
                nxt[k].append(np.asarray(o["object-state" if k == "object" else k]))
            acts.append(a.copy())
        demos.append(DemoRecord({k: np.array(v) for k, v in obs.items()},
                                {k: np.array(v) for k, v in nxt.items()}, np.array(acts)))
    env.close()
    return demos, env_args


def _write_lift_tiny(folder: Path) -> None:
    demos, env_args = record_lift_demos(n_demos=12, steps=40, seed=5)
    write_demos(folder / "lift_tiny.hdf5", demos, env_args)


@pytest.fixture(scope="session")
def lift_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Twelve 40-step Lift demos recorded in robosuite, once per run (the learn modules that
    read it may run on different workers; none of them writes to it)."""
    return built_once(tmp_path_factory, "lift-tiny", _write_lift_tiny) / "lift_tiny.hdf5"
