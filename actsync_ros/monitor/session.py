"""One monitored session: its two buffers, its counters and its verdict over time.

No rclpy here. The node feeds :meth:`SessionMonitor.ingest` from its callbacks (append-only).
An audit is three steps, so that the heavy middle one can run in a worker process
(``monitor/worker.py``): :meth:`SessionMonitor.snapshot` copies the window out of the buffers
into an :class:`AuditJob`, :func:`run_audit` grids it and runs the core audit (pure, picklable
in and out), and :meth:`SessionMonitor.apply` feeds the outcome to the change detector.
:meth:`SessionMonitor.status` turns the verdict into a status; :meth:`SessionMonitor.evaluate`
does all of it in-process (tests, the offline replay). Levels use the
``diagnostic_msgs/DiagnosticStatus`` numbers.
"""
from __future__ import annotations

import dataclasses
import math
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..core import AuditConfig, AuditReport, CoreError, Corpus, Episode, audit
from ..core.joints import in_order, named_corpus
from ..io.msgtypes import MSG_TYPES, field_of
from .accumulate import Accumulated, EvidenceAccumulator, Persistent
from .buffers import RingBuffer
from .change import ShiftChangeDetector, Step
from .config import MonitorConfig, SessionConfig
from .values import report_values
from .window import STATE_KEY, window_corpus

__all__ = ["OK", "WARN", "ERROR", "STALE", "LEVEL_NAMES", "SessionMonitor", "SessionResult",
           "Counters", "AuditJob", "AuditOutcome", "run_audit", "cross_check", "describe",
           "change_message"]

OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}
CONFIDENT = ("clean", "repair", "inspect")
#: header-stamp latencies kept per stream for the median and p95
LATENCY_SAMPLES = 2048
#: the accumulated evidence's flat-curve verdict (the commands do not drive the state)
FLAT = "flat"
#: header stamps this far ahead of the receive clock (median, s) mean a wrong stamp clock
AHEAD_S = 0.05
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
    restarts: int = 0              # the publisher restarted (a new episode began)
    no_clock: int = 0              # no header and no time yet (use_sim_time before /clock)


class SessionResult(NamedTuple):
    name: str
    level: int
    message: str
    values: dict[str, str]
    report: dict[str, Any] | None       # the JSON report of this evaluation's audit, if any


class AuditJob(NamedTuple):
    """One window to audit: copies of the buffered streams and how to grid them."""
    session: str
    t_state: FloatArray
    x_state: FloatArray
    t_command: FloatArray
    x_command: FloatArray
    breaks: tuple[float, ...]      # command stamps where a new episode began (publisher restart)
    period_s: float                # the declared control period (0 = infer)
    config: AuditConfig
    block_steps_auto: int          # 0 = MonitorConfig.blocks_for(period)
    window_s: float
    min_blocks: int
    gap_factor: float
    window_full: bool
    subframe_n: int = 1            # >1: re-grid a fast state stream at 1/subframe_n frame
    state_names: tuple[str, ...] | None = None    # what each value is (JointState ``name``,
    command_names: tuple[str, ...] | None = None  # or the table's ``position.x``, ...)
    named_joints: bool = False     # the names come from the messages (report the match)
    velocity: bool = False         # the commands are velocities (JointState ``velocity``)


class AuditOutcome(NamedTuple):
    report: AuditReport | None
    reason: str                    # why there is no report
    n_blocks: int
    window_samples: int
    audit_ms: float                # time to grid and audit the window (where it ran)
    extra: dict[str, Any]
    window_full: bool
    first: float = math.nan        # the window's first and last command stamps
    last: float = math.nan
    audit_cpu_ms: float = math.nan  # the same step's CPU time (its thread's): ``audit_ms``
    #                                 less the time other work on the machine took the core


def _field_names(type_name: str, fld: str, role: str) -> tuple[str, ...] | None:
    """The table's names of a field's values (``position.x``, ...), None where the messages
    name them or they are anonymous."""
    if type_name not in MSG_TYPES:
        return None
    return field_of(type_name, "?", fld or None, role)[1].names or None


