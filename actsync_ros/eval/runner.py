"""`actsync eval`: run the experiment sections on our datasets, write JSON, plots and a report.

Results go to ``OUT/audit_eval.json`` (each section replaces its own keys, so a single section
can be rerun) and ``OUT/../REPORT.md`` next to the paper's figures.
"""
from __future__ import annotations

import datetime as _dt
import json
import platform
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..core import Corpus
from ..api import load
from ..io import atomic_output
from .sections import EEF_GRIP, SECTIONS

__all__ = ["run_eval", "load_task_corpora", "TOY_SIZES"]

TOY_SIZES: dict[str, dict[str, Any]] = {
    "grid": {"offsets": (-2, 3), "subsample_sizes": (10,)},
    "wrong-direction": {},
    "negative-controls": {"per_task": 2, "demos": 20},
    "clean-stress": {"per_task": 2, "demos": 20, "small_per_task": 1, "small_sizes": (10,)},
    "sessions": {"offsets": (2,)},
    "robustness": {"noise_levels": (0.2,), "noise_seeds": 1, "fractional": (1.5,),
                   "jitter_amplitudes": (1.0,), "jitter_seeds": 1, "split_seeds": 2,
                   "offsets": (2,)},
    "chunking": {"horizons": (4, 8)},
    "runtime": {"repeats": 1, "small_repeats": 2},
    "human": {"offsets": (2,), "tasks": ("lift",)},
}


def _log(msg: str) -> None:
    print(f"[eval {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def load_task_corpora(paths: Mapping[str, Path]) -> dict[str, Corpus]:
    return {task: load(p, state_keys=list(EEF_GRIP)) for task, p in paths.items()}


def run_eval(sections: Sequence[str], corpora: Mapping[str, Corpus], out_dir: Path,
             inputs: Mapping[str, str], seed: int = 0, toy: bool = False,
             command: str = "") -> dict[str, Any]:
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "audit_eval.json"
    results: dict[str, Any] = json.loads(path.read_text()) if path.exists() else {}
    results.setdefault("meta", {})
    # per section too: a rerun of one section may see regenerated datasets
    sizes = {t: {"episodes": c.n_episodes, "steps": c.n_samples} for t, c in corpora.items()}
    for name in sections:
        t0 = time.perf_counter()
        _log(f"section {name} ...")
        kwargs = dict(TOY_SIZES[name]) if toy else {}
        part = SECTIONS[name](corpora, seed=seed, progress=_log, **kwargs)
        took = time.perf_counter() - t0
        results.update(part)
        results["meta"].setdefault("sections", {})[name] = {
            "seconds": round(took, 1), "toy": toy, "command": command,
            "finished": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "datasets": sizes}
        _log(f"section {name} done in {took:.1f} s")
        with atomic_output(path) as tmp:  # grow the file as sections finish
            tmp.write_text(json.dumps(results, indent=1, default=_jsonable) + "\n")
    results["meta"].update({
        "inputs": dict(inputs), "seed": seed, "python": platform.python_version(),
        "datasets": sizes})
    with atomic_output(path) as tmp:
        tmp.write_text(json.dumps(results, indent=1, default=_jsonable) + "\n")
    from .report import write_report

    write_report(results, out_dir)
    return results


def _jsonable(x: Any) -> Any:
    import numpy as np

    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating):
        return float(x)
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON serialisable: {type(x)}")
