"""The audit's thresholds and estimator defaults, one frozen dataclass.

``config/audit.yaml`` carries the same values; a test keeps the two equal. Unknown keys are an
error, so a typo never becomes a silent default.
"""
from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields

import numpy as np

from .channels import parse_channels
from .errors import ConfigError

__all__ = ["AuditConfig", "AUDIT_RULES", "Rule", "frames_override_seconds", "check_number",
           "check_bool", "check_text"]


def _shown(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def check_number(name: str, value: object, *, integer: bool = False, lo: float | None = None,
                 hi: float | None = None, lo_open: bool = False, hi_open: bool = False
                 ) -> int | float:
    """A finite number (an integer when ``integer``; booleans and text are not numbers) within
    the given bounds, or a `ConfigError` naming the parameter, what it expects and what it got.
    Shared by every settings reader (audit, bags, monitor)."""
    want = "an integer" if integer else "a finite number"
    if lo is not None:
        want += f" {'>' if lo_open else '>='} {lo:g}"
    if hi is not None:
        want += f"{' and' if lo is not None else ''} {'<' if hi_open else '<='} {hi:g}"
    ok = isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))
    if ok:
        v = float(value)  # type: ignore[arg-type]
        ok = math.isfinite(v) and (not integer or v == int(v))
    if not ok:
        raise ConfigError(f"{name} expects {want}, got {_shown(value)}")
    out: int | float = int(value) if integer else float(value)  # type: ignore[call-overload, arg-type]
    if ((lo is not None and (out < lo or (lo_open and out == lo)))
            or (hi is not None and (out > hi or (hi_open and out == hi)))):
        raise ConfigError(f"{name} expects {want}, got {_shown(value)}")
    return out


