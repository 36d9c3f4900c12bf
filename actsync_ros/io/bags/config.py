"""The ``bags:`` settings: which topics and fields become the corpus, and how episodes are cut."""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

from ...core.config import Rule
from ...core.errors import ConfigError
from ..grid import SUBFRAME_MAX_ROWS, SUBFRAME_N
from ..msgtypes import feature_name

__all__ = ["Stream", "BagConfig", "SIM_STATE_KEY", "RECORDING_TOPIC"]


#: Episode.states key of the flattened simulator state (written as the HDF5 ``states``)
SIM_STATE_KEY = "sim_state"
#: a std_msgs/String topic whose JSON describes a recording (``bags`` defaults, ``env_args``)
RECORDING_TOPIC = "/actsync/recording"


# --- configuration ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Stream:
    """One topic and the float field taken from it."""

    topic: str
    field: str | None = None   # None: the type's default (see msgtypes.MSG_TYPES)
    key: str | None = None     # feature name in the corpus / HDF5 obs; None: from the topic

    @classmethod
    def parse(cls, spec: Any, where: str) -> Stream:
        """``"/topic"``, ``"/topic:field"`` or a mapping with topic, field, key."""
        if isinstance(spec, str):
            topic, _, fld = spec.partition(":")
            if not topic:
                raise ConfigError(f"{where}: empty topic name")
            return cls(topic, fld or None)
        if isinstance(spec, Mapping):
            unknown = sorted(set(spec) - {"topic", "field", "key"})
            if unknown or "topic" not in spec:
                raise ConfigError(f"{where}: expected topic, field, key; got "
                                  f"{', '.join(map(str, spec)) or 'nothing'}")
            return cls(str(spec["topic"]), _opt_str(spec.get("field")), _opt_str(spec.get("key")))
        raise ConfigError(f"{where}: expected a topic name or a mapping, got {spec!r}")

    def feature_key(self, used_field: str, msgtype: str) -> str:
        """The feature name: ``key`` when given, else named by what the field is
        (``/robot0/eef_pose`` position -> ``robot0_eef_pos``, ``/robot0/joint_states``
        position -> ``robot0_joint_pos``; see ``msgtypes.feature_name``)."""
        return self.key or feature_name(self.topic, msgtype, used_field)


def _opt_str(v: Any) -> str | None:
    return None if v is None else str(v)


@dataclass(frozen=True)
class BagConfig:
    """How a bag becomes a corpus (the ``bags:`` section of the settings file)."""

    state: tuple[Stream, ...] = ()      # state streams (empty: pick one by type)
    obs: tuple[Stream, ...] = ()        # further streams kept as observations, not audited
    action: Stream | None = None        # command stream (None: pick one by type)
    gripper: Stream | None = None       # separate gripper command, appended to the action
    sim_state_topic: str | None = None  # flattened simulator state -> HDF5 ``states``
    episode_topic: str | None = None    # optional marker: each message starts an episode
    gap_s: float = 0.5                  # a command silence longer than this ends an episode
    block_steps: int = 200              # runs longer than 3x this are cut into blocks of it
    min_steps: int = 20                 # shorter episodes are dropped (and counted)
    block_s: float = 5.0                # ... and blocks last at least this long (high rates)
    min_s: float = 1.0                  # ... and episodes shorter than this are dropped too
    use_log_time: bool = False          # ignore header stamps, use the bag's log time
    fixed_blocks: bool = False          # cut every run into block_steps blocks (the remainder
    #                                     joins the last), as the live monitor's window does
    session: str | None = None          # session name (default: the bag's name)
    subframe_n: int = SUBFRAME_N        # state re-gridded at j/subframe_n of a period after
    #                                     each command when the state is at least twice as
    #                                     fast (Episode.substates); 1: control ticks only
    subframe_max_rows: int = SUBFRAME_MAX_ROWS  # no finer grid above this many fine rows
    #                                     (commands x subframe_n x state streams): memory
    #                                     stays bounded

    @classmethod
    def from_mapping(cls, m: Mapping[str, Any] | None, base: BagConfig | None = None
                     ) -> BagConfig:
        cfg = base or cls()
        if not m:
            return cfg
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(m) - known)
        if unknown:
            raise ConfigError(f"bags: unknown setting(s) {', '.join(unknown)}; known: "
                              f"{', '.join(sorted(known))}")
        ch: dict[str, Any] = {k: _RULES[k].check(f"bags.{k}", v) for k, v in m.items()}
        return replace(cfg, **ch)


_STREAM = Rule("parsed", parse=Stream.parse)
#: what every ``bags:`` setting accepts (a test keeps it in step with BagConfig's fields)
_RULES: dict[str, Rule] = {
    "state": Rule("list", item=_STREAM), "obs": Rule("list", item=_STREAM),
    "action": replace(_STREAM, optional=True), "gripper": replace(_STREAM, optional=True),
    **{k: Rule("str", optional=True) for k in ("sim_state_topic", "episode_topic", "session")},
    **{k: Rule("float", 0, lo_open=True) for k in ("gap_s", "block_s", "min_s")},
    **{k: Rule("int", 1) for k in ("block_steps", "min_steps", "subframe_n",
                                   "subframe_max_rows")},
    **{k: Rule("bool") for k in ("use_log_time", "fixed_blocks")},
}
