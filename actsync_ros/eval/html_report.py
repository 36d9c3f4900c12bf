"""A self-contained HTML page for one audit report (``actsync report``, ``audit --html``).

One file, no scripts, no network: inline CSS and SVG plots drawn here. It shows the verdict
and its reasons, the score curve with the chosen shift (and its 95 % interval when the report
has one), and tables (with plots where they help) per session, per channel and per segment,
plus the inputs that were skipped. Every value from the report is HTML-escaped.
"""
from __future__ import annotations

import html
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..io.atomic import atomic_output
from ..io.errors import ReaderError

__all__ = ["render_html", "write_html", "read_report", "REQUIRED"]

SCHEMA = "actsync.audit/1"
REQUIRED = ("schema", "shift", "confidence", "decision", "reasons", "scores", "sessions")
DECISION_COLOURS = {"clean": "#2e7d32", "repair": "#1565c0", "inspect": "#ef8f00",
                    "warn": "#ef8f00", "abstain": "#616e7c"}
DECISION_WORDS = {
    "clean": "no shift: the commands and the state are aligned",
    "repair": "a confident, homogeneous shift: safe to repair",
    "inspect": "a confident shift: a person should look before repairing",
    "warn": "a weak or low-data estimate: reported, never repaired",
    "abstain": "the audit cannot diagnose this corpus",
}
_MAX_READ = 64 << 20
#: no audit searches further; beyond this a number is not a shift but a broken file
MAX_SHIFT = 100_000


def read_report(path: Path) -> dict[str, Any]:
    """The audit report in ``path`` (JSON, schema ``actsync.audit/1``), checked."""
    from ..io.paths import read_small_text

    text = read_small_text(path, "audit report (JSON)", limit=_MAX_READ)
    try:
        doc = json.loads(text)
    except ValueError as err:
        raise ReaderError(f"{path}: not JSON ({err}); give the file that "
                          f"`actsync audit --json PATH` wrote") from err
    return _check(doc, str(path))


def _check(doc: Any, where: str) -> dict[str, Any]:
    if not isinstance(doc, dict):
        raise ReaderError(f"{where}: not an actsync audit report (a JSON object is expected); "
                          f"make one with `actsync audit INPUT --json PATH`")
    if doc.get("schema") != SCHEMA:
        raise ReaderError(f"{where}: schema is {doc.get('schema')!r}, not {SCHEMA!r}; make "
                          f"the report with `actsync audit INPUT --json PATH`")
    missing = [k for k in REQUIRED if k not in doc]
    if missing:
        raise ReaderError(f"{where}: the report lacks {', '.join(missing)}; make it again "
                          f"with `actsync audit INPUT --json PATH`")
    problems = []
    if not _is_int(doc["shift"]) or abs(doc["shift"]) > MAX_SHIFT:
        problems.append(f"shift is not an integer within +-{MAX_SHIFT}")
    if not _is_num(doc["confidence"]):
        problems.append("confidence is not a number")
    if not isinstance(doc["decision"], str):
        problems.append("decision is not a string")
    if not isinstance(doc["reasons"], list):
        problems.append("reasons is not a list")
    scores = doc["scores"]
    if not isinstance(scores, list) or not all(
            isinstance(s, dict) and _is_int(s.get("shift")) and abs(s["shift"]) <= MAX_SHIFT
            and (s.get("score") is None or _is_num(s.get("score"))) for s in scores):
        problems.append("scores is not a list of {shift, score}")
    if not isinstance(doc["sessions"], list) or not all(
            isinstance(s, dict) for s in doc["sessions"]):
        problems.append("sessions is not a list of objects")
    if problems:
        raise ReaderError(f"{where}: not a valid actsync audit report ({'; '.join(problems)})")
    return doc


