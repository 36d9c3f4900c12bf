"""The robosuite environments the project generates demonstrations in, behind one small wrapper.

Everything here imports robosuite lazily, so importing this module is cheap. The environment is
the Panda with robosuite's default OSC_POSE delta controller at 20 Hz, a 400-step horizon, no
rendering and low-dimensional observations only; ``env_args`` is written into every generated
dataset in robomimic's layout so robomimic's ``EnvUtils`` (or ``robosuite.make(env_name,
**env_kwargs)``) rebuilds the same environment for rollouts.
"""
from __future__ import annotations

import copy
import logging
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.errors import CoreError
from .tasks import TASKS

__all__ = ["TASKS", "CONTROL_FREQ", "HORIZON", "OBS_KEYS", "SimError", "env_kwargs",
           "env_args", "make_env", "make_robosuite_env", "observation", "import_robosuite"]

#: task name on the command line -> robosuite environment name
CONTROL_FREQ = 20
HORIZON = 400
#: the low-dim observation keys every generated dataset holds (robomimic's names)
OBS_KEYS = ("robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos", "robot0_joint_pos",
            "robot0_joint_pos_cos", "robot0_joint_pos_sin", "object")


class SimError(CoreError):
    """The simulator could not be set up or asked for something it cannot do."""


def import_robosuite() -> Any:
    """robosuite, quietened, or a one-line error naming what to install."""
    # robosuite logs set-up advice (macros file, optional robot models) at import and on every
    # make; keep only its errors. A logger filter survives robosuite's own setLevel calls.
    logger = logging.getLogger("robosuite_logs")
    if not any(isinstance(f, _ErrorsOnly) for f in logger.filters):
        logger.addFilter(_ErrorsOnly())
    try:
        import robosuite
    except ImportError as err:
        raise SimError(f"robosuite is not available ({err}); install the sim extra: "
                       f"pip install 'actsync_ros[sim]'") from err
    return robosuite


class _ErrorsOnly(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return record.levelno >= logging.ERROR


def _controller_config() -> dict[str, Any]:
    import_robosuite()
    from robosuite.controllers import load_composite_controller_config

    cfg: dict[str, Any] = load_composite_controller_config(robot="Panda")
    return cfg


def task_env_name(task: str) -> str:
    if task in TASKS:
        return TASKS[task]
    if task in TASKS.values():
        return task
    raise SimError(f"unknown task {task!r}: choose one of {', '.join(TASKS)}")


def env_kwargs(task: str) -> dict[str, Any]:
    """The ``robosuite.make`` keyword arguments (JSON-serialisable) for a task."""
    task_env_name(task)
    return {
        "robots": ["Panda"],
        "controller_configs": _controller_config(),
        "has_renderer": False,
        "has_offscreen_renderer": False,
        "ignore_done": True,
        "use_object_obs": True,
        "use_camera_obs": False,
        "camera_depths": False,
        "control_freq": CONTROL_FREQ,
        "horizon": HORIZON,
        "reward_shaping": False,
        "lite_physics": True,
    }


def env_args(task: str) -> dict[str, Any]:
    """``data.attrs["env_args"]`` as robomimic writes it (type 1 = robosuite)."""
    robosuite = import_robosuite()
    return {"env_name": task_env_name(task), "env_version": robosuite.__version__, "type": 1,
            "env_kwargs": env_kwargs(task)}


def make_robosuite_env(env_name: str, seed: int | None = None,
                       overrides: Mapping[str, Any] | None = None) -> Any:
    """A robosuite environment of any name with the project's Panda settings."""
    robosuite = import_robosuite()
    kwargs = env_kwargs("Lift")
    kwargs.update(overrides or {})
    try:
        env = robosuite.make(env_name, seed=seed, **copy.deepcopy(kwargs))
    except Exception as err:  # robosuite raises bare Exception/AssertionError for bad names
        raise SimError(f"robosuite cannot make environment {env_name!r} with a Panda "
                       f"({err.__class__.__name__}: {err})") from err
    # robomimic activates these on every robosuite env it builds; do the same so the
    # generated observations match robomimic rollouts key for key
    for name in env.observation_names:
        if "joint_pos" in name or "eef_vel" in name:
            env.modify_observable(observable_name=name, attribute="active", modifier=True)
    return env


def make_env(task: str, seed: int | None = None) -> Any:
    """The robosuite environment for ``task`` (Lift, Can or Square), seeded."""
    return make_robosuite_env(task_env_name(task), seed=seed)


def observation(raw: Mapping[str, NDArray[Any]]) -> dict[str, NDArray[Any]]:
    """robosuite's observation dict reduced to the dataset's low-dim keys (robomimic names:
    ``object-state`` becomes ``object``)."""
    out = {}
    for k in OBS_KEYS:
        src = "object-state" if k == "object" else k
        out[k] = np.array(raw[src], dtype=np.float64)
    return out
