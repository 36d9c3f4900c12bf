"""The matched-seed behaviour-cloning validation: how much a timing fault of size K costs a BC
policy in robosuite, and how much of that the audit's own repairs win back.

From one clean dataset it builds the conditions of a kind (``conditions.KINDS``), all on the
*same* observation timesteps (per episode the steps every condition can label):

- ``clean``   clean labels a_t, trimmed to the common steps;
- ``corrupt`` the kind's fault injected (``label_shift``: a_t <- a_{t+K}, as
  ``actsync corrupt --shift K``; ``gripper_lag``: only the gripper column; ``fractional``:
  K real, interpolated; ``drift``: the last 40% of the demos only);
- ``actsync`` the corrupted file audited (``audit(load(corrupt.hdf5))``) and relabelled by the
  audit's whole-corpus estimate r (unless it abstains: then it stays corrupted and says so);
- the kind's finer repair (``per_channel``, ``subframe`` or ``per_segment``): the offsets
  ``core.parts.plan_parts`` gives for that audit, as ``actsync repair --per-channel |
  --subframe | --per-segment --force`` writes them;
- ``oracle``  the corrupted data repaired with the true inverse of the fault.

Per seed every condition gets the same initial weights, minibatch order and env seeds. Trained
policies and rollouts are cached (``cache.Cache``) by the content of the training set, so a run
resumes where it stopped and identical training sets share one policy.
"""
from __future__ import annotations

import contextlib
import dataclasses
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..core.config import AuditConfig
from .bc import BCBudget, BCDataset, Policy, load_bc_dataset, train_bc
from .cache import Cache
from .conditions import (KIND_NAMES, KINDS, MAIN_CONDITIONS, OPTIONAL_CONDITIONS,
                         ConditionData, Kind, Offset, build_conditions, build_training_sets,
                         make_conditions, offsets_for)
from .config import SEED_STRIDE, ValidateConfig
from .results import SCHEMA, merge_results, schema_run, write_reports
from .summary import Cell, RunState, summarise

__all__ = ["SCHEMA", "MAIN_CONDITIONS", "OPTIONAL_CONDITIONS", "PROFILES", "KIND_NAMES",
           "ValidateConfig", "SEED_STRIDE", "ConditionData", "Cache", "build_conditions",
           "run_validation", "summarise", "merge_results", "write_reports", "schema_run",
           "env_seeds", "audit_corrupted", "corrupted_copy"]

TASK_NAMES = {"PickPlaceCan": "Can", "NutAssemblySquare": "Square"}

#: profile -> defaults (explicit options override them)
PROFILES: dict[str, dict[str, Any]] = {
    "quick": {"seeds": 1, "rollouts": 2, "budget": BCBudget(hidden=64, steps=300)},
    "paper": {"seeds": 8, "rollouts": 100, "budget": BCBudget(hidden=512, steps=20_000)},
}


def env_seeds(seed: int, rollouts: int) -> list[int]:
    """The env seeds every condition of ``seed`` is rolled out on."""
    return [int(seed) * SEED_STRIDE + i for i in range(int(rollouts))]


# ---------------------------------------------------------------------------- audit


def corrupted_copy(ds: BCDataset, kind: Kind, amount: float, cache: Cache) -> Path:
    """The corrupted copy of the dataset (``actsync corrupt`` semantics for a label shift, the
    kind's per-demo, per-dimension offsets otherwise), written once per dataset and fault."""
    from ..io import write_relabelled

    offset = kind.corruption(ds, amount)
    target: int | dict[str, Any]
    if kind.name == "label_shift":
        target = int(round(float(amount)))
        path = cache.data_path(f"corrupt-{ds.sha256[:16]}-k{target:+d}.hdf5")
    else:
        path = cache.data_path(f"corrupt-{ds.sha256[:16]}-{kind.name}{float(amount):+g}.hdf5")
        width = int(ds.actions[0].shape[1])
        target = {n: offsets_for(offset, n, width) for n in ds.names}
    if not path.exists():
        write_relabelled(Path(ds.path), path, target,
                         {"operation": "corrupt", "kind": kind.name,
                          "label_shift": float(amount) if not kind.integer else int(amount)})
    return path


