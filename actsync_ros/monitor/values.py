"""An audit's latency estimate as a session's values, and those values as a status shows them.

A session's values are text (:meth:`SessionMonitor.status`): full precision there, because the
report's ``details`` keep them; ``/diagnostics`` shows them rounded to what they can mean:

- ``shift_subframe``: the repair shift as a real number of frames, to 0.01 frame (the finest
  search grid is a tenth of a frame; ``shift_interval`` says how much of it is known).
- ``latency_ms``: ``shift_subframe`` times the control period, to 0.1 ms (the integer shift
  when the audit has no sub-frame estimate; ``n/a`` when the period is unknown).
- ``shift_interval``: ``lo..hi`` frames, the 95 % interval, to 0.01 frame.
- ``stability``: the share of resampled audits whose integer shift is ``shift_frames``, to
  0.01 (the audit draws 200 resamples).
- per channel (groups of action dimensions audited apart, the report's ``channels``):
  ``channel.<name>.shift`` (frames), ``.shift_subframe``, ``.latency_ms``, ``.confidence``
  (3 decimals) and ``.decision``.

Pure: no rclpy (``ros/diagnostics.py`` builds the messages from these).
"""
from __future__ import annotations

import math
from collections.abc import Mapping

from ..core import AuditReport

__all__ = ["report_values", "latency_ms", "optional_values", "parse_number", "fmt",
           "UNKNOWN", "CHANNEL_PREFIX"]

UNKNOWN = "n/a"
CHANNEL_PREFIX = "channel."
#: per channel, in the order a status lists them: (key, decimals; None = text)
_CHANNEL_KEYS: tuple[tuple[str, int | None], ...] = (
    ("shift", 0), ("shift_subframe", 2), ("latency_ms", 1), ("confidence", 3),
    ("decision", None))


def parse_number(text: str | None) -> float | None:
    """A value as a finite float, or None (missing, ``n/a``, NaN, text)."""
    if text is None:
        return None
    try:
        x = float(text)
    except ValueError:
        return None
    return x if math.isfinite(x) else None


def fmt(x: float | None, digits: int) -> str:
    """``x`` rounded to ``digits`` decimals, without trailing zeros (100.0 -> "100");
    :data:`UNKNOWN` for None."""
    if x is None:
        return UNKNOWN
    r = round(x, digits)
    if r == 0:
        return "0"
    return f"{r:.{digits}f}".rstrip("0").rstrip(".") if digits > 0 else f"{r:.0f}"


def _channel_name(name: object) -> str:
    """A channel name usable inside a key (no spaces, no dots)."""
    return "_".join(str(name).replace(".", "_").split()) or "unnamed"


def report_values(report: AuditReport) -> dict[str, str]:
    """The latency estimate of one audit as session values, full precision: ``shift_subframe``,
    ``shift_interval`` (``lo..hi``), ``stability``, ``subframe_resolution``, ``segments`` (how
    many runs of constant shift the window holds, with their ``segment_shifts`` when more than
    one) and the ``channel.<name>.*`` values; keys the audit has no value for are left out."""
    out: dict[str, str] = {}
    if report.shift_subframe is not None:
        out["shift_subframe"] = repr(float(report.shift_subframe))
    if report.shift_interval is not None:
        lo, hi = report.shift_interval
        out["shift_interval"] = f"{float(lo)!r}..{float(hi)!r}"
    if report.stability is not None:
        out["stability"] = repr(float(report.stability))
    if report.subframe.get("resolution") is not None:
        out["subframe_resolution"] = repr(float(report.subframe["resolution"]))
    out["segments"] = str(len(report.segments))
    if len(report.segments) > 1:
        out["segment_shifts"] = " ".join(f"{int(s['shift']):+d}" for s in report.segments)
    for c in report.channels:
        key = f"{CHANNEL_PREFIX}{_channel_name(c.get('name'))}."
        out[key + "shift"] = str(int(c["shift"]))
        if c.get("shift_subframe") is not None:
            out[key + "shift_subframe"] = repr(float(c["shift_subframe"]))
        if c.get("confidence") is not None:
            out[key + "confidence"] = repr(float(c["confidence"]))
        out[key + "decision"] = str(c.get("decision", ""))
    return out


def latency_ms(values: Mapping[str, str], prefix: str = "") -> str:
    """The latency in milliseconds, to 0.1 ms: the sub-frame shift (else the integer one) of
    the session (``prefix`` "") or of one channel (``prefix`` ``channel.<name>.``) times the
    session's ``period_s``; :data:`UNKNOWN` without a period or a shift."""
    period = parse_number(values.get("period_s"))
    frames = parse_number(values.get(prefix + "shift_subframe"))
    if frames is None:
        frames = parse_number(values.get(prefix + ("shift" if prefix else "shift_frames")))
    if frames is None or not period:
        return UNKNOWN
    return fmt(frames * period * 1000.0, 1)


def _interval(text: str | None) -> tuple[float, float] | None:
    lo, sep, hi = (text or "").partition("..")
    a, b = parse_number(lo), parse_number(hi)
    return None if not sep or a is None or b is None else (a, b)


def _channels(values: Mapping[str, str]) -> list[str]:
    """The channel prefixes in ``values``, in the order they first appear."""
    seen: dict[str, None] = {}
    for k in values:
        if k.startswith(CHANNEL_PREFIX):
            seen.setdefault(k[:k.rindex(".") + 1], None)
    return list(seen)


def optional_values(values: Mapping[str, str]) -> dict[str, str]:
    """The status keys a session has only when its audit gives them, rounded: the sub-frame
    shift, its interval and stability, and per channel its shift, sub-frame shift, latency,
    confidence and decision."""
    out: dict[str, str] = {}
    sub = parse_number(values.get("shift_subframe"))
    if sub is not None:
        out["shift_subframe"] = fmt(sub, 2)
    iv = _interval(values.get("shift_interval"))
    if iv is not None:
        out["shift_interval"] = f"{fmt(iv[0], 2)}..{fmt(iv[1], 2)}"
    stability = parse_number(values.get("stability"))
    if stability is not None:
        out["stability"] = fmt(stability, 2)
    for prefix in _channels(values):
        for key, digits in _CHANNEL_KEYS:
            if key == "latency_ms":
                out[prefix + key] = latency_ms(values, prefix)
            elif prefix + key in values:
                x = None if digits is None else parse_number(values[prefix + key])
                out[prefix + key] = (values[prefix + key] if x is None or digits is None
                                     else fmt(x, digits))
    return out
