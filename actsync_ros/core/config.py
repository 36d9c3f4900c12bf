"""The audit's thresholds and estimator defaults, one frozen dataclass.

``config/audit.yaml`` carries the same values; a test keeps the two equal. Unknown keys are an
error, so a typo never becomes a silent default.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, fields

from .errors import ConfigError

__all__ = ["AuditConfig"]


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

    def __post_init__(self) -> None:
        if not isinstance(self.max_shift, int) or self.max_shift < 1:
            raise ConfigError(f"max_shift must be an integer >= 1, got {self.max_shift!r}")
        for name in ("tau", "abstain_confidence"):
            v = getattr(self, name)
            if not 0.0 <= v < 1.0:
                raise ConfigError(f"{name} must lie in [0, 1), got {v}")
        if self.abstain_confidence > self.tau:
            raise ConfigError(f"abstain_confidence ({self.abstain_confidence}) must not exceed "
                              f"tau ({self.tau})")
        if not 0.0 < self.train_frac < 1.0:
            raise ConfigError(f"train_frac must lie strictly between 0 and 1, "
                              f"got {self.train_frac}")
        if self.min_episodes < 2:
            raise ConfigError(f"min_episodes must be >= 2, got {self.min_episodes}")

    @classmethod
    def from_mapping(cls, values: Mapping[str, object], base: AuditConfig | None = None
                     ) -> AuditConfig:
        known = {f.name: f for f in fields(cls)}
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise ConfigError(f"unknown audit setting(s) {', '.join(unknown)}; "
                              f"known: {', '.join(known)}")
        clean: dict[str, object] = {}
        for k, v in values.items():
            want = known[k].type
            try:
                if want in ("int", int):
                    if isinstance(v, bool) or float(v) != int(v):  # type: ignore[arg-type, call-overload]
                        raise ValueError
                    clean[k] = int(v)  # type: ignore[call-overload]
                elif want in ("float", float):
                    clean[k] = float(v)  # type: ignore[arg-type]
                elif want in ("bool", bool):
                    if not isinstance(v, bool):
                        raise ValueError
                    clean[k] = v
                else:
                    clean[k] = str(v)
            except (TypeError, ValueError):
                raise ConfigError(f"audit setting {k} expects {want}, got {v!r}") from None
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
