"""`actsync sim-teleop`: the scripted robosuite expert published live (same as `sim_teleop`)."""
from __future__ import annotations

import argparse

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    from ..ros.sim_teleop import add_arguments

    p = sub.add_parser("sim-teleop", help="publish a scripted robosuite teleop session live "
                       "(joint states, end-effector pose, commands) with an optional label "
                       "shift or command latency")
    add_arguments(p)
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from ..ros.sim_teleop import run

    return run(args)
