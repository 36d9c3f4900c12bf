"""Bag read throughput and memory: rosbags' raw read, rosbags' read and deserialize, and our
``read_bag`` (batch decoding, streams onto the grid, episodes), on the same bag, in one run.

Writes one recording (1 kHz sensor_msgs/JointState with 7 joints, 20 Hz
geometry_msgs/TwistStamped commands stamped 3 periods late, episodes of ~8 s) into a ROS 2 MCAP
bag of at least --size-mb, a ROS 1 bag and a ROS 2 sqlite3 bag of the same content, and a
second MCAP bag of --big-mb (peak memory must not grow with length). Each measurement runs in
its own process so that its peak RSS is its own. The bags are deleted afterwards.

    .venv/bin/python benchmarks/bench_bags.py --out benchmarks/results/bench_bags.json

``--messages`` measures the message types real robots publish instead, each in its own
recording and in each container: Odometry + unstamped Twist, a TF chain (``/tf`` with two
moving hops, ``/tf_static`` with one) + TwistStamped, a controller state alone, and JointState +
5-point JointTrajectory messages:

    .venv/bin/python benchmarks/bench_bags.py --messages --size-mb 300 \
        --out benchmarks/results/bench_bags_messages.json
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


def _until_size(writers: dict, size_mb: float, setup, one_round) -> None:
    """Open the writers, ``setup(c, writer)`` each, call ``one_round()`` until the first bag
    reaches ``size_mb``, close them (a failure closes them without keeping the bags)."""
    first = next(iter(writers))
    try:
        for c, w in writers.items():
            w.__enter__()
            setup(c, w)
        while True:
            one_round()
            tmp = writers[first]._tmp  # noqa: SLF001 - the bag being written
            if tmp is not None and _size(tmp) >= size_mb * 1e6:
                break
    except BaseException:
        for w in writers.values():
            w.__exit__(RuntimeError, None, None)
        raise
    for w in writers.values():
        w.__exit__(None, None, None)


def write_bench_bags(paths: dict[str, Path], size_mb: float, latency_frames: int = 3,
                     seed: int = 0) -> dict:
    """The same recording into each container; stops when the first reaches ``size_mb``.
    Messages are serialized from one template per type with numpy (the bag libraries'
    writers still write every record)."""
    from actsync_ros.io.bags_write import BagWriter

    rng = np.random.default_rng(seed)
    period, sub, t0 = 0.05, 50, 100.0
    writers = {c: BagWriter(p, c) for c, p in paths.items()}
    n = {"state": 0, "cmd": 0, "t0": t0}
    tpls = {}

    def setup(c: str, w) -> None:
        w.add_topic(STATE, JOINTS)
        w.add_topic(CMD, TWIST)
        tpls[c] = (_template(w, JOINTS, 7), _template(w, TWIST, 6))

    def one_round() -> None:
        k = int(rng.integers(140, 180))
        a = np.zeros((k, 6))
        for j in range(1, k):
            a[j] = 0.85 * a[j - 1] + 0.25 * rng.normal(size=6)
        a = np.clip(a, -1, 1)
        q0 = rng.uniform(-0.5, 0.5, 7)
        dq = 0.02 / sub * np.tanh(1.5 * a[:, [0, 1, 2, 3, 4, 5, 0]])
        steps = np.repeat(dq, sub, axis=0) + rng.normal(0, 1e-6, (k * sub, 7))
        q = q0 + np.cumsum(steps, axis=0) - steps
        t = n["t0"]
        ts = np.rint((t + np.arange(k * sub) * period / sub) * 1e9).astype(np.int64)
        tc = np.rint((t + (np.arange(k) + latency_frames) * period) * 1e9).astype(np.int64)
        order = np.argsort(np.r_[ts, tc], kind="stable")
        for c, w in writers.items():
            ms = _serialized(tpls[c][0], ts, q)
            mc = _serialized(tpls[c][1], tc, a)
            rows = [(STATE, int(ts[i]), ms[i]) for i in range(len(ts))] + \
                   [(CMD, int(tc[i]), mc[i]) for i in range(len(tc))]
            for i in order:
                topic, ns, m = rows[i]
                w.write_raw(topic, ns, m.tobytes())
        n["cmd"] += k
        n["state"] += k * sub
        n["t0"] = t + k * period + 1.0

    _until_size(writers, size_mb, setup, one_round)
    return {"state_messages": n["state"], "command_messages": n["cmd"],
            "bytes": {c: _size(p) for c, p in paths.items()}}


#: per robot kind: the topics (type), and the read_bag flags that audit them
SETUPS = {
    "odometry": ({"/odom": "nav_msgs/msg/Odometry", "/cmd_vel": "geometry_msgs/msg/Twist"},
                 {"state_topic": "/odom", "action_topic": "/cmd_vel"}),
    "tf": ({"/tf": "tf2_msgs/msg/TFMessage", "/tf_static": "tf2_msgs/msg/TFMessage",
            "/arm/cmd": TWIST}, {"state_topic": "/tf:base->tool", "action_topic": "/arm/cmd"}),
    "controller_state": ({"/arm_controller/controller_state":
                          "control_msgs/msg/JointTrajectoryControllerState"}, {}),
    "trajectory": ({STATE: JOINTS, "/arm/joint_trajectory":
                    "trajectory_msgs/msg/JointTrajectory"}, {}),
}


def _patcher(w, msg):
    """Serialize ``msg`` once; returns (raw template, leaf table) to patch copies with."""
    from actsync_ros.io.rawdecode import _plan

    typ = msg.__msgtype__
    raw = (w.typestore.serialize_ros1 if w.ros1 else w.typestore.serialize_cdr)(msg, typ)
    return np.frombuffer(raw, np.uint8), _plan(w.typestore, typ, np.frombuffer(raw, np.uint8),
                                               w.ros1).leaves


def _patched(tpl, cols: dict[str, np.ndarray]) -> np.ndarray:
    """Copies of the template with each leaf path (``a.b`` or ``a.b#k``, element k of an
    array) set to its column."""
    raw, leaves = tpl
    n = len(next(iter(cols.values())))
    m = np.repeat(raw[None, :], n, axis=0)
    for path, v in cols.items():
        name, _, k = path.partition("#")
        leaf = leaves[name]
        dt = np.dtype(leaf.dtype)
        o = leaf.offset + dt.itemsize * int(k or 0)
        m[:, o:o + dt.itemsize] = np.asarray(v).astype(dt).view(np.uint8).reshape(n, -1)
    return m


def _stamp_cols(prefix: str, ns: np.ndarray) -> dict[str, np.ndarray]:
    sec, nsec = np.divmod(ns, 1_000_000_000)
    return {f"{prefix}.sec": sec, f"{prefix}.nanosec": nsec}


def write_message_bags(setup: str, paths: dict[str, Path], size_mb: float, late: int = 3,
                       seed: int = 0) -> dict:
    """One recording of ``setup`` (see SETUPS) into each container, up to ``size_mb``:
    100 Hz state (1 kHz for JointState), 20 Hz commands ``late`` periods late."""
    from actsync_ros.io.bags_write import BagWriter

    rng = np.random.default_rng(seed)
    period, t0 = 0.05, 100.0
    sub = 50 if setup == "trajectory" else 5
    topics = SETUPS[setup][0]
    writers = {c: BagWriter(p, c) for c, p in paths.items()}
    counts = dict.fromkeys(topics, 0)
    tpls: dict[str, dict[str, tuple]] = {}
    first = next(iter(paths))
    state = {"t0": t0}

    def setup_one(c: str, w) -> None:
        for t, typ in topics.items():
            w.add_topic(t, typ)
        z6, z7 = np.zeros(6), np.zeros(7)
        tp = {}
        if setup == "odometry":
            tp["/odom"] = _patcher(w, w.message("nav_msgs/msg/Odometry", 1, np.zeros(3)))
            tp["/cmd_vel"] = _patcher(w, w.message("geometry_msgs/msg/Twist", 0, z6))
        elif setup == "tf":
            tp["/tf"] = _patcher(w, w.tf_message([(1, "link", "wrist", [0, 0, 0]),
                                                  (1, "wrist", "tool", [0, 0, 0.05])]))
            tp["/arm/cmd"] = _patcher(w, w.message(TWIST, 1, z6))
            w.write("/tf_static", int(t0 * 1e9) - 1,
                    w.tf_message([(int(t0 * 1e9), "base", "link", [0.1, 0.0, 0.2])]))
        elif setup == "controller_state":
            tp["/arm_controller/controller_state"] = _patcher(
                w, w.controller_state(1, NAMES, z7, z7))
        else:
            tp[STATE] = _patcher(w, w.message(JOINTS, 1, z7, names=NAMES))
            tp["/arm/joint_trajectory"] = _patcher(
                w, w.trajectory(1, NAMES, [(i * period, z7) for i in range(5)]))
        tpls[c] = tp

    def one_round() -> None:
        t0 = state["t0"]
        n = int(rng.integers(140, 180)) // 5 * 5
        a = np.zeros((n, 7))
        for j in range(1, n):
            a[j] = 0.85 * a[j - 1] + 0.25 * rng.normal(size=7)
        a = np.clip(a, -1, 1)
        x = np.repeat(0.02 / sub * np.tanh(1.5 * a), sub, axis=0)
        x = rng.uniform(-0.5, 0.5, 7) + np.cumsum(x, axis=0) - x
        ts = np.rint((t0 + np.arange(n * sub) * period / sub) * 1e9).astype(np.int64)
        tk = np.rint((t0 + np.arange(n) * period) * 1e9).astype(np.int64)
        tc = tk + int(late * period * 1e9)
        for c, w in writers.items():
            tp = tpls[c]
            rows: list[tuple[int, str, np.ndarray]] = []
            if setup == "odometry":
                ms = _patched(tp["/odom"], {**_stamp_cols("header.stamp", ts), **{
                    f"pose.pose.position.{k}": x[:, i] for i, k in enumerate("xyz")}})
                mc = _patched(tp["/cmd_vel"], {
                    f"{g}.{k}": a[:, 3 * gi + i] for gi, g in enumerate(("linear",
                                                                          "angular"))
                    for i, k in enumerate("xyz")})
                rows = [(int(t), "/odom", m) for t, m in zip(ts, ms)] + \
                    [(int(t), "/cmd_vel", m) for t, m in zip(tc, mc)]
            elif setup == "tf":
                cols = {**_stamp_cols("transforms[0].header.stamp", ts),
                        **_stamp_cols("transforms[1].header.stamp", ts),
                        **{f"transforms[0].transform.translation.{k}": x[:, i]
                           for i, k in enumerate("xyz")}}
                ms = _patched(tp["/tf"], cols)
                mc = _patched(tp["/arm/cmd"], {**_stamp_cols("header.stamp", tc), **{
                    f"twist.{g}.{k}": a[:, 3 * gi + i] for gi, g in enumerate(("linear",
                                                                               "angular"))
                    for i, k in enumerate("xyz")}})
                rows = [(int(t), "/tf", m) for t, m in zip(ts, ms)] + \
                    [(int(t), "/arm/cmd", m) for t, m in zip(tc, mc)]
            elif setup == "controller_state":
                ref = "desired" if w.ros1 else "reference"
                fb = "actual" if w.ros1 else "feedback"
                xs = x[::sub][late:]
                m = _patched(tp["/arm_controller/controller_state"], {
                    **_stamp_cols("header.stamp", tk[late:]),
                    **{f"{ref}.positions#{j}": a[:n - late, j] for j in range(7)},
                    **{f"{fb}.positions#{j}": xs[:, j] for j in range(7)}})
                rows = [(int(t), "/arm_controller/controller_state", r)
                        for t, r in zip(tk[late:], m)]
            else:
                ms = _patched(tp[STATE], {**_stamp_cols("header.stamp", ts),
                                          **{f"position#{j}": x[:, j] for j in range(7)}})
                k5 = np.arange(0, n, 5)
                cols = _stamp_cols("header.stamp", tc[k5])
                for i in range(5):
                    cols.update({f"points[{i}].positions#{j}": a[k5 + i, j]
                                 for j in range(7)})
                mc = _patched(tp["/arm/joint_trajectory"], cols)
                rows = [(int(t), STATE, m) for t, m in zip(ts, ms)] + \
                    [(int(t), "/arm/joint_trajectory", m) for t, m in zip(tc[k5], mc)]
            rows.sort(key=lambda r: r[0])
            for ns, topic, m in rows:
                w.write_raw(topic, ns, m.tobytes())
            if c == first:
                for _, topic, _ in rows:
                    counts[topic] += 1
        state["t0"] = t0 + n * period + 1.0

    _until_size(writers, size_mb, setup_one, one_round)
    return {"messages": counts, "bytes": {c: _size(p) for c, p in paths.items()}}


def _size(p: Path) -> int:
    return p.stat().st_size if p.is_file() else sum(f.stat().st_size for f in p.rglob("*")
                                                   if f.is_file())


def measure(kind: str, bag: Path, setup: str = "") -> dict:
    """One measurement in this process: seconds, messages, peak RSS."""
    import tqdm  # noqa: F401 - imported before the clock starts, as every reader needs it
    import yaml  # noqa: F401

    from actsync_ros.core import audit
    from actsync_ros.io.bags import open_bag, read_bag

    topics, flags = SETUPS[setup] if setup else ({STATE: JOINTS, CMD: TWIST},
                                                 {"state_topic": STATE, "action_topic": CMD})
    t, cpu0 = time.perf_counter(), _cpu()
    n = 0
    res: dict = {}
    if kind == "raw":
        with open_bag(bag) as b:
            for _ in b.raw_messages(list(topics)):
                n += 1
    elif kind == "deserialize":
        with open_bag(bag) as b:
            for conn, _, raw in b.raw_messages(list(topics)):
                b.deserialize(raw, conn.msgtype)
                n += 1
    else:   # load: read_bag, then the audit (inside ``seconds`` for ``load`` only)
        corpus = read_bag(bag, **flags)
        t_read, cpu_read = time.perf_counter() - t, _cpu() - cpu0
        rep = audit(corpus)
        t_audit = time.perf_counter() - t - t_read
        rec = corpus.meta["bags"][0]
        n = sum(s["received"] for s in rec["streams"].values())
        res = {"read_s": round(t_read, 3), "audit_s": round(t_audit, 3),
               "shift": rep.shift, "decision": rep.decision, "n_episodes": rep.n_episodes,
               "decoded_one_by_one": rec["decoding"]["decoded_one_by_one"]}
    dt = t_read if kind == "read" else time.perf_counter() - t
    cpu = cpu_read if kind == "read" else _cpu() - cpu0
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {"seconds": round(dt, 3), "cpu_s": round(cpu, 3), "messages": n,
            "msgs_per_s": round(n / dt), "peak_rss_mb": round(rss), **res}


def _cpu() -> float:
    """This process's CPU seconds (user + system, every thread)."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _child(kind: str, bag: Path, setup: str = "") -> dict:
    out = subprocess.run([sys.executable, __file__, "--measure", kind, str(bag),
                          *(["--setup", setup] if setup else [])],
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


def _machine() -> dict:
    return {"python": platform.python_version(), "cpus": os.cpu_count(),
            "load_average": [round(x, 2) for x in os.getloadavg()],
            "note": "each measurement in its own process; one run"}


def _emit(out: dict, path: Path | None) -> None:
    text = json.dumps(out, indent=2) + "\n"
    if path:
        path.write_text(text)
    print(text)


def run_messages(args: argparse.Namespace) -> int:
    """``--messages``: each robot kind's recording in each container, raw read vs load."""
    work = Path(tempfile.mkdtemp(prefix="bench_bags.", dir=args.dir))
    results: dict = {}
    try:
        for setup in args.setups or SETUPS:
            paths = {"mcap": work / f"{setup}_mcap", "ros1": work / f"{setup}.bag",
                     "sqlite3": work / f"{setup}_sqlite"}
            info = write_message_bags(setup, paths, args.size_mb)
            results[setup] = {"messages": info["messages"]}
            for c, bag in paths.items():
                r = {"raw": _child("raw", bag, setup), "load": _child("read", bag, setup)}
                mb = info["bytes"][c] / 1e6
                for v in r.values():
                    v["mb_per_s"] = round(mb / v["seconds"], 1)
                r["load_vs_raw"] = round(r["raw"]["seconds"] / r["load"]["seconds"], 2)
                r["load_vs_raw_cpu"] = round(r["raw"]["cpu_s"] / r["load"]["cpu_s"], 2)
                r["load_average_1min"] = round(os.getloadavg()[0], 2)
                results[setup][c] = {"bytes": info["bytes"][c], **r}
                print(setup, c, json.dumps(results[setup][c]), file=sys.stderr)
                shutil.rmtree(bag) if bag.is_dir() else bag.unlink()
        out = {"benchmark": "bench_bags --messages",
               "command": " ".join(["python", "benchmarks/bench_bags.py", *sys.argv[1:]]),
               "setups": {k: {"topics": SETUPS[k][0], "flags": SETUPS[k][1]}
                          for k in results},
               "kinds": {"raw": "rosbags AnyReader.messages, no deserialization",
                         "load": "actsync read_bag (batch decoding, grid, episodes); its "
                                 "audit_s (the audit of what it read) is not in seconds"},
               "results": results, "target": {"load_vs_raw": 1.0}, "machine": _machine()}
        _emit(out, args.out)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--size-mb", type=float, default=320.0)
    p.add_argument("--big-mb", type=float, default=2048.0)
    p.add_argument("--dir", type=Path, default=Path(tempfile.gettempdir()))
    p.add_argument("--out", type=Path, help="write the JSON result here")
    p.add_argument("--measure", nargs=2, metavar=("KIND", "BAG"), help=argparse.SUPPRESS)
    p.add_argument("--setup", default="", help=argparse.SUPPRESS)
    p.add_argument("--messages", action="store_true",
                   help="measure the robot message types (SETUPS) instead")
    p.add_argument("--setups", nargs="*", choices=list(SETUPS), help="with --messages")
    args = p.parse_args()
    if args.measure:
        print(json.dumps(measure(args.measure[0], Path(args.measure[1]), args.setup)))
        return 0
    if args.messages:
        return run_messages(args)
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
            r["load_vs_raw_cpu"] = round(r["raw"]["cpu_s"] / r["load"]["cpu_s"], 2)
            r["load_average_1min"] = round(os.getloadavg()[0], 2)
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
            "machine": _machine(),
        }
        _emit(out, args.out)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
