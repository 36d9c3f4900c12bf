"""Replaying recorded episodes as live teleoperation streams into the monitor's session logic.

What `sim_teleop` publishes, without DDS: the end-effector position and the 6-D command of each
control step with the same stamp, a pause between episodes, the logged command leading the
state by ``lead`` control steps (``lead_at(t)`` may change it over time). `replay` feeds a
`SessionMonitor` and audits every ``audit_period_s`` of stream time; `change_alarms` lists the
"shift changed" alarms it raised. Used by `benchmarks/monitor_changes.py` and the tests.

`rehearse` is `actsync monitor-replay`: any input that `load` reads, its episodes cycled in
random orders for ``minutes`` of stream time, with a constant lead or a change of it, through
the same session logic and the node's own parameters, as fast as the audits run (no sleeping).
`summarize` gives the ``actsync.monitor_replay/1`` document: every audit's level and shown
shift, the audits per level, the level changes per hour, the time to the first correct WARN
and to ERROR after the change.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..io.hdf5_read import read_robomimic
from ..monitor.config import parse_parameters
from ..monitor.session import ERROR, SessionMonitor, run_audit

__all__ = ["PERIOD", "load_episodes", "teleop_stream", "replay", "change_alarms",
           "monitor_params", "corpus_episodes", "cycle_order", "rehearse", "summarize",
           "SCHEMA", "WARM_UP_S"]

SCHEMA = "actsync.monitor_replay/1"
#: audits before this much stream time are left out of the shown-shift counts
WARM_UP_S = 60.0

PERIOD = 0.05
Episode = tuple[np.ndarray, np.ndarray]          # (eef positions (T, 3), actions (T, 7))
Event = tuple[float, str, np.ndarray]            # (stamp, "state" | "command", value)


def load_episodes(path: str | Path) -> list[Episode]:
    """Each demo's end-effector positions (one row per action) and actions, read by the
    RoboMimic reader (so a malformed file is the same one-line ReaderError as for ``audit``)."""
    corpus = read_robomimic(Path(path), state_keys=("robot0_eef_pos",))
    return [(e.states["robot0_eef_pos"][:len(e.actions)], e.actions) for e in corpus.episodes]


def teleop_stream(episodes: Sequence[Episode], order: Sequence[int],
                  lead_at: Callable[[float], int], gap_s: float = 1.0,
                  period: float = PERIOD, width: int | None = 6
                  ) -> tuple[list[Event], list[float]]:
    """Events in stamp order and each episode's start stamp. The lead of an episode is
    ``lead_at(start)``; commands past the episode's end repeat its last action. ``width``:
    the command's first dimensions (6: sim_teleop's twist; None: all)."""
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
            out.append((t, "command", act[min(max(j + k, 0), n - 1), :width]))
            t += period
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


def corpus_episodes(corpus: Any) -> list[Episode]:
    """A loaded corpus's episodes as (state, actions): the state keys side by side, one row per
    control step."""
    out = []
    for e in corpus.episodes:
        n = len(e.actions)
        state = np.hstack([np.asarray(e.states[k], dtype=float).reshape(len(e.states[k]), -1)[:n]
                           for k in corpus.state_keys])
        out.append((state, np.asarray(e.actions, dtype=float).reshape(n, -1)))
    return out


def cycle_order(episodes: Sequence[Episode], seconds: float, period: float, gap_s: float,
                seed: int = 0) -> list[int]:
    """Episode indices, random orders one after another, until ``seconds`` of stream."""
    rng = np.random.default_rng(seed)
    order: list[int] = []
    t = 0.0
    while t < seconds:
        for i in rng.permutation(len(episodes)):
            order.append(int(i))
            t += len(episodes[i][1]) * period + gap_s
            if t >= seconds:
                break
    return order


def rehearse(episodes: Sequence[Episode], period: float, params: Mapping[str, Any], *,
             minutes: float, lead: int = 0, change_at: float | None = None,
             change_to: int | None = None, seed: int = 0, gap_s: float = 1.0
             ) -> tuple[list[dict[str, Any]], float | None]:
    """The audit rows of one rehearsal and the stamp where the changed lead began (the first
    episode starting at or after ``change_at``; None without a change)."""
    order = cycle_order(episodes, minutes * 60.0, period, gap_s, seed)

    def lead_at(t: float) -> int:
        return int(change_to) if change_at is not None and change_to is not None \
            and t >= change_at else lead

    events, starts = teleop_stream(episodes, order, lead_at, gap_s, period, None)
    switch = None if change_at is None else next((t for t in starts if t >= change_at), None)
    return replay(events, params), switch


def _number(text: Any, kind: type) -> Any:
    try:
        return kind(text)
    except (TypeError, ValueError):
        return None


def summarize(rows: Sequence[Mapping[str, Any]], *, lead: int = 0,
              switch: float | None = None, change_to: int | None = None) -> dict[str, Any]:
    """The ``actsync.monitor_replay/1`` document of one rehearsal's audit rows."""
    from ..monitor.session import LEVEL_NAMES

    audits = [{"t": float(r["t"]), "level": LEVEL_NAMES[r["level"]],
               "shift_frames": _number(r.get("shift_frames"), int),
               "confidence": _number(r.get("confidence"), float),
               "decision": r.get("decision", "none"), "message": r["message"]} for r in rows]
    levels: dict[str, int] = {}
    changes = 0
    for i, a in enumerate(audits):
        levels[a["level"]] = levels.get(a["level"], 0) + 1
        changes += i > 0 and a["level"] != audits[i - 1]["level"]
    hours = (audits[-1]["t"] / 3600.0) if audits else 0.0
    first_warn = next((a["t"] for a in audits if lead != 0 and a["level"] == "WARN"
                       and a["shift_frames"] == -lead and (switch is None or a["t"] < switch)),
                      None)
    error_after = None if switch is None else next(
        (a["t"] - switch for a in audits if a["t"] >= switch and a["level"] == "ERROR"), None)
    shifts: dict[str, int] = {}
    for a in audits:
        if a["t"] > WARM_UP_S and a["shift_frames"] is not None:
            key = str(a["shift_frames"])
            shifts[key] = shifts.get(key, 0) + 1
    summary = {"n_audits": len(audits), "levels": levels, "level_changes": int(changes),
               "level_changes_per_hour": round(changes / hours, 3) if hours > 0 else 0.0,
               "first_correct_warn_s": first_warn, "error_after_change_s": error_after,
               "shifts_after_warm_up": shifts, "stream_s": audits[-1]["t"] if audits else 0.0,
               "lead": lead, "change_at_s": switch, "change_to": change_to}
    return {"schema": SCHEMA, "audits": audits, "summary": summary}