def _inputs(doc: Mapping[str, Any]) -> list[str]:
    inputs = doc.get("inputs")
    return [str(i) for i in inputs] if isinstance(inputs, list) else []


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_num(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


# ---- formatting -----------------------------------------------------------------------------
def _e(x: Any) -> str:
    return html.escape(str(x), quote=True)


def _num(x: Any, digits: int = 3) -> str:
    if x is None:
        return "&ndash;"
    if isinstance(x, bool) or not isinstance(x, int | float):
        return _e(x)
    if isinstance(x, int):
        return str(x)
    if not math.isfinite(x):
        return "&ndash;"
    return _e(f"{x:.{digits}f}".rstrip("0").rstrip(".") if digits else f"{x:.0f}")


def _signed(x: Any) -> str:
    return _e(f"{x:+d}") if _is_int(x) else _num(x)


def headline(doc: Mapping[str, Any]) -> str:
    """One sentence: which way the commands are shifted, by how much, how sure."""
    r, conf = doc["shift"], doc["confidence"]
    period = doc.get("period_s")
    ms = f" ({abs(r) * period * 1000:.0f} ms)" if _is_num(period) else ""
    frames = f"{abs(r)} frame{'s' if abs(r) != 1 else ''}{ms}"
    if doc["decision"] in ("warn", "abstain"):
        what = ("no diagnosis" if doc["decision"] == "abstain"
                else f"weak estimate {r:+d} frames{ms}")
        return f"{what}, confidence {conf:.2f}"
    if r == 0:
        return f"commands and state aligned, confidence {conf:.2f}"
    way = "lead" if r < 0 else "lag"
    return f"commands {way} the state by {frames}, confidence {conf:.2f}"


# ---- SVG ------------------------------------------------------------------------------------
class _Axes:
    """A plot box mapping data to pixels; y grows upwards."""

    def __init__(self, xlo: float, xhi: float, ylo: float, yhi: float, w: int = 640,
                 h: int = 260, left: int = 58, right: int = 16, top: int = 14,
                 bottom: int = 40) -> None:
        if xhi <= xlo:
            xlo, xhi = xlo - 1, xhi + 1
        if yhi <= ylo:
            ylo, yhi = ylo - 1, yhi + 1
        self.xlo, self.xhi, self.ylo, self.yhi = xlo, xhi, ylo, yhi
        self.w, self.h, self.left, self.right, self.top, self.bottom = (w, h, left, right,
                                                                         top, bottom)

    def x(self, v: float) -> float:
        pw = self.w - self.left - self.right
        return self.left + pw * (v - self.xlo) / (self.xhi - self.xlo)

    def y(self, v: float) -> float:
        ph = self.h - self.top - self.bottom
        return self.top + ph * (1 - (v - self.ylo) / (self.yhi - self.ylo))

    def frame(self, xlabel: str, ylabel: str, xticks: Sequence[float],
              yticks: Sequence[float], ydigits: int = 3) -> list[str]:
        out = [f'<rect x="{self.left}" y="{self.top}" width="{self.w - self.left - self.right}"'
               f' height="{self.h - self.top - self.bottom}" class="box"/>']
        base = self.h - self.bottom
        for t in xticks:
            out.append(f'<line x1="{self.x(t):.1f}" x2="{self.x(t):.1f}" y1="{base}" '
                       f'y2="{base + 4}" class="tick"/>')
            out.append(f'<text x="{self.x(t):.1f}" y="{base + 15}" text-anchor="middle">'
                       f'{_num(t, 0)}</text>')
        for t in yticks:
            out.append(f'<line x1="{self.left - 4}" x2="{self.w - self.right}" '
                       f'y1="{self.y(t):.1f}" y2="{self.y(t):.1f}" class="grid"/>')
            out.append(f'<text x="{self.left - 6}" y="{self.y(t) + 3:.1f}" '
                       f'text-anchor="end">{_num(t, ydigits)}</text>')
        out.append(f'<text x="{(self.left + self.w - self.right) / 2:.0f}" y="{self.h - 6}" '
                   f'text-anchor="middle" class="label">{_e(xlabel)}</text>')
        out.append(f'<text x="12" y="{(self.top + base) / 2:.0f}" text-anchor="middle" '
                   f'class="label" transform="rotate(-90 12 {(self.top + base) / 2:.0f})">'
                   f'{_e(ylabel)}</text>')
        return out

    def svg(self, body: Sequence[str], svg_id: str, title: str) -> str:
        return (f'<svg id="{svg_id}" class="plot" viewBox="0 0 {self.w} {self.h}" '
                f'role="img" aria-label="{_e(title)}" xmlns="http://www.w3.org/2000/svg">'
                f'<title>{_e(title)}</title>' + "".join(body) + "</svg>")


def _ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    """At most about ``n`` round ticks in [lo, hi] (a bounded loop whatever the numbers)."""
    if not hi > lo or not math.isfinite(hi - lo):
        return [lo]
    raw = (hi - lo) / n
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw)
    first = math.ceil(lo / step) * step
    ticks = [first + k * step for k in range(3 * n)]
    return [round(t, 12) for t in ticks if t <= hi + 1e-12 * step] or [lo]


