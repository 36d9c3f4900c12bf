"""`actsync audit`, `repair`, `corrupt`."""
from __future__ import annotations

import argparse
from pathlib import Path

from .common import (add_audit_options, add_input_options, audit_config, info, load_inputs,
                     refusal, write_json)

__all__ = ["register"]

EXIT_REFUSED = 3


def cmd_audit(args: argparse.Namespace) -> int:
    from ..core import audit

    cfg = audit_config(args)
    corpus = load_inputs(args, args.inputs)
    report = audit(corpus, config=cfg)
    if args.json is not None:
        write_json(report.to_dict(), args.json)
        if args.json == "-":
            return 0
    print("actsync audit: " + ", ".join(args.inputs))
    print(report.summary())
    return 0


def cmd_repair(args: argparse.Namespace) -> int:
    from ..core import audit
    from ..io import WriterError, refuse_same_file, write_relabelled

    src, dst = Path(args.input), Path(args.output)
    if src.exists():
        refuse_same_file(src, dst)
    forced = args.shift != "auto" and args.force
    if args.force and args.shift == "auto":
        raise WriterError("--force needs an explicit --shift N (the audit's estimate is only "
                          "written automatically when its decision is repair)")
    wanted = None if args.shift == "auto" else _int_shift(args.shift)
    cfg = audit_config(args)
    corpus = load_inputs(args, [args.input])
    report = None
    if not forced:
        report = audit(corpus, config=cfg)
        if report.decision != "repair":
            info(refusal("repair", report))
            return EXIT_REFUSED
        if wanted is not None and wanted != report.shift:
            info(f"actsync repair: refused, nothing written: the audit estimates "
                 f"{report.shift:+d}, not {wanted:+d}; add --force to write {wanted:+d} anyway")
            return EXIT_REFUSED
    shift = report.shift if wanted is None and report is not None else int(wanted or 0)
    prov = {"operation": "repair", "shift": shift, "forced": forced,
            "confidence": None if report is None else report.confidence,
            "decision": None if report is None else report.decision}
    write_relabelled(src, dst, shift, prov)
    print(f"actsync repair: wrote {dst} (repair shift {shift:+d}"
          + (", forced)" if forced else f", confidence {report.confidence:.3f})"))  # type: ignore[union-attr]
    return 0


def _int_shift(text: str) -> int:
    from ..core.errors import ConfigError

    try:
        return int(text)
    except ValueError:
        raise ConfigError(f"--shift expects 'auto' or an integer, got {text!r}") from None


def cmd_corrupt(args: argparse.Namespace) -> int:
    from ..io import write_relabelled

    write_relabelled(Path(args.input), Path(args.output), args.shift,
                     {"operation": "corrupt", "label_shift": args.shift})
    print(f"actsync corrupt: wrote {args.output} (label shift {args.shift:+d}: "
          f"a_t <- a_(t{args.shift:+d}))")
    return 0


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("audit", help="estimate the action-state shift and decide",
                       description="Audit one or more inputs as one corpus.")
    p.add_argument("inputs", nargs="+", metavar="INPUT")
    p.add_argument("--json", metavar="PATH|-", help="write the JSON report (- = stdout)")
    add_audit_options(p)
    add_input_options(p)
    p.set_defaults(func=cmd_audit)

    p = sub.add_parser("repair", help="write a repaired copy when the audit says repair",
                       description="Write a repaired copy only when the audit decides repair "
                                   "(or with --shift N --force). Exit 3 when refused.")
    p.add_argument("input", metavar="INPUT")
    p.add_argument("output", metavar="OUTPUT")
    p.add_argument("--shift", default="auto", metavar="auto|N",
                   help="repair shift r (default auto: the audit's estimate)")
    p.add_argument("--force", action="store_true",
                   help="with --shift N: write even when the audit does not decide repair")
    add_audit_options(p)
    add_input_options(p)
    p.set_defaults(func=cmd_repair)

    p = sub.add_parser("corrupt", help="inject a label shift (experiments, tests)",
                       description="Write a copy with a_t <- a_(t+K), trimming invalid steps.")
    p.add_argument("input", metavar="INPUT")
    p.add_argument("output", metavar="OUTPUT")
    p.add_argument("--shift", type=int, required=True, metavar="K")
    p.set_defaults(func=cmd_corrupt)
