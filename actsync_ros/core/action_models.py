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

Groups: when names are known, the dimensions are split by what they drive (``arms``,
``hands``, ``gripper``) because each answers its targets with its own delay (the G1's hands
about 9 frames after its arms). Each group is audited on its own; the first is the top level.
"""
from __future__ import annotations

import re
from typing import NamedTuple

import numpy as np

from .config import AuditConfig
from .corpus import Corpus, Episode
from .errors import ConfigError

__all__ = ["ACTION_MODELS", "ActionGroup", "action_groups", "dim_names", "expected_frames",
           "group_corpus", "group_of", "resolve_max_shift", "target_compatible"]

ACTION_MODELS = ("auto", "delta", "target")

#: group name -> pattern on a dimension name (first match wins; the rest are "arms")
_GROUP_PATTERNS: tuple[tuple[str, re.Pattern[str]], ...] = (
    ("hands", re.compile(r"hand|finger|thumb|pinky", re.IGNORECASE)),
    ("gripper", re.compile(r"grip|claw|jaw", re.IGNORECASE)),
)
_GROUP_ORDER = ("arms", "hands", "gripper")


class ActionGroup(NamedTuple):
    name: str
    action_dims: tuple[int, ...]
    state_dims: tuple[int, ...]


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


def action_groups(corpus: Corpus) -> list[ActionGroup]:
    """Groups of paired action/state dimensions by name; empty when names are unknown, do not
    pair up, or all fall in one group (then the corpus is audited whole)."""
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


def group_corpus(corpus: Corpus, group: ActionGroup) -> Corpus:
    """The corpus restricted to one group: its action dims, and its state dims of the (single)
    state feature."""
    if len(corpus.state_keys) != 1:
        raise ConfigError("dimension groups need exactly one state feature")
    key = corpus.state_keys[0]
    a_idx, s_idx = list(group.action_dims), list(group.state_dims)
    eps = tuple(Episode(states={key: np.asarray(e.states[key])[:, s_idx]},
                        actions=np.asarray(e.actions)[:, a_idx], episode_id=e.episode_id,
                        session=e.session, timestamps=e.timestamps)
                for e in corpus.episodes)
    meta = dict(corpus.meta)
    a_names, s_names = dim_names(corpus, "action"), dim_names(corpus, "state")
    if a_names is not None and s_names is not None:
        meta["action_names"] = [a_names[i] for i in a_idx]
        meta["state_names"] = [s_names[i] for i in s_idx]
    meta["group"] = group.name
    return Corpus(eps, corpus.state_keys, corpus.period_s, corpus.inputs, meta)


def target_compatible(corpus: Corpus) -> tuple[bool, str]:
    """Whether the target model applies: the same named dimensions in state and action."""
    a_names, s_names = dim_names(corpus, "action"), dim_names(corpus, "state")
    da = int(corpus.episodes[0].actions.shape[1])
    ds = int(sum(np.asarray(corpus.episodes[0].states[k]).reshape(
        len(corpus.episodes[0].states[k]), -1).shape[1] for k in corpus.state_keys))
    if a_names is None or s_names is None:
        return False, "state and action dimensions are not named"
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

