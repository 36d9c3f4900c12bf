"""The composition root: which readers exist, wired in one place.

``READERS`` is the full table of input formats: ``io``'s own readers and the raw robosuite
replay from ``sim`` (imported when a raw file is read, so that this module stays light).
``actsync_ros.load``, the command line, eval, learn and the engine's load jobs all read
through it; nothing registers itself on import.
"""
from __future__ import annotations

import functools
from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

from .core.corpus import Corpus
from .io.load import FORMATS, Reader
from .io.load import load as _load

__all__ = ["READERS", "load", "readers"]


def _read_raw_robosuite(path: Path, **kw: Any) -> Corpus:
    from .sim.replay import read_raw_input

    return read_raw_input(path, session=kw.get("session"))


def readers() -> dict[str, Reader]:
    """A fresh copy of the table (a plain dict: engine jobs carry it to worker processes,
    where each reader is unpickled by its module and name)."""
    return {**FORMATS, "robosuite-raw": _read_raw_robosuite}


#: every input format and its reader
READERS: Mapping[str, Reader] = MappingProxyType(readers())


@functools.wraps(_load)  # the same signature and documentation
def load(*inputs: str | Path, **settings: Any) -> Corpus:
    settings.setdefault("readers", READERS)
    return _load(*inputs, **settings)
