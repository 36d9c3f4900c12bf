"""`actsync eval SECTION -o DIR`: regenerate the paper's audit evidence."""
from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

__all__ = ["register"]

SECTION_NAMES = ("grid", "wrong-direction", "negative-controls", "clean-stress", "sessions",
                 "robustness", "chunking", "runtime", "human")
DEFAULT_DATA = {"lift": "out/gen/lift200.hdf5", "can": "out/gen/can200.hdf5",
                "square": "out/gen/square200.hdf5"}


def run(args: argparse.Namespace) -> int:
    from ..core.errors import ConfigError
    from ..eval.runner import load_task_corpora, run_eval

    paths = dict(DEFAULT_DATA)
    for item in args.data or []:
        task, sep, p = item.partition("=")
        if not sep:
            raise ConfigError(f"--data expects TASK=PATH, got {item!r}")
        paths[task] = p
    if args.tasks:
        paths = {t: paths[t] for t in args.tasks.split(",") if t in paths}
    missing = [f"{t}: {p}" for t, p in paths.items() if not Path(p).exists()]
    if missing:
        raise ConfigError("dataset(s) not found (" + "; ".join(missing) + "); make them with "
                          "`actsync generate --task Lift --demos 200 -o out/gen/lift200.hdf5`"
                          " (and Can, Square) or pass --data TASK=PATH")
    corpora = load_task_corpora({t: Path(p) for t, p in paths.items()})
    sections = list(SECTION_NAMES) if args.section == "all" else [args.section]
    command = "actsync " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    res = run_eval(sections, corpora, Path(args.output), paths, seed=args.seed, toy=args.toy,
                   command=command)
    print(f"actsync eval: wrote {Path(args.output) / 'audit_eval.json'} and "
          f"{Path(args.output).parent / 'REPORT.md'} ({len(sections)} section(s), "
          f"{len(res) - 1} result groups)")
    return 0


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("eval", help="regenerate the paper's audit evidence",
                       description="Run experiment sections on generated Lift/Can/Square "
                                   "datasets; write audit_eval.json, plots and REPORT.md.")
    p.add_argument("section", choices=("all", *SECTION_NAMES))
    p.add_argument("-o", "--output", default="benchmarks/results", metavar="DIR")
    p.add_argument("--data", action="append", metavar="TASK=PATH",
                   help="dataset per task (default out/gen/<task>200.hdf5)")
    p.add_argument("--tasks", metavar="T1,T2", help="only these tasks")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--toy", action="store_true", help="tiny case counts (for tests)")
    p.set_defaults(func=run)
