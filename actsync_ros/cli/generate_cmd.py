"""`actsync generate`: scripted robosuite demonstrations in RoboMimic HDF5."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..sim.tasks import TASKS
from .common import add_overwrite_option, check_paths, info

__all__ = ["register", "run"]


def run(args: argparse.Namespace) -> int:
    from ..sim.generate import generate_dataset

    check_paths(args, [], writes=[args.output, args.report])
    report = generate_dataset(args.task, args.demos, Path(args.output), seed=args.seed,
                              workers=args.workers, progress=not args.quiet,
                              compression="gzip" if args.compress else None,
                              regrasps=args.regrasps)
    if args.report is not None:
        text = json.dumps(report, indent=2) + "\n"
        if str(args.report) == "-":
            print(text, end="")
        else:
            from ..io import atomic_output

            with atomic_output(Path(args.report)) as tmp:
                Path(tmp).write_text(text)
    info(f"actsync generate: wrote {args.output}: {report['n_demos']} {args.task} demos from "
         f"{report['attempts']} attempts (success rate {report['success_rate']:.1%}), "
         f"{report['demos_per_min']:.1f} demos/min, median length "
         f"{report['episode_length']['median']:.0f} steps")
    return 0


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "generate", help="scripted robosuite demonstrations in RoboMimic HDF5",
        description="Run a scripted expert (Panda, OSC_POSE delta control, 20 Hz, horizon 400) "
                    "and write the successful episodes as a RoboMimic low-dim dataset.")
    p.add_argument("--task", required=True, choices=tuple(TASKS), help="robosuite task")
    p.add_argument("--demos", required=True, type=int, metavar="N",
                   help="number of successful demos to keep")
    p.add_argument("-o", "--output", required=True, metavar="OUTPUT.hdf5", help="dataset to write")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="run seed (default 0)")
    p.add_argument("--workers", type=int, default=1, metavar="W",
                   help="worker processes (default 1)")
    p.add_argument("--report", metavar="PATH|-",
                   help="also write the generation report as JSON (- for stdout)")
    p.add_argument("--compress", action="store_true", help="gzip-compress the datasets")
    p.add_argument("--regrasps", type=int, default=0, metavar="N",
                   help="Lift: re-grasp the cube N times before lifting it (set it down, "
                        "open, grasp again), so the gripper opens and closes several times "
                        "per episode (default 0)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_overwrite_option(p, "OUTPUT and the --report file")
    p.set_defaults(func=run)
