"""Replay and forward kinematics: observations for raw robosuite demonstrations.

robosuite's ``collect_human_demonstrations.py`` stores no observations, only the flattened
MuJoCo state ``[time, qpos..., qvel...]`` per step, the actions, and the MJCF of the scene
(``model_file``), which for old (1.0-era) files no longer loads. The arm's joint positions are
the first seven qpos entries (state columns 1..7) and the Panda's two finger joints follow
(columns 8..9), so the end-effector pose is rebuilt by forward kinematics of those joints
through robosuite's own Panda in a freshly made environment of the same name.
"""
from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.corpus import Corpus, Episode
from ..io.errors import ReaderError
from .env import SimError, make_robosuite_env

__all__ = ["read_raw_robosuite", "ForwardKinematics", "replay_actions", "reset_to_state",
           "DEFAULT_CHUNK"]

#: default pseudo-episode length for long raw demos (a single demo cannot be split 70/30)
DEFAULT_CHUNK = 60
ARM_COLUMNS = slice(1, 8)
FINGER_COLUMNS = slice(8, 10)


class ForwardKinematics:
    """End-effector pose of robosuite's Panda for given arm joint positions."""

    def __init__(self, env_name: str) -> None:
        self.env_name = env_name
        self._env = make_robosuite_env(env_name)
        self._env.reset()
        self._robot = self._env.robots[0]

    def close(self) -> None:
        self._env.close()

    def __enter__(self) -> ForwardKinematics:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __call__(self, joints: NDArray[Any]) -> tuple[NDArray[Any], NDArray[Any]]:
        """(positions (T, 3), quaternions xyzw (T, 4)) for joint rows (T, 7). The quaternion is
        the end-effector body's, as robosuite's ``robot0_eef_quat`` observation reports it."""
        import mujoco

        sim = self._env.sim
        model, data = sim.model._model, sim.data._data
        idx = list(self._robot._ref_joint_pos_indexes)
        site = self._robot.eef_site_id["right"]
        body = sim.model.body_name2id(self._robot.robot_model.eef_name["right"])
        joints = np.asarray(joints, dtype=np.float64)
        if joints.ndim != 2 or joints.shape[1] != len(idx):
            raise SimError(f"forward kinematics needs (T, {len(idx)}) joint rows, "
                           f"got {joints.shape}")
        pos = np.empty((joints.shape[0], 3))
        quat = np.empty((joints.shape[0], 4))
        for t, q in enumerate(joints):
            data.qpos[idx] = q
            mujoco.mj_kinematics(model, data)
            pos[t] = data.site_xpos[site]
            w, x, y, z = data.xquat[body]
            quat[t] = (x, y, z, w)
        return pos, quat


def _chunks(T: int, chunk: int | None) -> Iterator[tuple[int, int]]:
    """Contiguous [a, b) step ranges of ``chunk`` steps; a shorter remainder joins the last."""
    if chunk is None or T <= chunk:
        yield 0, T
        return
    starts = list(range(0, T - chunk + 1, chunk))
    for i, a in enumerate(starts):
        yield a, (T if i == len(starts) - 1 else a + chunk)


def _attr_text(value: Any) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)


