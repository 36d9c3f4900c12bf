"""Replay and forward kinematics: observations for raw robosuite demonstrations.

robosuite's ``collect_human_demonstrations.py`` stores no observations, only the flattened
MuJoCo state ``[time, qpos..., qvel...]`` per step, the actions, and the MJCF of the scene
(``model_file``), which for old (1.0-era) files no longer loads. The arm's joint positions are
the first seven qpos entries (state columns 1..7) and the Panda's two finger joints follow
(columns 8..9), so the end-effector pose is rebuilt by forward kinematics of those joints
through robosuite's own Panda in a freshly made environment of the same name.
"""
from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.corpus import Corpus, Episode
from ..core.pseudo import cut_episode
from ..io.errors import ReaderError
from ..io.load import register_reader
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


def _read_raw_file(path: Path) -> tuple[str, float,
                                         list[tuple[str, NDArray[Any], NDArray[Any]]]]:
    """Check and read a raw robosuite file before the simulator starts: ``data.attrs["env"]``
    (text), ``env_info`` (JSON object; its control_freq a positive number), and per demo a group
    with ``states`` (T, D >= 10, finite), ``actions`` (T, d >= 1) and, when present, a text
    ``model_file`` attribute."""
    from ..io.hdf5_read import (attr_text, control_period, demo_names, has_member, json_attr,
                                member, numeric_array, open_hdf5, read_attr)

    where = str(path)
    with open_hdf5(path) as f:
        if not has_member(f, "data", where):
            raise ReaderError(f"{where}: HDF5 file has no 'data' group (not a robosuite demo)")
        data = member(f, "data", "group", where)
        env_raw = read_attr(data, "env", f"{where}: data")
        if env_raw is None:
            raise ReaderError(f"{where}: data has no 'env' attribute; cannot tell which "
                              f"robosuite environment recorded it")
        env_name = attr_text(env_raw, f"{where}: data attribute env").strip()
        if not env_name or len(env_name) > 200 or not env_name.isprintable():
            raise ReaderError(f"{where}: data attribute env is not an environment name: "
                              f"{env_name[:40]!r}")
        info = json_attr(data, "env_info", f"{where}: data")
        period = 1.0 / 20.0  # robosuite's default control rate
        if info is not None and "control_freq" in info:
            period = control_period(info["control_freq"], f"{where}: env_info")
        names = demo_names(data, f"{where}: data")
        if not names:
            raise ReaderError(f"{where}: 'data' holds no demo_N groups")
        raw = []
        for name in names:
            base = f"{where}: data/{name}"
            g = member(data, name, "group", f"{where}: data")
            model = read_attr(g, "model_file", base)
            if model is not None:
                attr_text(model, f"{base}: attribute model_file")
            arrays = {}
            for key in ("states", "actions"):
                if not has_member(g, key, base):
                    raise ReaderError(f"{base} has no '{key}' dataset")
                arrays[key] = numeric_array(member(g, key, "dataset", base), f"{base}/{key}",
                                            ndim=(2,))
            states, actions = arrays["states"], arrays["actions"]
            if states.shape[1] < FINGER_COLUMNS.stop or states.shape[0] == 0:
                raise ReaderError(f"{base}/states has shape {states.shape}; want (T, D) with "
                                  f"T >= 1 and D >= {FINGER_COLUMNS.stop} "
                                  f"([time, qpos..., qvel...])")
            if actions.shape[0] != states.shape[0] or actions.shape[1] == 0:
                raise ReaderError(f"{base} has {states.shape[0]} states but actions of shape "
                                  f"{actions.shape}; want one action row per state")
            if not np.isfinite(states[:, :FINGER_COLUMNS.stop]).all():
                raise ReaderError(f"{base}/states: time or joint positions contain NaN or "
                                  f"inf values")
            raw.append((name, states, actions))
            if len(raw) > 1 and actions.shape[1] != raw[0][2].shape[1]:
                raise ReaderError(f"{base}/actions has {actions.shape[1]} columns, the first "
                                  f"demo has {raw[0][2].shape[1]}")
    return env_name, period, raw


def read_raw_robosuite(path: str | Path, session: str | None = None,
                       chunk: int | None = DEFAULT_CHUNK) -> Corpus:
    """Read a raw robosuite ``demo.hdf5`` into a corpus, rebuilding ``robot0_eef_pos``,
    ``robot0_eef_quat`` and ``robot0_gripper_qpos`` by forward kinematics.

    With 7-D actions (OSC_POSE deltas and the gripper), ``meta["channels"]`` names the arm
    (dims 0-5, the end effector) and the gripper (dim 6, the finger joints) as channels.

    Demos longer than ``chunk`` steps are cut into contiguous pseudo-episodes of ``chunk`` steps
    (the remainder joins the last one), so even a file with one long demo can be split into
    training and held-out episodes; ``chunk=None`` keeps whole demos. A pseudo-episode that is
    followed by another gets T+1 states (its last state is the next one's first); the final one
    has T states, because the raw format stores the state before each action only.
    """
    path = Path(path)
    if chunk is not None and chunk < 2:
        raise ReaderError(f"chunk must be at least 2 steps or None, got {chunk}")
    env_name, freq, raw = _read_raw_file(path)
    try:
        fk = ForwardKinematics(env_name)
    except SimError as err:
        first = " ".join(str(err).split())[:300]  # robosuite's messages can span lines
        raise ReaderError(f"{path}: {first}") from err
    episodes = []
    with fk:
        for name, states, actions in raw:
            pos, quat = fk(states[:, ARM_COLUMNS])
            grip = states[:, FINGER_COLUMNS]
            times = states[:, 0]
            whole = Episode(states={"robot0_eef_pos": pos, "robot0_eef_quat": quat,
                                    "robot0_gripper_qpos": grip},
                            actions=actions, episode_id=name, session=session or path.stem,
                            timestamps=times.copy())
            bounds = [a for a, _ in _chunks(actions.shape[0], chunk)] + [actions.shape[0]]
            episodes.extend(cut_episode(whole, bounds))
    meta: dict[str, Any] = {"format": "robosuite-raw", "env_name": env_name, "chunk": chunk}
    if episodes and episodes[0].actions.shape[1] == 7:  # OSC_POSE arm deltas and the gripper
        meta["channels"] = "arm=0-5:robot0_eef_pos;gripper=6:robot0_gripper_qpos"
    return Corpus(tuple(episodes), ("robot0_eef_pos",), freq, (str(path),), meta)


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


def _read_raw_input(path: Path, session: str | None = None) -> Corpus:
    try:
        return read_raw_robosuite(path, session=session)
    except ImportError as err:  # robosuite or mujoco missing
        raise ReaderError(f"{path}: raw robosuite demos need the simulator adapter "
                          f"(pip install 'actsync_ros[sim]'): {err}") from err


register_reader("robosuite-raw", _read_raw_input)
