"""Synthetic teleoperation streams for the monitor tests: a hidden smooth operator action
drives an end effector; the logged command at control tick j is the action of tick j + lead.
Also the one-session monitor those tests drive without DDS."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from actsync_ros.monitor.config import parse_parameters
from actsync_ros.monitor.session import SessionMonitor

PERIOD = 0.05


class Event(NamedTuple):
    stamp: float       # header stamp, seconds (the pacing clock of the publisher)
    role: str          # "state" | "command"
    value: np.ndarray
    at: float | None = None   # publish time on the stamp clock, when it differs from stamp


def ou(rng: np.random.Generator, n: int, dim: int, theta: float = 0.15,
       sigma: float = 0.4) -> np.ndarray:
    x = np.zeros((n, dim))
    x[0] = rng.normal(size=dim) * 0.3
    for t in range(1, n):
        x[t] = x[t - 1] - theta * x[t - 1] + sigma * np.sqrt(theta) * rng.normal(size=dim)
    return np.clip(x, -1, 1)


def teleop(seed: int, seconds: float, lead: int | list[tuple[float, int]] = 0,
           noise: bool = False, state_per_step: int = 2, t0: float = 0.0) -> list[Event]:
    """Events sorted by stamp. ``lead`` may be a schedule [(from_s, lead), ...]; ``noise``
    replaces the commands by white noise unrelated to the motion."""
    rng = np.random.default_rng(seed)
    n = int(round(seconds / PERIOD))
    a = ou(rng, n + 20, 6)
    schedule = [(0.0, lead)] if isinstance(lead, int) else list(lead)
    p = np.array([0.4, 0.0, 1.0])
    out: list[Event] = []
    for j in range(n):
        t = t0 + j * PERIOD
        k = [lv for start, lv in schedule if j * PERIOD >= start][-1]
        step = 0.02 * np.tanh(1.5 * a[j, :3]) + rng.normal(0, 5e-5, 3)
        for i in range(state_per_step):
            out.append(Event(t + i * PERIOD / state_per_step, "state",
                             p + step * i / state_per_step))
        label = rng.normal(size=6) if noise else a[min(max(j + k, 0), len(a) - 1)]
        out.append(Event(t, "command", label.copy()))
        p = p + step
    out.sort(key=lambda e: (e.stamp, e.role != "state"))
    return out


def session_monitor(**extra: object) -> SessionMonitor:
    """Session "arm" (PoseStamped state on /s, TwistStamped commands on /c, 20 Hz), window
    8 s, shifts up to 8; ``extra`` overrides any parameter."""
    cfg = parse_parameters({"sessions": ["arm"], "arm.state_topic": "/s",
                            "arm.command_topic": "/c",
                            "arm.state_type": "geometry_msgs/msg/PoseStamped",
                            "arm.command_type": "geometry_msgs/msg/TwistStamped",
                            "arm.control_period_s": PERIOD, "window_s": 8.0, "max_shift": 8,
                            **extra})
    return SessionMonitor(cfg.sessions[0], cfg)
