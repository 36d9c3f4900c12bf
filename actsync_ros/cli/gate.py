"""`actsync audit --fail-on DECISIONS --summary-md PATH`: the audit as a CI gate."""
from __future__ import annotations

import argparse
import os
from typing import TYPE_CHECKING, NamedTuple, get_args

if TYPE_CHECKING:
    from ..core.report import AuditReport

__all__ = ["add_gate_options", "gate_options", "Gate", "finish", "EXIT_FAIL_ON"]

#: the exit status when the decision is one that --fail-on lists
EXIT_FAIL_ON = 4


class Gate(NamedTuple):
    fail_on: frozenset[str]   # decisions that fail the run (exit 4)
    summary: str | None       # where the Markdown summary goes (- = stdout)
    append: bool              # summary is $GITHUB_STEP_SUMMARY: appended, not replaced


def add_gate_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--fail-on", metavar="DECISIONS",
                   help="exit 4 when the decision is one of these (comma list of clean, "
                        "repair, inspect, warn, abstain; e.g. repair,inspect)")
    p.add_argument("--summary-md", metavar="PATH|-",
                   help="write a short Markdown summary (- = stdout; appended when PATH is "
                        "$GITHUB_STEP_SUMMARY)")


def gate_options(args: argparse.Namespace) -> Gate:
    """The gate settings of a command line, checked before anything is read."""
    from ..core.errors import ConfigError
    from ..core.report import Decision

    known = get_args(Decision)
    names = [x.strip().lower() for x in (args.fail_on or "").split(",") if x.strip()]
    unknown = [x for x in names if x not in known]
    if unknown or (args.fail_on is not None and not names):
        raise ConfigError(f"--fail-on expects a comma list of {', '.join(known)}, got "
                          f"{args.fail_on!r}")
    dest = args.summary_md
    if dest == "-" and getattr(args, "json", None) == "-":
        raise ConfigError("--json - and --summary-md - both write to stdout; give one of "
                          "them a file path")
    step = os.environ.get("GITHUB_STEP_SUMMARY")
    append = bool(dest and dest != "-" and step
                  and os.path.abspath(dest) == os.path.abspath(step))
    return Gate(frozenset(names), dest, append)


def finish(gate: Gate, report: AuditReport) -> int:
    """Write the summary and give the exit status the gate decides (0 or 4)."""
    if gate.summary is not None:
        from ..eval.summary_md import render_summary, write_summary

        write_summary(render_summary(report), gate.summary, gate.append)
    return EXIT_FAIL_ON if report.decision in gate.fail_on else 0
