"""Which topics the bag's streams come from (as configured, recorded in the bag, or picked by
type), each turned into a decoding sink."""
from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ...core.errors import ConfigError
from ..errors import ReaderError
from ..msgtypes import (COMMAND_TYPES, CONTROLLER_STATE, MSG_TYPES, ODOMETRY, SCALAR_TYPES,
                        STATE_TYPES, TF_MESSAGE, Field, field_of, for_layout, timed_field)
from ..tfchain import TF_STATIC_TOPIC, TF_TOPIC, parse_tf_spec, tf_key
from .config import RECORDING_TOPIC, SIM_STATE_KEY, BagConfig, Stream
from .containers import OpenBag, _topic_list, _why
from .streams import _ROLES_SAMPLED, _Growing, _Sink, _TfSink

#: buffers are first sized for the index's message count, up to this many rows (a damaged
#: index can claim any count)
_EXPECT_MAX = 1 << 22

def _pick(topics: Mapping[str, tuple[str, int]], role: str, path: Path,
          taken: Sequence[str] = ()) -> str:
    """The one topic of the preferred types for ``role`` (not one of ``taken``), else a
    ReaderError."""
    order = ((("geometry_msgs/msg/PoseStamped",), ("sensor_msgs/msg/JointState",),
              (ODOMETRY,), ("std_msgs/msg/Float64MultiArray",)) if role == "state" else
             (("geometry_msgs/msg/TwistStamped", "trajectory_msgs/msg/JointTrajectory"),
              ("geometry_msgs/msg/Twist",), ("std_msgs/msg/Float64MultiArray",)))
    flag = "--state-topic" if role == "state" else "--action-topic"
    for types in order:
        cands = sorted(t for t, (typ, n) in topics.items()
                       if typ in types and n > 0 and not t.startswith("/actsync/")
                       and t not in taken)
        if len(cands) == 1:
            return cands[0]
        if len(cands) > 1:
            raise ReaderError(f"{path}: several {role} topics could be meant "
                              f"({', '.join(cands)}); choose one with {flag}")
    raise ReaderError(f"{path}: no {role} topic of a supported type; choose one with {flag} "
                      f"(topics present: {_topic_list(topics)})")


def _need(topics: Mapping[str, tuple[str, int]], topic: str, allowed: Sequence[str], role: str,
          path: Path) -> str:
    if topic not in topics:
        raise ReaderError(f"{path}: no topic {topic} (topics present: {_topic_list(topics)})")
    typ = topics[topic][0]
    if typ not in allowed:
        raise ReaderError(f"{path}: {role} topic {topic} has type {typ}; supported: "
                          f"{', '.join(allowed)}")
    return typ


def _recording_defaults(bag: OpenBag, topics: Mapping[str, tuple[str, int]]
                        ) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """``bags`` settings and env_args a recorder stored in the bag itself, if any (the first
    message of RECORDING_TOPIC: a JSON object with optional ``bags`` and ``env_args`` objects).
    """
    if topics.get(RECORDING_TOPIC, ("", 0))[0] != "std_msgs/msg/String":
        return {}, None
    where = f"{bag.path}: {RECORDING_TOPIC}"
    for _, _, msg in bag.messages([RECORDING_TOPIC]):
        text = getattr(msg, "data", None)
        if not isinstance(text, str):
            raise ReaderError(f"{where} is not a std_msgs/String message")
        try:
            doc = json.loads(text)
        except (ValueError, RecursionError) as err:
            raise ReaderError(f"{where} is not JSON ({_why(err)}); re-record the bag or "
                              f"pass the topics with --state-topic/--action-topic") from err
        if not isinstance(doc, dict):
            raise ReaderError(f"{where}: expected a JSON object, got "
                              f"{type(doc).__name__}")
        bags, env = doc.get("bags"), doc.get("env_args")
        for name, v in (("bags", bags), ("env_args", env)):
            if v is not None and not isinstance(v, dict):
                raise ReaderError(f"{where}: {name!r} must be a JSON object, got "
                                  f"{type(v).__name__}")
        return dict(bags or {}), (None if env is None else dict(env))
    return {}, None


def _recorded_config(bag: OpenBag, rec: Mapping[str, Any]) -> BagConfig:
    try:
        return BagConfig.from_mapping(rec)
    except ConfigError as err:
        raise ReaderError(f"{bag.path}: {RECORDING_TOPIC}: {err}") from err

