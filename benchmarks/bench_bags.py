"""Bag audit throughput against the bare read-and-deserialize rate of the same reader.

Writes a ROS 2 bag (MCAP storage) of at least --size-mb with 1 kHz sensor_msgs/JointState and
20 Hz geometry_msgs/TwistStamped commands stamped 3 periods late, then, in one run, times
(1) the bare rate: rosbags' AnyReader iterating and deserializing every message of the two
topics, and (2) the audit: ``read_bag`` (deserialize, extract, clean, resample, split) plus
``audit``. The bag is deleted afterwards.

    .venv/bin/python benchmarks/bench_bags.py --out benchmarks/results/bench_bags.json
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from actsync_ros.core import audit
from actsync_ros.io.bags import open_bag, read_bag
from actsync_ros.io.bags_write import BagWriter

STATE, CMD = "/arm/joint_states", "/arm/cmd"
JOINTS, TWIST = "sensor_msgs/msg/JointState", "geometry_msgs/msg/TwistStamped"


def write_bench_bag(path: Path, size_mb: float, latency_frames: int = 3, seed: int = 0) -> dict:
    """Episodes of ~8 s separated by 1 s; 7 joints at 1 kHz follow 20 Hz commands."""
    rng = np.random.default_rng(seed)
    period, sub, t0 = 0.05, 50, 100.0
    names = [f"panda_joint{i + 1}" for i in range(7)]
    n_state = n_cmd = 0
    with BagWriter(path, "mcap") as w:
        w.add_topic(STATE, JOINTS)
        w.add_topic(CMD, TWIST)
        data = next(w._tmp.glob("*.mcap"), None) if w._tmp else None  # noqa: SLF001
        while True:
            n = int(rng.integers(140, 180))
            a = np.zeros((n, 6))
            for j in range(1, n):
                a[j] = 0.85 * a[j - 1] + 0.25 * rng.normal(size=6)
            a = np.clip(a, -1, 1)
            q = rng.uniform(-0.5, 0.5, 7)
            msgs = []
            for j in range(n):
                tc = int(round((t0 + (j + latency_frames) * period) * 1e9))
                msgs.append((tc, CMD, w.message(TWIST, tc, a[j])))
                dq = 0.02 / sub * np.tanh(1.5 * a[j, [0, 1, 2, 3, 4, 5, 0]])
                for s in range(sub):
                    ts = int(round((t0 + j * period + s * period / sub) * 1e9))
                    msgs.append((ts, STATE, w.message(JOINTS, ts, q, names=names)))
                    q = q + dq + rng.normal(0, 1e-6, 7)
            msgs.sort(key=lambda m: m[0])
            for ns, topic, m in msgs:
                w.write(topic, ns, m)
            n_cmd += n
            n_state += n * sub
            t0 += n * period + 1.0
            data = data or next(w._tmp.glob("*.mcap"), None)  # noqa: SLF001
            if data is not None and data.stat().st_size >= size_mb * 1e6:
                break
    size = sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
    return {"bytes": size, "state_messages": n_state, "command_messages": n_cmd}


def bare_rate(path: Path) -> tuple[float, int]:
    t = time.perf_counter()
    n = 0
    with open_bag(path) as bag:
        for conn, _, raw in bag.raw_messages([STATE, CMD]):
            bag.deserialize(raw, conn.msgtype)
            n += 1
    return time.perf_counter() - t, n


def audited(path: Path) -> tuple[float, dict]:
    t = time.perf_counter()
    corpus = read_bag(path, state_topic=STATE, action_topic=CMD)
    t_read = time.perf_counter() - t
    rep = audit(corpus)
    total = time.perf_counter() - t
    return total, {"read_s": round(t_read, 3), "audit_s": round(total - t_read, 3),
                   "shift": rep.shift, "shift_s": rep.to_dict()["shift_s"],
                   "decision": rep.decision, "n_episodes": rep.n_episodes,
                   "n_samples": rep.n_samples}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--size-mb", type=float, default=520.0)
    p.add_argument("--dir", type=Path, default=Path(tempfile.gettempdir()))
    p.add_argument("--out", type=Path, help="write the JSON result here")
    args = p.parse_args()
    free = shutil.disk_usage(args.dir).free
    if free < 3 * args.size_mb * 1e6:
        print(f"bench_bags: only {free / 1e9:.1f} GB free in {args.dir}", file=sys.stderr)
        return 2
    work = Path(tempfile.mkdtemp(prefix="bench_bags.", dir=args.dir))
    bag = work / "bench_bag"
    try:
        t = time.perf_counter()
        info = write_bench_bag(bag, args.size_mb)
        t_write = time.perf_counter() - t
        print(f"wrote {info['bytes'] / 1e6:.0f} MB in {t_write:.0f} s", file=sys.stderr)
        t_bare, n = bare_rate(bag)
        t_audit, res = audited(bag)
        rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        out = {
            "benchmark": "bench_bags",
            "command": "python benchmarks/bench_bags.py --out benchmarks/results/bench_bags.json",
            "bag": {**info, "container": "rosbag2 mcap", "state": f"{STATE} {JOINTS} 1 kHz "
                    "(7 joints)", "commands": f"{CMD} {TWIST} 20 Hz, stamped 3 periods late"},
            "bare_read_deserialize": {"seconds": round(t_bare, 3), "messages": n,
                                      "msgs_per_s": round(n / t_bare),
                                      "mb_per_s": round(info["bytes"] / 1e6 / t_bare, 1)},
            "audit": {"seconds": round(t_audit, 3), "msgs_per_s": round(n / t_audit),
                      "mb_per_s": round(info["bytes"] / 1e6 / t_audit, 1), **res},
            "audit_vs_bare": round(t_bare / t_audit, 3),
            "target": 0.70,
            "peak_rss_mb": round(rss_mb),
            "machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                        "note": "2 cores shared with other jobs; one run"},
        }
        text = json.dumps(out, indent=2) + "\n"
        if args.out:
            args.out.write_text(text)
        print(text)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
