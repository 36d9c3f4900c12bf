"""Audit time and peak memory against corpus size, beside a bare pyarrow read of the same
columns, on synthetic LeRobot v3.0 corpora (14-D state, 14-D velocity commands, a known
label shift of +3 frames, so the audit's repair shift is -3).

For each size (10k, 100k, 1M, 10M frames by default) the corpus is written once into
``--data-dir`` (streamed, one row group at a time, 1M frames per data file; deterministic
in the seed), then two fresh processes are timed:

- ``bare``: ``pyarrow.parquet.ParquetFile.iter_batches`` over the state, action and
  ``episode_index`` columns with the conversion to float64 arrays (what any reader pays);
- ``audit``: the streamed audit (`io.stream.open_stream` + `engine.stream.audit_stream`,
  what ``actsync audit --stream on`` runs), its time split into planning, reading the parts
  (every pass reads each part again: decoded parquet on the first pass, the spilled values
  after) and the statistics.

Peak RSS is the child's ``ru_maxrss``; with ``--workers`` > 1 (default 2) also the largest
worker's, and their sum over the process and its workers (a bound on what they held
together). CPU time counts the workers' too. Results go to ``--out`` (JSON) and ``--png``.

    .venv/bin/python benchmarks/bench_scale.py --data-dir /tmp/scale \\
        --out benchmarks/results/bench_scale.json --png benchmarks/results/bench_scale.png
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

D = 14
FPS = 20
LABEL_SHIFT = 3
GROUP_FRAMES = 100_000
FILE_FRAMES = 1_000_000
#: bump when the generator changes, so corpora written before are written again
GENERATOR = 1
COLUMNS = ["observation.state", "action", "episode_index"]


def write_corpus(root: Path, frames: int, seed: int = 0) -> Path:
    """A v3.0 dataset of ``frames`` frames, written one row group (about 100k frames of whole
    episodes) at a time. The true command u follows an AR(1) process per dimension; the
    state moves by a fixed 14 x 14 gain of u; the logged action is a_t = u_{t+3}."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    from scipy.signal import lfilter

    root = Path(root)
    (root / "data" / "chunk-000").mkdir(parents=True, exist_ok=True)
    (root / "meta" / "episodes" / "chunk-000").mkdir(parents=True, exist_ok=True)
    gain = np.eye(D) + 0.2 * np.random.default_rng([seed, 0]).normal(size=(D, D)) / np.sqrt(D)
    schema = pa.schema([("observation.state", pa.list_(pa.float32(), D)),
                        ("action", pa.list_(pa.float32(), D)),
                        ("episode_index", pa.int64()), ("frame_index", pa.int64()),
                        ("index", pa.int64())])
    lengths: list[int] = []
    done, group, writer, file_index = 0, 0, None, -1
    while done < frames:
        if done // FILE_FRAMES != file_index:
            if writer is not None:
                writer.close()
            file_index = done // FILE_FRAMES
            writer = pq.ParquetWriter(root / "data" / "chunk-000" /
                                      f"file-{file_index:03d}.parquet", schema)
        rng = np.random.default_rng([seed, 1, group])
        room = min(GROUP_FRAMES, frames - done, FILE_FRAMES - done % FILE_FRAMES)
        lens: list[int] = []
        while sum(lens) < room:
            lens.append(min(int(rng.integers(400, 601)), room - sum(lens)))
        if len(lens) > 1 and lens[-1] < 50:  # no stub episode at the end
            lens[-2] += lens.pop()
        n = sum(lens)
        u = lfilter([1.0], [1.0, -0.9], rng.normal(size=(n + LABEL_SHIFT, D)), axis=0)
        ds = 0.01 * (u[:n] @ gain.T) + rng.normal(scale=1e-3, size=(n, D))
        s = np.empty((n, D))
        ep = np.empty(n, dtype=np.int64)
        fi = np.empty(n, dtype=np.int64)
        start = 0
        for T in lens:
            s[start] = rng.normal(size=D)
            s[start + 1:start + T] = s[start] + np.cumsum(ds[start:start + T - 1], axis=0)
            ep[start:start + T] = len(lengths)
            fi[start:start + T] = np.arange(T)
            lengths.append(T)
            start += T

        def fixed(x: np.ndarray) -> Any:
            return pa.FixedSizeListArray.from_arrays(pa.array(x.astype(np.float32).ravel()), D)

        assert writer is not None
        writer.write_table(pa.table({"observation.state": fixed(s),
                                     "action": fixed(u[LABEL_SHIFT:]), "episode_index": ep,
                                     "frame_index": fi,
                                     "index": np.arange(done, done + n, dtype=np.int64)},
                                    schema=schema))
        done += n
        group += 1
    if writer is not None:
        writer.close()
    pq.write_table(pa.table({"episode_index": np.arange(len(lengths), dtype=np.int64),
                             "length": np.array(lengths, dtype=np.int64)}),
                   root / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    feats = {"observation.state": {"dtype": "float32", "shape": [D], "names": None},
             "action": {"dtype": "float32", "shape": [D], "names": None},
             "episode_index": {"dtype": "int64", "shape": [1], "names": None},
             "frame_index": {"dtype": "int64", "shape": [1], "names": None},
             "index": {"dtype": "int64", "shape": [1], "names": None}}
    info = {"codebase_version": "v3.0", "robot_type": "synthetic", "fps": FPS,
            "total_episodes": len(lengths), "total_frames": int(done), "chunks_size": 1000,
            "data_files_size_in_mb": 120, "features": feats,
            "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
            "bench_scale": {"generator": GENERATOR, "seed": seed, "label_shift": LABEL_SHIFT}}
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=2) + "\n")
    return root


