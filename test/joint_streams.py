"""A 7-joint arm under absolute JointState targets whose JointState state names 9 joints (the
arm in another order, the two fingers last), for the bag and live-node tests of named
dimensions. The arm moves toward the target it received, at the state's rate; the command
of tick j is stamped ``latency`` control periods late (the repair shift is +latency)."""
from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

PERIOD = 0.05
ARM = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGERS = ("panda_finger_joint1", "panda_finger_joint2")
#: the state's order: the arm joints shuffled, the fingers last
STATE_JOINTS = (ARM[2], ARM[0], ARM[1], ARM[6], ARM[4], ARM[3], ARM[5], *FINGERS)
JOINT_STATE = "sensor_msgs/msg/JointState"


class JointMsg(NamedTuple):
    stamp: float                 # header stamp, seconds
    role: str                    # "state" | "command"
    names: tuple[str, ...]
    value: np.ndarray


def _walk(rng: np.random.Generator, n: int, dim: int) -> np.ndarray:
    x = np.zeros((n, dim))
    v = np.zeros(dim)
    for t in range(1, n):
        v = 0.95 * v + 0.6 * np.sqrt(0.05) * rng.normal(size=dim)
        x[t] = x[t - 1] + 0.02 * np.clip(v, -1, 1)
    return x


def joint_streams(seed: int, latency: int, n_ep: int = 24, sub: int = 5,
                  steps: tuple[int, int] = (160, 220), t0: float = 100.0,
                  pause: float = 2.0) -> list[JointMsg]:
    """Episodes of ``steps`` control ticks (``sub`` state samples per tick) separated by
    ``pause`` seconds, sorted by stamp."""
    rng = np.random.default_rng(seed)
    out: list[JointMsg] = []
    where = [STATE_JOINTS.index(j) for j in ARM]
    for _ in range(n_ep):
        n = int(rng.integers(*steps))
        target = _walk(rng, n * sub, len(ARM))
        q = target[0].copy()
        full = np.full(len(STATE_JOINTS), 0.04)
        for i in range(n * sub):
            full[where] = q + rng.normal(0, 2e-5, len(ARM))
            out.append(JointMsg(t0 + i * PERIOD / sub, "state", STATE_JOINTS, full.copy()))
            q = q + 0.35 / sub * (target[i] - q)
        for j in range(n):
            out.append(JointMsg(t0 + (j + latency) * PERIOD, "command", ARM,
                                target[j * sub].copy()))
        t0 += n * PERIOD + pause
    out.sort(key=lambda m: (m.stamp, m.role != "state"))
    return out


def write_joint_bag(path, container: str, msgs: Sequence[JointMsg],  # type: ignore[no-untyped-def]
                    state_topic: str = "/robot/joint_states",
                    command_topic: str = "/robot/joint_targets", velocity: bool = False):
    """The messages as a bag (``BagWriter`` containers); ``velocity``: the commands carry
    their values in ``velocity`` and leave ``position`` empty."""
    import dataclasses

    from .builders import write_bag

    topic = {"state": state_topic, "command": command_topic}

    def messages(w):  # type: ignore[no-untyped-def]
        for m in msgs:
            msg = w.message(JOINT_STATE, int(round(m.stamp * 1e9)), m.value, names=m.names)
            if velocity and m.role == "command":
                msg = dataclasses.replace(msg, position=np.empty(0), velocity=msg.position)
            yield m.stamp, topic[m.role], msg

    return write_bag(path, container, {state_topic: JOINT_STATE, command_topic: JOINT_STATE},
                     messages)
