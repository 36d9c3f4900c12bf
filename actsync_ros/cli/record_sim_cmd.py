"""`actsync record-sim`: scripted robosuite demos recorded as a ROS 2 bag with command latency."""
from __future__ import annotations

import argparse
from pathlib import Path

from ..sim.tasks import TASKS

__all__ = ["register", "run"]


def run(args: argparse.Namespace) -> int:
    from ..io.atomic import atomic_output
    from ..io.paths import refuse_existing
    from ..sim.record import record_sim

    out = Path(args.output)
    refuse_existing(out, args.overwrite)
    # the bag is written under a free sibling name and renamed over OUT when complete: a
    # failed or interrupted run leaves the old OUT (or none) as it was
    with atomic_output(out, "name") as target:
        res = record_sim(args.task, args.demos, target, latency_s=args.latency_ms / 1000.0,
                         seed=args.seed, container=args.storage, state_hz=args.state_hz,
                         progress=not args.quiet)
    steps = sum(len(d.actions) for d in res.demos)
    print(f"actsync record-sim: wrote {out} ({len(res.demos)} demos of {args.task}, "
          f"{steps} control steps, {res.attempts} attempts, commands stamped "
          f"{args.latency_ms:+g} ms late)")
    return 0


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "record-sim", help="record scripted robosuite demos as a ROS 2 bag",
        description="Drive the scripted expert in robosuite and write a ROS 2 bag (MCAP by "
                    "default) with joint states and end-effector pose at --state-hz, 20 Hz "
                    "commands stamped --latency-ms late, a gripper command and the flattened "
                    "MuJoCo state. `actsync convert OUT` turns it into RoboMimic HDF5.")
    p.add_argument("--task", default="Lift", choices=tuple(TASKS),
                   help="robosuite task (default Lift)")
    p.add_argument("--demos", type=int, required=True, metavar="N",
                   help="successful demos to record")
    p.add_argument("--latency-ms", type=float, default=0.0, metavar="L",
                   help="command stamps are this many ms late (negative: early)")
    p.add_argument("-o", "--output", required=True, metavar="OUT",
                   help="bag to create (a directory; a file for --storage ros1/bare-mcap)")
    p.add_argument("--seed", type=int, default=0, metavar="N")
    p.add_argument("--storage", default="mcap", choices=("mcap", "sqlite3", "bare-mcap", "ros1"),
                   help="container (default: ROS 2 bag with MCAP storage)")
    p.add_argument("--state-hz", type=float, default=100.0, metavar="HZ",
                   help="rate of the state topics, a multiple of 20 (default 100)")
    p.add_argument("--overwrite", action="store_true", help="replace OUT if it exists")
    p.add_argument("--quiet", action="store_true",
                   help="no progress on stderr (default: a bar on a terminal, else a line "
                        "per tenth of the demos)")
    p.set_defaults(func=run)
