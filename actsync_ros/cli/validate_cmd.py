"""`actsync validate`: the bundled BC + robosuite validation of a label shift and its repair."""
from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path
from typing import Any

from ..core.config import AuditConfig
from .common import add_overwrite_option, info

__all__ = ["register"]

#: the timing faults (``learn.conditions.KINDS``, kept here so --help imports no numpy)
KINDS = {"label_shift": "every action dimension shifted by K frames",
         "gripper_lag": "only the gripper (action dimension 6) shifted by K, the arm aligned; "
                        "adds the per_channel repair",
         "fractional": "labels delayed by a real K frames (interpolated); adds the subframe "
                       "repair",
         "drift": "the first 60%% of the demos aligned, the rest shifted by K; adds the "
                  "per_segment repair"}

#: what validate writes into its output folder; a folder holding only these is resumed
_OWN = ("cache", "validation.json", "validation.csv", "validation.md", "validation.png")


def _check_output_folder(args: argparse.Namespace, out: Path, cache: Path,
                         results: Path | None) -> None:
    """The dataset is never written; an existing output folder is resumed when it holds this
    same validation (same dataset and shift), else replaced only with --overwrite. The cache
    and the --results file accumulate by design (collision with the dataset still refused)."""
    import json

    from ..io import WriterError
    from ..io.paths import OVERWRITE_HINT, check_outputs

    from ..learn.bc import load_bc_dataset

    check_outputs([args.dataset], [])  # a FIFO or device is refused before it is opened
    load_bc_dataset(Path(args.dataset))  # an unusable dataset is one line before the run
    check_outputs([args.dataset], [results], overwrite=True, out_dirs=[out, cache],
                  make_parents=True)
    if args.overwrite or not out.is_dir() or not any(out.iterdir()):
        return
    names = {p.name for p in out.iterdir()}
    prev: dict[str, Any] = {}
    if "validation.json" in names:
        try:
            prev = json.loads((out / "validation.json").read_text())
        except (OSError, ValueError):
            prev = {}
        prev = prev if isinstance(prev, dict) else {}
    same = (prev.get("dataset") == str(args.dataset) and prev.get("shift") == args.shift
            and prev.get("kind", "label_shift") == args.kind
            if prev else "validation.json" not in names)
    if names <= set(_OWN) and same:
        return  # the same validation, resumed from its cache
    what = (f"holds a validation of {prev.get('dataset')} at shift {prev.get('shift')} "
            f"({prev.get('kind', 'label_shift')})"
            if prev else "already exists and is not empty")
    raise WriterError(f"output folder {out} {what}; {OVERWRITE_HINT}")


def _first_missing(path: Path) -> Path:
    """The outermost folder of ``path`` that does not exist yet (the run creates it)."""
    path = path.absolute()
    while not path.parent.exists():
        path = path.parent
    return path


def _remove_empty_dirs(root: Path) -> None:
    """Remove ``root`` and the folders under it when no file was written into them."""
    import os

    if not root.is_dir():
        return
    for dirpath, _, files in os.walk(root, topdown=False):
        if not files:
            try:
                os.rmdir(dirpath)
            except OSError:
                return  # something is left in it: keep it


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from ..learn.errors import LearnError
    from ..learn.validate import PROFILES, ValidateConfig, run_validation

    prof = PROFILES[args.profile]
    budget = prof["budget"]
    over = {k: getattr(args, k) for k in ("hidden", "layers", "steps", "batch", "lr")
            if getattr(args, k) is not None}
    if over:
        budget = dataclasses.replace(budget, **over)
    n_seeds = prof["seeds"] if args.seeds is None else args.seeds
    if n_seeds < 1:
        raise LearnError(f"--seeds must be >= 1, got {n_seeds}")
    optional = tuple(x.strip().replace("-", "_") for x in (args.extra or "").split(",")
                     if x.strip())
    cfg = ValidateConfig(
        shift=args.shift, seeds=tuple(range(args.first_seed, args.first_seed + n_seeds)),
        rollouts=prof["rollouts"] if args.rollouts is None else args.rollouts,
        horizon=args.horizon, workers=args.workers, budget=budget, optional=optional,
        **({} if args.max_shift is None else {"max_shift": args.max_shift}),
        audit_state_keys=tuple(k for k in (args.state_keys or "").split(",") if k),
        command="actsync " + " ".join(shlex.quote(a) for a in sys.argv[1:]), kind=args.kind)
    out = Path(args.output)
    results = None if args.results is None else Path(args.results)
    cache = out / "cache" if args.cache is None else Path(args.cache)
    _check_output_folder(args, out, cache, results)
    info(f"actsync validate: {args.dataset}, {_what(cfg.kind)} {cfg.shift_value:+g}, seeds "
         f"{cfg.seeds[0]}..{cfg.seeds[-1]}, {cfg.rollouts} rollouts x {cfg.horizon} steps, "
         f"MLP {budget.layers}x{budget.hidden}, {budget.steps} steps")
    created = [_first_missing(p) for p in (out, cache) if not p.exists()]
    # SIGTERM stops the rollout workers like Ctrl-C (actsync's interrupt guard); the cache
    # keeps the finished work, a run that wrote nothing leaves no empty folder behind
    try:
        summary = run_validation(Path(args.dataset), out, cfg, results=results,
                                 cache_dir=cache)
    except BaseException:
        for p in created:
            _remove_empty_dirs(p)
        raise
    _print_summary(summary)
    return 0