def read_raw_robosuite(path: str | Path, session: str | None = None,
                       chunk: int | None = DEFAULT_CHUNK) -> Corpus:
    """Read a raw robosuite ``demo.hdf5`` into a corpus, rebuilding ``robot0_eef_pos``,
    ``robot0_eef_quat`` and ``robot0_gripper_qpos`` by forward kinematics.

    Demos longer than ``chunk`` steps are cut into contiguous pseudo-episodes of ``chunk`` steps
    (the remainder joins the last one), so even a file with one long demo can be split into
    training and held-out episodes; ``chunk=None`` keeps whole demos. A pseudo-episode that is
    followed by another gets T+1 states (its last state is the next one's first); the final one
    has T states, because the raw format stores the state before each action only.
    """
    from ..io.robomimic import demo_names, open_hdf5

    path = Path(path)
    if chunk is not None and chunk < 2:
        raise ReaderError(f"chunk must be at least 2 steps or None, got {chunk}")
    with open_hdf5(path) as f:
        if "data" not in f:
            raise ReaderError(f"{path}: HDF5 file has no 'data' group (not a robosuite demo)")
        data = f["data"]
        env_name = data.attrs.get("env")
        if env_name is None:
            raise ReaderError(f"{path}: data has no 'env' attribute; cannot tell which robosuite "
                              f"environment recorded it")
        env_name = _attr_text(env_name)
        freq = 20.0
        if "env_info" in data.attrs:
            try:
                info = json.loads(_attr_text(data.attrs["env_info"]))
                freq = float(info.get("control_freq", freq))
            except (ValueError, TypeError, AttributeError) as err:
                raise ReaderError(f"{path}: env_info is not valid JSON ({err})") from err
        names = demo_names(data)
        if not names:
            raise ReaderError(f"{path}: 'data' holds no demo_N groups")
        raw = []
        for name in names:
            g = data[name]
            for key in ("states", "actions"):
                if key not in g:
                    raise ReaderError(f"{path}: {name} has no '{key}' dataset")
            states = np.asarray(g["states"][()], dtype=np.float64)
            actions = np.asarray(g["actions"][()], dtype=np.float64)
            if states.ndim != 2 or states.shape[1] < FINGER_COLUMNS.stop:
                raise ReaderError(f"{path}: {name}/states has shape {states.shape}; want (T, D) "
                                  f"with D >= {FINGER_COLUMNS.stop} ([time, qpos..., qvel...])")
            if actions.ndim != 2 or actions.shape[0] != states.shape[0]:
                raise ReaderError(f"{path}: {name} has {states.shape[0]} states but actions of "
                                  f"shape {actions.shape}")
            raw.append((name, states, actions))
    try:
        fk = ForwardKinematics(env_name)
    except SimError as err:
        raise ReaderError(f"{path}: {err}") from err
    episodes = []
    with fk:
        for name, states, actions in raw:
            pos, quat = fk(states[:, ARM_COLUMNS])
            grip = states[:, FINGER_COLUMNS]
            times = states[:, 0]
            T = actions.shape[0]
            for a, b in _chunks(T, chunk):
                end = min(b + 1, T)  # one more state when the next step's state is recorded
                eid = name if (a, b) == (0, T) else f"{name}[{a}:{b}]"
                episodes.append(Episode(
                    states={"robot0_eef_pos": pos[a:end], "robot0_eef_quat": quat[a:end],
                            "robot0_gripper_qpos": grip[a:end]},
                    actions=actions[a:b], episode_id=eid,
                    session=session or path.stem, timestamps=times[a:b].copy()))
    return Corpus(tuple(episodes), ("robot0_eef_pos",), 1.0 / freq, (str(path),),
                  {"format": "robosuite-raw", "env_name": env_name, "chunk": chunk})


def reset_to_state(env: Any, state: NDArray[Any]) -> None:
    """Set a flattened MuJoCo state and re-anchor the controllers to it.

    robosuite's OSC keeps the joint configuration it was reset in as the posture its null-space
    torques pull toward; that configuration is not part of the MuJoCo state, so after
    ``set_state_from_flattened`` alone a replay drifts by millimetres per step. A demo's
    ``states[0]`` is the configuration its controller was reset in, so anchoring there makes the
    replay follow the recording to a fraction of a millimetre.
    """
    env.sim.set_state_from_flattened(np.asarray(state, dtype=np.float64))
    env.sim.forward()
    for robot in env.robots:
        for ctrl in robot.composite_controller.part_controllers.values():
            if hasattr(ctrl, "initial_joint"):
                ctrl.update(force=True)
                ctrl.initial_joint = np.array(ctrl.joint_pos)
                if hasattr(ctrl, "reset_goal"):
                    ctrl.reset_goal()


def replay_actions(task_or_env: str, initial_state: NDArray[Any], actions: NDArray[Any],
                   ) -> dict[str, NDArray[Any]]:
    """Reset an environment to a flattened MuJoCo state and step the given actions; returns the
    observations after each action (T rows per key). Used to check robomimic's convention."""
    from .env import make_env, observation, task_env_name

    try:
        env = make_env(task_or_env)
    except SimError:
        env = make_robosuite_env(task_env_name(task_or_env))
    try:
        env.reset()
        reset_to_state(env, initial_state)
        rows: dict[str, list[NDArray[Any]]] = {}
        for a in np.asarray(actions, dtype=np.float64):
            raw, _, _, _ = env.step(a)
            for k, v in observation(raw).items():
                rows.setdefault(k, []).append(v)
        return {k: np.stack(v) for k, v in rows.items()}
    finally:
        env.close()
