"""The matched-seed behaviour-cloning validation: how much a label shift of K costs a BC policy
in robosuite, and how much of that the audit's own repair wins back.

From one clean dataset it builds four conditions, all on the *same* observation timesteps
(per episode t in [|K|, T-|K|) when the audit recovers -K), so no condition gets more samples:

- ``clean``   clean labels a_t, trimmed to the common steps;
- ``corrupt`` the label shift a_t <- a_{t+K} (``actsync corrupt --shift K``);
- ``actsync`` the corrupted file audited (``audit(load(corrupt.hdf5))``) and relabelled by the
  audit's estimate r (unless it abstains: then it stays corrupted and says so);
- ``oracle``  the corrupted data repaired with the true -K.

Per seed every condition gets the same initial weights, minibatch order and env seeds. Trained
policies and rollouts are cached under ``DIR/cache`` keyed by the content of the training set
(dataset sha256, the exact samples, seed, budget), so a run resumes where it stopped; two
conditions whose training sets are identical share one policy, which is what identical data,
seed and budget produce anyway.
"""
from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import hashlib
import json
import os
import sys
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from ..core.config import AuditConfig
from ..core.repair import relabel_indices
from .bc import BCBudget, BCDataset, Policy, data_digest, load_bc_dataset, train_bc
from .errors import LearnError
from .stats import clean_gate, paired_interval, recovery, sign_test

__all__ = ["SCHEMA", "MAIN_CONDITIONS", "OPTIONAL_CONDITIONS", "PROFILES", "ValidateConfig",
           "ConditionData", "build_conditions", "run_validation", "summarise", "merge_results",
           "write_reports", "env_seeds"]

SCHEMA = "actsync.bc/1"
MAIN_CONDITIONS = ("clean", "corrupt", "actsync", "oracle")
OPTIONAL_CONDITIONS = ("wrong_sign", "corrupt_2x")
TASK_NAMES = {"PickPlaceCan": "Can", "NutAssemblySquare": "Square"}
SEED_STRIDE = 10_000  # env seed of rollout i under seed s: s * SEED_STRIDE + i

#: profile -> defaults (explicit options override them)
PROFILES: dict[str, dict[str, Any]] = {
    "quick": {"seeds": 1, "rollouts": 2, "budget": BCBudget(hidden=64, steps=300)},
    "paper": {"seeds": 8, "rollouts": 100, "budget": BCBudget(hidden=512, steps=20_000)},
}


@dataclass(frozen=True)
class ValidateConfig:
    shift: int                                   # injected label shift K (non-zero)
    seeds: tuple[int, ...] = tuple(range(8))     # training/env seeds, one matched block each
    rollouts: int = 100                          # rollouts per policy (env seeds shared)
    horizon: int = 400                           # control steps before a rollout fails
    workers: int = 1                             # rollout processes
    budget: BCBudget = field(default_factory=BCBudget)
    optional: tuple[str, ...] = ()               # extra conditions: wrong_sign, corrupt_2x
    max_shift: int = AuditConfig.max_shift       # the audit's search range (its default)
    audit_state_keys: tuple[str, ...] = ()       # the audit's state features (() = default)
    command: str = ""                            # how this run was started (recorded)

    def __post_init__(self) -> None:
        if int(self.shift) == 0:
            raise LearnError("--shift must be a non-zero label shift K")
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
        if abs(int(self.shift)) > self.max_shift:
            raise LearnError(f"--shift {self.shift} lies outside the audit's search range "
                             f"+-{self.max_shift}; raise --max-shift")

    @property
    def conditions(self) -> tuple[str, ...]:
        return MAIN_CONDITIONS + tuple(c for c in OPTIONAL_CONDITIONS if c in self.optional)


def env_seeds(seed: int, rollouts: int) -> list[int]:
    """The env seeds every condition of ``seed`` is rolled out on."""
    return [int(seed) * SEED_STRIDE + i for i in range(int(rollouts))]


# ---------------------------------------------------------------------------- conditions


@dataclass(frozen=True)
class ConditionData:
    name: str
    chain: tuple[int, ...]       # relabel offsets applied to the clean data, in order
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    digest: str                  # content hash of (x, y)
    steps_factor: int = 1        # corrupt_2x trains twice as long