def _print_summary(s: dict[str, Any]) -> None:
    st = s["stats"]
    print(f"actsync validate: {s['task']}, {_what(s['kind'])} {s['shift']:+g}: audit estimate "
          f"{s['actsync_shift']:+d} ({s['actsync_decision']}), {st['complete_seeds']} seeds x "
          f"{s['rollouts_per_seed']} rollouts")
    if st.get("totals"):
        m = st["complete_seeds"] * s["rollouts_per_seed"]
        print("  " + ", ".join(f"{c} {st['totals'][c]}/{m}" for c in st["totals"]))
        rec = st["recovery"]
        a = st["actsync_vs_corrupt"]
        print(f"  recovery {'n/a' if rec is None else f'{rec:.3f}'}; ActSync > corrupt in "
              f"{a['n_pos']}/{st['complete_seeds']} seeds, sign test p = {a['sign_test_p']:.4f}"
              f"; clean gate: {st['clean_gate']}")
        f = s.get("finer")
        if f:
            d = st[f"{f}_vs_actsync"]
            plan = s.get("finer_plan") or {}
            print(f"  {f} ({'repaired' if plan.get('repaired') else 'nothing repaired'}): "
                  f"{f} - actsync {100 * d['mean_delta']:+.1f} pp, > actsync in "
                  f"{d['n_pos']}/{st['complete_seeds']} seeds, sign test p = "
                  f"{d['sign_test_p']:.4f}")


def _what(kind: str) -> str:
    return {"label_shift": "label shift", "gripper_lag": "gripper lag",
            "fractional": "fractional delay", "drift": "drift"}.get(kind, kind)


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "validate", help="behaviour-cloning validation of a label shift and its repair",
        description="Train BC policies on matched conditions built from one clean "
        "RoboMimic dataset (clean-trim, corrupted by a timing fault of size K, repaired by the "
        "audit's own whole-corpus estimate, for --kind gripper_lag, fractional or drift also "
        "repaired per channel, sub-frame or per segment as actsync repair --force would, and "
        "repaired by the true inverse of the fault), roll them out in the robosuite "
        "environment of the file's env_args and report successes per seed, recovery, sign "
        "tests and 95% intervals. Resumes from DIR/cache.")
    p.add_argument("--dataset", required=True, metavar="CLEAN.hdf5",
                   help="clean RoboMimic low-dim dataset with env_args")
    p.add_argument("--shift", type=float, required=True, metavar="K",
                   help="size of the fault in frames (label_shift: a_t <- a_(t+K)); a whole "
                        "number except for --kind fractional")
    p.add_argument("--kind", choices=tuple(KINDS), default="label_shift",
                   help="the timing fault: " + "; ".join(f"{k}: {v}" for k, v in KINDS.items())
                   + " (default label_shift)")
    p.add_argument("-o", "--output", required=True, metavar="DIR",
                   help="output folder (validation.json/.csv/.md/.png and cache/)")
    p.add_argument("--profile", choices=("quick", "paper"), default="paper",
                   help="defaults: quick = 1 seed, 2 rollouts, MLP 2x64, 300 steps; paper = "
                        "8 seeds, 100 rollouts, MLP 2x512, 20000 steps (default)")
    p.add_argument("--seeds", type=int, metavar="N", help="number of seeds")
    p.add_argument("--first-seed", type=int, default=0, metavar="S",
                   help="seeds are S..S+N-1 (default 0)")
    p.add_argument("--rollouts", type=int, metavar="N", help="rollouts per policy")
    p.add_argument("--horizon", type=int, default=400, metavar="STEPS",
                   help="control steps before a rollout counts as failed (default 400)")
    p.add_argument("--workers", type=int, default=1, metavar="W",
                   help="rollout processes (default 1)")
    p.add_argument("--hidden", type=int, metavar="H", help="MLP width")
    p.add_argument("--layers", type=int, metavar="L", help="MLP hidden layers")
    p.add_argument("--steps", type=int, metavar="N", help="gradient steps per policy")
    p.add_argument("--batch", type=int, metavar="B", help="minibatch size")
    p.add_argument("--lr", type=float, metavar="LR", help="Adam learning rate")
    p.add_argument("--extra", metavar="LIST",
                   help="optional conditions, comma-separated: wrong-sign, corrupt-2x")
    p.add_argument("--max-shift", type=int, metavar="K",
                   help="the audit's search range (default: the audit's own, "
                        f"{AuditConfig.max_shift})")
    p.add_argument("--state-keys", metavar="K1,K2",
                   help="state features the audit uses (default: as actsync audit)")
    p.add_argument("--cache", metavar="DIR",
                   help="cache of trained policies and rollouts (default DIR/cache); runs "
                        "that share it reuse every identical policy, e.g. +K and -K share "
                        "the clean-trim one")
    p.add_argument("--results", metavar="JSON",
                   help="also insert this run into an actsync.bc/1 results file (e.g. "
                        "benchmarks/results/bc_validation.json) and rewrite its .csv/.md/.png")
    add_overwrite_option(p, "an output folder that holds a different validation")
    p.set_defaults(func=run)
