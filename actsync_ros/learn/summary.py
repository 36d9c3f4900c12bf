"""The state of a validation run, typed, and its summary: the per-seed table, totals, recovery,
sign tests and paired intervals of what is done (``validation.json``)."""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from .config import ValidateConfig
from .stats import Paired, tally

__all__ = ["Cell", "RunState", "summarise", "paired"]


@dataclass(frozen=True)
class Cell:
    """One (seed, condition) cell: a trained policy and its rollouts."""
    seed: int
    condition: str
    successes: int
    model: str | None = None
    rollouts: int | None = None
    mean_steps: float | None = None
    train_loss: float | None = None
    n_samples: int | None = None

    @classmethod
    def from_mapping(cls, m: Mapping[str, Any]) -> Cell:
        return cls(int(m["seed"]), str(m["condition"]), int(m["successes"]), m.get("model"),
                   m.get("rollouts"), m.get("mean_steps"), m.get("train_loss"),
                   m.get("n_samples"))

    def to_dict(self) -> dict[str, Any]:
        return {"seed": self.seed, "condition": self.condition, "model": self.model,
                "successes": self.successes, "rollouts": self.rollouts,
                "mean_steps": self.mean_steps, "train_loss": self.train_loss,
                "n_samples": self.n_samples}


@dataclass
class RunState:
    """What a run knows: the dataset, the audit of its corrupted copy, the cells done."""
    dataset: str
    dataset_sha256: str
    task: str
    env_name: str
    audit: dict[str, Any]                      # the audit of the corrupted file (JSON)
    actsync_applied_shift: int | None          # None: the audit abstained
    actsync_status: str                        # repaired | abstained
    n_samples: dict[str, int] = field(default_factory=dict)
    cells: dict[str, Cell] = field(default_factory=dict)   # "seed/condition" -> cell
    finer: dict[str, Any] | None = None        # the finer repair's plan (kinds but label_shift)

    @classmethod
    def from_mapping(cls, m: Mapping[str, Any]) -> RunState:
        return cls(str(m["dataset"]), str(m["dataset_sha256"]), str(m["task"]),
                   str(m["env_name"]), dict(m["audit"]), m.get("actsync_applied_shift"),
                   str(m.get("actsync_status", "repaired")), dict(m.get("n_samples", {})),
                   {k: v if isinstance(v, Cell) else Cell.from_mapping(v)
                    for k, v in m.get("cells", {}).items()}, m.get("finer"))

    def add(self, cell: Cell) -> None:
        self.cells[f"{cell.seed}/{cell.condition}"] = cell


def paired(p: Paired) -> dict[str, Any]:
    """A paired comparison as ``validation.json`` records it (rounded)."""
    st, ci = p.sign, p.interval
    return {"deltas": [round(x, 4) for x in p.deltas], "n_pos": st.n_pos, "n_neg": st.n_neg,
            "n_ties": st.n_ties, "sign_test_p": round(st.p_value, 6),
            "mean_delta": round(ci.mean, 4),
            "ci95": None if ci.low is None or ci.high is None
            else [round(ci.low, 4), round(ci.high, 4)]}


def _round(x: float | None) -> float | None:
    return None if x is None else round(x, 4)


def summarise(state: RunState | Mapping[str, Any], cfg: ValidateConfig) -> dict[str, Any]:
    """Per-seed table, totals, recovery, sign tests and paired intervals of what is done."""
    st_ = state if isinstance(state, RunState) else RunState.from_mapping(state)
    cells = st_.cells
    n = cfg.rollouts
    conditions, main = cfg.conditions, cfg.main_conditions
    finer = cfg.kind_spec.finer
    seeds = []
    for s in cfg.seeds:
        row: dict[str, Any] = {"seed": int(s)}
        for c in conditions:
            cell = cells.get(f"{s}/{c}")
            row[c] = None if cell is None else int(cell.successes)
        seeds.append(row)
    complete = [r for r in seeds if all(r[c] is not None for c in main)]
    stats: dict[str, Any] = {"complete_seeds": len(complete)}
    t = tally(complete, main, n, finer)
    if t is not None:
        stats["totals"] = t.totals
        stats["rates"] = {c: round(v, 4) for c, v in t.rates.items()}
        stats["recovery"] = _round(t.recovery_of("actsync"))
        stats["oracle_recovery"] = _round(t.recovery_of("oracle"))
        stats["clean_gate"] = t.gate
        for (a, b), p in t.pairs.items():
            stats[f"{a}_vs_{b}"] = paired(p)
        stats["actsync_beats_corrupt_every_seed"] = t.every_seed[("actsync", "corrupt")]
        if finer:
            stats[f"{finer}_recovery"] = _round(t.recovery_of(finer))
            stats[f"{finer}_beats_actsync_every_seed"] = t.every_seed[(finer, "actsync")]
        for c in conditions[len(main):]:
            done = [r for r in complete if r[c] is not None]
            if done:
                stats[f"{c}_rate"] = round(sum(r[c] for r in done) / (n * len(done)), 4)
    aud = st_.audit
    out: dict[str, Any] = {
        "task": st_.task, "env_name": st_.env_name, "dataset": st_.dataset,
        "dataset_sha256": st_.dataset_sha256, "kind": cfg.kind, "shift": cfg.shift_value,
        "rollouts_per_seed": n, "horizon": int(cfg.horizon),
        "actsync_shift": int(aud["shift"]), "actsync_decision": aud["decision"],
        "actsync_confidence": aud["confidence"], "actsync_status": st_.actsync_status,
        "actsync_applied_shift": st_.actsync_applied_shift, "audit": dict(aud),
        "budget": cfg.budget.to_dict(), "n_samples": dict(st_.n_samples),
        "conditions": list(conditions), "command": cfg.command,
        "complete": len(complete) == len(seeds) and all(
            r[c] is not None for r in seeds for c in conditions),
        "seeds": seeds, "stats": stats,
        "cells": [cells[k].to_dict() for k in sorted(
            cells, key=lambda k: (int(k.split("/")[0]), conditions.index(k.split("/")[1])))],
    }
    if finer:
        out["finer"] = finer
        out["finer_plan"] = st_.finer
    return out