def corpus(data_dir: Path, frames: int, seed: int) -> tuple[Path, float | None]:
    """The corpus of ``frames`` frames under ``data_dir``, written unless already there."""
    root = data_dir / f"scale_{frames}"
    try:
        info = json.loads((root / "meta" / "info.json").read_text())
        if info.get("bench_scale") == {"generator": GENERATOR, "seed": seed,
                                       "label_shift": LABEL_SHIFT} \
                and info.get("total_frames") == frames:
            return root, None
    except (OSError, ValueError):
        pass
    import shutil

    shutil.rmtree(root, ignore_errors=True)
    t0 = time.perf_counter()
    write_corpus(root, frames, seed)
    return root, time.perf_counter() - t0


# --- the children -----------------------------------------------------------------------

def _cpu() -> float:
    """CPU time of this process and of the worker processes it has waited for."""
    return sum(r.ru_utime + r.ru_stime for r in (resource.getrusage(resource.RUSAGE_SELF),
                                                  resource.getrusage(resource.RUSAGE_CHILDREN)))


def child_bare(root: Path) -> dict[str, Any]:
    import pyarrow.parquet as pq

    c0, t0 = _cpu(), time.perf_counter()
    n = 0
    for f in sorted((root / "data").glob("chunk-*/file-*.parquet")):
        with pq.ParquetFile(f) as pf:
            for b in pf.iter_batches(columns=COLUMNS, batch_size=GROUP_FRAMES):
                for c in COLUMNS[:2]:
                    arr = b.column(c)
                    np.asarray(arr.flatten().to_numpy(), dtype=np.float64).reshape(len(arr), -1)
                np.flatnonzero(np.diff(b.column("episode_index").to_numpy()))
                n += b.num_rows
    return {"seconds": time.perf_counter() - t0, "cpu_s": _cpu() - c0, "frames": n}


def child_audit(root: Path, workers: int) -> dict[str, Any]:
    import pyarrow.parquet  # noqa: F401  (imports are not timed, as in the bare read)

    import actsync_ros.core.audit  # noqa: F401
    from actsync_ros.core.config import AuditConfig
    from actsync_ros.engine.stream import audit_stream
    from actsync_ros.io import lerobot, stream as io_stream  # noqa: F401

    reads = {"n": 0, "s": 0.0}
    plain = io_stream.EpisodeStream.read

    def timed(self: Any, i: int) -> Any:  # where the time goes: reading the parts
        t0 = time.perf_counter()
        out = plain(self, i)
        reads["s"] += time.perf_counter() - t0
        reads["n"] += 1
        return out

    io_stream.EpisodeStream.read = timed  # type: ignore[method-assign]
    c0, t0 = _cpu(), time.perf_counter()
    stream = io_stream.open_stream(root)
    t1 = time.perf_counter()
    report, engine, _ = audit_stream(stream, AuditConfig(), workers=workers)
    t2 = time.perf_counter()
    out: dict[str, Any] = {
        "seconds": t2 - t0, "cpu_s": _cpu() - c0, "plan_s": t1 - t0, "audit_s": t2 - t1,
        "shift": report.shift, "confidence": report.confidence, "decision": report.decision,
        "action_model": report.action_model, "n_episodes": report.n_episodes,
        "n_samples": report.n_samples, "stream": engine["stream"]}
    if workers == 1:  # the reads happen in this process
        out.update(read_s=reads["s"], statistics_s=t2 - t1 - reads["s"],
                   part_reads=reads["n"], passes=reads["n"] / max(len(stream.parts), 1))
    return out


def run_child(mode: str, root: Path, workers: int) -> dict[str, Any]:
    """One measurement in a fresh process: its result and its peak RSS."""
    cmd = [sys.executable, __file__, "--child", mode, "--root", str(root),
           "--workers", str(workers)]
    load = os.getloadavg()[0]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False,
                          env={**os.environ, "PYTHONWARNINGS": "ignore"})
    if proc.returncode != 0:
        raise SystemExit(f"bench_scale: {mode} on {root} failed: {proc.stderr.strip()[-400:]}")
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    out["load_average_1m_before"] = round(load, 2)
    return out


# --- the run ------------------------------------------------------------------------------

