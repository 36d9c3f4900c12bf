"""A bag recorder around the scripted expert: robosuite demonstrations as a ROS 2 bag with the
topics a real robot logs, including a known command-stamp latency (the logging defect).

Topics (all stamps in one clock; demos are separated by ``gap_s`` of silence):

- ``/robot0/eef_pose`` ``geometry_msgs/PoseStamped`` and ``/robot0/joint_states``,
  ``/robot0/gripper_joint_states`` ``sensor_msgs/JointState`` and ``/object/state``
  ``std_msgs/Float64MultiArray`` at ``state_hz`` (default 100 Hz). robosuite observes once per
  20 Hz control step; the samples at each control tick are the simulator's values and the ones
  between ticks are linear interpolations of the two neighbouring ticks.
- ``/robot0/cmd`` ``geometry_msgs/TwistStamped`` (the OSC_POSE delta, action[0:6]) and
  ``/robot0/gripper_cmd`` ``std_msgs/Float64`` (action[6]) at 20 Hz, stamped and logged
  ``latency_s`` after the control tick they were applied at.
- ``/sim/state`` ``std_msgs/Float64MultiArray``: the flattened MuJoCo state at each tick.
- ``/actsync/recording`` ``std_msgs/String``: JSON with robomimic ``env_args`` and the ``bags``
  settings that map these topics to robomimic observation keys, so ``actsync convert BAG``
  needs no flags.
"""
from __future__ import annotations

import json
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["RecordedDemo", "RecordResult", "record_sim", "TOPICS", "recording_config"]

TOPICS = {
    "/robot0/eef_pose": "geometry_msgs/msg/PoseStamped",
    "/robot0/joint_states": "sensor_msgs/msg/JointState",
    "/robot0/gripper_joint_states": "sensor_msgs/msg/JointState",
    "/object/state": "std_msgs/msg/Float64MultiArray",
    "/robot0/cmd": "geometry_msgs/msg/TwistStamped",
    "/robot0/gripper_cmd": "std_msgs/msg/Float64",
    "/sim/state": "std_msgs/msg/Float64MultiArray",
    "/actsync/recording": "std_msgs/msg/String",
}
_T0_NS = 1_700_000_000 * 1_000_000_000  # the recording's first tick (an ordinary wall time)


def recording_config() -> dict[str, Any]:
    """The ``bags`` settings stored in the bag: topics -> robomimic observation keys."""
    return {
        "state": [{"topic": "/robot0/eef_pose", "field": "position", "key": "robot0_eef_pos"}],
        "obs": [
            {"topic": "/robot0/eef_pose", "field": "orientation", "key": "robot0_eef_quat"},
            {"topic": "/robot0/joint_states", "field": "position", "key": "robot0_joint_pos"},
            {"topic": "/robot0/gripper_joint_states", "field": "position",
             "key": "robot0_gripper_qpos"},
            {"topic": "/object/state", "field": "data", "key": "object"},
        ],
        "action": {"topic": "/robot0/cmd", "field": "linear+angular"},
        "gripper": {"topic": "/robot0/gripper_cmd", "field": "data"},
        "sim_state_topic": "/sim/state",
    }


@dataclass(frozen=True)
class RecordedDemo:
    """What the expert really did (the oracle): per-step actions and MuJoCo states."""

    seed: int
    actions: np.ndarray  # (T, 7) applied at tick t
    states: np.ndarray   # (T, d) before action t
    success: bool


@dataclass(frozen=True)
class RecordResult:
    path: Path
    demos: tuple[RecordedDemo, ...]
    attempts: int
    latency_s: float
    period_s: float


def _interp_rows(a: np.ndarray, b: np.ndarray, sub: int) -> Iterator[tuple[float, np.ndarray]]:
    for s in range(sub):
        f = s / sub
        yield f, a + f * (b - a)


def _episode_messages(w: Any, steps: list[dict[str, Any]], t0_ns: int, period_ns: int,
                      sub: int, latency_ns: int) -> list[tuple[int, str, Any]]:
    """All messages of one demo as (log time ns, topic, message)."""
    out: list[tuple[int, str, Any]] = []
    obs = [s["obs"] for s in steps] + [steps[-1]["next_obs"]]
    n = len(steps)
    njoint = len(obs[0]["robot0_joint_pos"])
    jnames = [f"robot0_joint{i + 1}" for i in range(njoint)]
    gnames = ["robot0_finger_joint1", "robot0_finger_joint2"]
    for j in range(n + 1):
        tick = t0_ns + j * period_ns
        out.append((tick, "/sim/state", w.message("std_msgs/msg/Float64MultiArray", tick,
                                                  steps[min(j, n - 1)]["state"]
                                                  if j < n else steps[-1]["next_state"])))
        ahead = obs[min(j + 1, n)]
        for f, pos in _interp_rows(obs[j]["robot0_eef_pos"], ahead["robot0_eef_pos"],
                                   1 if j == n else sub):
            ns = tick + int(round(f * period_ns))
            q0, q1 = obs[j]["robot0_eef_quat"], ahead["robot0_eef_quat"]
            q = q0 + f * (q1 - q0)
            q = q / np.linalg.norm(q) if f else q0
            jp = obs[j]["robot0_joint_pos"] + f * (ahead["robot0_joint_pos"]
                                                   - obs[j]["robot0_joint_pos"])
            gp = obs[j]["robot0_gripper_qpos"] + f * (ahead["robot0_gripper_qpos"]
                                                      - obs[j]["robot0_gripper_qpos"])
            ob = obs[j]["object"] + f * (ahead["object"] - obs[j]["object"])
            out.append((ns, "/robot0/eef_pose",
                        w.message("geometry_msgs/msg/PoseStamped", ns, np.r_[pos, q])))
            out.append((ns, "/robot0/joint_states",
                        w.message("sensor_msgs/msg/JointState", ns, jp, names=jnames)))
            out.append((ns, "/robot0/gripper_joint_states",
                        w.message("sensor_msgs/msg/JointState", ns, gp, names=gnames)))
            out.append((ns, "/object/state",
                        w.message("std_msgs/msg/Float64MultiArray", ns, ob)))
        if j < n:
            a = steps[j]["action"]
            late = tick + latency_ns
            out.append((late, "/robot0/cmd", w.message("geometry_msgs/msg/TwistStamped", late,
                                                       a[:6])))
            out.append((late, "/robot0/gripper_cmd",
                        w.message("std_msgs/msg/Float64", late, a[6:7])))
    out.sort(key=lambda m: m[0])
    return out


