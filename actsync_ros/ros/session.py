"""One monitored session: its two buffers, its counters and its verdict over time.

No rclpy here: the node feeds :meth:`SessionMonitor.ingest` from its callbacks and calls
:meth:`SessionMonitor.evaluate` from the audit thread; tests and the benchmark can drive it
directly. Levels use the ``diagnostic_msgs/DiagnosticStatus`` numbers.
"""
from __future__ import annotations

import time
from collections import Counter, deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..core import AuditReport, CoreError, audit
from .buffers import RingBuffer
from .config import MonitorConfig, SessionConfig
from .window import window_corpus

__all__ = ["OK", "WARN", "ERROR", "STALE", "SessionMonitor", "SessionResult", "Counters",
           "cross_check", "describe"]

OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}
CONFIDENT = ("clean", "repair", "inspect")
FloatArray = NDArray[np.float64]


@dataclass
class Counters:
    """Per-stream message counts; written by the callback thread, read by the audit thread."""
    received: int = 0
    accepted: int = 0
    empty: int = 0
    non_finite: int = 0
    wrong_length: int = 0
    out_of_order: int = 0
    receive_stamped: int = 0       # accepted with the receive time (no header / zero stamp)


class SessionResult(NamedTuple):
    name: str
    level: int
    message: str
    values: dict[str, str]
    report: dict[str, Any] | None       # the JSON report of this evaluation's audit, if any


@dataclass
class _Verdict:
    report: AuditReport | None = None
    audit_ms: float = 0.0
    n_blocks: int = 0
    window_samples: int = 0
    reason: str = ""
    last_confident: int | None = None    # the confirmed confident shift
    votes: deque[tuple[float, int, bool]] = field(default_factory=deque)  # (wall, shift, full)
    final: bool = False                  # confirmed by full windows: a change now is an ERROR
    settled: str = ""                    # what the first full window corrected, if anything
    change: str = ""
    changed_at: float = -np.inf
    seen: tuple[int, int] = (-1, -1)     # accepted counts the last verdict was computed on
    extra: dict[str, Any] = field(default_factory=dict)


def describe(report: AuditReport) -> str:
    """The human line for one audit."""
    r, conf = report.shift, report.confidence
    ms = "" if report.shift_s is None else f" ({abs(report.shift_s) * 1000:.0f} ms)"
    frames = f"{abs(r)} frame{'s' if abs(r) != 1 else ''}{ms}"
    reason = report.reasons[0] if report.reasons else ""
    if report.decision == "clean":
        return f"aligned: no shift between commands and state, confidence {conf:.2f}"
    if report.decision in ("repair", "inspect"):
        way = "lead" if r < 0 else "lag"
        return (f"commands {way} the state by {frames}, confidence {conf:.2f}: "
                f"repair before training")
    if report.decision == "warn":
        return f"weak estimate {r:+d} frames: {reason}"
    return f"abstain: {reason}"


