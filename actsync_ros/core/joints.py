"""Named dimensions: the command's joints matched to the state's by name.

A robot's state often names more joints than its commands drive (a 9-joint JointState with
the fingers, 7-joint arm targets), in another order. Matched by name, the audit regresses the
state of exactly the joints the commands drive, in the commands' order, and the dimension
names (``meta['action_names']``, ``meta['state_names']``) tell the action models that each
command is a target for the state of the same name (``action_models.target_compatible``).
Readers call :func:`named_corpus` with the names their messages carry; the report lists the
match in ``input_meta.joints``.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .corpus import Corpus, Episode

__all__ = ["JointMatch", "match_joints", "in_order", "named_corpus", "VELOCITY"]

FloatArray = NDArray[np.float64]
#: ``meta['action_quantity']`` of commands that are velocities (JointState ``velocity``)
VELOCITY = "velocity"


class JointMatch(NamedTuple):
    matched: tuple[str, ...]        # in the command's order
    state_only: tuple[str, ...]
    command_only: tuple[str, ...]
    action_idx: tuple[int, ...]     # the matched joints' columns in the command
    state_idx: tuple[int, ...]      # ... and in the state

    def record(self) -> dict[str, list[str]]:
        return {"matched": list(self.matched), "state_only": list(self.state_only),
                "command_only": list(self.command_only)}


def match_joints(command: Sequence[str] | None, state: Sequence[str] | None
                 ) -> JointMatch | None:
    """The joints both name; None when either list is missing, empty or names a joint
    twice (then names cannot pair dimensions)."""
    if not command or not state or len(set(command)) != len(command) \
            or len(set(state)) != len(state):
        return None
    where = {n: i for i, n in enumerate(state)}
    matched = tuple(n for n in command if n in where)
    have = set(command)
    return JointMatch(matched, tuple(n for n in state if n not in have),
                      tuple(n for n in command if n not in where),
                      tuple(i for i, n in enumerate(command) if n in where),
                      tuple(where[n] for n in matched))


def in_order(names: Sequence[str], ref: Sequence[str], vals: FloatArray) -> FloatArray:
    """Rows of values named ``names`` in the order of ``ref`` (a stream's first name list);
    ``(n, 0)`` (malformed) when they name other joints. Rows without names are taken as they
    are."""
    if not names or tuple(names) == tuple(ref):
        return vals
    if len(names) != len(ref) or set(names) != set(ref) or vals.shape[1] != len(names):
        return np.empty((len(vals), 0))
    pos = {nm: i for i, nm in enumerate(names)}
    return vals[:, [pos[nm] for nm in ref]]


def named_corpus(corpus: Corpus, state_key: str, command_names: Sequence[str] | None,
                 state_names: Sequence[str] | None, *, joints: bool = True,
                 velocity: bool = False) -> Corpus:
    """The corpus with the command's dimensions matched by name to those of the state feature
    ``state_key``: only the matched ones are kept, the state's in the command's order
    (``substates`` too). Action columns past the named ones (a separate gripper command)
    stay. ``joints``: record the match in ``meta['joints']`` (names from the messages'
    name lists, not from the message table). ``velocity``: the commands are velocities,
    never position targets (``meta['action_quantity']``). Unchanged when nothing matches."""
    m = match_joints(command_names, state_names)
    meta = dict(corpus.meta)
    if velocity:
        meta["action_quantity"] = VELOCITY
    if m is None or not corpus.episodes or not m.matched:
        if m is not None and joints:
            meta["joints"] = m.record()
        return replace(corpus, meta=meta)
    assert command_names is not None
    width = int(corpus.episodes[0].actions.shape[1])
    extra = tuple(range(len(command_names), width))
    a_idx = list(m.action_idx + extra)
    s_idx = list(m.state_idx)

    def taken(v: FloatArray, idx: list[int]) -> FloatArray:
        """The columns ``idx`` of ``v``; ``v`` itself where they are all of them, in order
        (the joints already match: nothing to copy)."""
        v = np.asarray(v)
        if idx == list(range(v.shape[-1])) and v.flags.c_contiguous:
            return v
        return np.ascontiguousarray(v[..., idx])

    def cols(arrays: Mapping[str, FloatArray]) -> dict[str, FloatArray]:
        return {k: (taken(v, s_idx) if k == state_key else v) for k, v in arrays.items()}

    def matched(e: Episode) -> Episode:
        acts, states = taken(e.actions, a_idx), cols(e.states)
        old = e.substates
        subs = None if old is None else cols(old)
        if acts is e.actions and all(states[k] is e.states[k] for k in states) and \
                (subs is None or old is None or all(subs[k] is old[k] for k in subs)):
            return e    # every column where it was
        return replace(e, actions=acts, states=states, substates=subs)

    eps = [matched(e) for e in corpus.episodes]
    if joints:
        meta["joints"] = m.record()
    if not extra and tuple(corpus.state_keys) == (state_key,):
        meta["action_names"] = list(m.matched)
        meta["state_names"] = list(m.matched)
    return replace(corpus, episodes=tuple(eps), meta=meta)