def _sinks(cfg: BagConfig, topics: Mapping[str, tuple[str, int]], path: Path,
           typestore: Any = None) -> list[_Sink]:
    state, action = _default_streams(cfg, topics, path)
    out: list[_Sink] = []
    keys: set[str] = set()

    def sink(role: str, topic: str, key: str, typ: str, used: str, ex: Any,
             header: bool | None = None) -> _Sink:
        hdr = (typ in MSG_TYPES and MSG_TYPES[typ].header and not cfg.use_log_time
               if header is None else header)
        t = MSG_TYPES.get(typ)
        if t is not None and t.layouts and typestore is not None \
                and typ in getattr(typestore, "fielddefs", {}):
            ex = for_layout(t, ex, [f for f, _ in typestore.fielddefs[typ][1]])
        rows = bool(t is not None and t.row_time and role != "marker")
        if rows:
            assert t is not None
            ex = timed_field(t, ex)
        buf = _Growing(role in _ROLES_SAMPLED, min(topics[topic][1], _EXPECT_MAX))
        return _Sink(role, topic, key, ex, hdr, typ, used, buf,
                     joint_names=typ in MSG_TYPES and bool(MSG_TYPES[typ].names_path),
                     row_time=rows)

    tf = [s for s in state if _is_tf(s)]
    for s in tf:
        out.append(_tf_sink(cfg, topics, path, s))
        keys.add(out[-1].key)
    for role, streams in (("state", state), ("obs", cfg.obs)):
        for s in streams:
            if s in tf:
                continue
            typ = _need(topics, s.topic, STATE_TYPES, role, path)
            used, ex = field_of(typ, s.topic, s.field, "state")
            key = s.feature_key(used, typ)
            if key in keys or key == SIM_STATE_KEY:
                raise ReaderError(f"{path}: two state streams would both be called {key!r}; "
                                  f"give them distinct keys in the bags: config")
            keys.add(key)
            out.append(sink(role, s.topic, key, typ, used, ex))
    both = topics.get(action.topic, ("", 0))[0] == CONTROLLER_STATE
    if action.topic in {s.topic for s in (*state, *cfg.obs)} and not both:
        raise ReaderError(f"{path}: topic {action.topic} cannot be both a state and the "
                          f"command; choose them with --state-topic and --action-topic")
    typ = _need(topics, action.topic, COMMAND_TYPES, "command", path)
    used, ex = field_of(typ, action.topic, action.field, "command")
    out.append(sink("action", action.topic, "action", typ, used, ex))
    if cfg.gripper:
        g = cfg.gripper
        typ = _need(topics, g.topic, (*COMMAND_TYPES, *SCALAR_TYPES), "gripper", path)
        used, ex = field_of(typ, g.topic, g.field, "command")
        out.append(sink("gripper", g.topic, "gripper", typ, used, ex))
    if cfg.sim_state_topic:
        typ = _need(topics, cfg.sim_state_topic, ("std_msgs/msg/Float64MultiArray",),
                    "simulator state", path)
        used, ex = field_of(typ, cfg.sim_state_topic, "data", "state")
        out.append(sink("sim_state", cfg.sim_state_topic, SIM_STATE_KEY, typ, used, ex,
                        header=False))
    if cfg.episode_topic:
        if cfg.episode_topic not in topics:
            raise ReaderError(f"{path}: no episode marker topic {cfg.episode_topic} (topics "
                              f"present: {_topic_list(topics)})")
        typ = topics[cfg.episode_topic][0]
        out.append(sink("marker", cfg.episode_topic, "marker", typ, "", Field(())))
    return out


def _is_tf(s: Stream) -> bool:
    """``/tf:BASE->TIP``: a pose composed from the TF tree."""
    return s.topic == TF_TOPIC and s.field is not None and "->" in s.field


def _tf_sink(cfg: BagConfig, topics: Mapping[str, tuple[str, int]], path: Path, s: Stream
             ) -> _TfSink:
    assert s.field is not None
    spec = parse_tf_spec(s.field, f"{path}: --state-topic {s.topic}:{s.field}")
    have = [t for t in (TF_TOPIC, TF_STATIC_TOPIC) if t in topics]
    if TF_TOPIC not in have:
        raise ReaderError(f"{path}: a TF state needs a {TF_TOPIC} topic (topics present: "
                          f"{_topic_list(topics)})")
    for t in have:
        if topics[t][0] != TF_MESSAGE:
            raise ReaderError(f"{path}: {t} has type {topics[t][0]}; a TF state needs "
                              f"{TF_MESSAGE}")
    _, ex = field_of(TF_MESSAGE, s.topic, None, "state")
    return _TfSink("state", TF_TOPIC, tf_key(spec, s.key), ex, False, TF_MESSAGE,
                   f"{spec.base}->{spec.tip}:{spec.field}", _Growing(True),
                   extra_topics=tuple(t for t in have if t != TF_TOPIC), spec=spec,
                   stamps=not cfg.use_log_time)


def _default_streams(cfg: BagConfig, topics: Mapping[str, tuple[str, int]], path: Path
                     ) -> tuple[tuple[Stream, ...], Stream]:
    """The state streams and the command stream: as configured, else picked by type. A
    controller state gives both (``TOPIC:feedback`` and ``TOPIC:reference``): when it is
    the state and no command is named, and, with no topic named, when it is the bag's only
    candidate."""
    ctrl = sorted(t for t, (typ, n) in topics.items() if typ == CONTROLLER_STATE and n > 0)
    state = cfg.state
    if not state:
        others = [t for t, (typ, n) in topics.items() if n > 0 and typ in STATE_TYPES
                  and typ != CONTROLLER_STATE and not t.startswith("/actsync/")]
        if len(ctrl) == 1 and not others and (cfg.action is None
                                              or cfg.action.topic == ctrl[0]):
            state = (Stream(ctrl[0], "feedback"),)
        else:
            state = (Stream(_pick(topics, "state", path)),)
    action = cfg.action
    if action is None and len(state) == 1 and \
            topics.get(state[0].topic, ("", 0))[0] == CONTROLLER_STATE:
        action = Stream(state[0].topic, "reference")
    if action is None:
        action = Stream(_pick(topics, "command", path, [s.topic for s in state]))
    return state, action


