"""Synthetic corpora with known timing: smooth (autocorrelated) operator commands drive a
simulated end effector. Used by tests, the demo and benchmarks when no simulator is wanted."""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .corpus import Corpus, Episode
from .design import make_rng

__all__ = ["synthetic_corpus"]


def _smooth_commands(rng: np.random.Generator, n: int, dim: int, rho: float
                     ) -> NDArray[np.float64]:
    """AR(1) commands with stationary unit-ish scale, clipped to the [-1, 1] action box."""
    x = np.empty((n, dim))
    x[0] = rng.normal(size=dim) * 0.5
    innov = rng.normal(size=(n, dim)) * 0.5 * np.sqrt(1 - rho * rho)
    for t in range(1, n):
        x[t] = rho * x[t - 1] + innov[t]
    return np.clip(x, -1.0, 1.0)


def synthetic_corpus(n_episodes: int = 150, seed: int = 0, min_len: int = 90,
                     max_len: int = 160, rho: float = 0.9, lag: float = 0.0,
                     noise: float = 2e-4, session: str = "default",
                     period_s: float = 0.05) -> Corpus:
    """``n_episodes`` demonstrations of a 7-D delta-pose + gripper command stream.

    The end effector moves by a saturating gain of the position command, through a first-order
    response with coefficient ``lag`` (0 = immediate); the gripper follows its open/close command
    with a lag. Actions are correctly aligned (the audit's answer is shift 0).
    """
    rng = make_rng(seed, 7)
    eps = []
    for i in range(n_episodes):
        T = int(rng.integers(min_len, max_len + 1))
        a = _smooth_commands(rng, T, 7, rho)
        a[:, 3:6] *= 0.3
        close_at = int(rng.integers(T // 4, 3 * T // 4))
        a[:, 6] = np.where(np.arange(T) < close_at, -1.0, 1.0)
        pos = np.empty((T + 1, 3))
        pos[0] = np.array([0.0, 0.0, 0.9]) + rng.uniform(-0.1, 0.1, 3)
        grip = np.empty((T + 1, 2))
        grip[0] = [0.04, -0.04]
        vel = np.zeros(3)
        for t in range(T):
            step = 0.02 * np.tanh(1.5 * a[t, :3])
            vel = lag * vel + (1 - lag) * step
            pos[t + 1] = pos[t] + vel + rng.normal(0.0, noise, 3)
            target = 0.0 if a[t, 6] > 0 else 0.04
            g = grip[t, 0] + 0.3 * (target - grip[t, 0])
            grip[t + 1] = [g, -g]
        quat = np.tile([1.0, 0.0, 0.0, 0.0], (T + 1, 1))
        eps.append(Episode(states={"robot0_eef_pos": pos, "robot0_gripper_qpos": grip,
                                   "robot0_eef_quat": quat},
                           actions=a, episode_id=f"demo_{i}", session=session))
    return Corpus(tuple(eps), ("robot0_eef_pos",), period_s, ())
