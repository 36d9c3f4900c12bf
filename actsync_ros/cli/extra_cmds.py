"""Registration of the subcommands that live in their own modules."""
from __future__ import annotations

import argparse

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    from . import (convert_cmd, eval_cmd, generate_cmd, monitor_cmd, monitor_replay_cmd,
                   record_sim_cmd, sim_teleop_cmd, validate_cmd)

    for mod in (convert_cmd, generate_cmd, validate_cmd, eval_cmd, monitor_cmd,
                monitor_replay_cmd, record_sim_cmd, sim_teleop_cmd):
        mod.register(sub)
    from . import dashboard_cmd, report_cmd  # the live dashboard; an audit as an HTML page
    for extra in (dashboard_cmd, report_cmd):
        extra.register(sub)
