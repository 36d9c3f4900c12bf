"""Action models: what the shifted regressor of the ridge audit is, and how dimensions group.

- ``delta``: the logged action itself (the paper's model: end-effector deltas, velocities).
- ``target``: absolute position targets (LeRobot joint targets, absolute end-effector
  targets). A target predicts the next position, not the change, and targets move smoothly,
  so a_{t+r} - s_t fits every r almost equally well (a flat curve). What pins the timing down
  is the *change* of the target: the state change Δs_t is regressed on a_{t+r} - a_{t+r-1}
  plus the previous state change s_t - s_{t-1} (the arm's momentum). On the real G1 arms this
  gives confidence 0.12 against 0.018 for the target error a_{t+r} - s_t (docs/lerobot.md).
- ``auto``: ``target`` is considered only when state and action carry the same named
  dimensions (a position target per joint); then both models are fitted and the one with the
  higher held-out coupling wins. Otherwise ``delta``.

Groups (channels, ``core/channels.py``): given as text (the ``channels`` setting,
``--channels``), or by a reader that knows its layout (``corpus.meta["channels"]``: RoboMimic
7-D actions with a gripper state, bags with a gripper topic), or, when names are known, split
by what they drive (``arms``, ``hands``, ``gripper``), because each answers its commands with
its own delay (the G1's hands about 9 frames after its arms). Each group is audited on its
own; the first is the top level.
"""
from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from .channels import ActionGroup, parse_channels
from .config import AuditConfig
from .corpus import Corpus
from .errors import ConfigError, CorpusError
from .joints import VELOCITY

__all__ = ["ACTION_MODELS", "ActionGroup", "action_groups", "dim_names", "expected_frames",
           "group_corpus", "group_of", "group_state_keys", "resolve_max_shift",
           "target_compatible"]

ACTION_MODELS = ("auto", "delta", "target")

#: group name -> pattern on a dimension name (first match wins; the rest are "arms")
_GROUP_PATTERNS: tuple[tuple[str, re.Pattern[str]], ...] = (
    ("hands", re.compile(r"hand|finger|thumb|pinky", re.IGNORECASE)),
    ("gripper", re.compile(r"grip|claw|jaw", re.IGNORECASE)),
)
_GROUP_ORDER = ("arms", "hands", "gripper")


def dim_names(corpus: Corpus, which: str) -> tuple[str, ...] | None:
    """The dimension names a reader recorded (``meta['action_names']`` or
    ``meta['state_names']``), or None."""
    v = corpus.meta.get(f"{which}_names") if corpus.meta else None
    if isinstance(v, (list, tuple)) and all(isinstance(x, str) for x in v):
        return tuple(v)
    return None


def group_of(name: str) -> str:
    for group, pat in _GROUP_PATTERNS:
        if pat.search(name):
            return group
    return "arms"


def action_groups(corpus: Corpus, channels: str | None = None) -> list[ActionGroup]:
    """The channels a corpus is audited in: ``channels`` (text, see ``core/channels.py``)
    when given, else the reader's ``meta["channels"]``, else groups of paired action/state
    dimensions by name. Empty when none applies (then the corpus is audited whole), and
    always for a corpus that is itself one channel (``meta["group"]``). `ConfigError` when a
    channel names an action dimension the corpus does not have."""
    if corpus.meta.get("group") is not None:
        return []
    hint = corpus.meta.get("channels")
    text = channels if channels is not None else hint if isinstance(hint, str) else None
    if text is not None:
        return _checked(corpus, parse_channels(text), "channels" if channels is not None
                        else "the reader's channels")
    return _named_groups(corpus)


def _checked(corpus: Corpus, groups: tuple[ActionGroup, ...], what: str) -> list[ActionGroup]:
    """Channels checked against the actions' width; a channel that names no state feature
    is paired with the same-named state dimensions when the names pair up (LeRobot), else
    with the corpus's state features whole."""
    if not corpus.episodes:
        return []
    width = int(corpus.episodes[0].actions.shape[1])
    for g in groups:
        bad = [d for d in g.action_dims if d >= width]
        if bad:
            raise ConfigError(f"{what}: channel {g.name} names action dimension(s) "
                              f"{', '.join(map(str, bad))}, but the actions have {width} "
                              f"(0-{width - 1})")
    a_names, s_names = dim_names(corpus, "action"), dim_names(corpus, "state")
    if (a_names is None or s_names is None or len(corpus.state_keys) != 1
            or len(a_names) != width):
        return list(groups)
    where = {n: i for i, n in enumerate(s_names)}
    out = []
    for g in groups:
        if not g.state_keys and all(a_names[d] in where for d in g.action_dims):
            g = g._replace(state_dims=tuple(where[a_names[d]] for d in g.action_dims))
        out.append(g)
    return out


