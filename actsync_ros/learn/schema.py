"""The ``actsync.bc/1`` results schema: its name and what a run of it holds (kind and per-seed
conditions), shared by the results file and the tables written from it."""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from .conditions import KIND_NAMES, KINDS
from .errors import LearnError

__all__ = ["SCHEMA", "DEFAULT_KIND", "run_kind", "run_conditions"]

SCHEMA = "actsync.bc/1"
DEFAULT_KIND = "label_shift"


def run_kind(run: Mapping[str, Any]) -> str:
    """The kind of a results-file run (absent: a label shift)."""
    return str(run.get("kind", DEFAULT_KIND))


def run_conditions(run: Mapping[str, Any]) -> tuple[str, ...]:
    """The main conditions a results-file run reports per seed, in table order."""
    kind = KINDS.get(run_kind(run))
    if kind is None:
        raise LearnError(f"unknown kind {run_kind(run)!r} in a results file (known: "
                         f"{', '.join(KIND_NAMES)})")
    return kind.conditions(())
