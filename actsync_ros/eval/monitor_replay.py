"""Replaying RoboMimic episodes as live teleoperation streams into the monitor's session logic.

What `sim_teleop` publishes, without DDS: the end-effector position and the 6-D command of each
control step with the same stamp, a pause between episodes, the logged command leading the
state by ``lead`` control steps (``lead_at(t)`` may change it over time). `replay` feeds a
`SessionMonitor` and audits every ``audit_period_s`` of stream time; `change_alarms` lists the
"shift changed" alarms it raised. Used by `benchmarks/monitor_changes.py` and the tests.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ..monitor.config import parse_parameters
from ..monitor.session import ERROR, SessionMonitor, run_audit

__all__ = ["PERIOD", "load_episodes", "teleop_stream", "replay", "change_alarms",
           "monitor_params"]

PERIOD = 0.05
Episode = tuple[np.ndarray, np.ndarray]          # (eef positions (T, 3), actions (T, 7))
Event = tuple[float, str, np.ndarray]            # (stamp, "state" | "command", value)


def load_episodes(path: str | Path) -> list[Episode]:
    with h5py.File(path, "r") as f:
        data = f["data"]
        names = sorted(data, key=lambda k: int(k.split("_")[-1]))
        return [(data[k]["obs"]["robot0_eef_pos"][()], data[k]["actions"][()])
                for k in names]


def teleop_stream(episodes: Sequence[Episode], order: Sequence[int],
                  lead_at: Callable[[float], int], gap_s: float = 1.0
                  ) -> tuple[list[Event], list[float]]:
    """Events in stamp order and each episode's start stamp. The lead of an episode is
    ``lead_at(start)``; commands past the episode's end repeat its last action."""
    out: list[Event] = []
    starts = []
    t = 0.0
    for i in order:
        pos, act = episodes[i]
        starts.append(t)
        k = lead_at(t)
        n = len(act)
        for j in range(n):
            out.append((t, "state", pos[j]))
            out.append((t, "command", act[min(max(j + k, 0), n - 1), :6]))
            t += PERIOD
        t += gap_s
    return out, starts


def monitor_params(**overrides: Any) -> dict[str, Any]:
    """One session "arm" on sim_teleop's topics; the rest as config/monitor.yaml."""
    params: dict[str, Any] = {"sessions": ["arm"], "arm.state_topic": "/sim/eef_pose",
                              "arm.state_type": "geometry_msgs/msg/PoseStamped",
                              "arm.command_topic": "/sim/cmd",
                              "arm.command_type": "geometry_msgs/msg/TwistStamped",
                              "arm.control_period_s": PERIOD, "window_s": 30.0,
                              "audit_period_s": 2.0, "max_shift": 10, "tau": 0.10}
    params.update(overrides)
    return params


def replay(events: Sequence[Event], params: Mapping[str, Any]) -> list[dict[str, Any]]:
    """One row per audit: the diagnostic values, then time, level (int) and message."""
    cfg = parse_parameters(params)
    mon = SessionMonitor(cfg.sessions[0], cfg)
    every = cfg.audit_period_s
    next_audit = every
    rows = []

    def audit() -> None:
        job = mon.snapshot()
        outcome = None if job is None else run_audit(job)
        if outcome is not None:
            mon.apply(outcome, next_audit)
        res = mon.status(next_audit, next_audit)
        row = {**res.values, "t": next_audit, "level": res.level, "message": res.message}
        if outcome is not None and outcome.report is not None:
            row["scores"] = [(s.shift, s.score) for s in outcome.report.scores]
            row["full"] = outcome.window_full
        rows.append(row)

    for stamp, role, value in events:
        while stamp >= next_audit:
            audit()
            next_audit += every
        mon.ingest(role, stamp, np.asarray(value, dtype=float), stamp, stamp)
    audit()
    return rows


def change_alarms(rows: Sequence[Mapping[str, Any]]) -> list[tuple[float, str]]:
    """(time, "shift changed from X to Y") for each new change alarm."""
    out = []
    last = ""
    for r in rows:
        if r["level"] == ERROR and "shift changed" in r["message"]:
            text = r["message"].split(";")[0]
            if text != last:
                out.append((r["t"], text))
            last = text
        else:
            last = ""
    return out