def audit_corrupted(ds: BCDataset, shift: float, cache: Cache, max_shift: int,
                    state_keys: Sequence[str] | None = None, kind: str = "label_shift"
                    ) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """Write the corrupted copy and audit it as a user would: ``audit(load(corrupt.hdf5))``;
    for a kind with a finer repair also plan it (``core.parts.plan_parts`` with that kind's
    options and ``force``, as ``actsync repair ... --force``). The audit is rerun every time
    (seconds), so a resumed run always reports the current engine's call. Returns the audit
    record and the finer plan (None for a label shift)."""
    from ..api import load
    from ..core import audit
    from ..core.parts import plan_parts

    spec = KINDS[kind]
    corrupt = corrupted_copy(ds, spec, shift, cache)
    cfg = AuditConfig.from_mapping({"max_shift": int(max_shift)})
    corpus = load(corrupt, state_keys=list(state_keys) if state_keys else None)
    report = audit(corpus, config=cfg)
    rd = report.to_dict()
    record = {"shift": int(report.shift), "decision": report.decision,
              "confidence": round(float(report.confidence), 6), "reasons": list(report.reasons),
              "state_keys": list(state_keys) if state_keys else None,
              "scores": [[sc.shift, sc.score] for sc in report.scores],
              "corrupted_file": str(corrupt)}
    for k in ("shift_subframe", "segments", "channels"):
        if rd.get(k) is not None:
            record[k] = rd[k]
    if spec.finer is None:
        return record, None
    plan = plan_parts(corpus, report, cfg, by=spec.by, per_channel=spec.per_channel,
                      force=True, subframe=spec.subframe)
    offsets = {e: [round(float(x), 6) for x in o] for e, o in plan.offsets.items()}
    finer = {"condition": spec.finer, "by": spec.by or "corpus",
             "per_channel": spec.per_channel, "subframe": spec.subframe, "forced": True,
             "parts": plan.parts, "repaired": bool(plan.repaired), "offsets": offsets}
    return record, finer


def kind_conditions(ds: BCDataset, cfg: ValidateConfig, applied: int | None,
                    finer: dict[str, Any] | None) -> dict[str, ConditionData]:
    """The training sets of the run's conditions (matched over its main conditions)."""
    spec = cfg.kind_spec
    if spec.name == "label_shift":
        return build_conditions(ds, int(cfg.shift), applied, cfg.conditions)
    plan: Offset | None = None
    if finer is not None and finer["repaired"]:
        plan = {e: tuple(o) for e, o in finer["offsets"].items()}
    conds = make_conditions(spec.corruption(ds, cfg.shift), cfg.conditions, applied, plan)
    return build_training_sets(ds, conds, cfg.main_conditions)


# ---------------------------------------------------------------------------- the run


def _task_name(ds: BCDataset) -> str:
    return TASK_NAMES.get(ds.task, ds.task)


def _progress(iterable: Any, total: int, desc: str) -> Any:
    from tqdm import tqdm

    return tqdm(iterable, total=total, desc=desc, file=sys.stderr, leave=False,
                mininterval=1.0)


def run_validation(dataset: Path, out_dir: Path, cfg: ValidateConfig,
                   results: Path | None = None, cache_dir: Path | None = None,
                   on_cell: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Run (or resume) every cell, rewriting the outputs after each one; returns the summary."""
    from .rollout import RolloutPool

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ds = load_bc_dataset(Path(dataset))
    cache = Cache(out_dir / "cache" if cache_dir is None else Path(cache_dir))
    aud, finer = audit_corrupted(ds, cfg.shift, cache, cfg.max_shift, cfg.audit_state_keys,
                                 cfg.kind)
    applied = None if aud["decision"] == "abstain" else int(aud["shift"])
    conds = kind_conditions(ds, cfg, applied, finer)
    state = RunState(str(dataset), ds.sha256, _task_name(ds), ds.task, aud, applied,
                     "abstained" if applied is None else "repaired",
                     {n: int(c.x.shape[0]) for n, c in conds.items()}, {}, finer)

    def flush() -> dict[str, Any]:
        summary = summarise(state, cfg)
        write_reports(summary, out_dir)
        if results is not None:
            merge_results(results, summary)
        return summary

    summary = summarise(state, cfg)  # files are rewritten once a cell is (re)counted
    with contextlib.ExitStack() as stack:
        pool: RolloutPool | None = None
        for seed in cfg.seeds:
            for name in cfg.conditions:
                data = conds[name]
                key = cache.model_key(ds.sha256, data, seed, cfg.budget)
                mpath = cache.model_path(key)
                if mpath.exists():
                    policy = Policy.load(mpath)
                else:
                    budget = dataclasses.replace(cfg.budget,
                                                 steps=cfg.budget.steps * data.steps_factor)
                    policy = train_bc(data.x, data.y, budget, seed,
                                      progress=f"train {state.task} {name} s{seed}")
                    policy.save(mpath)
                seeds = env_seeds(seed, cfg.rollouts)
                done = cache.rollouts(key, cfg.horizon)
                todo = [s for s in seeds if s not in done]
                if todo:
                    if pool is None:
                        pool = stack.enter_context(
                            RolloutPool(ds.env_args, cfg.horizon, cfg.workers, ds.obs_keys))
                    it = pool.run(mpath, todo)
                    for r in _progress(it, len(todo), f"roll {state.task} {name} s{seed}"):
                        done[r.env_seed] = (r.success, r.steps)
                        cache.save_rollouts(key, cfg.horizon, done)
                cell = [done[s] for s in seeds]
                state.add(Cell(int(seed), name, int(sum(ok for ok, _ in cell)), key,
                               len(cell), float(np.mean([n for _, n in cell])),
                               policy.final_loss, int(data.x.shape[0])))
                summary = flush()
                if on_cell is not None:
                    on_cell(summary)
    return summary
