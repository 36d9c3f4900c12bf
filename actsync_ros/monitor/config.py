"""The monitor's parameters, validated once at start and frozen into dataclasses.

Names follow the contract: global parameters (``window_s`` ...) plus, per session listed in
``sessions``, dotted parameters ``<session>.state_topic`` and so on. Values arrive as a plain
``{name: value}`` mapping (from the node's parameter overrides), so this module needs no rclpy
and a typo is an error, never a silent default.

The audit's own settings are not re-declared here: :class:`MonitorConfig` nests the core's
:class:`~actsync_ros.core.AuditConfig`, and the node parameters of :data:`AUDIT_PARAMETERS`
(``max_shift``, ``tau``, ``estimator``, ``seed``, ``n_splits``) are its fields, with its checks
and the defaults of :data:`LIVE_AUDIT`.
"""
from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import MISSING, dataclass, fields
from typing import Any

from ..core import AuditConfig, ConfigError
from ..core.config import AUDIT_RULES, Rule
from ..io.errors import ReaderError
from ..io.msgtypes import TF_MESSAGE
from ..io.tfchain import TfSpec, is_tf_spec, parse_tf_spec
from .messages import MESSAGE_TYPES, SHARED_TOPIC_TYPES, STATE_ONLY_TYPES, field_choices

__all__ = ["SessionConfig", "MonitorConfig", "parse_parameters", "GLOBAL_DEFAULTS",
           "SESSION_DEFAULTS", "IGNORED_PARAMETERS", "AUDIT_PARAMETERS", "LIVE_AUDIT",
           "tf_state_spec"]

#: node parameters that are fields of the nested AuditConfig (its defaults, its checks)
AUDIT_PARAMETERS = ("max_shift", "tau", "estimator", "seed", "n_splits")
#: how a live window differs from a dataset: the low-data rung counts blocks, not demos, the
#: search range is ``max_shift`` frames (the window's period is known), and the held-out score
#: is averaged over 3 seeded block splits: a 30 s window holds 7-8 blocks, so one 70/30 split
#: scores every shift on 2-3 held-out blocks, and which ones they are decided between
#: neighbouring shifts for many audits in a row (docs/monitor.md, "One held-out split or three")
LIVE_AUDIT = AuditConfig(low_data_episodes=2, max_shift_s=None, n_splits=3)

# parameters every rclpy node has; not ours to validate
IGNORED_PARAMETERS = ("use_sim_time", "start_type_description_service")
_IGNORED_PREFIXES = ("qos_overrides.",)
#: parameters of earlier versions, and what replaced them
_RETIRED = {"change_confirm": "change_threshold", "change_vote_s": "change_settle_s"}
_SESSION_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


@dataclass(frozen=True)
class SessionConfig:
    name: str                          # session id: status name "actsync: <name>", hardware_id
    state_topic: str                   # the robot's measured state
    state_type: str                    # one of messages.MESSAGE_TYPES
    command_topic: str                 # the command / action stream (defines the control grid)
    command_type: str
    control_period_s: float = 0.0      # 0 = median command interval
    state_field: str = ""              # which part of the state message ("" = the type's default)
    command_field: str = ""            # which part of the command message
    state_qos: str = "sensor_data"     # sensor_data (best effort) | reliable
    command_qos: str = "reliable"      # reliable | sensor_data (for best-effort publishers)
    robot: str = ""                    # sessions of one robot must agree (else ERROR); "" = none
    action_model: str = "auto"         # auto | delta | target (absolute position targets)
    expected_shift_s: float = math.nan  # target commands: the declared offset (s); NaN = none