def _compose(n_steps: int, chain: Sequence[int]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Original obs rows kept and original action rows labelling them after applying the
    relabellings in ``chain`` one after the other (each as ``core.relabel_indices``)."""
    keep = np.arange(n_steps, dtype=np.int64)
    source = keep.copy()
    for off in chain:
        idx = relabel_indices(len(keep), int(off))
        keep, source = keep[idx.keep], source[idx.source]
    return keep, source


def condition_chains(shift: int, actsync_shift: int | None) -> dict[str, tuple[int, ...]]:
    """Relabelling chains from the clean data; ``actsync_shift`` None = the audit abstained."""
    k = int(shift)
    return {"clean": (), "corrupt": (k,),
            "actsync": (k,) if actsync_shift is None else (k, int(actsync_shift)),
            "oracle": (k, -k), "wrong_sign": (k, k), "corrupt_2x": (k,)}


def build_conditions(ds: BCDataset, shift: int, actsync_shift: int | None,
                     names: Sequence[str] = MAIN_CONDITIONS) -> dict[str, ConditionData]:
    """Training sets of the conditions on the common timesteps: the intersection over the
    four main conditions of the steps each keeps. Optional conditions use the common steps
    they can label (the wrong-sign repair loses |K| more per episode)."""
    chains = condition_chains(shift, actsync_shift)
    xs: dict[str, list[NDArray[np.float64]]] = {n: [] for n in names}
    ys: dict[str, list[NDArray[np.float64]]] = {n: [] for n in names}
    for obs, acts in zip(ds.obs, ds.actions):
        T = acts.shape[0]
        composed = {n: _compose(T, chains[n]) for n in chains}
        common = composed["clean"][0]
        for n in MAIN_CONDITIONS:
            common = np.intersect1d(common, composed[n][0])
        if common.size == 0:
            continue
        for n in names:
            keep, source = composed[n]
            sel = np.isin(keep, common)
            xs[n].append(obs[keep[sel]])
            ys[n].append(acts[source[sel]])
    out = {}
    for n in names:
        if not xs[n]:
            raise LearnError(f"{ds.path}: no episode is longer than 2*|K| = {2 * abs(shift)} "
                             f"steps, nothing is left to train on")
        x, y = np.concatenate(xs[n]), np.concatenate(ys[n])
        out[n] = ConditionData(n, chains[n], x, y, data_digest(x, y),
                               2 if n == "corrupt_2x" else 1)
    return out


# ---------------------------------------------------------------------------- cache


def _write_json(path: Path, obj: Any) -> None:
    from ..io.atomic import atomic_output

    with atomic_output(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=1, sort_keys=False) + "\n")


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except ValueError as err:
        raise LearnError(f"{path}: unreadable JSON ({err}); delete it to start afresh") from err


class Cache:
    """Trained policies and rollout results on disk, keyed by content."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        for sub in ("models", "rollouts", "data"):
            (self.root / sub).mkdir(parents=True, exist_ok=True)

    @staticmethod
    def model_key(dataset_sha: str, data: ConditionData, seed: int, budget: BCBudget) -> str:
        blob = json.dumps({"dataset": dataset_sha, "data": data.digest, "seed": int(seed),
                           "budget": budget.to_dict(), "steps_factor": data.steps_factor},
                          sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:24]

    def model_path(self, key: str) -> Path:
        return self.root / "models" / f"{key}.npz"

    def rollout_path(self, key: str, horizon: int) -> Path:
        return self.root / "rollouts" / f"{key}-h{horizon}.json"

    def rollouts(self, key: str, horizon: int) -> dict[int, tuple[bool, int]]:
        raw = _read_json(self.rollout_path(key, horizon)) or {}
        return {int(s): (bool(v[0]), int(v[1])) for s, v in raw.items()}

    def save_rollouts(self, key: str, horizon: int, done: Mapping[int, tuple[bool, int]]
                      ) -> None:
        _write_json(self.rollout_path(key, horizon),
                    {str(s): [bool(v[0]), int(v[1])] for s, v in sorted(done.items())})


# ---------------------------------------------------------------------------- audit


def audit_corrupted(ds: BCDataset, shift: int, cache: Cache, max_shift: int,
                    state_keys: Sequence[str] | None = None) -> dict[str, Any]:
    """Write the corrupted copy (``actsync corrupt`` semantics, cached by dataset hash and
    shift) and audit it as a user would: ``audit(load(corrupt.hdf5))``. The audit itself is
    rerun every time (seconds), so a resumed run always reports the current engine's call."""
    from ..core import audit
    from .. import load
    from ..io import write_relabelled

    corrupt = cache.root / "data" / f"corrupt-{ds.sha256[:16]}-k{int(shift):+d}.hdf5"
    if not corrupt.exists():
        write_relabelled(Path(ds.path), corrupt, int(shift),
                         {"operation": "corrupt", "label_shift": int(shift)})
    report = audit(load(corrupt, state_keys=list(state_keys) if state_keys else None),
                   max_shift=max_shift)
    return {"shift": int(report.shift), "decision": report.decision,
            "confidence": round(float(report.confidence), 6), "reasons": list(report.reasons),
            "state_keys": list(state_keys) if state_keys else None,
            "scores": [[sc.shift, sc.score] for sc in report.scores],
            "corrupted_file": str(corrupt)}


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
    aud = audit_corrupted(ds, cfg.shift, cache, cfg.max_shift, cfg.audit_state_keys)
    applied = None if aud["decision"] == "abstain" else int(aud["shift"])
    conds = build_conditions(ds, cfg.shift, applied, cfg.conditions)
    state: dict[str, Any] = {
        "dataset": str(dataset), "dataset_sha256": ds.sha256, "task": _task_name(ds),
        "env_name": ds.task, "audit": aud, "actsync_applied_shift": applied,
        "actsync_status": "abstained" if applied is None else "repaired",
        "n_samples": {n: int(c.x.shape[0]) for n, c in conds.items()},
        "cells": {},
    }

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
                                      progress=f"train {state['task']} {name} s{seed}")
                    policy.save(mpath)
                seeds = env_seeds(seed, cfg.rollouts)
                done = cache.rollouts(key, cfg.horizon)
                todo = [s for s in seeds if s not in done]
                if todo:
                    if pool is None:
                        pool = stack.enter_context(
                            RolloutPool(ds.env_args, cfg.horizon, cfg.workers, ds.obs_keys))
                    it = pool.run(mpath, todo)
                    for r in _progress(it, len(todo), f"roll {state['task']} {name} s{seed}"):
                        done[r.env_seed] = (r.success, r.steps)
                        cache.save_rollouts(key, cfg.horizon, done)
                cell = [done[s] for s in seeds]
                state["cells"][f"{seed}/{name}"] = {
                    "seed": int(seed), "condition": name, "model": key,
                    "successes": int(sum(ok for ok, _ in cell)), "rollouts": len(cell),
                    "mean_steps": float(np.mean([n for _, n in cell])),
                    "train_loss": policy.final_loss, "n_samples": int(data.x.shape[0]),
                }
                summary = flush()
                if on_cell is not None:
                    on_cell(summary)
    return summary