def check_bool(name: str, value: object) -> bool:
    """true or false (not 0/1, not text)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ConfigError(f"{name} expects true or false, got {_shown(value)}")
    return bool(value)


def check_text(name: str, value: object) -> str:
    """A non-empty string."""
    if not isinstance(value, str) or not value.strip():
        raise ConfigError(f"{name} expects a non-empty string, got {_shown(value)}")
    return value


@dataclass(frozen=True)
class Rule:
    """What one setting accepts, checked by :meth:`check` for every settings reader (the audit,
    the ``bags:`` section, the node parameters, the command line): kind "int", "float", "bool"
    or "str", with optional bounds; "parsed" (a value read by ``parse``, e.g. a topic and
    field) or "list" (one ``item`` or a list of them, as a tuple)."""

    kind: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    optional: bool = False              # None (YAML null) is accepted
    choices: tuple[str, ...] = ()       # for "str": the accepted values (empty: any)
    empty: bool = False                 # for "str": the empty string is accepted
    nan: bool = False                   # for "float": NaN is accepted (a "none" marker)
    parse: Callable[[object, str], object] | None = None  # for "parsed": (value, name)
    item: Rule | None = None            # for "list": the rule of each item

    def check(self, name: str, value: object) -> object:
        if value is None and self.optional:
            return None
        if self.kind == "bool":
            return check_bool(name, value)
        if self.kind == "str":
            if self.empty and isinstance(value, str):
                text = value
            elif self.empty:
                raise ConfigError(f"{name} expects a string, got {_shown(value)}")
            else:
                text = check_text(name, value)
            if self.choices and text not in self.choices:
                raise ConfigError(f"{name} expects one of {', '.join(self.choices)}, "
                                  f"got {_shown(value)}")
            return text
        if self.kind == "parsed" and self.parse is not None:
            return self.parse(value, name)
        if self.kind == "list" and self.item is not None:
            if value is None:
                return ()
            items = value if isinstance(value, list) else [value]
            return tuple(self.item.check(f"{name}[{i}]", v) for i, v in enumerate(items))
        if self.nan and isinstance(value, float) and math.isnan(value):
            return value
        return check_number(name, value, integer=self.kind == "int", lo=self.lo, hi=self.hi,
                            lo_open=self.lo_open, hi_open=self.hi_open)


@dataclass(frozen=True)
class AuditConfig:
    max_shift: int = 10                 # search r in [-max_shift, max_shift] (frames)
    estimator: str = "ridge"            # ridge | insample | correlation | vote | random
    seed: int = 0                       # seed of the demo-level split
    # estimator parameters (used by the estimators that take them)
    alpha: float = 0.01                 # ridge penalty on standardised actions
    huber_delta: float = 1.0            # Huber delta on standardised state changes
    motion_percentile: float = 60.0     # keep steps at or above this motion percentile
    train_frac: float = 0.7             # demo-level train share
    n_splits: int = 1                   # average the held-out score over this many splits
    action_lags: int = 0                # extra covariates: earlier actions a_{t+r-1..}
    state_covariate: bool = False       # extra covariate: the current state s_t
    velocity_covariate: bool = True     # extra covariate: the previous change s_t - s_{t-1}
    ensemble: bool = True               # with covariates: average with the actions-only model
    # the decision ladder
    tau: float = 0.10                   # confidence needed to inspect or repair
    abstain_confidence: float = 0.05    # below this the audit abstains
    min_episodes: int = 2               # fewer episodes: abstain (no demo-level split)
    min_pairs: int = 50                 # fewer usable high-motion steps: abstain
    min_coupling: float = 0.05          # held-out gain over an action-blind model, else abstain
    low_data_episodes: int = 20         # fewer episodes: warn, never inspect or repair
    repair_min_episodes: int = 100      # fewer episodes: inspect instead of repair
    # action models and search range in seconds (LeRobot and other absolute-target data)
    action_model: str = "auto"          # auto | delta | target (see core/action_models.py)
    max_shift_s: float | None = 0.5     # search range in seconds when the period is known;
                                        # an explicit max_shift (frames) overrides it
    max_shift_cap_s: float | None = 2.0  # widen that range, when the estimate lies on its
                                        # edge or the coupling is weak, up to this many
                                        # seconds; None (or a range given): fixed range
    expected_shift: int | None = None   # target data: the declared offset (frames) ...
    expected_shift_s: float | None = None  # ... or in seconds; decisions become relative to it
    # channels: groups of action dims audited apart (core/channels.py)
    channels: str | None = None         # "NAME=DIMS[:STATE_KEYS];..." (None: the reader's
                                        # channels, or groups from dimension names)
    gripper_alpha: float = 0.01         # gripper channels' state-conditioned model: ridge
                                        # penalty per step (core/conditioned.py)
    gripper_huber_delta: float = 0.3    # ... and its Huber delta on standardised changes

    def __post_init__(self) -> None:
        for f in fields(self):
            rule = AUDIT_RULES.get(f.name)  # every field has one (a test checks)
            if rule is not None:
                object.__setattr__(self, f.name, rule.check(f.name, getattr(self, f.name)))
        if self.expected_shift is not None and self.expected_shift_s is not None:
            raise ConfigError("give expected_shift (frames) or expected_shift_s (seconds), "
                              "not both")
        if self.channels is not None:
            parse_channels(self.channels)  # a malformed text is an error here, not later
        if self.abstain_confidence > self.tau:
            raise ConfigError(f"abstain_confidence ({self.abstain_confidence}) must not exceed "
                              f"tau ({self.tau})")

    @classmethod
    def from_mapping(cls, values: Mapping[str, object], base: AuditConfig | None = None
                     ) -> AuditConfig:
        """``base`` (default: the defaults) with the given settings replaced; every value is
        checked for its type and range, and an unknown name is an error."""
        if not isinstance(values, Mapping):
            raise ConfigError(f"audit settings must be a mapping of name to value, got "
                              f"{type(values).__name__}")
        known = [f.name for f in fields(cls)]
        unknown = sorted(k if isinstance(k, str) and k.isidentifier() else _shown(k)
                         for k in values if k not in known)
        if unknown:
            raise ConfigError(f"unknown audit setting(s) {', '.join(unknown)}; "
                              f"known: {', '.join(known)}")
        clean = {str(k): AUDIT_RULES[str(k)].check(str(k), v) for k, v in values.items()}
        clean = frames_override_seconds(clean)
        return dataclasses.replace(base or cls(), **clean)  # type: ignore[arg-type]

    def estimator_params(self) -> dict[str, object]:
        """Constructor arguments for the configured estimator."""
        if self.estimator in ("ridge", "insample"):
            return {"alpha": self.alpha, "delta": self.huber_delta,
                    "motion_percentile": self.motion_percentile, "train_frac": self.train_frac,
                    "seed": self.seed, "n_splits": self.n_splits,
                    "action_lags": self.action_lags, "state_covariate": self.state_covariate,
                    "velocity_covariate": self.velocity_covariate,
                    "ensemble": self.ensemble}
        if self.estimator == "random":
            return {"seed": self.seed}
        return {}


def frames_override_seconds(values: Mapping[str, object]) -> dict[str, object]:
    """The one rule for settings given both in frames and in seconds, applied to the settings
    given together (a command line, a file section, API keywords, node parameters) before they
    replace their base: ``max_shift`` (frames) overrides the base's ``max_shift_s`` (given
    together, as in the shipped config file, the seconds are the range wherever the period is
    known and the frames the range where it is not); a range given is the
    range searched (no widening unless ``max_shift_cap_s`` is given too); and one expected
    shift given, in frames or in seconds, replaces the base's other one (both given together
    stay an error)."""
    out = dict(values)
    if "max_shift" in out and "max_shift_s" not in out:
        out["max_shift_s"] = None
    if "max_shift" in out or "max_shift_s" in out:
        out.setdefault("max_shift_cap_s", None)
    for given, other in (("expected_shift", "expected_shift_s"),
                         ("expected_shift_s", "expected_shift")):
        if given in out:
            out.setdefault(other, None)
    return out


#: type and range of every AuditConfig field (a test keeps the two in step)
AUDIT_RULES: dict[str, Rule] = {
    "max_shift": Rule("int", 1, 100_000),
    "estimator": Rule("str"),
    "seed": Rule("int", 0),
    "alpha": Rule("float", 0),
    "huber_delta": Rule("float", 0, lo_open=True),
    "motion_percentile": Rule("float", 0, 100, hi_open=True),
    "train_frac": Rule("float", 0, 1, lo_open=True, hi_open=True),
    "n_splits": Rule("int", 1, 1000),
    "action_lags": Rule("int", 0, 1000),
    "state_covariate": Rule("bool"),
    "velocity_covariate": Rule("bool"),
    "ensemble": Rule("bool"),
    "tau": Rule("float", 0, 1, hi_open=True),
    "abstain_confidence": Rule("float", 0, 1, hi_open=True),
    "min_episodes": Rule("int", 2),
    "min_pairs": Rule("int", 0),
    "min_coupling": Rule("float", None, 1),
    "low_data_episodes": Rule("int", 0),
    "repair_min_episodes": Rule("int", 0),
    "action_model": Rule("str", choices=("auto", "delta", "target")),
    "max_shift_s": Rule("float", 0, 3600, lo_open=True, optional=True),
    "max_shift_cap_s": Rule("float", 0, 3600, lo_open=True, optional=True),
    "expected_shift": Rule("int", -100_000, 100_000, optional=True),
    "expected_shift_s": Rule("float", -3600, 3600, optional=True),
    "channels": Rule("str", optional=True),
    "gripper_alpha": Rule("float", 0),
    "gripper_huber_delta": Rule("float", 0, lo_open=True),
}
