"""Bag read throughput and memory: rosbags' raw read, rosbags' read and deserialize, and our
``read_bag`` (batch decoding, streams onto the grid, episodes), on the same bag, in one run.

Writes one recording (1 kHz sensor_msgs/JointState with 7 joints, 20 Hz
geometry_msgs/TwistStamped commands stamped 3 periods late, episodes of ~8 s) into a ROS 2 MCAP
bag of at least --size-mb, a ROS 1 bag and a ROS 2 sqlite3 bag of the same content, and a
second MCAP bag of --big-mb (peak memory must not grow with length). Each measurement runs in
its own process so that its peak RSS is its own. The bags are deleted afterwards.

    .venv/bin/python benchmarks/bench_bags.py --out benchmarks/results/bench_bags.json
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

STATE, CMD = "/arm/joint_states", "/arm/cmd"
JOINTS, TWIST = "sensor_msgs/msg/JointState", "geometry_msgs/msg/TwistStamped"
NAMES = [f"panda_joint{i + 1}" for i in range(7)]


def _template(w, typ: str, width: int):
    """A serialized message of ``typ`` and the byte offsets of its stamp and values."""
    from actsync_ros.io.msgtypes import MSG_TYPES
    from actsync_ros.io.rawdecode import _plan

    msg = w.message(typ, 1, np.arange(width, dtype=float) + 0.5, names=NAMES)
    raw = (w.typestore.serialize_ros1 if w.ros1 else w.typestore.serialize_cdr)(msg, typ)
    lay = _plan(w.typestore, typ, np.frombuffer(raw, np.uint8), w.ros1)
    fld = MSG_TYPES[typ].fields[MSG_TYPES[typ].state_default]
    offs = []
    for p in fld.paths:
        leaf = lay.leaves[p]
        offs.extend(leaf.offset + 8 * k for k in range(max(leaf.n, 1)))
    return (np.frombuffer(raw, np.uint8), lay.leaves["header.stamp.sec"].offset,
            lay.leaves["header.stamp.nanosec"].offset, np.array(offs))


def _serialized(tpl, stamps_ns: np.ndarray, values: np.ndarray) -> np.ndarray:
    raw, o_sec, o_nsec, offs = tpl
    m = np.repeat(raw[None, :], len(stamps_ns), axis=0)
    sec, nsec = np.divmod(stamps_ns, 1_000_000_000)
    m[:, o_sec:o_sec + 4] = sec.astype("<i4").view(np.uint8).reshape(-1, 4)
    m[:, o_nsec:o_nsec + 4] = nsec.astype("<u4").view(np.uint8).reshape(-1, 4)
    for j, o in enumerate(offs):
        m[:, o:o + 8] = values[:, j].astype("<f8").view(np.uint8).reshape(-1, 8)
    return m


def write_bench_bags(paths: dict[str, Path], size_mb: float, latency_frames: int = 3,
                     seed: int = 0) -> dict:
    """The same recording into each container; stops when the first reaches ``size_mb``.
    Messages are serialized from one template per type with numpy (the bag libraries'
    writers still write every record)."""
    from actsync_ros.io.bags_write import BagWriter

    rng = np.random.default_rng(seed)
    period, sub, t0 = 0.05, 50, 100.0
    writers = {c: BagWriter(p, c) for c, p in paths.items()}
    n_state = n_cmd = 0
    try:
        tpls = {}
        for c, w in writers.items():
            w.__enter__()
            w.add_topic(STATE, JOINTS)
            w.add_topic(CMD, TWIST)
            tpls[c] = (_template(w, JOINTS, 7), _template(w, TWIST, 6))
        first = next(iter(paths))
        while True:
            n = int(rng.integers(140, 180))
            a = np.zeros((n, 6))
            for j in range(1, n):
                a[j] = 0.85 * a[j - 1] + 0.25 * rng.normal(size=6)
            a = np.clip(a, -1, 1)
            q0 = rng.uniform(-0.5, 0.5, 7)
            dq = 0.02 / sub * np.tanh(1.5 * a[:, [0, 1, 2, 3, 4, 5, 0]])
            steps = np.repeat(dq, sub, axis=0) + rng.normal(0, 1e-6, (n * sub, 7))
            q = q0 + np.cumsum(steps, axis=0) - steps
            ts = np.rint((t0 + np.arange(n * sub) * period / sub) * 1e9).astype(np.int64)
            tc = np.rint((t0 + (np.arange(n) + latency_frames) * period) * 1e9).astype(np.int64)
            order = np.argsort(np.r_[ts, tc], kind="stable")
            for c, w in writers.items():
                ms = _serialized(tpls[c][0], ts, q)
                mc = _serialized(tpls[c][1], tc, a)
                rows = [(STATE, int(ts[i]), ms[i]) for i in range(len(ts))] + \
                       [(CMD, int(tc[i]), mc[i]) for i in range(len(tc))]
                for k in order:
                    topic, ns, m = rows[k]
                    w.write_raw(topic, ns, m.tobytes())
            n_cmd += n
            n_state += n * sub
            t0 += n * period + 1.0
            tmp = writers[first]._tmp  # noqa: SLF001 - the bag being written
            if tmp is not None and _size(tmp) >= size_mb * 1e6:
                break
    except BaseException:
        for w in writers.values():
            w.__exit__(RuntimeError, None, None)
        raise
    for w in writers.values():
        w.__exit__(None, None, None)
    return {"state_messages": n_state, "command_messages": n_cmd,
            "bytes": {c: _size(p) for c, p in paths.items()}}


def _size(p: Path) -> int:
    return p.stat().st_size if p.is_file() else sum(f.stat().st_size for f in p.rglob("*")
                                                   if f.is_file())


def measure(kind: str, bag: Path) -> dict:
    """One measurement in this process: seconds, messages, peak RSS."""
    import tqdm  # noqa: F401 - imported before the clock starts, as every reader needs it
    import yaml  # noqa: F401

    from actsync_ros.core import audit
    from actsync_ros.io.bags import open_bag, read_bag

    t = time.perf_counter()
    n = 0
    res: dict = {}
    if kind == "raw":
        with open_bag(bag) as b:
            for _ in b.raw_messages([STATE, CMD]):
                n += 1
    elif kind == "deserialize":
        with open_bag(bag) as b:
            for conn, _, raw in b.raw_messages([STATE, CMD]):
                b.deserialize(raw, conn.msgtype)
                n += 1
    else:
        corpus = read_bag(bag, state_topic=STATE, action_topic=CMD)
        t_read = time.perf_counter() - t
        rep = audit(corpus)
        rec = corpus.meta["bags"][0]
        n = sum(s["received"] for s in rec["streams"].values())
        res = {"read_s": round(t_read, 3), "audit_s": round(time.perf_counter() - t - t_read, 3),
               "shift": rep.shift, "decision": rep.decision, "n_episodes": rep.n_episodes}
    dt = time.perf_counter() - t
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {"seconds": round(dt, 3), "messages": n, "msgs_per_s": round(n / dt),
            "peak_rss_mb": round(rss), **res}


def _child(kind: str, bag: Path) -> dict:
    out = subprocess.run([sys.executable, __file__, "--measure", kind, str(bag)],
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--size-mb", type=float, default=320.0)
    p.add_argument("--big-mb", type=float, default=2048.0)
    p.add_argument("--dir", type=Path, default=Path(tempfile.gettempdir()))
    p.add_argument("--out", type=Path, help="write the JSON result here")
    p.add_argument("--measure", nargs=2, metavar=("KIND", "BAG"), help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.measure:
        print(json.dumps(measure(args.measure[0], Path(args.measure[1]))))
        return 0
    need = (3 * args.size_mb + args.big_mb) * 1.2e6
    if shutil.disk_usage(args.dir).free < need:
        print(f"bench_bags: needs {need / 1e9:.1f} GB free in {args.dir}", file=sys.stderr)
        return 2
    work = Path(tempfile.mkdtemp(prefix="bench_bags.", dir=args.dir))
    try:
        paths = {"mcap": work / "mcap", "ros1": work / "bag.bag", "sqlite3": work / "sqlite"}
        t = time.perf_counter()
        info = write_bench_bags(paths, args.size_mb)
        print(f"wrote 3 bags in {time.perf_counter() - t:.0f} s: {info['bytes']}",
              file=sys.stderr)
        results = {}
        for c, bag in paths.items():
            r = {k: _child(k, bag) for k in ("raw", "deserialize", "load")}
            mb = info["bytes"][c] / 1e6
            for v in r.values():
                v["mb_per_s"] = round(mb / v["seconds"], 1)
            r["load_vs_raw"] = round(r["raw"]["seconds"] / r["load"]["seconds"], 2)
            r["load_vs_deserialize"] = round(r["deserialize"]["seconds"]
                                             / r["load"]["seconds"], 2)
            results[c] = {"bytes": info["bytes"][c], **r}
            print(c, json.dumps(results[c]), file=sys.stderr)
        for bag in paths.values():
            shutil.rmtree(bag) if bag.is_dir() else bag.unlink()
        big = {"mcap": work / "big"}
        info_big = write_bench_bags(big, args.big_mb)
        rb = {k: _child(k, big["mcap"]) for k in ("raw", "load")}
        for v in rb.values():
            v["mb_per_s"] = round(info_big["bytes"]["mcap"] / 1e6 / v["seconds"], 1)
        rb["load_vs_raw"] = round(rb["raw"]["seconds"] / rb["load"]["seconds"], 2)
        out = {
            "benchmark": "bench_bags",
            "command": "python benchmarks/bench_bags.py --out benchmarks/results/bench_bags.json",
            "recording": {"state": f"{STATE} {JOINTS} 1 kHz (7 joints)",
                          "commands": f"{CMD} {TWIST} 20 Hz, stamped 3 periods late",
                          "state_messages": info["state_messages"],
                          "command_messages": info["command_messages"]},
            "kinds": {"raw": "rosbags AnyReader.messages, no deserialization",
                      "deserialize": "rosbags AnyReader.messages + deserialize each message",
                      "load": "actsync read_bag (batch decoding, grid, episodes) + audit"},
            "containers": results,
            "big_mcap": {"bytes": info_big["bytes"]["mcap"],
                         "state_messages": info_big["state_messages"], **rb},
            "targets": {"load_vs_raw": 0.5, "peak_rss_mb": 450},
            "machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                        "load_average": [round(x, 2) for x in os.getloadavg()],
                        "note": "each measurement in its own process; one run"},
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
