"""The settings of one matched-seed validation run, validated once when it is built."""
from __future__ import annotations

from dataclasses import dataclass, field

from ..core.config import AuditConfig
from .bc import BCBudget
from .conditions import KIND_NAMES, KINDS, OPTIONAL_CONDITIONS, Kind
from .errors import LearnError

__all__ = ["ValidateConfig", "SEED_STRIDE"]

SEED_STRIDE = 10_000  # env seed of rollout i under seed s: s * SEED_STRIDE + i


@dataclass(frozen=True)
class ValidateConfig:
    shift: float                                 # the fault's size K (non-zero; frames)
    seeds: tuple[int, ...] = tuple(range(8))     # training/env seeds, one matched block each
    rollouts: int = 100                          # rollouts per policy (env seeds shared)
    horizon: int = 400                           # control steps before a rollout fails
    workers: int = 1                             # rollout processes
    budget: BCBudget = field(default_factory=BCBudget)
    optional: tuple[str, ...] = ()               # extra conditions: wrong_sign, corrupt_2x
    max_shift: int = AuditConfig.max_shift       # the audit's search range (its default)
    audit_state_keys: tuple[str, ...] = ()       # the audit's state features (() = default)
    command: str = ""                            # how this run was started (recorded)
    kind: str = "label_shift"                    # label_shift | gripper_lag | fractional | drift

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise LearnError(f"unknown --kind {self.kind!r}; choose from "
                             f"{', '.join(KIND_NAMES)}")
        KINDS[self.kind].check(self.shift)
        if KINDS[self.kind].integer:
            object.__setattr__(self, "shift", int(round(float(self.shift))))
        if not self.seeds:
            raise LearnError("need at least one seed")
        if any(int(s) < 0 for s in self.seeds):
            raise LearnError(f"seeds must be >= 0, got {list(self.seeds)}")
        if not 1 <= int(self.rollouts) < SEED_STRIDE:
            raise LearnError(f"--rollouts must lie in [1, {SEED_STRIDE}), got {self.rollouts}")
        if int(self.horizon) < 1:
            raise LearnError(f"--horizon must be >= 1, got {self.horizon}")
        bad = sorted(set(self.optional) - set(OPTIONAL_CONDITIONS))
        if bad:
            raise LearnError(f"unknown optional condition(s) {', '.join(bad)}; choose from "
                             f"{', '.join(OPTIONAL_CONDITIONS)}")
        if abs(float(self.shift)) > self.max_shift:
            raise LearnError(f"--shift {self.shift:g} lies outside the audit's search range "
                             f"+-{self.max_shift}; raise --max-shift")

    @property
    def kind_spec(self) -> Kind:
        return KINDS[self.kind]

    @property
    def conditions(self) -> tuple[str, ...]:
        return self.kind_spec.conditions(self.optional)

    @property
    def main_conditions(self) -> tuple[str, ...]:
        return self.kind_spec.conditions(())

    @property
    def shift_value(self) -> int | float:
        """K as recorded: an int for whole frames, a float for a fractional delay."""
        k = float(self.shift)
        return int(k) if k == round(k) and self.kind_spec.integer else k