class _Progress:
    """Progress on stderr: a bar on a terminal, else a line at the start and per tenth of
    the demos (so a long run in a log or a pipe is not silent, and a test is not flooded)."""

    def __init__(self, total: int, task: str, enabled: bool) -> None:
        self.total, self.task, self.enabled = total, task, enabled
        self.bar: Any = None
        if not enabled:
            return
        if sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="demo", desc=f"record-sim {task}",
                            file=sys.stderr, leave=False)
        else:
            print(f"actsync record-sim: recording {total} {task} demo(s) with the scripted "
                  f"expert", file=sys.stderr, flush=True)

    def update(self, done: int, attempts: int) -> None:
        if self.bar is not None:
            self.bar.update(1)
        elif self.enabled and (done * 10 // self.total > (done - 1) * 10 // self.total):
            print(f"actsync record-sim: {done}/{self.total} demos recorded "
                  f"({attempts} attempts)", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def record_sim(task: str, n_demos: int, out: Path | str, latency_s: float = 0.0, seed: int = 0,
               container: str = "mcap", state_hz: float = 100.0, gap_s: float = 2.0,
               max_attempts: int | None = None, progress: bool = True) -> RecordResult:
    """Drive the scripted expert until ``n_demos`` successful demos are recorded (failed
    attempts are not written) and write them as one bag at ``out`` (atomically)."""
    from ..io.bags_write import BagWriter
    from .env import CONTROL_FREQ, SimError, env_args, make_env
    from .generate import episode_seed, iter_expert_episode

    if n_demos < 1:
        raise SimError(f"--demos must be at least 1, got {n_demos}")
    period_ns = int(round(1e9 / CONTROL_FREQ))
    sub = int(round(state_hz / CONTROL_FREQ))
    if sub < 1 or abs(sub * CONTROL_FREQ - state_hz) > 1e-6:
        raise SimError(f"--state-hz must be a multiple of the {CONTROL_FREQ} Hz control rate, "
                       f"got {state_hz}")
    latency_ns = int(round(latency_s * 1e9))
    limit = max_attempts or 3 * n_demos
    bar = _Progress(n_demos, task, progress)
    demos: list[RecordedDemo] = []
    attempts = 0
    t0 = _T0_NS
    env = make_env(task, seed=seed)
    try:
        with BagWriter(Path(out), container) as w:
            for topic, typ in TOPICS.items():
                w.add_topic(topic, typ)
            info = {"tool": "actsync record-sim", "task": task, "latency_s": latency_s,
                    "seed": seed, "env_args": env_args(task), "bags": recording_config()}
            w.write("/actsync/recording", t0 - period_ns, w.string(json.dumps(info)))
            while len(demos) < n_demos and attempts < limit:
                ep_seed = episode_seed(seed, attempts)
                attempts += 1
                steps: list[dict[str, Any]] = []
                for st in iter_expert_episode(task, ep_seed, env=env):
                    steps.append(dict(st))
                if not steps or not steps[-1]["success"]:
                    continue
                steps[-1]["next_state"] = np.array(env.sim.get_state().flatten())
                for log_ns, topic, msg in _episode_messages(w, steps, t0, period_ns, sub,
                                                            latency_ns):
                    w.write(topic, log_ns, msg)
                demos.append(RecordedDemo(ep_seed, np.stack([s["action"] for s in steps]),
                                          np.stack([s["state"] for s in steps]), True))
                bar.update(len(demos), attempts)
                t0 += (len(steps) + 1) * period_ns + int(round(gap_s * 1e9))
            if len(demos) < n_demos:
                raise SimError(f"the expert succeeded in {len(demos)} of {attempts} attempts, "
                               f"fewer than the {n_demos} demos asked for; nothing written")
    finally:
        bar.close()
        env.close()
    return RecordResult(Path(out), tuple(demos), attempts, latency_s, period_ns * 1e-9)