def _int_ticks(lo: int, hi: int, n: int = 10) -> list[float]:
    """Integer ticks from lo to hi, about ``n`` of them, and 0 when it is in range."""
    step = max(1, math.ceil((hi - lo) / n))
    ticks = {lo + k * step for k in range(n + 2) if lo + k * step <= hi}
    if lo <= 0 <= hi:
        ticks.add(0)
    return [float(v) for v in sorted(ticks)]


def score_plot(doc: Mapping[str, Any]) -> str:
    """Score per searched shift, the chosen shift marked, its interval shaded."""
    pts = [(int(s["shift"]), s.get("score")) for s in doc["scores"]]
    if not pts:
        return '<p class="muted">The report has no scores.</p>'
    finite = [v for _, v in pts if v is not None]
    shifts = [k for k, _ in pts]
    ylo, yhi = (min(finite), max(finite)) if finite else (0.0, 1.0)
    pad = 0.08 * (yhi - ylo or abs(yhi) or 1.0)
    ax = _Axes(min(shifts) - 0.5, max(shifts) + 0.5, ylo - pad, yhi + pad)
    yt = _ticks(ylo - pad, yhi + pad)
    span = yt[-1] - yt[0]
    digits = (max(0, min(6, 2 - math.floor(math.log10(span))))
              if math.isfinite(span) and span > 0 else 3)
    body = ax.frame("repair shift r (frames); negative: the commands lead the state",
                    "held-out score (lower is better)", _int_ticks(min(shifts), max(shifts)),
                    yt, digits)
    interval = doc.get("shift_interval")
    if (isinstance(interval, list) and len(interval) == 2 and all(_is_num(v) for v in interval)):
        lo, hi = sorted(float(v) for v in interval)
        body.append(f'<rect data-role="interval" data-lo="{_num(lo)}" data-hi="{_num(hi)}" '
                    f'x="{ax.x(lo):.1f}" y="{ax.top}" width="{max(2.0, ax.x(hi) - ax.x(lo)):.1f}"'
                    f' height="{ax.h - ax.top - ax.bottom}" class="interval">'
                    f'<title>95% interval {_num(lo)} .. {_num(hi)} frames</title></rect>')
    r = doc["shift"]
    body.append(f'<line data-role="chosen" data-shift="{r}" x1="{ax.x(r):.1f}" '
                f'x2="{ax.x(r):.1f}" y1="{ax.top}" y2="{ax.h - ax.bottom}" class="chosen"/>')
    body.append(f'<text x="{ax.x(r) + 5:.1f}" y="{ax.top + 13}" class="chosen-label">'
                f'r = {r:+d}</text>')
    segs: list[list[tuple[float, float]]] = [[]]
    for k, v in pts:
        if v is None:
            segs.append([])
        else:
            segs[-1].append((ax.x(k), ax.y(v)))
    for seg in segs:
        if len(seg) > 1:
            body.append('<polyline class="curve" data-role="scores" points="'
                        + " ".join(f"{x:.1f},{y:.1f}" for x, y in seg) + '"/>')
    for k, v in pts:
        if v is None:
            body.append(f'<text x="{ax.x(k):.1f}" y="{ax.h - ax.bottom - 4}" '
                        f'text-anchor="middle" class="nan">&#215;<title>shift {k:+d}: no finite '
                        f'score</title></text>')
        else:
            cls = "point best" if k == r else "point"
            body.append(f'<circle cx="{ax.x(k):.1f}" cy="{ax.y(v):.1f}" '
                        f'r="{4 if k == r else 2.5}" class="{cls}" data-shift="{k}">'
                        f'<title>shift {k:+d}: score {_num(v, 6)}</title></circle>')
    return ax.svg(body, "scores", "score per searched shift")