# ---------------------------------------------------------------------------- statistics


def summarise(state: Mapping[str, Any], cfg: ValidateConfig) -> dict[str, Any]:
    """Per-seed table, totals, recovery, sign tests and paired intervals of what is done."""
    cells = state["cells"]
    n = cfg.rollouts
    seeds = []
    for s in cfg.seeds:
        row: dict[str, Any] = {"seed": int(s)}
        for c in cfg.conditions:
            cell = cells.get(f"{s}/{c}")
            row[c] = None if cell is None else int(cell["successes"])
        seeds.append(row)
    complete = [r for r in seeds if all(r[c] is not None for c in MAIN_CONDITIONS)]
    stats: dict[str, Any] = {"complete_seeds": len(complete)}
    if complete:
        tot = {c: int(sum(r[c] for r in complete)) for c in MAIN_CONDITIONS}
        rate = {c: tot[c] / (n * len(complete)) for c in MAIN_CONDITIONS}
        stats["totals"] = tot
        stats["rates"] = {c: round(v, 4) for c, v in rate.items()}
        rec = recovery(rate["clean"], rate["corrupt"], rate["actsync"])
        rec_o = recovery(rate["clean"], rate["corrupt"], rate["oracle"])
        stats["recovery"] = None if rec is None else round(rec, 4)
        stats["oracle_recovery"] = None if rec_o is None else round(rec_o, 4)
        stats["clean_gate"] = clean_gate(rate["clean"])
        for label, a, b in (("actsync_vs_corrupt", "actsync", "corrupt"),
                            ("clean_vs_corrupt", "clean", "corrupt"),
                            ("actsync_vs_clean", "actsync", "clean")):
            d = [(r[a] - r[b]) / n for r in complete]
            st, ci = sign_test(d), paired_interval(d)
            stats[label] = {"deltas": [round(x, 4) for x in d], "n_pos": st.n_pos,
                            "n_neg": st.n_neg, "n_ties": st.n_ties,
                            "sign_test_p": round(st.p_value, 6),
                            "mean_delta": round(ci.mean, 4),
                            "ci95": None if ci.low is None or ci.high is None
                            else [round(ci.low, 4), round(ci.high, 4)]}
        stats["actsync_beats_corrupt_every_seed"] = all(r["actsync"] > r["corrupt"]
                                                        for r in complete)
        for c in cfg.conditions[len(MAIN_CONDITIONS):]:
            done = [r for r in complete if r[c] is not None]
            if done:
                stats[f"{c}_rate"] = round(sum(r[c] for r in done) / (n * len(done)), 4)
    aud = state["audit"]
    return {
        "task": state["task"], "env_name": state["env_name"], "dataset": state["dataset"],
        "dataset_sha256": state["dataset_sha256"], "shift": int(cfg.shift),
        "rollouts_per_seed": n, "horizon": int(cfg.horizon),
        "actsync_shift": int(aud["shift"]), "actsync_decision": aud["decision"],
        "actsync_confidence": aud["confidence"], "actsync_status": state["actsync_status"],
        "actsync_applied_shift": state["actsync_applied_shift"], "audit": dict(aud),
        "budget": cfg.budget.to_dict(), "n_samples": state["n_samples"],
        "conditions": list(cfg.conditions), "command": cfg.command,
        "complete": len(complete) == len(seeds) and all(
            r[c] is not None for r in seeds for c in cfg.conditions),
        "seeds": seeds, "stats": stats,
        "cells": [cells[k] for k in sorted(cells, key=lambda k: (int(k.split("/")[0]),
                                                                 cfg.conditions.index(
                                                                     k.split("/")[1])))],
    }