@dataclass(frozen=True)
class MonitorConfig:
    sessions: tuple[SessionConfig, ...]
    audit: AuditConfig = LIVE_AUDIT    # the core's settings (AUDIT_PARAMETERS and the rest)
    window_s: float = 30.0             # sliding window audited per session (seconds of stamps)
    audit_period_s: float = 2.0        # wall-clock period of the audits
    block_steps: int = 0               # control steps per pseudo-episode; 0 = auto from window
    min_blocks: int = 4                # blocks needed before the first audit
    stale_after_s: float = 0.0         # silence (wall clock) before STALE; 0 = auto
    change_hold_s: float = 0.0         # how long a shift change stays ERROR; 0 = window_s
    change_drift: float = 0.2          # CUSUM: evidence per audit an alternative must beat
    change_threshold: float = 5.0      # CUSUM: accumulated evidence that confirms a change
    change_settle_s: float = 0.0       # full-window audits pooled before the shift is final
                                       # (seconds of audits); 0 = window_s
    backjump_s: float = 0.5            # a stamp this far behind the newest resets the window
    max_rate_hz: float = 1000.0        # highest message rate buffered in full (sizes buffers)
    qos_depth: int = 1000              # subscription queue depth (1 s of a 1 kHz stream)
    gap_factor: float = 3.0            # a stream silence longer than this many periods splits
    audit_worker: bool = True          # audit in a worker process (False: in the audit thread)
    evidence_horizon_s: float = 120.0  # stream time the session's level weighs audits over
    min_evidence_s: float = 0.0        # motion seconds before a shift may be WARN;
                                       # 0 = 0.9 window_s
    evidence_tau: float = 0.40         # how much better than alignment (relative loss) the
                                       # accumulated best shift must fit to be WARN
    rate_tolerance: float = 0.25       # a command rate this far (relative) from the declared
                                       # period is WARN
    subframe_n: int = 1                # >1: a state stream at least twice the command rate is
                                       # also re-gridded at 1/subframe_n frame (sub-frame
                                       # latency; each audit costs about subframe_n fits)

    @property
    def max_shift(self) -> int:
        return self.audit.max_shift

    @property
    def tau(self) -> float:
        return self.audit.tau

    @property
    def estimator(self) -> str:
        return self.audit.estimator

    @property
    def seed(self) -> int:
        return self.audit.seed

    @property
    def stale_s(self) -> float:
        if self.stale_after_s > 0:
            return self.stale_after_s
        return max(5.0, 3.0 * self.audit_period_s)

    @property
    def hold_s(self) -> float:
        return self.change_hold_s if self.change_hold_s > 0 else self.window_s

    @property
    def evidence_needed_s(self) -> float:
        """Seconds of motion the accumulated evidence needs before it may say WARN."""
        return self.min_evidence_s if self.min_evidence_s > 0 else 0.9 * self.window_s

    @property
    def settle_audits(self) -> int:
        """Full-window audits pooled before the confirmed shift is final (one window's worth
        unless ``change_settle_s`` says otherwise)."""
        settle = self.change_settle_s if self.change_settle_s > 0 else self.window_s
        return max(1, math.ceil(settle / self.audit_period_s - 1e-9))

    @property
    def buffer_capacity(self) -> int:
        return int(math.ceil(self.window_s * self.max_rate_hz * 1.25)) + 64

    def audit_config(self) -> AuditConfig:
        """The core's settings for a live window."""
        return self.audit

    def audit_config_for(self, session: SessionConfig) -> AuditConfig:
        """The core's settings for one session's window: its action model and, for absolute
        targets, its declared expected offset; the search range stays ``max_shift`` frames."""
        import dataclasses

        exp = None if math.isnan(session.expected_shift_s) else session.expected_shift_s
        return dataclasses.replace(self.audit, action_model=session.action_model,
                                   expected_shift_s=exp)

    def blocks_for(self, period_s: float) -> int:
        """Block length: ~1/6 of the window, at least 4 * max_shift, at most 100 steps."""
        if self.block_steps > 0:
            return self.block_steps
        window_steps = int(self.window_s / period_s) if period_s > 0 else 0
        return max(4 * self.max_shift, min(100, window_steps // 6))


GLOBAL_DEFAULTS: dict[str, Any] = {
    **{f.name: f.default for f in fields(MonitorConfig) if f.name not in ("sessions", "audit")},
    **{k: getattr(LIVE_AUDIT, k) for k in AUDIT_PARAMETERS}}
SESSION_DEFAULTS: dict[str, Any] = {f.name: f.default for f in fields(SessionConfig)
                                    if f.name != "name" and f.default is not MISSING}
_REQUIRED_SESSION = ("state_topic", "state_type", "command_topic", "command_type")
#: how each parameter's value is read (its range is checked with the others, below); the
#: audit's own parameters by AuditConfig's rules
_KINDS = {"bool": Rule("bool"), "float": Rule("float"), "int": Rule("int"),
          "str": Rule("str", empty=True)}
_RULES: dict[str, Rule] = {
    **{f.name: _KINDS[str(f.type)] for f in (*fields(MonitorConfig), *fields(SessionConfig))
       if str(f.type) in _KINDS},
    **{k: AUDIT_RULES[k] for k in AUDIT_PARAMETERS},
    "expected_shift_s": Rule("float", nan=True)}  # NaN: no declared offset


def _coerce(name: str, key: str, value: Any) -> Any:
    return _RULES[key].check(f"parameter {name}", value)


def _check_global(c: MonitorConfig) -> None:
    positive = ("window_s", "audit_period_s", "max_rate_hz", "gap_factor", "change_threshold",
                "evidence_horizon_s", "rate_tolerance", "evidence_tau")
    for key in positive:
        if not getattr(c, key) > 0:
            raise ConfigError(f"parameter {key} must be > 0, got {getattr(c, key)}")
    for key in ("stale_after_s", "change_hold_s", "change_drift", "change_settle_s",
                "backjump_s", "min_evidence_s"):
        if getattr(c, key) < 0:
            raise ConfigError(f"parameter {key} must be >= 0, got {getattr(c, key)}")
    if c.block_steps and c.block_steps <= c.max_shift:
        raise ConfigError(f"parameter block_steps ({c.block_steps}) must exceed max_shift "
                          f"({c.max_shift}), or be 0 for automatic")
    if c.min_blocks < 2:
        raise ConfigError(f"parameter min_blocks must be >= 2, got {c.min_blocks}")
    if c.subframe_n < 1:
        raise ConfigError(f"parameter subframe_n must be >= 1, got {c.subframe_n}")
    if c.qos_depth < 1:
        raise ConfigError(f"parameter qos_depth must be >= 1, got {c.qos_depth}")
    from ..core import ESTIMATORS

    if c.estimator not in ESTIMATORS:
        raise ConfigError(f"parameter estimator must be one of {', '.join(ESTIMATORS)}, "
                          f"got {c.estimator!r}")


def tf_state_spec(s: SessionConfig) -> TfSpec:
    """The TF chain a session's state is composed from: ``state_topic: /tf:BASE->TIP``, or
    ``/tf:BASE->TIP:FIELD`` for the orientation or the whole pose (as ``--state-topic``)."""
    where = f"parameter {s.name}.state_topic"
    if not is_tf_spec(s.state_topic):
        raise ConfigError(f"{where}: a {TF_MESSAGE} state names the chain of frames, "
                          f"/tf:BASE->TIP (e.g. /tf:base_link->tool0), got {s.state_topic!r}")
    if s.state_field:
        raise ConfigError(f"parameter {s.name}.state_field: a TF state takes its part of the "
                          f"pose from the topic (/tf:BASE->TIP:orientation, :pose); leave "
                          f"state_field empty")
    try:
        return parse_tf_spec(s.state_topic.partition(":")[2], where)
    except ReaderError as err:
        raise ConfigError(str(err)) from None


def _check_session(s: SessionConfig) -> None:
    if s.state_type == TF_MESSAGE:
        tf_state_spec(s)
    elif is_tf_spec(s.state_topic):
        raise ConfigError(f"parameter {s.name}.state_topic {s.state_topic} names a TF chain; "
                          f"set {s.name}.state_type: {TF_MESSAGE}")
    for role in ("state", "command"):
        topic = getattr(s, f"{role}_topic")
        mtype = getattr(s, f"{role}_type")
        if not topic:
            raise ConfigError(f"parameter {s.name}.{role}_topic is empty")
        if role == "command" and mtype in STATE_ONLY_TYPES:
            raise ConfigError(f"parameter {s.name}.{role}_type: {mtype}: "
                              f"{STATE_ONLY_TYPES[mtype]}")
        if mtype == TF_MESSAGE:
            continue
        if mtype not in MESSAGE_TYPES:
            raise ConfigError(f"parameter {s.name}.{role}_type: unsupported message type "
                              f"{mtype!r}; supported: {', '.join(MESSAGE_TYPES)}")
        fld = getattr(s, f"{role}_field")
        if fld and fld not in field_choices(mtype):
            raise ConfigError(f"parameter {s.name}.{role}_field: {fld!r} is not a field of "
                              f"{mtype}; choose one of {', '.join(field_choices(mtype))}")
    if s.state_topic == s.command_topic and not (
            s.state_type == s.command_type and s.state_type in SHARED_TOPIC_TYPES):
        raise ConfigError(f"session {s.name}: state_topic and command_topic are the same topic")
    if s.control_period_s < 0:
        raise ConfigError(f"parameter {s.name}.control_period_s must be >= 0 (0 = infer), "
                          f"got {s.control_period_s}")
    if s.action_model not in ("auto", "delta", "target"):
        raise ConfigError(f"parameter {s.name}.action_model must be auto, delta or target, "
                          f"got {s.action_model!r}")
    if math.isinf(s.expected_shift_s):
        raise ConfigError(f"parameter {s.name}.expected_shift_s must be a finite number of "
                          f"seconds (or .nan for none), got {s.expected_shift_s}")
    for key in ("state_qos", "command_qos"):
        if getattr(s, key) not in ("sensor_data", "reliable"):
            raise ConfigError(f"parameter {s.name}.{key} must be sensor_data or reliable, "
                              f"got {getattr(s, key)!r}")


def parse_parameters(values: Mapping[str, Any]) -> MonitorConfig:
    """Validate the node's parameters (name -> value) into a frozen MonitorConfig."""
    values = {k: v for k, v in values.items()
              if k not in IGNORED_PARAMETERS and not k.startswith(_IGNORED_PREFIXES)}
    sessions = values.get("sessions")
    if sessions is None:
        raise ConfigError("parameter sessions is missing: list the session names, e.g. "
                          "sessions: [\"arm\"] (see config/monitor.yaml)")
    if isinstance(sessions, str) or not isinstance(sessions, (list, tuple)) or not sessions \
            or not all(isinstance(s, str) for s in sessions):
        raise ConfigError(f"parameter sessions expects a non-empty list of names, got "
                          f"{sessions!r}")
    names = list(sessions)
    for n in names:
        if not _SESSION_NAME.match(n):
            raise ConfigError(f"session name {n!r} must start with a letter and hold only "
                              f"letters, digits and _")
    if len(set(names)) != len(names):
        raise ConfigError(f"parameter sessions lists a name twice: {names}")
    known_global = set(GLOBAL_DEFAULTS) | {"sessions"}
    per: dict[str, dict[str, Any]] = {n: {} for n in names}
    glob: dict[str, Any] = {}
    for key, value in values.items():
        if key == "sessions":
            continue
        head, dot, tail = key.partition(".")
        if dot and head in per:
            if tail not in SESSION_DEFAULTS and tail not in _REQUIRED_SESSION:
                known = sorted(set(SESSION_DEFAULTS) | set(_REQUIRED_SESSION))
                raise ConfigError(f"unknown parameter {key}; per-session parameters are "
                                  f"{', '.join(known)}")
            per[head][tail] = _coerce(key, tail, value)
        elif key in known_global:
            glob[key] = _coerce(key, key, value)
        elif key in _RETIRED:
            raise ConfigError(f"parameter {key} is gone: shift changes are confirmed by a "
                              f"CUSUM now; set {_RETIRED[key]} instead (see "
                              f"config/monitor.yaml)")
        elif dot:
            raise ConfigError(f"parameter {key} names session {head!r}, which is not listed in "
                              f"sessions {names}")
        else:
            raise ConfigError(f"unknown parameter {key}; known: {', '.join(sorted(known_global))}"
                              f" and <session>.<name>")
    built = []
    for n in names:
        missing = [k for k in _REQUIRED_SESSION if k not in per[n]]
        if missing:
            raise ConfigError(f"session {n} lacks parameter(s) "
                              f"{', '.join(f'{n}.{k}' for k in missing)}")
        s = SessionConfig(name=n, **per[n])
        _check_session(s)
        built.append(s)
    audit = {k: glob.pop(k) for k in AUDIT_PARAMETERS if k in glob}
    try:
        nested = AuditConfig.from_mapping(audit, base=LIVE_AUDIT)
    except ConfigError as err:
        raise ConfigError(f"parameter {err}") from err
    cfg = MonitorConfig(sessions=tuple(built), audit=nested, **glob)
    _check_global(cfg)
    return cfg