def _dot_plot(rows: Sequence[tuple[str, float | None]], overall: float, svg_id: str,
              title: str, xlabel: str) -> str:
    """One row per item, a dot at its shift, the overall shift as a line."""
    vals = [v for _, v in rows if v is not None] + [overall]
    lo, hi = math.floor(min(vals)) - 1, math.ceil(max(vals)) + 1
    h = 34 + 22 * len(rows) + 24
    ax = _Axes(lo, hi, 0, len(rows), h=h, left=150, bottom=40)
    body = [f'<rect x="{ax.left}" y="{ax.top}" width="{ax.w - ax.left - ax.right}" '
            f'height="{ax.h - ax.top - ax.bottom}" class="box"/>']
    for t in _int_ticks(lo, hi):
        body.append(f'<text x="{ax.x(t):.1f}" y="{ax.h - ax.bottom + 15}" '
                    f'text-anchor="middle">{_num(t, 0)}</text>')
        body.append(f'<line x1="{ax.x(t):.1f}" x2="{ax.x(t):.1f}" y1="{ax.top}" '
                    f'y2="{ax.h - ax.bottom}" class="grid"/>')
    body.append(f'<line x1="{ax.x(overall):.1f}" x2="{ax.x(overall):.1f}" y1="{ax.top}" '
                f'y2="{ax.h - ax.bottom}" class="chosen"/>')
    for i, (name, v) in enumerate(rows):
        y = ax.y(len(rows) - i - 0.5)
        label = name if len(name) <= 22 else name[:21] + "\u2026"
        body.append(f'<text x="{ax.left - 6}" y="{y + 3:.1f}" text-anchor="end">{_e(label)}'
                    f'<title>{_e(name)}</title></text>')
        if v is not None:
            body.append(f'<circle cx="{ax.x(v):.1f}" cy="{y:.1f}" r="5" class="point" '
                        f'data-shift="{_num(v)}"><title>{_e(name)}: {_num(v)}</title></circle>')
    body.append(f'<text x="{(ax.left + ax.w - ax.right) / 2:.0f}" y="{ax.h - 6}" '
                f'text-anchor="middle" class="label">{_e(xlabel)}</text>')
    return ax.svg(body, svg_id, title)


def _segment_plot(segments: Sequence[Mapping[str, Any]], overall: int) -> str:
    spans = [(s["episodes"][0], s["episodes"][1], s.get("shift")) for s in segments
             if isinstance(s.get("episodes"), list) and len(s["episodes"]) == 2
             and all(_is_int(v) for v in s["episodes"])]
    if not spans:
        return ""
    shifts = [v for *_, v in spans if _is_num(v)] + [overall]
    lo, hi = math.floor(min(shifts)) - 1, math.ceil(max(shifts)) + 1
    ax = _Axes(min(a for a, _, _ in spans), max(b for _, b, _ in spans) + 1, lo, hi, h=200)
    body = ax.frame("episode (collection order)", "shift (frames)",
                    _ticks(ax.xlo, ax.xhi), _int_ticks(lo, hi), 0)
    for a, b, v in spans:
        if _is_num(v):
            body.append(f'<line x1="{ax.x(a):.1f}" x2="{ax.x(b + 1):.1f}" y1="{ax.y(v):.1f}" '
                        f'y2="{ax.y(v):.1f}" class="segment"><title>episodes {a}..{b}: '
                        f'{_num(v)}</title></line>')
    return ax.svg(body, "segments-plot", "shift per segment of episodes")


