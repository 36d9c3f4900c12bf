"""LeRobot read + audit throughput against a plain pyarrow read of the same columns.

Two datasets, each timed in the same run (median of --repeat runs, frames per second):

- the shared real G1 dataset (v2.1, 100 episode files, 26-joint state and action);
- a synthetic v3.0 dataset of --episodes episodes (absolute joint targets, 4 joints, 20 fps,
  1000 episodes per data file), written to a temporary directory and deleted afterwards.

"bare" is ``pyarrow.parquet.read_table`` of exactly the columns the reader needs (state,
action, and ``episode_index`` for v3.0) with the conversion to float arrays; "read" is
``actsync_ros.io.load``; "audit path" is ``load`` plus ``audit`` with the defaults. Beside each
median wall time, ``cpu_seconds`` holds the median CPU time of the process (pyarrow's threads
included), which a loaded machine inflates less.

    .venv/bin/python benchmarks/bench_lerobot.py --out benchmarks/results/bench_lerobot.json
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from actsync_ros import audit, load
from actsync_ros.io.lerobot import read_info
from actsync_ros.io.lerobot_write import write_lerobot

ROOT = Path(__file__).resolve().parents[1]
G1 = ROOT.parent / "shared" / "data" / "lerobot-g1-pick-bottle"


def bare_read(root: Path) -> int:
    """pyarrow only: the state and action columns as float arrays (and episode_index)."""
    import pyarrow.parquet as pq

    info = read_info(root)
    cols = ["observation.state", "action"] + (["episode_index"] if info.major == 3 else [])
    pattern = "chunk-*/episode_*.parquet" if info.major == 2 else "chunk-*/file-*.parquet"
    n = 0
    for f in sorted((root / "data").glob(pattern)):
        t = pq.read_table(f, columns=cols)
        for c in ("observation.state", "action"):
            arr = t.column(c).combine_chunks()
            vals = np.asarray(arr.flatten().to_numpy(), dtype=np.float64)
            vals.reshape(len(arr), -1)
        if info.major == 3:
            idx = t.column("episode_index").to_numpy()
            np.flatnonzero(np.diff(idx))
        n += t.num_rows
    return n


def timed(fn: Callable[[], Any], repeat: int, cpu: list[float] | None = None
          ) -> tuple[float, Any]:
    """The median wall time of ``repeat`` runs and the last result; ``cpu`` gets the median
    CPU time of this process (all threads), which a loaded machine inflates less."""
    times, cpus, out = [], [], None
    for _ in range(repeat):
        c0, t0 = time.process_time(), time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    if cpu is not None:
        cpu.append(statistics.median(cpus))
    return statistics.median(times), out


def synthetic(root: Path, n_ep: int, seed: int = 0) -> Path:
    """Absolute joint targets; each joint follows its target as a first-order system."""
    rng = np.random.default_rng(seed)
    S, A = [], []
    k = np.ones(9) / 9
    for _ in range(n_ep):
        T = int(rng.integers(80, 120))
        x = np.cumsum(rng.normal(size=(T + 20, 4)), axis=0)
        a = np.stack([np.convolve(x[:, j], k, mode="same") for j in range(4)], axis=1)[10:-10]
        a *= 0.05
        s = np.zeros_like(a)
        s[0] = a[0]
        for t in range(T - 1):
            s[t + 1] = s[t] + 0.6 * (a[t] - s[t]) + rng.normal(0, 1e-4, 4)
        S.append(s)
        A.append(a)
    names = ["shoulder_pan", "shoulder_lift", "elbow", "wrist"]
    return write_lerobot(root / "synthetic_v30", S, A, fps=20, version="v3.0",
                         state_names=names, action_names=names)


def measure(root: Path, repeat: int) -> dict[str, Any]:
    cpu: list[float] = []
    bare_s, n = timed(lambda: bare_read(root), repeat, cpu)
    read_s, corpus = timed(lambda: load(root), repeat, cpu)

    def path() -> Any:
        return audit(load(root))

    path_s, report = timed(path, repeat, cpu)
    audit_s, _ = timed(lambda: audit(corpus), repeat, cpu)
    bare_c, read_c, path_c, audit_c = cpu
    return {
        "dataset": str(root.name), "codebase_version": read_info(root).version,
        "frames": int(n), "episodes": corpus.n_episodes,
        "bare_read": {"seconds": round(bare_s, 4), "frames_per_s": round(n / bare_s)},
        "read": {"seconds": round(read_s, 4), "frames_per_s": round(n / read_s)},
        "audit_only": {"seconds": round(audit_s, 4)},
        "audit_path": {"seconds": round(path_s, 4), "frames_per_s": round(n / path_s)},
        "read_vs_bare": round(bare_s / read_s, 3),
        "audit_path_vs_bare": round(bare_s / path_s, 3),
        "cpu_seconds": {"bare_read": round(bare_c, 4), "read": round(read_c, 4),
                        "audit_only": round(audit_c, 4), "audit_path": round(path_c, 4)},
        "cpu_read_vs_bare": round(bare_c / read_c, 3),
        "cpu_audit_path_vs_bare": round(bare_c / path_c, 3),
        "report": {"shift": report.shift, "confidence": round(report.confidence, 4),
                   "decision": report.decision, "action_model": report.action_model,
                   "max_shift": report.max_shift,
                   "channels": [(c["name"], c["shift"]) for c in report.channels]},
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    results: dict[str, Any] = {
        "benchmark": "bench_lerobot",
        "command": " ".join(["python", "benchmarks/bench_lerobot.py", *sys.argv[1:]]),
        "machine": {"python": sys.version.split()[0], "platform": platform.platform(),
                    "cpus": os.cpu_count(),
                    "load_average_1m_at_start": round(os.getloadavg()[0], 2)},
        "datasets": [],
    }
    if (G1 / "meta" / "info.json").is_file():
        results["datasets"].append(measure(G1, args.repeat))
    tmp = Path(tempfile.mkdtemp(prefix="bench_lerobot_"))
    try:
        t0 = time.perf_counter()
        root = synthetic(tmp, args.episodes)
        results["synthetic_write_s"] = round(time.perf_counter() - t0, 2)
        results["datasets"].append(measure(root, args.repeat))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    text = json.dumps(results, indent=2) + "\n"
    print(text)
    if args.out:
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
