"""A short Markdown summary of one audit (``actsync audit --summary-md``), for CI job pages.

It gives the decision, the shift in frames and milliseconds, the confidence, the channels,
the segments, the reasons and the command that repairs the input. Written whole to a new file
(atomically), to stdout, or appended to the GitHub Actions step summary.
"""
from __future__ import annotations

import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from ..core.report import AuditReport, _dims
from .html_report import DECISION_WORDS

__all__ = ["render_summary", "write_summary", "repair_commands"]

_BAGS = ("rosbag2", "mcap", "ros1bag")


def _ms(frames: float, period_s: float | None) -> str:
    return "" if period_s is None else f" ({frames * period_s * 1000:+.0f} ms)"


def _cell(x: object) -> str:
    return str(x).replace("|", "\\|").replace("\n", " ")


def _out_path(src: str, fmt: str) -> str:
    p = Path(src.rstrip("/"))
    if fmt == "lerobot":
        return str(p.with_name(p.name + "_repaired"))
    return str(p.with_name(p.stem + "_repaired.hdf5"))


def repair_commands(report: AuditReport, inputs: Sequence[str],
                    formats: Sequence[str]) -> list[str]:
    """The commands that write a repaired copy of each input (none when nothing needs it).
    A repair decision on one input is written as the audit decides; a shift that needs a
    review first (inspect, warn), or one found over several inputs, is written explicitly."""
    shift = report.repair_shift
    if shift == 0 or report.decision in ("clean", "abstain"):
        return []
    explicit = report.decision != "repair" or len(inputs) > 1
    flags = f" --shift {shift} --force" if explicit else ""
    out = []
    for src, fmt in zip(inputs, formats):
        q = shlex.quote(src)
        if fmt in _BAGS:  # a bag is not rewritten: convert it to RoboMimic HDF5, repaired
            if explicit:
                p = Path(src.rstrip("/"))
                mid = str(p.with_name(p.stem + ".hdf5"))
                out.append(f"actsync convert {q} -o {shlex.quote(mid)} && actsync repair "
                           f"{shlex.quote(mid)} {shlex.quote(_out_path(mid, fmt))}{flags}")
            else:
                out.append(f"actsync convert {q} -o {shlex.quote(_out_path(src, fmt))} "
                           f"--repair")
        else:
            out.append(f"actsync repair {q} {shlex.quote(_out_path(src, fmt))}{flags}")
    return out


def _format(raw: str) -> str:
    from ..io.errors import ReaderError
    from ..io.hf_cache import resolve_input
    from ..io.load import detect_format

    try:
        return detect_format(Path(resolve_input(raw)))
    except ReaderError:
        return "unknown"


def render_summary(report: AuditReport) -> str:
    """The Markdown summary of ``report``, its inputs named as the user gave them."""
    d = report.decision
    inputs = list(report.inputs)
    formats = [_format(i) for i in inputs]
    lines = [f"### actsync audit: {d.upper()}", "",
             "Input" + ("s" if len(inputs) > 1 else "") + ": "
             + ", ".join(f"`{_cell(i)}`" for i in inputs)
             + f" ({report.n_episodes} episodes, {report.n_samples} samples"
             + ("" if report.period_s is None else f", {1 / report.period_s:g} Hz") + ")", "",
             "| | |", "|---|---|",
             f"| decision | **{d}**: {DECISION_WORDS.get(d, '')} |",
             f"| shift | {report.shift:+d} frames{_ms(report.shift, report.period_s)} |"]
    if report.shift_subframe is not None:
        iv = ("" if report.shift_interval is None else
              f", 95% {report.shift_interval[0]:+.2f}..{report.shift_interval[1]:+.2f}")
        lines.append(f"| sub-frame shift | {report.shift_subframe:+.2f} frames{iv} |")
    lines.append(f"| confidence | {report.confidence:.3f} (needed: {report.tau:.2f}) |")
    if report.expected_shift is not None:
        lines.append(f"| expected shift | {report.expected_shift:+d} frames "
                     f"(repair shift {report.repair_shift:+d}) |")
    lines.append(f"| action model | {report.action_model} |")
    if report.channels:
        lines += ["", "| channel | action dims | shift | confidence | decision |",
                  "|---|---|---|---|---|"]
        lines += [f"| {_cell(c['name'])} | {_dims(c['action_dims'])} | {c['shift']:+d}"
                  f"{_ms(c['shift'], report.period_s)} | {c['confidence']:.3f} | "
                  f"{c['decision']} |" for c in report.channels]
    if report.segments:
        lines += ["", "| segment (episodes) | shift | confidence |", "|---|---|---|"]
        lines += [f"| {s['episodes'][0]}..{s['episodes'][1]} | {s['shift']:+d}"
                  f"{_ms(s['shift'], report.period_s)} | {s['confidence']:.3f} |"
                  for s in report.segments]
    if report.reasons:
        lines += ["", "Reasons:"] + [f"- {_cell(r)}" for r in report.reasons]
    skipped = report.extras.get("input_meta", {}).get("skipped") or []
    if skipped:
        lines += ["", "Skipped as unreadable:"] + [
            f"- `{_cell(s.get('input'))}`: {_cell(s.get('reason'))}" for s in skipped]
    cmds = repair_commands(report, inputs, formats)
    if cmds:
        review = "" if d == "repair" else " after review"
        lines += ["", f"Repair{review}:", "```", *cmds, "```"]
    else:
        lines += ["", "Nothing to repair."]
    return "\n".join(lines) + "\n"


def write_summary(text: str, dest: str, append: bool) -> None:
    """``text`` to stdout (``-``), appended to ``dest`` (the step summary), or to a new file
    written atomically."""
    if dest == "-":
        sys.stdout.write(text)
        return
    from ..io import WriterError
    from ..io.atomic import atomic_output

    try:
        if append:
            with open(dest, "a", encoding="utf-8") as fh:
                fh.write(text + "\n")
            return
        with atomic_output(Path(dest)) as tmp:
            Path(tmp).write_text(text, encoding="utf-8")
    except OSError as err:
        raise WriterError(f"{dest}: could not write the summary ({err.strerror or err})") \
            from err