# ---- the page -------------------------------------------------------------------------------
def _table(headers: Sequence[str], rows: Sequence[Sequence[str]], table_id: str) -> str:
    head = "".join(f"<th>{_e(h)}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
    return (f'<table id="{table_id}"><thead><tr>{head}</tr></thead>'
            f"<tbody>{body}</tbody></table>")


def _facts(doc: Mapping[str, Any]) -> str:
    rows = [("inputs", _e(", ".join(_inputs(doc))) or "&ndash;"),
            ("episodes / steps", f"{_num(doc.get('n_episodes'))} / {_num(doc.get('n_samples'))}"),
            ("control period", "&ndash;" if doc.get("period_s") is None
             else f"{_num(doc.get('period_s'), 4)} s"),
            ("repair shift r", f"{_signed(doc['shift'])} frames"
             + ("" if doc.get("shift_s") is None else f" ({_num(doc.get('shift_s'), 4)} s)")),
            ("confidence (tau)", f"{_num(doc['confidence'])} ({_num(doc.get('tau'))})"),
            ("estimator", _e(doc.get("estimator", "?"))),
            ("shifts searched", f"&minus;{_num(doc.get('max_shift'))}.."
                                f"{_num(doc.get('max_shift'))}")]
    optional = [("shift_subframe", "sub-frame shift", lambda v: f"{_num(v, 2)} frames"),
                ("shift_interval", "95% interval", lambda v: " .. ".join(_num(x, 2) for x in v)
                 if isinstance(v, list) else _e(v)),
                ("stability", "stability", lambda v: _num(v)),
                ("action_model", "action model", lambda v: _e(v)),
                ("coupling", "action-state coupling", lambda v: _num(v)),
                ("n_pairs", "held-out pairs", lambda v: _num(v)),
                ("session", "monitor session", lambda v: _e(v)),
                ("sessions_agree", "sessions agree", lambda v: "yes" if v else "NO")]
    for key, label, show in optional:
        if doc.get(key) is not None:
            rows.append((label, show(doc[key])))
    eng = doc.get("engine")
    if isinstance(eng, dict):
        rows.append(("engine", ", ".join(f"{_e(k)} {_e(v)}" for k, v in eng.items())))
    return ('<table id="facts" class="facts"><tbody>'
            + "".join(f"<tr><th>{_e(k)}</th><td>{v}</td></tr>" for k, v in rows)
            + "</tbody></table>")


def _sessions(doc: Mapping[str, Any]) -> str:
    sessions = doc["sessions"]
    if not sessions:
        return '<p class="muted">No sessions in the report.</p>'
    rows = [[_e(s.get("id", "?")), _num(s.get("n_episodes")), _signed(s.get("shift")),
             _num(s.get("confidence"))] for s in sessions]
    out = _table(["session", "episodes", "shift (frames)", "confidence"], rows, "sessions")
    if 1 < len(sessions) <= 60:
        pts = [(str(s.get("id", "?")), s.get("shift") if _is_num(s.get("shift")) else None)
               for s in sessions]
        out += _dot_plot(pts, doc["shift"], "sessions-plot", "shift per session",
                         "shift per session (frames); the line is the corpus estimate")
    return out


def _channels(doc: Mapping[str, Any]) -> str:
    chans = doc.get("channels")
    if not isinstance(chans, list) or not chans:
        return ""
    rows = [[_e(c.get("name", "?")), _e(c.get("action_dims", "")),
             _e(", ".join(str(k) for k in c["state_keys"])
                if isinstance(c.get("state_keys"), list) else c.get("state_keys", "")),
             _signed(c.get("shift")), _num(c.get("shift_subframe"), 2),
             _num(c.get("confidence")), _e(c.get("decision", ""))]
            for c in chans if isinstance(c, dict)]
    out = ("<h2>Channels</h2>" + _table(["channel", "action dims", "state keys", "shift",
                                          "sub-frame", "confidence", "decision"], rows,
                                         "channels"))
    pts = [(str(c.get("name", "?")), c.get("shift_subframe") if _is_num(c.get("shift_subframe"))
            else c.get("shift") if _is_num(c.get("shift")) else None)
           for c in chans if isinstance(c, dict)]
    if 1 < len(pts) <= 60:
        out += _dot_plot(pts, doc["shift"], "channels-plot", "shift per channel",
                         "shift per channel (frames); the line is the corpus estimate")
    return out


def _segments(doc: Mapping[str, Any]) -> str:
    segs = doc.get("segments")
    if not isinstance(segs, list) or not segs:
        return ""
    segs = [s for s in segs if isinstance(s, dict)]
    rows = [[_e(" .. ".join(str(v) for v in s["episodes"]) if isinstance(s.get("episodes"),
                                                                        list) else "?"),
             _signed(s.get("shift")), _num(s.get("confidence"))] for s in segs]
    return ("<h2>Segments</h2>" + _table(["episodes", "shift (frames)", "confidence"], rows,
                                         "segments") + _segment_plot(segs, doc["shift"]))


def _skipped(doc: Mapping[str, Any]) -> str:
    meta = doc.get("input_meta")
    skipped = meta.get("skipped") if isinstance(meta, dict) else None
    if not isinstance(skipped, list) or not skipped:
        return ""
    rows = [[_e(s.get("input", "?")), _e(s.get("reason", ""))] for s in skipped
            if isinstance(s, dict)]
    return "<h2>Skipped inputs</h2>" + _table(["input", "reason"], rows, "skipped")


CSS = """
body { margin: 0 auto; max-width: 980px; padding: 20px 28px 40px; color: #1f2933;
       font: 14px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; }
h1 { font-size: 22px; margin: 0 0 4px; } h2 { font-size: 17px; margin: 26px 0 8px; }
.muted { color: #616e7c; }
.verdict { border-left: 10px solid var(--c); background: #f5f7fa; padding: 12px 18px;
           border-radius: 6px; margin: 14px 0; }
.verdict .decision { display: inline-block; background: var(--c); color: #fff;
                     font-weight: 700; padding: 2px 10px; border-radius: 4px;
                     letter-spacing: .05em; }
.verdict .headline { font-size: 19px; font-weight: 600; margin: 8px 0 2px; }
.verdict ul { margin: 6px 0 0; padding-left: 20px; }
table { border-collapse: collapse; width: 100%; margin: 6px 0 10px; }
th, td { text-align: left; padding: 4px 10px; border-bottom: 1px solid #e4e7eb;
         vertical-align: top; }
thead th { color: #616e7c; font-weight: 600; }
table.facts th { width: 190px; color: #616e7c; font-weight: 500; }
td { font-variant-numeric: tabular-nums; }
svg.plot { width: 100%; height: auto; display: block; margin: 4px 0 10px; }
svg text { font-size: 11px; fill: #52606d; } svg text.label { font-size: 12px; }
.box { fill: #fbfcfd; stroke: #d9e2ec; } .grid { stroke: #eef1f4; } .tick { stroke: #9aa5b1; }
.curve { fill: none; stroke: #1565c0; stroke-width: 2; }
.point { fill: #1565c0; } .point.best { fill: #c62828; }
.chosen { stroke: #c62828; stroke-width: 1.5; stroke-dasharray: 5 3; }
.chosen-label { fill: #c62828; font-weight: 600; }
.interval { fill: #c62828; fill-opacity: .12; }
.segment { stroke: #1565c0; stroke-width: 4; } .nan { fill: #9aa5b1; font-size: 14px; }
details pre { background: #f5f7fa; padding: 10px; overflow-x: auto; font-size: 12px; }
footer { margin-top: 28px; color: #9aa5b1; font-size: 12px; }
"""


def render_html(doc: Mapping[str, Any], source: str = "") -> str:
    """The page for report ``doc`` (checked first; :class:`ReaderError` if it is not one)."""
    from .._version import __version__

    _check(dict(doc), source or "report")
    decision = str(doc["decision"])
    colour = DECISION_COLOURS.get(decision, "#616e7c")
    reasons = [str(r) for r in doc["reasons"]]
    reason_list = ("<ul>" + "".join(f"<li>{_e(r)}</li>" for r in reasons) + "</ul>"
                   if reasons else "")
    title = "actsync audit: " + (", ".join(_inputs(doc)) or source or "report")
    raw = json.dumps(doc, indent=2, allow_nan=True)
    parts = [
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{_e(title)}</title><style>{CSS}</style></head><body>",
        f"<h1>{_e(title)}</h1>",
        f'<p class="muted">schema {_e(doc["schema"])}'
        + (f", from {_e(source)}" if source else "") + "</p>",
        f'<section class="verdict" id="verdict" data-decision="{_e(decision)}" '
        f'data-shift="{doc["shift"]}" style="--c: {colour}">'
        f'<span class="decision">{_e(decision.upper())}</span> '
        f'<span class="muted">{_e(DECISION_WORDS.get(decision, ""))}</span>'
        f'<p class="headline">{_e(headline(doc))}</p>{reason_list}</section>',
        _facts(doc),
        "<h2>Score curve</h2>",
        '<p class="muted">Held-out score of each searched repair shift; the dashed line is the '
        "chosen shift" + (", the band its 95% interval" if doc.get("shift_interval") else "")
        + ".</p>",
        score_plot(doc),
        "<h2>Sessions</h2>", _sessions(doc),
        _channels(doc), _segments(doc), _skipped(doc),
        "<details><summary>The report as JSON</summary><pre>" + _e(raw) + "</pre></details>",
        f"<footer>actsync_ros {_e(__version__)}</footer>",
        "</body></html>",
    ]
    return "\n".join(p for p in parts if p) + "\n"


def write_html(doc: Mapping[str, Any], path: Path, source: str = "") -> None:
    """Render and write atomically (a temporary file, then one rename)."""
    text = render_html(doc, source)
    with atomic_output(Path(path)) as tmp:
        tmp.write_text(text, encoding="utf-8")
