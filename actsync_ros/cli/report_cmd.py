"""`actsync report REPORT.json -o report.html`: an audit report as one self-contained page."""
from __future__ import annotations

import argparse
from pathlib import Path

from .common import add_overwrite_option, check_paths

__all__ = ["register"]


def cmd_report(args: argparse.Namespace) -> int:
    from ..eval.html_report import read_report, write_html

    check_paths(args, [args.report], writes=[args.output])
    doc = read_report(Path(args.report))
    write_html(doc, Path(args.output), source=args.report)
    print(f"actsync report: wrote {args.output} (decision {doc['decision']}, "
          f"shift {doc['shift']:+d})")
    return 0


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("report", help="turn an audit's JSON report into a self-contained "
                       "HTML page", description="Render the JSON that `actsync audit --json` "
                       "wrote as one HTML file (no scripts, no network): the verdict and its "
                       "reasons, the score curve with the chosen shift, per-session, "
                       "per-channel and per-segment tables and plots.")
    p.add_argument("report", metavar="REPORT.json")
    p.add_argument("-o", "--output", required=True, metavar="OUT.html",
                   help="the HTML file to write")
    add_overwrite_option(p)
    p.set_defaults(func=cmd_report)