class SessionMonitor:
    def __init__(self, session: SessionConfig, config: MonitorConfig) -> None:
        self.session = session
        self.config = config
        cap = config.buffer_capacity
        self.state = RingBuffer(cap, config.window_s)
        self.command = RingBuffer(cap, config.window_s)
        self.counts = {"state": Counters(), "command": Counters()}
        self.last_receive = {"state": -np.inf, "command": -np.inf}
        self.resets = 0
        self.first_stamp = np.inf          # oldest command stamp since start or the last reset
        self._verdict = _Verdict()

    # ---- callback side: cheap, never raises on bad data ------------------------------------
    def ingest(self, role: str, stamp: float | None, x: FloatArray, receive_time: float,
               wall_time: float) -> bool:
        """Validate and buffer one message of ``role`` ("state" or "command"); False if skipped."""
        c = self.counts[role]
        buf = self.state if role == "state" else self.command
        c.received += 1
        if x.size == 0:
            c.empty += 1
            return False
        if buf.width is not None and x.size != buf.width:
            c.wrong_length += 1
            return False
        if not np.all(np.isfinite(x)):
            c.non_finite += 1
            return False
        if stamp is None:
            stamp = receive_time
            c.receive_stamped += 1
        if stamp <= buf.newest:
            if stamp < buf.newest - self.config.backjump_s:
                self.reset()          # bag loop, sim-time restart: start a fresh window
            else:
                c.out_of_order += 1
                return False
        buf.append(stamp, x)
        if role == "command" and stamp < self.first_stamp:
            self.first_stamp = stamp
        c.accepted += 1
        self.last_receive[role] = wall_time
        return True

    @property
    def last_confident(self) -> int | None:
        """The confirmed confident shift (None before the first one)."""
        return self._verdict.last_confident

    def reset(self) -> None:
        self.state.clear()
        self.command.clear()
        self.first_stamp = np.inf
        self.resets += 1
        # stamps went back: the votes' clock is gone, and the window grows again from empty
        self._verdict.votes.clear()
        self._verdict.final = False

    @property
    def window_full(self) -> bool:
        """True once the commands span the whole window (data has started to slide out)."""
        return self.command.newest - self.first_stamp >= self.config.window_s

    # ---- audit side --------------------------------------------------------------------------
    def _audit(self) -> None:
        v = self._verdict
        cut = max(self.state.newest, self.command.newest) - self.config.window_s
        t_s, x_s = self.state.window(cut)
        t_c, x_c = self.command.window(cut)
        t0 = time.perf_counter()
        period = self.session.control_period_s
        if period <= 0 and len(t_c) > 1:
            period = float(np.median(np.diff(t_c)))
        block = self.config.blocks_for(period) if period > 0 else 4 * self.config.max_shift
        w = window_corpus(t_s, x_s, t_c, x_c, period_s=period, block_steps=block,
                          min_blocks=self.config.min_blocks,
                          gap_factor=self.config.gap_factor, session=self.session.name,
                          min_run_steps=min(block, 3 * self.config.max_shift))
        v.n_blocks, v.window_samples = w.n_blocks, w.n_steps
        v.extra = {"period_s": w.period_s, "block_steps": block, "state_samples": len(t_s),
                   "command_samples": len(t_c),
                   "window_span_s": float(t_c[-1] - t_c[0]) if len(t_c) > 1 else 0.0}
        if w.corpus is None:
            v.report, v.reason = None, w.reason
            v.audit_ms = (time.perf_counter() - t0) * 1000
            return
        try:
            v.report = audit(w.corpus, config=self.config.audit_config_for(self.session))
            v.reason = ""
        except CoreError as err:          # e.g. a window the core refuses: say why, carry on
            v.report, v.reason = None, f"audit refused the window: {err}"
        v.audit_ms = (time.perf_counter() - t0) * 1000

    def _confirm(self, r: int, wall_time: float) -> None:
        """Confident audits vote on the shift over the last ``vote_s`` seconds. A shift is
        confirmed when it holds a strict majority of those votes and at least
        ``change_confirm`` of them. Audits too weak to decide do not vote.

        Successive windows overlap almost entirely, so one wrong estimate on a short window
        tends to repeat for an audit or two: "N in a row" then confirms it and raises a false
        change, whereas a majority over a window has to be outvoted by fresh data.

        Until the votes of full windows alone confirm it, the confirmed shift is provisional:
        while the window grows, each audit sees the data of the earlier ones plus more, and a
        new majority is the estimate settling with more data (short windows of 20 Hz arm data
        are biased by a frame), not the logging changing. Once final, a new confirmed shift is
        a change and raises ERROR. Votes are kept on the data clock (the newest command
        stamp), like the window itself."""
        v = self._verdict
        now = self.command.newest           # the data clock, like the window (replays at x2)
        v.votes.append((now, r, self.window_full))
        while v.votes and v.votes[0][0] < now - self.config.vote_s:
            v.votes.popleft()
        best, confirmed = self._majority([s for _, s, _ in v.votes])
        if confirmed and best != v.last_confident:
            if v.last_confident is not None:
                if v.final:
                    v.change = f"shift changed from {v.last_confident:+d} to {best:+d}"
                    v.changed_at = wall_time
                    v.settled = ""
                else:
                    v.settled = f"moved from {v.last_confident:+d} to {best:+d} with more data"
            v.last_confident = best
        if confirmed and not v.final:  # final once full windows alone confirm it too
            full_best, full_confirmed = self._majority([s for _, s, full in v.votes if full])
            v.final = full_confirmed and full_best == best

    def _majority(self, shifts: list[int]) -> tuple[int, bool]:
        """The most frequent shift, and whether it holds a strict majority of ``shifts`` and
        at least ``change_confirm`` of them."""
        if not shifts:
            return 0, False
        (best, n), = Counter(shifts).most_common(1)
        return best, n >= self.config.change_confirm and 2 * n > len(shifts)

    def evaluate(self, wall_time: float, stamp: float) -> SessionResult:
        """Audit the current window (when new data arrived) and turn it into a status."""
        v = self._verdict
        cfg = self.config
        seen = (self.counts["state"].accepted, self.counts["command"].accepted)
        fresh = seen != v.seen
        if fresh:
            v.seen = seen
            self._audit()
            if v.report is not None and v.report.decision in CONFIDENT:
                self._confirm(v.report.shift, wall_time)
        values = self._values()
        report_json = None
        if v.report is not None:
            level, message = (OK if v.report.decision == "clean" else WARN), describe(v.report)
            if fresh:
                report_json = v.report.to_dict()
        elif v.reason:
            level, message = WARN, v.reason
        else:
            level, message = STALE, "no data yet"
        if wall_time - v.changed_at < cfg.hold_s:
            level, message = ERROR, f"{v.change}; now: {message}"
        silent = [role for role in ("state", "command")
                  if wall_time - self.last_receive[role] > cfg.stale_s]
        if silent:
            topics = {"state": self.session.state_topic, "command": self.session.command_topic}
            if all(np.isinf(self.last_receive[r]) for r in silent):
                what = "no messages yet on " + ", ".join(topics[r] for r in silent)
            else:
                ago = min(wall_time - self.last_receive[r] for r in silent)
                what = (f"no messages on {', '.join(topics[r] for r in silent)} for "
                        f"{ago:.1f} s")
            level, message = STALE, what if v.report is None else f"{what}; last: {message}"
        values["level"] = LEVEL_NAMES[level]
        if report_json is not None:
            report_json.update(session=self.session.name, stamp=stamp, level=LEVEL_NAMES[level],
                               message=message, audit_ms=round(v.audit_ms, 3),
                               window_samples=v.window_samples, blocks=v.n_blocks)
        return SessionResult(self.session.name, level, message, values, report_json)

    def _values(self) -> dict[str, str]:
        v = self._verdict
        rep = v.report
        out: dict[str, Any] = {
            "shift_frames": "n/a" if rep is None else rep.shift,
            "shift_s": "n/a" if rep is None or rep.shift_s is None else rep.shift_s,
            "confidence": "n/a" if rep is None else round(rep.confidence, 4),
            "decision": "none" if rep is None else rep.decision,
            "window_samples": v.window_samples,
            "blocks": v.n_blocks,
            "audit_ms": round(v.audit_ms, 2),
            "last_confident_shift": "none" if v.last_confident is None else v.last_confident,
            "last_confident_final": v.final,
            "resets": self.resets,
            "state_topic": self.session.state_topic,
            "command_topic": self.session.command_topic,
            "buffer_drops": self.state.dropped + self.command.dropped,
        }
        if rep is not None and rep.reasons:
            out["reason"] = rep.reasons[0]
        if v.settled:
            out["last_confident_note"] = v.settled
        out.update(v.extra)
        for role, c in self.counts.items():
            for k, n in vars(c).items():
                out[f"{role}_{k}"] = n
            out[f"{role}_stamp_source"] = (
                "none" if c.accepted == 0 else "header" if c.receive_stamped == 0
                else "receive" if c.receive_stamped == c.accepted else "mixed")
        return {k: str(val) for k, val in out.items()}


def cross_check(results: Sequence[SessionResult], sessions: Sequence[SessionConfig],
                monitors: Sequence[SessionMonitor]) -> list[SessionResult]:
    """Sessions sharing a ``robot`` must agree on their confident shifts, else all go ERROR."""
    groups: dict[str, list[int]] = {}
    for i, s in enumerate(sessions):
        if s.robot:
            groups.setdefault(s.robot, []).append(i)
    out = list(results)
    for robot, idx in groups.items():
        shifts = {i: monitors[i].last_confident for i in idx}
        known = {i: r for i, r in shifts.items() if r is not None}
        if len(set(known.values())) > 1:
            text = ", ".join(f"{sessions[i].name} {r:+d}" for i, r in known.items())
            for i in known:
                res = out[i]
                if res.level == STALE:
                    continue
                vals = dict(res.values, level="ERROR")
                out[i] = res._replace(level=ERROR, values=vals, message=(
                    f"sessions of robot {robot} disagree ({text}); {res.message}"))
    return out
