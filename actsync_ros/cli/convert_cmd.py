"""`actsync convert`."""
from __future__ import annotations

import argparse

__all__ = ["register"]


def run(args: argparse.Namespace) -> int:
    from ..core.errors import CoreError

    raise CoreError("actsync convert is not built yet")


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("convert", help="(not built yet)")
    p.set_defaults(func=run)