def _named_groups(corpus: Corpus) -> list[ActionGroup]:
    """Groups of paired action/state dimensions by name; empty when names are unknown, do not
    pair up, or all fall in one group."""
    a_names, s_names = dim_names(corpus, "action"), dim_names(corpus, "state")
    if a_names is None or s_names is None or len(set(a_names)) != len(a_names):
        return []
    where = {n: i for i, n in enumerate(s_names)}
    if any(n not in where for n in a_names):
        return []
    dims: dict[str, list[int]] = {}
    for i, n in enumerate(a_names):
        dims.setdefault(group_of(n), []).append(i)
    if len(dims) < 2:
        return []
    return [ActionGroup(g, tuple(dims[g]), tuple(where[a_names[i]] for i in dims[g]))
            for g in _GROUP_ORDER if g in dims]


def group_state_keys(corpus: Corpus, group: ActionGroup) -> tuple[str, ...]:
    """The state features a group is paired with: its own, else the corpus's."""
    return group.state_keys or tuple(corpus.state_keys)


def group_corpus(corpus: Corpus, group: ActionGroup) -> Corpus:
    """The corpus restricted to one group: its action dims, and its state features
    (``state_keys``, whole) or its state dims of the (single) state feature (``state_dims``).
    `CorpusError` when an episode lacks one of the state features."""
    a_idx = list(group.action_dims)
    meta = {k: v for k, v in corpus.meta.items() if k != "channels"}
    cols: list[int] | None = None  # columns of the single state feature, or whole features
    if group.state_dims and not group.state_keys:
        if len(corpus.state_keys) != 1:
            raise ConfigError("dimension groups need exactly one state feature")
        keys = tuple(corpus.state_keys)
        cols = list(group.state_dims)
        a_names, s_names = dim_names(corpus, "action"), dim_names(corpus, "state")
        if a_names is not None and s_names is not None:
            meta["action_names"] = [a_names[i] for i in a_idx]
            meta["state_names"] = [s_names[i] for i in cols]
    else:
        keys = group_state_keys(corpus, group)
        for e in corpus.episodes:
            missing = [k for k in keys if k not in e.states]
            if missing:
                raise CorpusError(
                    f"episode {e.episode_id or '?'} has no state feature "
                    f"{', '.join(missing)} for channel {group.name} (available: "
                    f"{', '.join(sorted(e.states))}); read it with --state-keys")
        meta.pop("action_names", None)
        meta.pop("state_names", None)
    eps = tuple(replace(e, states=_pick(e.states, keys, cols),
                        actions=np.asarray(e.actions)[:, a_idx],
                        substates=(None if e.substates is None
                                   or any(k not in e.substates for k in keys)
                                   else _pick(e.substates, keys, cols)))
                for e in corpus.episodes)
    meta["group"] = group.name
    return Corpus(eps, keys, corpus.period_s, corpus.inputs, meta)


def _pick(arrays: Mapping[str, Any], keys: tuple[str, ...], cols: list[int] | None
          ) -> dict[str, Any]:
    """The named features, whole or (``cols``) their last-axis columns."""
    return {k: arrays[k] if cols is None else np.asarray(arrays[k])[..., cols] for k in keys}


def target_compatible(corpus: Corpus) -> tuple[bool, str]:
    """Whether the target model applies: the same named dimensions in state and action."""
    a_names, s_names = dim_names(corpus, "action"), dim_names(corpus, "state")
    da = int(corpus.episodes[0].actions.shape[1])
    ds = int(sum(np.asarray(corpus.episodes[0].states[k]).reshape(
        len(corpus.episodes[0].states[k]), -1).shape[1] for k in corpus.state_keys))
    if a_names is None or s_names is None:
        return False, "state and action dimensions are not named"
    if corpus.meta.get("action_quantity") == VELOCITY:
        return False, "the commands are velocities (JointState velocity), not targets"
    if da != ds or list(a_names) != list(s_names):
        return False, (f"state ({ds}) and action ({da}) dimensions do not carry the same "
                       f"names")
    return True, f"state and action carry the same {da} named dimensions"


def resolve_max_shift(cfg: AuditConfig, period_s: float | None) -> int:
    """K in frames: round(max_shift_s / period) when both are known, else ``max_shift``."""
    if cfg.max_shift_s is None or period_s is None or not period_s > 0:
        return cfg.max_shift
    return max(1, int(round(cfg.max_shift_s / period_s)))


def expected_frames(cfg: AuditConfig, period_s: float | None) -> int | None:
    """The declared expected offset in frames (``expected_shift_s`` needs a known period)."""
    if cfg.expected_shift is not None:
        return int(cfg.expected_shift)
    if cfg.expected_shift_s is None:
        return None
    if period_s is None or not period_s > 0:
        raise ConfigError("expected_shift_s needs a known control period; give "
                          "--expected-shift N in frames instead")
    return int(round(cfg.expected_shift_s / period_s))