def plot(results: dict[str, Any], png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = results["sizes"]
    n = np.array([p["frames"] for p in pts], dtype=float)
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 4))
    ax.loglog(n, [p["audit"]["seconds"] for p in pts], "o-", label="streamed audit")
    ax.loglog(n, [p["audit"]["cpu_s"] for p in pts], "o:", label="streamed audit, CPU time")
    if all("read_s" in p["audit"] for p in pts):
        ax.loglog(n, [p["audit"]["statistics_s"] for p in pts], "s--",
                  label="of which statistics")
        ax.loglog(n, [p["audit"]["read_s"] for p in pts], "^--",
                  label="of which reading parts")
    ax.loglog(n, [p["bare"]["seconds"] for p in pts], "o-", label="bare pyarrow read")
    ax.loglog(n, n * pts[-1]["audit"]["seconds"] / n[-1], ":", color="grey",
              label="linear")
    ax.axhline(60, color="red", lw=0.8, ls=":")
    ax.set_xlabel("frames (14-D state + 14-D action)")
    ax.set_ylabel("seconds")
    ax.legend(fontsize=8)
    ax.set_title("time")
    bx.semilogx(n, [p["audit"].get("peak_rss_mb_total_bound", p["audit"]["peak_rss_mb"])
                    for p in pts], "o-", label="streamed audit (with its workers)")
    bx.semilogx(n, [p["bare"]["peak_rss_mb"] for p in pts], "o-", label="bare pyarrow read")
    bx.axhline(2048, color="red", lw=0.8, ls=":", label="2 GB")
    bx.set_xlabel("frames")
    bx.set_ylabel("peak RSS (MB)")
    bx.set_ylim(bottom=0)
    bx.legend(fontsize=8)
    bx.set_title("peak memory")
    loads = [p["audit"]["load_average_1m_before"] for p in pts]
    fig.suptitle(f"bench_scale ({results['machine']['cpus']} CPUs, load average "
                 f"{min(loads):.1f}-{max(loads):.1f}; workers {results['workers']})",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(png, dpi=110)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="10000,100000,1000000,10000000",
                    help="frames per corpus, comma separated")
    ap.add_argument("--data-dir", type=Path, default=Path("/tmp/scale"),
                    help="where the corpora are written (kept for later runs)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2,
                    help="worker processes of the streamed audit (default 2: both cores)")
    ap.add_argument("--out", type=Path)
    ap.add_argument("--png", type=Path)
    ap.add_argument("--child", choices=("bare", "audit"), help=argparse.SUPPRESS)
    ap.add_argument("--root", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        res = child_bare(args.root) if args.child == "bare" else child_audit(args.root,
                                                                           args.workers)
        res["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        if args.child == "audit" and args.workers > 1:
            # the largest worker's peak; the peaks of the process and its workers summed
            # bound what they held together
            res["peak_rss_mb_workers"] = (resource.getrusage(resource.RUSAGE_CHILDREN)
                                          .ru_maxrss / 1024)
            # (workers start only where there are parts for two or more)
            used = min(args.workers, res["stream"]["parts"]) if res["stream"]["parts"] > 1 else 0
            res["peak_rss_mb_total_bound"] = (res["peak_rss_mb"]
                                              + used * res["peak_rss_mb_workers"])
        print(json.dumps(res))
        return 0
    results: dict[str, Any] = {
        "benchmark": "bench_scale",
        "command": " ".join(["python", "benchmarks/bench_scale.py", *sys.argv[1:]]),
        "machine": {"python": sys.version.split()[0], "platform": platform.platform(),
                    "cpus": os.cpu_count()},
        "workers": args.workers, "expected_shift": -LABEL_SHIFT, "sizes": []}
    args.data_dir.mkdir(parents=True, exist_ok=True)
    for frames in (int(x) for x in args.sizes.split(",")):
        root, gen_s = corpus(args.data_dir, frames, args.seed)
        mb = sum(f.stat().st_size for f in (root / "data").rglob("*.parquet")) / 2**20
        bare = run_child("bare", root, 1)
        aud = run_child("audit", root, args.workers)
        point = {"frames": frames, "episodes": aud["n_episodes"], "parquet_mb": round(mb, 1),
                 "generate_s": None if gen_s is None else round(gen_s, 2),
                 "bare": {"seconds": round(bare["seconds"], 3),
                          "frames_per_s": round(frames / bare["seconds"]),
                          "cpu_s": round(bare["cpu_s"], 3),
                          "peak_rss_mb": round(bare["peak_rss_mb"], 1),
                          "load_average_1m_before": bare["load_average_1m_before"]},
                 "audit": {k: round(v, 4) if isinstance(v, float) else v
                           for k, v in aud.items()},
                 "audit_vs_bare": round(bare["seconds"] / aud["seconds"], 4),
                 "audit_vs_bare_cpu": round(bare["cpu_s"] / aud["cpu_s"], 4),
                 "audit_us_per_frame": round(1e6 * aud["seconds"] / frames, 2),
                 "shift_right": aud["shift"] == -LABEL_SHIFT}
        results["sizes"].append(point)
        print(json.dumps(point), flush=True)
    text = json.dumps(results, indent=2) + "\n"
    if args.out:
        args.out.write_text(text)
    if args.png:
        plot(results, args.png)
    return 0


if __name__ == "__main__":
    sys.exit(main())
