"""Session results -> the messages an operator and a dashboard read.

``/diagnostics`` carries, per session, one ``DiagnosticStatus`` (name ``actsync: <session>``,
hardware_id the session) with a one-line message and a short, fixed set of keys
(:data:`STATUS_KEYS`), each rounded to what it can mean: a frame count, seconds to 0.1 ms,
milliseconds to 0.1 ms, a confidence to three decimals; then, when the audit gives them, the
sub-frame shift, its interval and stability and the per-channel shifts
(``monitor/values.py``, :data:`OPTIONAL_KEYS`). Everything else the session knows
(per-stream counters, stamp sources, buffer sizes) goes into the ``details`` of the JSON
report on ``/actsync/report``, rounded the same way.
"""
from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from std_msgs.msg import String

from ..monitor.session import SessionResult
from ..monitor.values import UNKNOWN, fmt as _fmt, latency_ms, optional_values, parse_number

__all__ = ["to_status", "to_array", "status_values", "report_message", "details",
           "parse_number", "STATUS_KEYS", "OPTIONAL_KEYS", "NUMERIC_KEYS", "UNKNOWN"]

#: the keys of every status, in this order (the contract's first, then what an operator needs)
STATUS_KEYS = (
    "shift_frames",          # repair shift r (frames); negative: the commands lead the state
    "shift_s",               # r * control period, seconds
    "latency_ms",            # the same in milliseconds (sub-frame when the estimate has it)
    "confidence",            # relative gap between the best and the second-best shift
    "decision",              # clean | repair | inspect | warn | abstain | none
    "window_samples",        # control steps the audit used
    "window_s",              # seconds of commands in the window
    "reason",                # why the decision is not clean, or why there is no audit
    "last_confident_shift",  # the confirmed shift ("none" before the first)
    "audit_ms",              # how long the last audit took
    "state_dropped",         # state messages rejected (empty, NaN, wrong length, out of order)
    "command_dropped",       # the same for commands
    "resets",                # windows restarted because the stamps jumped back
    "window_shift_frames",   # the latest window's own estimate (the level uses the evidence)
    "evidence_s",            # seconds of motion behind the level
    "state_rate_hz",         # messages per second over the window (silences left out)
    "command_rate_hz",
    "stamp_latency_ms",      # state: median receive time - header stamp (n/a: unstamped)
    "stamp_latency_p95_ms",
    "dropped",               # messages dropped as out of order or late
    "gaps",                  # silences longer than gap_s in the window's streams
)
#: keys added when the session provides them (sub-frame and per-channel estimates)
OPTIONAL_KEYS = ("shift_subframe", "shift_interval", "stability")
#: per channel: channel.<name>.shift, .shift_subframe, .latency_ms, .confidence, .decision
OPTIONAL_PREFIXES = ("channel.",)
#: keys whose value is a number (or :data:`UNKNOWN`), for plots of the values
NUMERIC_KEYS = ("shift_frames", "shift_s", "latency_ms", "confidence", "window_samples",
                "window_s", "audit_ms", "state_dropped", "command_dropped", "resets",
                "window_shift_frames", "evidence_s", "state_rate_hz", "command_rate_hz",
                "stamp_latency_ms", "stamp_latency_p95_ms", "dropped", "gaps")


def _dropped(values: Mapping[str, str], role: str) -> str:
    got = parse_number(values.get(f"{role}_received"))
    kept = parse_number(values.get(f"{role}_accepted"))
    if got is None or kept is None:
        return UNKNOWN
    return str(int(got - kept))


def status_values(values: Mapping[str, str]) -> dict[str, str]:
    """The fixed keys of one status from a session's full values, rounded."""
    shift_s = parse_number(values.get("shift_s"))
    shift = parse_number(values.get("shift_frames"))
    latency = latency_ms(values)
    if latency == UNKNOWN and shift_s is not None:   # a shift in seconds but no period
        latency = _fmt(shift_s * 1000.0, 1)
    out = {
        "shift_frames": UNKNOWN if shift is None else str(int(shift)),
        "shift_s": _fmt(shift_s, 4),
        "latency_ms": latency,
        "confidence": _fmt(parse_number(values.get("confidence")), 3),
        "decision": values.get("decision", "none"),
        "window_samples": values.get("window_samples", "0"),
        "window_s": _fmt(parse_number(values.get("window_span_s")), 1),
        "reason": values.get("reason", ""),
        "last_confident_shift": values.get("last_confident_shift", "none"),
        "audit_ms": _fmt(parse_number(values.get("audit_ms")), 1),
        "state_dropped": _dropped(values, "state"),
        "command_dropped": _dropped(values, "command"),
        "resets": values.get("resets", "0"),
        "window_shift_frames": values.get("window_shift_frames", UNKNOWN),
        "evidence_s": _fmt(parse_number(values.get("evidence_s")), 1),
        "state_rate_hz": _fmt(parse_number(values.get("state_rate_hz")), 2),
        "command_rate_hz": _fmt(parse_number(values.get("command_rate_hz")), 2),
        "stamp_latency_ms": _fmt(parse_number(values.get("stamp_latency_ms")), 2),
        "stamp_latency_p95_ms": _fmt(parse_number(values.get("stamp_latency_p95_ms")), 2),
        "dropped": values.get("dropped", "0"),
        "gaps": values.get("gaps", "0"),
    }
    out.update(optional_values(values))
    return out


def _one_line(text: str) -> str:
    return " ".join(text.split())


def to_status(result: SessionResult) -> DiagnosticStatus:
    """One status: name ``actsync: <session>``, hardware_id the session, the fixed keys."""
    st = DiagnosticStatus()
    st.level = bytes([result.level])
    st.name = f"actsync: {result.name}"
    st.hardware_id = result.name
    st.message = _one_line(result.message)
    st.values = [KeyValue(key=k, value=v) for k, v in status_values(result.values).items()]
    return st


def to_array(results: Sequence[SessionResult], stamp: object) -> DiagnosticArray:
    arr = DiagnosticArray()
    arr.header.stamp = stamp
    arr.status = [to_status(r) for r in results]
    return arr


def _detail(text: str) -> Any:
    """A value of the details as JSON: integers and booleans as such, floats to 4 significant
    digits (all integer digits kept), everything else as text."""
    if text in ("True", "False"):
        return text == "True"
    try:
        return int(text)
    except ValueError:
        pass
    x = parse_number(text)
    if x is None or x == 0:
        return text if x is None else 0.0
    return round(x, min(9, max(0, 3 - math.floor(math.log10(abs(x))))))


def details(values: Mapping[str, str]) -> dict[str, Any]:
    """Every value the session computed, typed and rounded, for ``/actsync/report``."""
    return {k: _detail(v) for k, v in values.items()}


def report_message(result: SessionResult) -> String:
    """The JSON report of ``result``'s audit with the session's ``details`` added."""
    doc = dict(result.report or {})
    doc["details"] = details(result.values)
    return String(data=json.dumps(doc))