# ---------------------------------------------------------------------------- outputs


def schema_run(summary: Mapping[str, Any]) -> dict[str, Any]:
    """One run of ``benchmarks/results/bc_validation.json`` (schema actsync.bc/1)."""
    return {"task": summary["task"], "shift": summary["shift"],
            "rollouts_per_seed": summary["rollouts_per_seed"], "horizon": summary["horizon"],
            "actsync_shift": summary["actsync_shift"],
            "actsync_decision": summary["actsync_decision"], "command": summary["command"],
            "seeds": [{k: r[k] for k in ("seed", *MAIN_CONDITIONS)} for r in summary["seeds"]]}


@contextlib.contextmanager
def _locked(directory: Path) -> Iterator[None]:
    fd = os.open(directory, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


def merge_results(path: Path, summary: Mapping[str, Any]) -> dict[str, Any]:
    """Insert or replace this run (same task, shift, rollouts and horizon) in the results
    file, then rewrite its CSV, markdown and plot siblings. Atomic, under a directory lock."""
    path = Path(path)
    if not path.parent.is_dir():
        raise LearnError(f"results directory {path.parent} does not exist")
    run = schema_run(summary)
    ident = ("task", "shift", "rollouts_per_seed", "horizon")
    with _locked(path.parent):
        doc = _read_json(path) or {"schema": SCHEMA, "runs": []}
        if doc.get("schema") != SCHEMA or not isinstance(doc.get("runs"), list):
            raise LearnError(f"{path}: not an {SCHEMA} results file")
        runs = [r for r in doc["runs"] if any(r.get(k) != run[k] for k in ident)]
        runs.append(run)
        runs.sort(key=lambda r: (str(r["task"]), int(r["shift"]), int(r["rollouts_per_seed"])))
        doc = {"schema": SCHEMA, "runs": runs}
        _write_json(path, doc)
        from .report import write_table_files

        write_table_files(doc, path.with_suffix(""))
    return doc


def write_reports(summary: Mapping[str, Any], out_dir: Path) -> None:
    """DIR/validation.json (everything), and its CSV, markdown and plot."""
    from .report import write_table_files

    _write_json(Path(out_dir) / "validation.json", dict(summary))
    write_table_files({"schema": SCHEMA, "runs": [dict(summary)]}, Path(out_dir) / "validation",
                      plot=summary["stats"].get("complete_seeds", 0) > 0)
