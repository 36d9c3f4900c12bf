"""``hf://datasets/ORG/NAME`` inputs, found on this disk only: never a network call.

A LeRobot dataset is looked for where LeRobot and the Hugging Face hub keep their copies:

1. ``$HF_LEROBOT_HOME/ORG/NAME`` (LeRobot's root; default ``$HF_HOME/lerobot``, and
   ``$HF_HOME`` defaults to ``$XDG_CACHE_HOME/huggingface`` or ``~/.cache/huggingface``);
2. the hub cache (``$HF_HUB_CACHE``, default ``$HF_HOME/hub``):
   ``datasets--ORG--NAME/snapshots/<revision>/``, the revision ``refs/main`` names, else the
   newest snapshot by modification time.

A dataset in neither place is a ``ReaderError`` that gives the download command.
"""
from __future__ import annotations

import os
import re
from collections.abc import Mapping
from pathlib import Path

from .errors import ReaderError

__all__ = ["HF_PREFIX", "is_hf_uri", "resolve_hf", "resolve_input"]

HF_PREFIX = "hf://"
_URI = re.compile(r"hf://datasets/([A-Za-z0-9][A-Za-z0-9_.-]*)/([A-Za-z0-9][A-Za-z0-9_.-]*)/?")


def is_hf_uri(raw: object) -> bool:
    return isinstance(raw, str) and raw.startswith(HF_PREFIX)


def _hf_home(env: Mapping[str, str]) -> Path:
    if env.get("HF_HOME"):
        return Path(env["HF_HOME"]).expanduser()
    cache = env.get("XDG_CACHE_HOME") or "~/.cache"
    return Path(cache).expanduser() / "huggingface"


def _lerobot_home(env: Mapping[str, str]) -> Path:
    if env.get("HF_LEROBOT_HOME"):
        return Path(env["HF_LEROBOT_HOME"]).expanduser()
    return _hf_home(env) / "lerobot"


def _hub_cache(env: Mapping[str, str]) -> Path:
    for key in ("HF_HUB_CACHE", "HUGGINGFACE_HUB_CACHE"):
        if env.get(key):
            return Path(env[key]).expanduser()
    return _hf_home(env) / "hub"


def _snapshot(repo: Path) -> Path | None:
    """The snapshot ``refs/main`` names, else the newest one, of a hub-cache repository."""
    snaps = repo / "snapshots"
    try:
        ref = (repo / "refs" / "main").read_text(encoding="utf-8").strip()
    except (OSError, UnicodeDecodeError):
        ref = ""
    if ref and "/" not in ref and (snaps / ref).is_dir():
        return snaps / ref
    try:
        found = [p for p in snaps.iterdir() if p.is_dir()]
    except OSError:
        return None
    return max(found, key=lambda p: (p.stat().st_mtime, p.name)) if found else None


def resolve_hf(uri: str, env: Mapping[str, str] | None = None) -> Path:
    """The local directory of ``hf://datasets/ORG/NAME`` (``env``: the environment, default
    ``os.environ``). Raises ``ReaderError`` for another form or a dataset not on this disk."""
    env = os.environ if env is None else env
    m = _URI.fullmatch(uri)
    if m is None:
        raise ReaderError(f"{uri}: expected hf://datasets/ORG/NAME (a LeRobot dataset in the "
                          f"local Hugging Face cache)")
    org, name = m.groups()
    home = _lerobot_home(env) / org / name
    if home.is_dir():
        return home
    hub = _hub_cache(env) / f"datasets--{org}--{name}"
    snap = _snapshot(hub)
    if snap is not None:
        return snap
    raise ReaderError(f"{uri}: not on this disk (looked in {home} and {hub}/snapshots); "
                      f"download it first: hf download {org}/{name} --repo-type dataset")


def resolve_input(raw: str) -> str:
    """An INPUT as a path: ``hf://`` URIs resolved from the local cache, the rest unchanged."""
    return str(resolve_hf(raw)) if is_hf_uri(raw) else raw
