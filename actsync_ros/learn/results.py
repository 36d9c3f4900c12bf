"""The results file ``benchmarks/results/bc_validation.json`` (schema ``actsync.bc/1``): one
run per (kind, task, shift, rollouts, horizon), each with its per-seed success counts, and its
CSV, markdown and plot siblings. A run without ``"kind"`` is a label shift (every run written
before the other kinds existed); runs of the other kinds carry ``"kind"``."""
from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from ..io.atomic import write_json
from .cache import read_json
from .conditions import KIND_NAMES
from .errors import LearnError
from .report import write_table_files
from .schema import DEFAULT_KIND, SCHEMA, run_conditions, run_kind

__all__ = ["SCHEMA", "DEFAULT_KIND", "run_kind", "run_conditions", "schema_run",
           "merge_results", "write_reports"]

_IDENT = ("task", "shift", "rollouts_per_seed", "horizon")


def schema_run(summary: Mapping[str, Any]) -> dict[str, Any]:
    """One run of ``benchmarks/results/bc_validation.json`` (schema actsync.bc/1)."""
    kind = str(summary.get("kind", DEFAULT_KIND))
    run: dict[str, Any] = {"kind": kind} if kind != DEFAULT_KIND else {}
    run.update({"task": summary["task"], "shift": summary["shift"],
                "rollouts_per_seed": summary["rollouts_per_seed"],
                "horizon": summary["horizon"], "actsync_shift": summary["actsync_shift"],
                "actsync_decision": summary["actsync_decision"],
                "command": summary["command"]})
    conds = run_conditions(run)
    run["seeds"] = [{k: r[k] for k in ("seed", *conds)} for r in summary["seeds"]]
    return run


def _same(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
    return run_kind(a) == run_kind(b) and all(a.get(k) == b.get(k) for k in _IDENT)


def _order(r: Mapping[str, Any]) -> tuple[str, int, float, int]:
    k = run_kind(r)
    return (str(r["task"]), KIND_NAMES.index(k) if k in KIND_NAMES else len(KIND_NAMES),
            float(r["shift"]), int(r["rollouts_per_seed"]))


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
    """Insert or replace this run (same kind, task, shift, rollouts and horizon) in the
    results file, then rewrite its CSV, markdown and plot siblings. Atomic, under a
    directory lock; every other run is kept as it is."""
    path = Path(path)
    if not path.parent.is_dir():
        raise LearnError(f"results directory {path.parent} does not exist")
    run = schema_run(summary)
    with _locked(path.parent):
        doc = read_json(path) or {"schema": SCHEMA, "runs": []}
        if doc.get("schema") != SCHEMA or not isinstance(doc.get("runs"), list):
            raise LearnError(f"{path}: not an {SCHEMA} results file")
        runs = [r for r in doc["runs"] if not _same(r, run)]
        runs.append(run)
        runs.sort(key=_order)
        doc = {"schema": SCHEMA, "runs": runs}
        write_json(doc, path, indent=1)
        write_table_files(doc, path.with_suffix(""))
    return doc


def write_reports(summary: Mapping[str, Any], out_dir: Path) -> None:
    """DIR/validation.json (everything), and its CSV, markdown and plot."""
    write_json(dict(summary), Path(out_dir) / "validation.json", indent=1)
    write_table_files({"schema": SCHEMA, "runs": [schema_run(summary)]},
                      Path(out_dir) / "validation",
                      plot=summary["stats"].get("complete_seeds", 0) > 0)
