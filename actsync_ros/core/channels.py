"""Channels: groups of action dimensions, each paired with the state it drives.

A channel is audited on its own, because each part of a robot answers its commands with its
own delay (an arm, and a gripper whose command is logged through another path). The text form,
used by ``--channels``, by the ``channels`` audit setting and by readers that know their
layout (``corpus.meta["channels"]``), is::

    NAME=DIMS[:STATE_KEYS];NAME=DIMS[:STATE_KEYS];...

``DIMS`` are action columns: ``6``, ``0-5`` or a comma list of both (``0-2,6``);
``STATE_KEYS`` are state features separated by commas (left out: the corpus's own state
features). ``arm=0-5:robot0_eef_pos;gripper=6:robot0_gripper_qpos`` is the RoboMimic default.

A channel whose name says it is a gripper (``grip``, ``claw``, ``jaw``) is of kind
``gripper``: its command is an absolute open/close target, audited with the state-conditioned
model of ``core/conditioned.py``.
"""
from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np

from .corpus import Corpus, Episode
from .errors import ConfigError, CorpusError

__all__ = ["ActionGroup", "GRIPPER", "channel_kind", "parse_channels", "format_channels",
           "format_dims", "label_shift_channels"]

#: the kind of a channel whose command is an absolute open/close target
GRIPPER = "gripper"
_GRIPPER_NAME = re.compile(r"grip|claw|jaw", re.IGNORECASE)
_NAME = re.compile(r"^[^=;:,\s][^=;:,]*$")
_EXAMPLE = "arm=0-5:robot0_eef_pos;gripper=6:robot0_gripper_qpos"


class ActionGroup(NamedTuple):
    """One channel: its action columns and the state it is paired with.

    ``state_dims`` index the columns of the corpus's single state feature (groups found from
    LeRobot dimension names); ``state_keys`` name whole state features (channels given as
    text); with neither, the corpus's state features are used whole. ``kind`` is ``gripper``
    for an absolute open/close target, else empty (the corpus's action model)."""

    name: str
    action_dims: tuple[int, ...]
    state_dims: tuple[int, ...] = ()
    state_keys: tuple[str, ...] = ()
    kind: str = ""


def channel_kind(name: str) -> str:
    """``gripper`` for a name that says so, else empty."""
    return GRIPPER if _GRIPPER_NAME.search(name) else ""


def _bad(text: str, why: str) -> ConfigError:
    shown = text if len(text) <= 80 else text[:77] + "..."
    return ConfigError(f"channels expects NAME=DIMS[:STATE_KEYS];... (e.g. {_EXAMPLE!r}), "
                       f"got {shown!r}: {why}")


def _dims(text: str, spec: str, name: str) -> tuple[int, ...]:
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        m = re.fullmatch(r"(\d{1,6})(?:\s*-\s*(\d{1,6}))?", part)
        if m is None:
            raise _bad(spec, f"channel {name}: {part!r} is not a dimension (6) or a range "
                             f"(0-5)")
        lo = int(m.group(1))
        hi = int(m.group(2)) if m.group(2) is not None else lo
        if hi < lo:
            raise _bad(spec, f"channel {name}: range {part} runs backwards")
        out.extend(range(lo, hi + 1))
    if len(set(out)) != len(out):
        raise _bad(spec, f"channel {name} names a dimension twice")
    return tuple(out)


def parse_channels(text: str) -> tuple[ActionGroup, ...]:
    """The channels of a ``NAME=DIMS[:STATE_KEYS];...`` text, in order; `ConfigError` for
    anything malformed, a repeated name, or a dimension in two channels."""
    if not isinstance(text, str) or not text.strip():
        raise _bad(str(text), "it is empty")
    out: list[ActionGroup] = []
    for item in (p.strip() for p in text.split(";")):
        if not item:
            continue
        name, eq, rest = item.partition("=")
        name = name.strip()
        if not eq or not _NAME.match(name):
            raise _bad(text, f"{item!r} does not start with a channel name and '='")
        dims_text, colon, keys_text = rest.partition(":")
        dims = _dims(dims_text, text, name)
        keys = tuple(k.strip() for k in keys_text.split(",") if k.strip()) if colon else ()
        if colon and not keys:
            raise _bad(text, f"channel {name}: no state key after ':'")
        if len(set(keys)) != len(keys):
            raise _bad(text, f"channel {name} names a state key twice")
        out.append(ActionGroup(name, dims, (), keys, channel_kind(name)))
    if not out:
        raise _bad(text, "it names no channel")
    names = [g.name for g in out]
    if len(set(names)) != len(names):
        raise _bad(text, "two channels have the same name")
    seen: dict[int, str] = {}
    for g in out:
        for d in g.action_dims:
            if d in seen:
                raise _bad(text, f"dimension {d} is in channels {seen[d]} and {g.name}")
            seen[d] = g.name
    return tuple(out)


def format_dims(dims: Sequence[int]) -> str:
    """``0-5`` for a run, ``0-2,6`` otherwise (the text form of DIMS)."""
    parts: list[str] = []
    ds = [int(d) for d in dims]
    i = 0
    while i < len(ds):
        j = i
        while j + 1 < len(ds) and ds[j + 1] == ds[j] + 1:
            j += 1
        parts.append(str(ds[i]) if i == j else f"{ds[i]}-{ds[j]}")
        i = j + 1
    return ",".join(parts)


def format_channels(groups: Sequence[ActionGroup]) -> str:
    """The text form of channels (what `parse_channels` reads back)."""
    return ";".join(f"{g.name}={format_dims(g.action_dims)}"
                    + (f":{','.join(g.state_keys)}" if g.state_keys else "") for g in groups)


def label_shift_channels(corpus: Corpus, shifts: Mapping[tuple[int, ...], int] |
                         Sequence[tuple[Sequence[int], int]]) -> Corpus:
    """Each group of action columns relabelled by its own offset: a'_t[dims] = a_{t+k}[dims]
    (the injected defect of a channel logged late or early). Steps where any group's source
    leaves the episode are trimmed from every array, states included; columns in no group
    keep their timing. Episodes left with fewer than two steps are dropped (`CorpusError`
    when none is left)."""
    items = list(shifts.items()) if isinstance(shifts, Mapping) else list(shifts)
    width = int(corpus.episodes[0].actions.shape[1])
    plan = [(np.asarray([int(d) for d in dims], dtype=np.int64), int(k)) for dims, k in items]
    for dims, _ in plan:
        if dims.size == 0 or dims.min() < 0 or dims.max() >= width:
            raise ConfigError(f"label_shift_channels: dimensions {dims.tolist()} are not "
                              f"columns of {width}-dimensional actions")
    lo = max([0, *(-k for _, k in plan)])
    hi = max([0, *(k for _, k in plan)])
    eps: list[Episode] = []
    for e in corpus.episodes:
        T = e.n_steps
        keep = np.arange(lo, T - hi, dtype=np.int64)
        if len(keep) < 2:
            continue
        acts = np.asarray(e.actions, dtype=np.float64)[keep].copy()
        for dims, k in plan:
            acts[:, dims] = np.asarray(e.actions, dtype=np.float64)[keep + k][:, dims]
        eps.append(e.cut(int(keep[0]), int(keep[-1]), acts))
    if not eps:
        raise CorpusError(f"label_shift_channels: offsets {[k for _, k in plan]} leave no "
                          f"episode with two or more steps")
    return corpus.with_episodes(eps)
