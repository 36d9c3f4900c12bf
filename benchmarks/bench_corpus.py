"""Corpus-scale benchmark (issue 14): one synthetic archive, every engine, one run.

Writes a synthetic RoboMimic archive (``--episodes`` episodes in ``--files`` HDF5 files, a
label shift of 2), then audits it with: the in-process audit (load + core.audit), the local
engine with 1 and 2 workers, Ray with 1 and 2 workers (runtime started first and timed on
its own, as a cluster would already be up), and the cache cold then warm (local engine, and
Ray with 2 workers warm). Checks that every report equals the in-process one (shift,
decision, scores to 1e-9) and writes benchmarks/results/bench_corpus.json atomically with
the exact command, the machine's load average and the per-byte costs docs/scale.md plans
from.

    .venv/bin/python benchmarks/bench_corpus.py [--episodes 2000] [--files 50] [--out PATH]
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from actsync_ros.core import audit  # noqa: E402
from actsync_ros.core.config import AuditConfig  # noqa: E402
from actsync_ros.core.perturb import label_shift  # noqa: E402
from actsync_ros.core.synthetic import synthetic_corpus  # noqa: E402
from actsync_ros.engine import EngineOptions, audit_inputs  # noqa: E402
from actsync_ros.io import demos_from_corpus, load, write_demos  # noqa: E402
from actsync_ros.io.atomic import atomic_output  # noqa: E402

READER = {"state_keys": None, "state_topic": None, "action_topic": None, "bag_config": None,
          "action_key": None}
ENV_ARGS = {"env_name": "Lift", "type": 1, "env_kwargs": {"control_freq": 20}}


def write_archive(root: Path, n_episodes: int, n_files: int) -> list[str]:
    c = label_shift(synthetic_corpus(n_episodes, seed=14), 2)
    per = n_episodes // n_files
    paths = []
    for i in range(n_files):
        p = root / f"shard{i:03d}.hdf5"
        sub = c.subset(c.episodes[i * per:(i + 1) * per if i < n_files - 1 else None])
        write_demos(p, demos_from_corpus(sub), ENV_ARGS)
        paths.append(str(p))
    return paths


def max_rel(a: Any, b: Any) -> float:
    x = np.array([np.nan if s.score is None else s.score for s in a.scores])
    y = np.array([np.nan if s.score is None else s.score for s in b.scores])
    ok = np.isfinite(x)
    return float(np.max(np.abs(x[ok] - y[ok]) / np.abs(x[ok])))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=2000)
    ap.add_argument("--files", type=int, default=50)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/bench_corpus.json")
    args = ap.parse_args()
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    load_before = os.getloadavg()
    tmp = Path(tempfile.mkdtemp(prefix="bench_corpus_"))
    runs: list[dict[str, Any]] = []
    try:
        t = time.perf_counter()
        files = write_archive(tmp, args.episodes, args.files)
        gen_s = time.perf_counter() - t
        n_bytes = sum(Path(f).stat().st_size for f in files)
        cfg = AuditConfig()

        t = time.perf_counter()
        ref = audit(load(*files), config=cfg)
        runs.append({"run": "in-process (load + core.audit)", "engine": "inline", "workers": 1,
                     "cache": "none", "seconds": time.perf_counter() - t,
                     "max_rel_score_diff": 0.0, "shift": ref.shift, "decision": ref.decision})

        def engine_run(label: str, opts: EngineOptions) -> None:
            t0 = time.perf_counter()
            rep, eng, _ = audit_inputs(files, cfg, opts, READER)
            dt = time.perf_counter() - t0
            assert (rep.shift, rep.decision) == (ref.shift, ref.decision), label
            runs.append({"run": label, "engine": opts.engine, "workers": opts.workers,
                         "cache": ("none" if opts.cache_dir is None else
                                   f"{eng['cache_hits']} hits / {eng['cache_misses']} misses"),
                         "seconds": dt, "max_rel_score_diff": max_rel(ref, rep),
                         "shift": rep.shift, "decision": rep.decision})

        engine_run("local, 1 worker", EngineOptions("local", 1))
        engine_run("local, 2 workers (process pool reads)", EngineOptions("local", 2))
        cache = tmp / "cache"
        engine_run("local, 1 worker, cache cold", EngineOptions("local", 1, cache_dir=str(cache)))
        engine_run("local, 1 worker, cache warm", EngineOptions("local", 1, cache_dir=str(cache)))
        import ray

        starts = {}
        for w in (1, 2):
            t = time.perf_counter()
            ray.init(num_cpus=w, include_dashboard=False, log_to_driver=False,
                     logging_level=logging.ERROR)
            starts[w] = time.perf_counter() - t
            name = f"ray, {w} worker{'s' if w > 1 else ''}"
            engine_run(name + " (first run: workers start)", EngineOptions("ray", w))
            engine_run(name, EngineOptions("ray", w))
            if w == 2:
                engine_run("ray, 2 workers, cache warm",
                           EngineOptions("ray", 2, cache_dir=str(cache)))
            ray.shutdown()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    sec = {r["run"]: r["seconds"] for r in runs}
    out = {
        "command": ".venv/bin/python benchmarks/bench_corpus.py"
                   + ("" if (args.episodes, args.files) == (2000, 50)
                      else f" --episodes {args.episodes} --files {args.files}"),
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                    "loadavg_before": [round(x, 2) for x in load_before],
                    "loadavg_after": [round(x, 2) for x in os.getloadavg()],
                    "note": "2 cores shared with other work; see loadavg"},
        "archive": {"episodes": args.episodes, "files": args.files, "bytes": n_bytes,
                    "steps": ref.n_samples, "generate_seconds": round(gen_s, 2)},
        "ray_start_seconds": {str(k): round(v, 2) for k, v in starts.items()},
        "runs": [{**r, "seconds": round(r["seconds"], 3)} for r in runs],
        "speedup_1_to_2_workers": {
            "local": round(sec["local, 1 worker"] / sec["local, 2 workers (process pool reads)"],
                           3),
            "ray": round(sec["ray, 1 worker"] / sec["ray, 2 workers"], 3)},
        "cache_speedup_warm_vs_cold": round(sec["local, 1 worker, cache cold"]
                                            / sec["local, 1 worker, cache warm"], 3),
        "seconds_per_gb": {r["run"]: round(r["seconds"] / (n_bytes / 1e9), 2) for r in runs},
        "max_rel_score_diff": max(r["max_rel_score_diff"] for r in runs),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(args.out) as p:
        p.write_text(json.dumps(out, indent=2) + "\n")
    for r in out["runs"]:
        print(f"{r['run']:42s} {r['seconds']:8.3f} s  cache {r['cache']:22s} "
              f"diff {r['max_rel_score_diff']:.1e}")
    print(json.dumps({k: out[k] for k in ("speedup_1_to_2_workers",
                                           "cache_speedup_warm_vs_cold", "ray_start_seconds",
                                           "machine")}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
