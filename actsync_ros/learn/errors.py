"""Errors of the learning adapters (a CoreError, so the CLI reports them in one line)."""
from __future__ import annotations

from ..core.errors import CoreError

__all__ = ["LearnError", "require"]


class LearnError(CoreError):
    """A behaviour-cloning or rollout input is unusable (bad dataset, env args, budget)."""


def require(module: str, extra: str) -> object:
    """Import an optional heavy dependency, naming what to install when it is missing."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as err:
        raise LearnError(f"{module} is needed for {extra}; install the learn extra: "
                         f"pip install 'actsync_ros[learn]'") from err
