"""A replayed live stream that exercises every case of the window audit: a state stream 20
times the command rate with jittered stamps, dropped command ticks, a lead that changes, a
silence that splits the window, a publisher restart (an episode break) and stamps that jump
back (a reset). `outcomes` audits it every 2 s of stream time through one session's logic and
gives each audit's outcome as plain data (``audit_ms`` left out: it is a time, not a result).

``test/monitor/data/window_audits.json`` holds these outcomes as the monitor computed them
before the live window kept its grid between audits; ``test_window_audits.py`` checks the
monitor still gives them. Rewrite it (only for a change meant to move the results) with

    PYTHONPATH=. .venv/bin/python -m test.monitor.window_replay
"""
from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from actsync_ros.monitor.session import AuditOutcome, SessionMonitor, run_audit

from .streams import Event, session_monitor, teleop

GOLDEN = Path(__file__).with_name("data") / "window_audits.json"
AUDIT_EVERY_S = 2.0
#: the sessions replayed: the declared period, and the period inferred from the commands; one
#: held-out split per audit, as when the outcomes were recorded (the gridding they check is
#: the same for any ``n_splits``)
CASES: dict[str, dict[str, Any]] = {
    "declared": {"window_s": 12.0, "n_splits": 1},
    "inferred": {"window_s": 12.0, "arm.control_period_s": 0.0, "max_shift": 6, "n_splits": 1},
}


def segments() -> list[tuple[str, list[Event]]]:
    """(what happens before it, events) of each part of the stream, in order."""
    rng = np.random.default_rng(11)
    a = teleop(3, 20.0, lead=[(0.0, 2), (12.0, -1)], state_per_step=20)
    cmd = [e for e in a if e.role == "command"]
    dropped = {id(e) for e in cmd[5::37]}
    a = [e for e in a if id(e) not in dropped]
    b = teleop(4, 14.0, lead=2, state_per_step=20, t0=22.0)
    # state stamps jittered by up to a fifth of their interval (still in order)
    b = [e._replace(stamp=e.stamp + float(rng.uniform(-5e-4, 5e-4)))
         if e.role == "state" else e for e in b]
    b.sort(key=lambda e: (e.stamp, e.role != "state"))
    c = teleop(5, 12.0, lead=0, state_per_step=20, t0=1.0)      # stamps jump back: a reset
    return [("start", a), ("restart", b), ("none", c)]


def _plain(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    return x


def as_data(o: AuditOutcome) -> dict[str, Any]:
    """One outcome as JSON-able data, its audit time left out."""
    return _plain({"report": None if o.report is None else o.report.to_dict(),
                   "reason": o.reason, "n_blocks": o.n_blocks,
                   "window_samples": o.window_samples, "extra": o.extra,
                   "window_full": o.window_full, "first": o.first, "last": o.last})


def replay(mon: SessionMonitor, audit: Any = run_audit) -> list[tuple[AuditOutcome, Any]]:
    """Feed the stream to ``mon``, audit (``audit(job)``) every 2 s of stream time and apply
    each outcome; (outcome, status) per audit."""
    out = []
    clock = [AUDIT_EVERY_S]

    def once(now: float) -> None:
        job = mon.snapshot()
        if job is not None:
            o = audit(job)
            mon.apply(o, now)
            out.append((o, mon.status(now, now)))

    wall = 0.0
    for what, events in segments():
        if what == "restart":
            mon.publisher_restarted("command")
        clock[0] = events[0].stamp + AUDIT_EVERY_S
        for e in events:
            while e.stamp >= clock[0]:
                wall += AUDIT_EVERY_S
                once(wall)
                clock[0] += AUDIT_EVERY_S
            mon.ingest(e.role, e.stamp, e.value, e.stamp, wall)
        wall += AUDIT_EVERY_S
        once(wall)
    return out


def outcomes(case: str) -> list[dict[str, Any]]:
    return [as_data(o) for o, _ in replay(session_monitor(**CASES[case]))]


def main() -> int:
    GOLDEN.parent.mkdir(parents=True, exist_ok=True)
    doc = {case: outcomes(case) for case in CASES}
    GOLDEN.write_text(json.dumps(doc, indent=None, separators=(",", ":")) + "\n")
    print(f"{GOLDEN}: {', '.join(f'{k} {len(v)} audits' for k, v in doc.items())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