def _block_steps(job: AuditJob, period: float) -> int:
    if job.block_steps_auto > 0:
        return job.block_steps_auto
    if period <= 0:
        return 4 * job.config.max_shift
    window_steps = int(job.window_s / period)
    return max(4 * job.config.max_shift, min(100, window_steps // 6))


def _grid(job: AuditJob, period: float, block: int) -> tuple[Any, int, int, str]:
    """(corpus or None, blocks, steps, reason). A publisher restart (``job.breaks``) starts a
    new episode: each part between breaks is gridded alone, so no block straddles one."""
    kw = dict(period_s=period, block_steps=block, gap_factor=job.gap_factor,
              session=job.session, min_run_steps=min(block, 3 * job.config.max_shift),
              n_sub=job.subframe_n)
    if not job.breaks:
        w = window_corpus(job.t_state, job.x_state, job.t_command, job.x_command,
                          min_blocks=job.min_blocks, **kw)  # type: ignore[arg-type]
        return w.corpus, w.n_blocks, w.n_steps, w.reason
    edges = [-np.inf, *job.breaks, np.inf]
    episodes: list[Episode] = []
    keys: tuple[str, ...] = ()
    steps = 0
    for lo, hi in zip(edges[:-1], edges[1:]):
        s = (job.t_state >= lo) & (job.t_state < hi)
        c = (job.t_command >= lo) & (job.t_command < hi)
        w = window_corpus(job.t_state[s], job.x_state[s], job.t_command[c], job.x_command[c],
                          min_blocks=1, **kw)  # type: ignore[arg-type]
        if w.corpus is not None:
            keys = w.corpus.state_keys
            episodes += [dataclasses.replace(e, episode_id=f"{job.session}/{len(episodes) + i}")
                         for i, e in enumerate(w.corpus.episodes)]
            steps += w.n_steps
    if len(episodes) < job.min_blocks:
        return None, len(episodes), steps, (f"collecting data: {len(episodes)} of "
                                            f"{job.min_blocks} blocks of {block} steps")
    return Corpus(tuple(episodes), keys, period, (f"live:{job.session}",)), len(episodes), \
        steps, ""


def _rate_hz(t: FloatArray, gap_s: float) -> float | None:
    """Messages per second over the window's stamps, silences longer than ``gap_s`` left out
    (None below two messages)."""
    d = np.diff(t)
    if gap_s > 0:
        d = d[d <= gap_s]
    span = float(d.sum())
    return round(len(d) / span, 3) if span > 0 else None


def _gaps(t: FloatArray, gap_s: float) -> int:
    """Silences longer than ``gap_s`` between successive stamps."""
    return int(np.count_nonzero(np.diff(t) > gap_s)) if len(t) > 1 and gap_s > 0 else 0


def run_audit(job: AuditJob) -> AuditOutcome:
    """Grid one window onto its command grid, cut it into blocks and audit it."""
    t0, c0 = time.perf_counter(), time.thread_time()
    t_c = job.t_command
    period = job.period_s
    if period <= 0 and len(t_c) > 1:
        period = float(np.median(np.diff(t_c)))
    block = _block_steps(job, period)
    corpus, n_blocks, n_steps, reason = _grid(job, period, block)
    extra = {"period_s": period if period > 0 else None, "block_steps": block,
             "state_samples": len(job.t_state), "command_samples": len(t_c),
             "window_span_s": float(t_c[-1] - t_c[0]) if len(t_c) > 1 else 0.0}
    gap_s = job.gap_factor * period if period > 0 else 0.0
    extra.update(state_rate_hz=_rate_hz(job.t_state, gap_s), command_rate_hz=_rate_hz(t_c, gap_s),
                 gap_s=round(gap_s, 6), gaps=_gaps(job.t_state, gap_s) + _gaps(t_c, gap_s))
    report = None
    if corpus is not None:
        corpus = named_corpus(corpus, STATE_KEY, job.command_names, job.state_names,
                              joints=job.named_joints, velocity=job.velocity)
        try:
            report = audit(corpus, config=job.config)
        except CoreError as err:          # e.g. a window the core refuses: say why, carry on
            report, reason = None, f"audit refused the window: {err}"
    return AuditOutcome(report, reason, n_blocks, n_steps,
                        (time.perf_counter() - t0) * 1000, extra, job.window_full,
                        float(t_c[0]) if len(t_c) else math.nan,
                        float(t_c[-1]) if len(t_c) else math.nan,
                        (time.thread_time() - c0) * 1000)


@dataclass
class _Verdict:
    report: AuditReport | None = None
    audit_ms: float = 0.0
    audit_cpu_ms: float = math.nan
    wait_ms: float = 0.0                 # snapshot to outcome (transfer + queue + audit)
    transfer_ms: float = 0.0             # moving the batch to the worker and back
    n_blocks: int = 0
    window_samples: int = 0
    reason: str = ""
    settled: str = ""                    # what the first full windows corrected, if anything
    change: str = ""
    changed_at: float = -np.inf
    seen: tuple[int, int, int] = (-1, -1, -1)  # accepted counts + resets of the last audit
    fresh: bool = False                  # the last status has a new audit to publish
    step: Step = Step("none", None, None, 0.0)
    extra: dict[str, Any] = field(default_factory=dict)


def change_message(step: Step) -> str:
    """The alarm for a confirmed change: the window's runs when it held the change itself."""
    if step.segments:
        runs = ", ".join(f"{r:+d}" for r in step.segments)
        return (f"shift changed from {step.segments[0]:+d} to {step.segments[-1]:+d} within "
                f"the window (segments {runs})")
    return f"shift changed from {step.old:+d} to {step.new:+d}"


def describe(report: AuditReport) -> str:
    """The human line for one audit."""
    r, conf = report.shift, report.confidence
    if len(report.segments) > 1:
        runs = " then ".join(f"{int(s['shift']):+d}" for s in report.segments)
        return f"latency changes within the window: shift {runs} frames: inspect the logs"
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
        self.breaks: list[float] = []      # stamps where a restarted publisher began anew
        self._pending_break = False
        self.detector = ShiftChangeDetector(config.change_drift, config.change_threshold,
                                            config.settle_audits)
        self.evidence = EvidenceAccumulator(config.evidence_horizon_s)
        # what the accumulated evidence said last: a confident shift, FLAT, or None
        self._held: int | str | None = None
        # the coupling over the horizon is weak (flips only after a window of audits agree)
        self._weak = Persistent(config.window_s)
        # receive time minus header stamp of the latest stamped messages, per stream (s)
        self.latency: dict[str, deque[float]] = {"state": deque(maxlen=LATENCY_SAMPLES),
                                                 "command": deque(maxlen=LATENCY_SAMPLES)}
        self._verdict = _Verdict()
        # what each value is: the first message's name list, else the table's field names
        self.names: dict[str, tuple[str, ...] | None] = {
            "state": _field_names(session.state_type, session.state_field, "state"),
            "command": _field_names(session.command_type, session.command_field, "command")}
        self.named_joints = all(t in MSG_TYPES and MSG_TYPES[t].names_path
                                for t in (session.state_type, session.command_type))
        self.velocity = False              # the first command's values were velocities

    # ---- callback side: cheap, never raises on bad data ------------------------------------
    def ingest(self, role: str, stamp: float | None, x: FloatArray, receive_time: float,
               wall_time: float, names: Sequence[str] | None = None,
               fallback: bool = False) -> bool:
        """Validate and buffer one message of ``role`` ("state" or "command"); False if skipped.
        ``names``: the joints the message names (JointState ``name``): the first message's
        list fixes the order, later ones in another order are reordered, and one naming
        other joints counts as the wrong length. ``fallback``: the values are the field's
        fallback (a JointState command's velocities)."""
        c = self.counts[role]
        buf = self.state if role == "state" else self.command
        c.received += 1
        if x.size == 0:
            c.empty += 1
            return False
        if role == "command" and not c.accepted:
            self.velocity = bool(fallback)
        if names:
            ref = self.names[role]
            if ref is None:
                self.names[role] = ref = tuple(names)
            x = in_order(names, ref, x.reshape(1, -1))[0]
            if x.size == 0:
                c.wrong_length += 1
                return False
        if buf.width is not None and x.size != buf.width:
            c.wrong_length += 1
            return False
        if not np.all(np.isfinite(x)):
            c.non_finite += 1
            return False
        by_receive = stamp is None
        if stamp is None:
            stamp = receive_time
        if stamp <= buf.newest:
            if stamp < buf.newest - self.config.backjump_s:
                self.reset()          # bag loop, sim-time restart: start a fresh window
            else:
                c.out_of_order += 1
                return False
        if self._pending_break and stamp > max(self.state.newest, self.command.newest):
            self._pending_break = False
            if np.isfinite(self.first_stamp):
                self.breaks.append(stamp)
        buf.append(stamp, x)
        if role == "command" and stamp < self.first_stamp:
            self.first_stamp = stamp
        c.accepted += 1
        c.receive_stamped += by_receive
        if not by_receive and receive_time > 0:
            self.latency[role].append(receive_time - stamp)
        self.last_receive[role] = wall_time
        return True

    def ingest_batch(self, role: str, stamps: FloatArray, x: FloatArray,
                     receive_times: FloatArray, wall_times: FloatArray) -> int:
        """:meth:`ingest` for consecutive messages of ``role`` at once (a decoded batch of
        serialized messages): ``stamps`` NaN where a message has no header stamp, ``x`` one
        row each. The same counts and the same buffer as message by message; a batch that is
        anything but fresh, finite, in order and of the stream's width goes message by
        message. Returns how many were accepted."""
        n = len(stamps)
        buf = self.state if role == "state" else self.command
        c = self.counts[role]
        by_receive = np.isnan(stamps)
        t = np.where(by_receive, receive_times, stamps)
        simple = (n > 0 and x.ndim == 2 and x.shape[1] > 0 and not self._pending_break
                  and (buf.width is None or x.shape[1] == buf.width)
                  and bool(np.isfinite(x).all()) and t[0] > buf.newest
                  and bool(np.all(np.diff(t) > 0)))
        if not simple:
            before = c.accepted
            for k in range(n):
                self.ingest(role, None if by_receive[k] else float(stamps[k]), x[k],
                            float(receive_times[k]), float(wall_times[k]))
            return c.accepted - before
        c.received += n
        if role == "command" and not c.accepted:
            self.velocity = False
        buf.extend(t, x)
        if role == "command" and t[0] < self.first_stamp:
            self.first_stamp = float(t[0])
        c.accepted += n
        c.receive_stamped += int(by_receive.sum())
        stamped = ~by_receive & (receive_times > 0)
        self.latency[role].extend((receive_times[stamped] - t[stamped]).tolist())
        self.last_receive[role] = float(wall_times[-1])
        return n

    def publisher_restarted(self, role: str) -> None:
        """A publisher of ``role`` started anew (its sequence numbers restarted): the data from
        the next message on is a new episode, never stitched onto the data before."""
        self.counts[role].restarts += 1
        self._pending_break = True

    def unclocked(self, role: str) -> None:
        """A message without a header arrived before the clock had a time (``use_sim_time``
        before the first ``/clock``): it cannot be placed, so it is counted and dropped."""
        self.counts[role].received += 1
        self.counts[role].no_clock += 1

    @property
    def last_confident(self) -> int | None:
        """The confirmed confident shift (None before the first one)."""
        return self.detector.reference

    @property
    def last_report(self) -> AuditReport | None:
        return self._verdict.report

    def reset(self) -> None:
        self.state.clear()
        self.command.clear()
        self.first_stamp = np.inf
        self.breaks.clear()
        self._pending_break = False
        self.resets += 1
        # stamps went back: the window grows again from empty, the shift is provisional
        self.detector.provisional()
        self.evidence.rebase()

    @property
    def window_full(self) -> bool:
        """True once the commands span the whole window (data has started to slide out)."""
        return self.command.newest - self.first_stamp >= self.config.window_s

    # ---- audit side --------------------------------------------------------------------------
    def snapshot(self) -> AuditJob | None:
        """The current window as an :class:`AuditJob`, or None when no message arrived since
        the last one (nothing new to audit)."""
        v = self._verdict
        seen = (self.counts["state"].accepted, self.counts["command"].accepted, self.resets)
        if seen == v.seen:
            return None
        v.seen = seen
        cfg = self.config
        cut = max(self.state.newest, self.command.newest) - cfg.window_s
        t_s, x_s = self.state.window(cut)
        t_c, x_c = self.command.window(cut)
        breaks = tuple(b for b in list(self.breaks) if b > cut)
        return AuditJob(self.session.name, t_s, x_s, t_c, x_c, breaks,
                        self.session.control_period_s, cfg.audit_config_for(self.session),
                        cfg.block_steps, cfg.window_s, cfg.min_blocks, cfg.gap_factor,
                        self.window_full, cfg.subframe_n, self.names["state"],
                        self.names["command"], self.named_joints, self.velocity)

    def apply(self, outcome: AuditOutcome, wall_time: float, wait_ms: float = 0.0,
              transfer_ms: float = 0.0) -> None:
        """Take one audit's outcome: the verdict, and the change detector's step. ``wait_ms``:
        snapshot to outcome for the node's batch; ``transfer_ms``: the part of it spent moving
        the windows to the worker process and back."""
        v = self._verdict
        v.transfer_ms = transfer_ms
        v.report, v.reason = outcome.report, outcome.reason
        v.n_blocks, v.window_samples = outcome.n_blocks, outcome.window_samples
        v.audit_ms, v.wait_ms, v.extra = outcome.audit_ms, wait_ms, outcome.extra
        v.audit_cpu_ms = outcome.audit_cpu_ms
        v.fresh = True
        rep = outcome.report
        if rep is None:
            return
        confident = rep.shift if rep.decision in CONFIDENT else None
        step = self.detector.update([s.shift for s in rep.scores],
                                    [s.score for s in rep.scores], confident=confident,
                                    window_full=outcome.window_full,
                                    segments=[int(s["shift"]) for s in rep.segments])
        v.step = step
        if step.kind == "changed":
            v.change = change_message(step)
            v.changed_at = wall_time
            v.settled = ""
            # the evidence before the change is about the old shift: start over on windows
            # that hold only data from after it
            self.evidence.reset(since=outcome.last)
            self._held = None
            self._weak = Persistent(self.config.window_s)
        elif step.kind == "settled":
            v.settled = f"moved from {step.old:+d} to {step.new:+d} with more data"
        self._accumulate(rep, outcome)

    def _accumulate(self, rep: AuditReport, outcome: AuditOutcome) -> None:
        """Add one audit's score curve to the session's evidence; note the shift it holds."""
        usable = outcome.window_samples * (rep.period_s or 0.0)
        if not rep.scores or not self.evidence.add(
                [s.shift for s in rep.scores], [s.score for s in rep.scores], rep.coupling,
                outcome.first, outcome.last, usable,
                weight=min(1.0, usable / self.config.window_s) ** 2):
            return
        acc = self.evidence.estimate()
        enough = acc is not None and acc.evidence_s >= self.config.evidence_needed_s
        if enough and acc is not None:
            low = self.config.audit.min_coupling
            weak = acc.coupling is not None and acc.coupling < low
            # far under the threshold is no early wobble: the WARN comes at once
            self._weak.update(weak, outcome.last, at_once=weak and acc.coupling is not None
                              and acc.coupling < low / 2)
        else:
            self._weak.pause()
        confident = enough and acc is not None and _evidence_decision(
            acc, self.config, self._held, _aligned_at(rep), self._weak.state)
        self._held = None if acc is None or not confident else (
            FLAT if confident == "warn" else acc.shift if confident != "abstain" else None)

    def evaluate(self, wall_time: float, stamp: float) -> SessionResult:
        """Audit the current window in-process (when new data arrived) and give its status."""
        job = self.snapshot()
        if job is not None:
            self.apply(run_audit(job), wall_time)
        return self.status(wall_time, stamp)

    def status(self, wall_time: float, stamp: float) -> SessionResult:
        """The session's status now; carries the JSON report when an audit was applied since
        the last status."""
        v = self._verdict
        cfg = self.config
        fresh, v.fresh = v.fresh, False
        acc = self.evidence.estimate()
        values = self._values(acc)
        report_json = None
        if v.report is not None or v.reason:
            level, message = self._level(acc, values)
            if v.report is not None and fresh:
                report_json = v.report.to_dict()
        else:
            level, message = STALE, "no data yet"
        since = wall_time - v.changed_at
        if since < cfg.hold_s or (since < 3 * cfg.hold_s and self._collecting()):
            if self._collecting() and v.report is not None:
                message = describe(v.report)   # the latest window, until the evidence speaks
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

    def _collecting(self) -> bool:
        """After a change: the evidence behind the new shift is not yet enough to show it."""
        return math.isfinite(self.evidence.since) and (
            self.evidence.evidence_s < self.config.evidence_needed_s)

    def _level(self, acc: Accumulated | None, values: dict[str, str]) -> tuple[int, str]:
        """The session's level and message from the accumulated evidence and the transport:
        WARN only for a confident non-zero shift or a persistent problem, never for one
        window."""
        cfg = self.config
        if acc is None or acc.evidence_s < cfg.evidence_needed_s:
            got = 0.0 if acc is None else acc.evidence_s
            level, message = OK, f"no confident estimate yet ({got:.0f} s of motion)"
            if acc is None and self._verdict.reason:
                message = f"{message}: {self._verdict.reason}"
        else:
            level, message = _evidence_level(acc, cfg, self._period(), self._held,
                                             _aligned_at(self._verdict.report), self._weak.state)
        problem = self._transport_problem(values)
        if problem:
            level, message = WARN, problem if level == OK else f"{problem}; {message}"
        return level, message

    def _period(self) -> float | None:
        p = self.session.control_period_s or self._verdict.extra.get("period_s") or 0.0
        return float(p) if p > 0 else None

    def _transport_problem(self, values: dict[str, str]) -> str:
        """A rate far from the declared period, or header stamps ahead of the receive clock."""
        out = []
        period = self.session.control_period_s
        rate = self._verdict.extra.get("command_rate_hz")
        if period > 0 and rate and abs(rate * period - 1.0) > self.config.rate_tolerance:
            out.append(f"command rate {rate:.1f} Hz, far from the declared period "
                       f"{period:g} s ({1 / period:.1f} Hz)")
        for role in ("state", "command"):
            med = _median_ms(self.latency[role])
            if med is not None and med < -AHEAD_S * 1000:
                topic = getattr(self.session, f"{role}_topic")
                out.append(f"{topic} header stamps are {-med:.0f} ms ahead of the receive "
                           f"clock: check the publisher's clock")
        return "; ".join(out)

    def _values(self, acc: Accumulated | None) -> dict[str, str]:
        v = self._verdict
        rep = v.report
        period = self._period()
        shown = None if acc is None or acc.evidence_s < self.config.evidence_needed_s else acc
        out: dict[str, Any] = {
            "shift_frames": "n/a" if shown is None else shown.shift,
            "shift_s": "n/a" if shown is None or period is None else round(
                shown.shift * period, 6),
            "confidence": "n/a" if shown is None else round(shown.confidence, 4),
            "decision": "none" if shown is None else _evidence_decision(
                shown, self.config, self._held, _aligned_at(rep), self._weak.state),
            "window_shift_frames": "n/a" if rep is None else rep.shift,
            "window_confidence": "n/a" if rep is None else round(rep.confidence, 4),
            "window_decision": "none" if rep is None else rep.decision,
            "evidence_s": round(0.0 if acc is None else acc.evidence_s, 1),
            "evidence_coupling": "n/a" if acc is None or acc.coupling is None
            else round(acc.coupling, 4),
            "evidence_horizon_s": self.config.evidence_horizon_s,
            "stamp_latency_ms": _median_ms(self.latency["state"]),
            "stamp_latency_p95_ms": _p95_ms(self.latency["state"]),
            "command_stamp_latency_ms": _median_ms(self.latency["command"]),
            "command_stamp_latency_p95_ms": _p95_ms(self.latency["command"]),
            "dropped": sum(c.out_of_order for c in self.counts.values()),
            "window_samples": v.window_samples,
            "blocks": v.n_blocks,
            "audit_ms": round(v.audit_ms, 2),
            "audit_cpu_ms": None if math.isnan(v.audit_cpu_ms) else round(v.audit_cpu_ms, 2),
            "last_confident_shift": "none" if self.last_confident is None
            else self.last_confident,
            "last_confident_final": self.detector.final,
            "change_statistic": round(self.detector.statistic, 4),
            "audit_wait_ms": round(v.wait_ms, 2),
            "audit_transfer_ms": round(v.transfer_ms, 2),
            "episode_breaks": len(self.breaks),
            "resets": self.resets,
            "state_topic": self.session.state_topic,
            "command_topic": self.session.command_topic,
            "buffer_drops": self.state.dropped + self.command.dropped,
        }
        if rep is not None:
            win = report_values(rep)
            if shown is None or shown.shift != rep.shift:
                # the window's sub-frame estimate refines another integer shift than the one
                # shown: a detail of the window, not the session's latency
                for key in ("shift_subframe", "shift_interval", "stability"):
                    if key in win:
                        win[f"window_{key}"] = win.pop(key)
            out.update(win)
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
        return {k: "n/a" if val is None else str(val) for k, val in out.items()}


def _median_ms(lat: deque[float]) -> float | None:
    return round(float(np.median(np.fromiter(lat, float))) * 1000, 3) if lat else None


def _p95_ms(lat: deque[float]) -> float | None:
    return round(float(np.percentile(np.fromiter(lat, float), 95)) * 1000, 3) if lat else None


def _aligned_at(report: AuditReport | None) -> int | None:
    """The shift that means aligned: 0, or the declared expected offset of absolute targets
    (None: absolute targets without one, never clean nor repair)."""
    if report is None or report.action_model != "target":
        return 0
    return report.expected_shift


def _evidence_decision(acc: Accumulated, mon: MonitorConfig, held: int | str | None,
                       aligned_at: int | None = 0, weak: bool = False) -> str:
    """The accumulated evidence in the audit's words: clean, repair (inspect for absolute
    targets without a declared offset), warn (the commands do not drive the state: weak
    coupling, or no shift standing out after half a horizon of motion) or abstain (no shift
    stands out yet). A shift other than the aligned one becomes confident when it fits better
    than alignment by ``evidence_tau`` (relative loss), and stays so down to
    ``abstain_confidence`` while a non-aligned shift was ``held`` (shown last): two
    neighbouring shifts that trade places (a latency between two frames) keep the WARN. The
    aligned shift is confident by the curve's own gap. A flat curve is WARN below
    ``abstain_confidence`` and stays so up to ``tau``: the level does not flicker around
    either. ``weak``: the coupling over the horizon has stayed below ``min_coupling`` for a
    window of audits (``Persistent``), so one low early reading is no WARN, nor one high one
    the end of it. A best shift on the edge of the searched range is never confident: a
    foreign state topic's curve can keep falling toward +K for a minute."""
    cfg = mon.audit
    if weak:
        return "warn"
    mature = acc.evidence_s >= mon.evidence_horizon_s / 2
    if mature and acc.confidence < (cfg.tau if held == FLAT else cfg.abstain_confidence):
        return "warn"
    base = 0 if aligned_at is None else aligned_at
    if acc.shift == base:
        sure = acc.confidence >= (cfg.abstain_confidence if held == base else cfg.tau)
    elif acc.on_edge:
        sure = False      # a curve that keeps falling toward the edge: no shift (as the core)
    else:
        was = held is not None and held != FLAT and held != base
        sure = acc.against(base) >= (cfg.abstain_confidence if was else mon.evidence_tau)
    if not sure:
        return "abstain"
    if aligned_at is None:
        return "inspect"
    return "clean" if acc.shift == aligned_at else "repair"


def _evidence_level(acc: Accumulated, mon: MonitorConfig, period: float | None,
                    held: int | str | None, aligned_at: int | None = 0,
                    weak: bool = False) -> tuple[int, str]:
    """Level and message of enough accumulated evidence."""
    cfg = mon.audit
    over = f"over {acc.evidence_s:.0f} s of motion"
    decision = _evidence_decision(acc, mon, held, aligned_at, weak)
    if decision == "warn":
        if weak and acc.coupling is not None:
            why = f"coupling {acc.coupling:.3f}, need {cfg.min_coupling:.2f}"
        else:
            why = f"no shift stands out: confidence {acc.confidence:.2f}"
        return WARN, (f"weak action-state coupling: the commands do not drive the state "
                      f"{over} ({why}); check that the topics pair up")
    if decision == "abstain":
        return OK, (f"no confident estimate yet ({acc.evidence_s:.0f} s of motion, best "
                    f"{acc.shift:+d} frames at confidence {acc.confidence:.2f})")
    if decision == "clean":
        rel = "" if not aligned_at else f" beyond the expected {aligned_at:+d} frames"
        return OK, (f"aligned: no shift between commands and state{rel}, confidence "
                    f"{acc.confidence:.2f} {over}")
    r = acc.shift - (aligned_at or 0)
    ms = "" if period is None else f" ({abs(r) * period * 1000:.0f} ms)"
    way = "lead" if r < 0 else "lag"
    text = (f"commands {way} the state by {abs(r)} frame{'s' if abs(r) != 1 else ''}{ms}"
            + (f" beyond the expected {aligned_at:+d}" if aligned_at else "")
            + f", held-out loss {acc.against(aligned_at or 0):.0%} below aligned {over}")
    if decision == "inspect":
        return WARN, (f"{text}: absolute targets without a declared expected_shift_s: "
                      f"inspect")
    return WARN, f"{text}: repair before training"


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
