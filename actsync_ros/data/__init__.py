"""Package data: a small generated Lift dataset for demos and tests.

``lift_sample.hdf5`` holds 25 scripted Lift demonstrations (low-dim RoboMimic layout, gzip),
made with ``actsync generate --task Lift --demos 25 --seed 1 --compress``.
"""
from __future__ import annotations

from pathlib import Path

__all__ = ["SAMPLE_LIFT", "sample_path"]

SAMPLE_LIFT = "lift_sample.hdf5"


def sample_path(name: str = SAMPLE_LIFT) -> Path:
    """Path of a bundled dataset (installed next to this module)."""
    path = Path(__file__).with_name(name)
    if not path.exists():
        from ..io.errors import ReaderError

        raise ReaderError(f"bundled dataset {name} is missing from {path.parent}; reinstall "
                          f"actsync_ros")
    return path
