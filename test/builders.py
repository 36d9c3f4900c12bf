"""Small inputs with known content that several test modules build the same way."""
from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from actsync_ros.io.bags_write import BagWriter


def write_raw_robosuite(path: Path, T: int = 40,
                        mutate: Callable[[h5py.File], None] | None = None) -> Path:
    """A tiny raw robosuite file as collect_human_demonstrations.py writes it (one demo of
    ``T`` steps); ``mutate`` may damage it before it is closed."""
    rng = np.random.default_rng(0)
    states = np.zeros((T, 32))
    states[:, 0] = np.arange(T) * 0.05
    states[:, 1:8] = [0, 0.2, 0, -2.6, 0, 2.9, 0.78]
    states[:, 1:8] += np.cumsum(rng.normal(0, 0.01, (T, 7)), axis=0)
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        data.attrs["env"] = "Lift"
        data.attrs["env_info"] = json.dumps({"control_freq": 20})
        g = data.create_group("demo_1")
        g.attrs["model_file"] = "<mujoco model='x'/>"
        g.create_dataset("states", data=states)
        g.create_dataset("actions", data=rng.uniform(-1, 1, (T, 7)))
        if mutate is not None:
            mutate(f)
    return path


def target_episodes(n: int, lengths: tuple[int, int], seed: int = 0
                    ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """(states, actions) of ``n`` episodes of 3 joints that follow absolute position targets
    with no delay (s_t moves 60 % of the way to a_{t-1}); lengths drawn from ``lengths``."""
    rng = np.random.default_rng(seed)
    S, A = [], []
    for _ in range(n):
        T = int(rng.integers(*lengths))
        a = np.cumsum(rng.normal(0, 0.05, (T, 3)), axis=0)
        s = np.zeros_like(a)
        for t in range(1, T):
            s[t] = s[t - 1] + 0.6 * (a[t - 1] - s[t - 1])
        S.append(s)
        A.append(a)
    return S, A


def slow_arm_episodes(n: int, delay: int, seed: int = 0, dim: int = 7
                      ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """(states, actions) of ``n`` episodes at 30 fps of a slow position-controlled arm: the
    absolute targets are a smooth random walk with teleop jitter, and each joint moves a
    fixed share of the way toward the target it got ``delay`` frames ago, at most a few
    milliradians a frame (a first-order, rate-limited response), plus measurement noise."""
    rng = np.random.default_rng(seed)
    S, A = [], []
    for _ in range(n):
        T = int(rng.integers(300, 420))
        m = T + delay
        vel = np.zeros((m, dim))
        for t in range(1, m):
            vel[t] = 0.95 * vel[t - 1] + 0.001 * rng.normal(size=dim)
        a = np.cumsum(vel, axis=0) + 0.004 * rng.normal(size=(m, dim))
        s = np.zeros((m, dim))
        s[0] = a[0]
        for t in range(m - 1):
            s[t + 1] = s[t] + np.clip(0.08 * (a[max(0, t - delay)] - s[t]), -0.004, 0.004)
        s += rng.normal(0, 4e-4, s.shape)
        S.append(s[delay:].astype(np.float32))
        A.append(a[delay:].astype(np.float32))
    return S, A


def write_bag(path: Path, container: str, topics: Mapping[str, str],
              messages: Callable[[BagWriter], Iterable[tuple[Any, str, object]]],
              ns: bool = False) -> Path:
    """A new bag of ``topics`` (name -> type, declared in this order) in ``container`` that
    holds ``messages(writer)``: (log time, topic, message) written in log-time order (equal
    times keep their order). Log times are seconds, or integer nanoseconds with ``ns``."""
    with BagWriter(path, container) as w:
        for topic, typ in topics.items():
            w.add_topic(topic, typ)
        for t, topic, msg in sorted(messages(w), key=lambda m: m[0]):
            w.write(topic, int(t) if ns else int(round(t * 1e9)), msg)
    return path


def sample_bag(path: Path, container: str, topics: Mapping[str, str],
               samples: Iterable[tuple[Any, ...]], ns: bool = False) -> Path:
    """:func:`write_bag` of plain values: each sample (log time, topic, values[, header
    stamp]) becomes a message of the topic's type whose header stamp is the log time unless
    given (a headerless type ignores it)."""
    rows = list(samples)

    def messages(w: BagWriter) -> list[tuple[Any, str, object]]:
        out = []
        for t, topic, values, *stamp in rows:
            at = stamp[0] if stamp else t
            out.append((t, topic, w.message(topics[topic], int(at) if ns
                                            else int(round(at * 1e9)), values)))
        return out

    return write_bag(path, container, topics, messages, ns)
