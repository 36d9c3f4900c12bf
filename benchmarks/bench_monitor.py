"""Live monitor load benchmark: four sessions, each 1 kHz state + 50 Hz commands, 30 s windows.

Starts ``actsync monitor`` as a subprocess (a random ROS_DOMAIN_ID, localhost discovery),
publishes the streams from this process in real time for ``--seconds`` (serialized messages
with the stamp and numbers patched in: the publisher's own cost stays small), and reads back the
node's own counters from /diagnostics and /actsync/report. Reports: messages dropped by the
node's ring buffers (must be 0), messages lost before the node saw them (DDS / queue), the CPU
share of the node and of its audit worker process (of one core, from /proc), and the audit
time per 30-s window: offline (window -> blocks -> core audit on the same data, no ROS), and
under load as the worker measured it, with the round trip of the node's batch of four windows
(snapshot -> shared memory -> audit -> socket) and the transfer's share of it; offline, the
transfer of a batch through shared memory and pickled through the socket; and the session
logic alone (``session_logic``: one session fed a sliding stream message by message, audited
every 2 s of stream time as the node does, with the thread CPU time of each audit beside its
wall time, and the p95 as ``session_logic_audit_ms_p95``). ``--in-process`` runs the
audits in the node's own audit thread instead (``audit_worker: false``), for comparison. The
load average of the machine before and after goes into the JSON. Writes
benchmarks/results/bench_monitor.json atomically.

    .venv/bin/python benchmarks/bench_monitor.py [--seconds 45] [--repeat 3] [--in-process]
        [--out PATH]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import random
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from actsync_ros.monitor.config import MonitorConfig

ROOT = Path(__file__).resolve().parents[1]
SESSIONS = ("s0", "s1", "s2", "s3")
STATE_HZ, CMD_HZ, WINDOW_S = 1000, 50, 30.0
LEADS = (0, 1, 2, 3)


def params_yaml(worker: bool = True, depth: int = 200) -> str:
    lines = ["actsync_monitor:", "  ros__parameters:",
             f"    sessions: [{', '.join(repr(s) for s in SESSIONS)}]"]
    for s in SESSIONS:
        lines += [f"    {s}.state_topic: /bench/{s}/eef_pose",
                  f"    {s}.state_type: geometry_msgs/msg/PoseStamped",
                  f"    {s}.command_topic: /bench/{s}/cmd",
                  f"    {s}.command_type: geometry_msgs/msg/TwistStamped",
                  f"    {s}.control_period_s: {1.0 / CMD_HZ}"]
    lines += [f"    window_s: {WINDOW_S}", "    audit_period_s: 2.0", "    max_shift: 10",
              "    tau: 0.10", "    max_rate_hz: 1000.0", f"    qos_depth: {depth}",
              f"    audit_worker: {'true' if worker else 'false'}"]
    return "\n".join(lines) + "\n"


def make_streams(seed: int, seconds: float, lead: int) -> tuple[np.ndarray, np.ndarray]:
    """Hidden smooth actions (OU, 50 Hz) -> 1 kHz end-effector positions; labels lead by
    ``lead`` control steps. Returns (positions (n_state, 3), labels (n_cmd, 6))."""
    rng = np.random.default_rng(seed)
    n = int(seconds * CMD_HZ) + 20
    a = np.zeros((n, 6))
    for t in range(1, n):
        a[t] = 0.85 * a[t - 1] + 0.4 * np.sqrt(0.15) * rng.normal(size=6)
    a = np.clip(a, -1, 1)
    per = STATE_HZ // CMD_HZ
    step = 0.02 * np.tanh(1.5 * a[:, :3]) / per
    pos = np.array([0.4, 0.0, 1.0]) + np.cumsum(np.repeat(step, per, axis=0), axis=0)
    pos += rng.normal(0, 2e-5, pos.shape)
    labels = a[np.clip(np.arange(n) + lead, 0, n - 1)]
    return pos, labels


class Serialized:
    """A message type's CDR bytes with the stamp and the numbers patched in place: the
    publisher sends serialized messages (``publish(bytes)``), as a C++ driver costs next to
    nothing per message, so the two cores go to the node under test rather than to building
    4,200 Python messages a second here."""

    def __init__(self, cls: Any, paths: tuple[str, ...]) -> None:
        import struct

        from rclpy.serialization import serialize_message

        msg = cls()
        marks = [1000.0 + 17.0 * k + 0.125 for k in range(len(paths))]
        for path, mark in zip(paths, marks):
            *head, last = path.split(".")
            obj = msg
            for part in head:
                obj = getattr(obj, part)
            setattr(obj, last, mark)
        msg.header.stamp.sec, msg.header.stamp.nanosec = 123456789, 987654321
        self.buf = bytearray(serialize_message(msg))
        data = bytes(self.buf)
        self.offsets = [data.index(struct.pack("<d", m)) for m in marks]
        self.stamp_at = data.index(struct.pack("<iI", 123456789, 987654321))
        self._pack = struct.pack_into

    def make(self, stamp_ns: int, values: Any) -> bytes:
        self._pack("<iI", self.buf, self.stamp_at, stamp_ns // 1_000_000_000,
                   stamp_ns % 1_000_000_000)
        for off, v in zip(self.offsets, values):
            self._pack("<d", self.buf, off, float(v))
        return bytes(self.buf)


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def offline_audit_ms(repeats: int = 15) -> dict[str, float]:
    """Audit time of one full 30-s window (1 kHz state, 50 Hz commands) without ROS."""
    from actsync_ros.monitor.config import parse_parameters
    from actsync_ros.monitor.session import SessionMonitor

    cfg = parse_parameters({"sessions": ["s"], "s.state_topic": "/a", "s.command_topic": "/b",
                            "s.state_type": "geometry_msgs/msg/PoseStamped",
                            "s.command_type": "geometry_msgs/msg/TwistStamped",
                            "s.control_period_s": 1.0 / CMD_HZ, "window_s": WINDOW_S})
    pos, lab = make_streams(7, WINDOW_S + 1, lead=2)
    times = []
    for _ in range(repeats):
        mon = SessionMonitor(cfg.sessions[0], cfg)
        for i, p in enumerate(pos):
            mon.ingest("state", i / STATE_HZ, p, 0.0, 0.0)
        for j, a in enumerate(lab[: int((WINDOW_S + 1) * CMD_HZ)]):
            mon.ingest("command", j / CMD_HZ, a, 0.0, 0.0)
        res = mon.evaluate(0.0, 0.0)
        times.append(float(res.values["audit_ms"]))
        assert res.values["shift_frames"] == "-2", res.message
    # the same window, four times (one batch of the node), through the worker's pipe
    from actsync_ros.monitor.worker import AuditWorker

    mon.reset()
    for i, p in enumerate(pos):
        mon.ingest("state", i / STATE_HZ, p, 0.0, 0.0)
    for j, a in enumerate(lab[: int((WINDOW_S + 1) * CMD_HZ)]):
        mon.ingest("command", j / CMD_HZ, a, 0.0, 0.0)
    job = mon.snapshot()
    assert job is not None
    nbytes = sum(a.nbytes for a in (job.t_state, job.x_state, job.t_command, job.x_command))
    batches = {}
    for how, shared in (("shared_memory", True), ("pickled_through_socket", False)):
        worker = AuditWorker(shared_memory=shared)
        pipe, trip = [], []
        try:
            worker.run([job])                   # warm-up: the worker's interpreter starts
            for _ in range(repeats):
                t0 = time.perf_counter()
                worker.run([job] * len(SESSIONS))
                trip.append((time.perf_counter() - t0) * 1000)
                pipe.append(worker.transfer_ms)
        finally:
            worker.close()
        batches[how] = {"round_trip_ms_median": round(float(np.median(trip)), 2),
                        "transfer_ms_median": round(float(np.median(pipe)), 2),
                        "transfer_ms_p95": round(float(np.percentile(pipe, 95)), 2)}
    return {"median_ms": round(float(np.median(times)), 2),
            "p95_ms": round(float(np.percentile(times, 95)), 2),
            "window_samples": int(res.values["window_samples"]),
            "state_samples": int(res.values["state_samples"]),
            "worker_batch_of_4": {"array_bytes": nbytes * len(SESSIONS), **batches}}


def session_logic_ms(audits: int = 60, seed: int = 11, lead: int = 2) -> dict[str, Any]:
    """The audit of one session as the node runs it, without ROS: a sliding 1 kHz / 50 Hz
    stream fed message by message, a window audited every 2 s of stream time once it is
    full (``snapshot`` -> ``run_audit`` -> ``apply`` -> ``status``, the node's steps).
    ``audit_ms`` is what the node reports (gridding the window and the core audit, wall
    clock), ``audit_cpu_ms`` the same step's thread CPU time (less sensitive to other
    work on the machine); the other steps are timed apart."""
    from actsync_ros.monitor.config import parse_parameters
    from actsync_ros.monitor.session import SessionMonitor, run_audit

    cfg = parse_parameters({"sessions": ["s"], "s.state_topic": "/a", "s.command_topic": "/b",
                            "s.state_type": "geometry_msgs/msg/PoseStamped",
                            "s.command_type": "geometry_msgs/msg/TwistStamped",
                            "s.control_period_s": 1.0 / CMD_HZ, "window_s": WINDOW_S})
    seconds = WINDOW_S + 2.0 * audits + 1.0
    pos, lab = make_streams(seed, seconds, lead)
    mon = SessionMonitor(cfg.sessions[0], cfg)
    per = STATE_HZ // CMD_HZ
    keys = ("audit_ms", "audit_cpu_ms", "snapshot_ms", "apply_ms", "status_ms")
    got: dict[str, list[float]] = {k: [] for k in keys}
    shifts = []
    every = int(2.0 * STATE_HZ)
    for i in range(int(seconds * STATE_HZ)):
        t = i / STATE_HZ
        mon.ingest("state", t, pos[i], t, t)
        if i % per == 0:
            mon.ingest("command", t, lab[i // per], t, t)
        if i < WINDOW_S * STATE_HZ or (i + 1) % every:
            continue
        t0 = time.perf_counter()
        job = mon.snapshot()
        t1 = time.perf_counter()
        c0 = time.thread_time()
        assert job is not None
        outcome = run_audit(job)
        cpu = (time.thread_time() - c0) * 1000
        t2 = time.perf_counter()
        mon.apply(outcome, t)
        t3 = time.perf_counter()
        res = mon.status(t, t)
        t4 = time.perf_counter()
        for k, v in zip(keys, (outcome.audit_ms, cpu, (t1 - t0) * 1000, (t3 - t2) * 1000,
                               (t4 - t3) * 1000)):
            got[k].append(v)
        shifts.append(res.values["window_shift_frames"])
    out: dict[str, Any] = {"audits": len(got["audit_ms"]), "window_s": WINDOW_S,
                           "audit_period_s": 2.0, "label_lead": lead,
                           "window_shift_frames_seen": sorted(set(shifts))}
    for k in keys:
        out[k] = {"median": round(float(np.median(got[k])), 2),
                  "p95": round(float(np.percentile(got[k], 95)), 2),
                  "max": round(float(np.max(got[k])), 2)}
    return out


def _children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(c) for c in path.read_text().split()] if path.exists() else []


def run_live(seconds: float, worker: bool = True, depth: int = 200) -> dict[str, Any]:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import String
    from geometry_msgs.msg import PoseStamped, TwistStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile

    env = dict(os.environ, ROS_DOMAIN_ID=str(random.SystemRandom().randint(1, 101)),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    os.environ.update(env)
    tmp = Path(tempfile.mkdtemp(prefix="bench_monitor_"))
    (tmp / "monitor.yaml").write_text(params_yaml(worker, depth))
    log = open(tmp / "node.log", "w")
    proc = subprocess.Popen([str(Path(sys.executable).parent / "actsync"), "monitor",
                             "--ros-args", "--params-file", str(tmp / "monitor.yaml")],
                            stdout=log, stderr=subprocess.STDOUT, env=env)
    latest: dict[str, dict[str, str]] = {}
    audit_ms: dict[str, list[float]] = {s: [] for s in SESSIONS}
    audit_cpu: list[float] = []                        # the same audits' thread CPU time
    details: dict[str, dict[str, Any]] = {}
    report_stamps: dict[str, list[float]] = {}
    batches: dict[float, tuple[float, float]] = {}     # stamp -> (round trip, pipe) ms
    lock = threading.Lock()

    def on_diag(msg: Any) -> None:
        with lock:
            for st in msg.status:
                vals = {kv.key: kv.value for kv in st.values}
                latest[st.hardware_id] = vals | {"_level": str(st.level[0]),
                                                 "_message": st.message}

    def on_report(msg: Any) -> None:
        import json as _json

        doc = _json.loads(msg.data)
        d = doc.get("details", {})
        with lock:
            details[doc["session"]] = d
            # when the audit of this report copied its window (its stamp less its round trip)
            report_stamps.setdefault(doc["session"], []).append(
                float(doc["stamp"]) - float(d.get("audit_wait_ms", 0.0)) / 1000)
            if float(d.get("window_span_s", 0)) >= WINDOW_S - 1:
                audit_ms[doc["session"]].append(float(d["audit_ms"]))
                if _num(d.get("audit_cpu_ms")) is not None:
                    audit_cpu.append(float(d["audit_cpu_ms"]))
                batches[doc["stamp"]] = (float(d.get("audit_wait_ms", 0.0)),
                                         float(d.get("audit_transfer_ms", 0.0)))

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("bench_publisher", context=ctx)
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
    node.create_subscription(String, "/actsync/report", on_report, 50)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    spin = threading.Thread(target=ex.spin, daemon=True)
    spin.start()
    qos = QoSProfile(depth=200)
    pubs = {s: (node.create_publisher(PoseStamped, f"/bench/{s}/eef_pose", qos),
                node.create_publisher(TwistStamped, f"/bench/{s}/cmd", qos)) for s in SESSIONS}
    data = {s: make_streams(i, seconds + 2, LEADS[i]) for i, s in enumerate(SESSIONS)}
    pose = Serialized(PoseStamped, ("pose.position.x", "pose.position.y", "pose.position.z"))
    twist = Serialized(TwistStamped, tuple(f"twist.{p}.{a}" for p in ("linear", "angular")
                                           for a in "xyz"))
    published = {s: [0, 0] for s in SESSIONS}
    try:
        end = time.monotonic() + 20
        while time.monotonic() < end and len(latest) < len(SESSIONS):
            time.sleep(0.1)  # the node is up and discovered
        kids = _children(proc.pid)
        cpu0, wall0 = cpu_seconds(proc.pid), time.monotonic()
        kid0 = sum(cpu_seconds(k) for k in kids)
        pub0 = time.process_time()
        t_stamp0_ns = time.time_ns()
        per_tick = STATE_HZ // 100            # publish every 10 ms: 10 states per session
        n_ticks = int(seconds * 100)
        from tqdm import tqdm

        for tick in tqdm(range(n_ticks), desc="publishing", unit="tick", mininterval=2,
                         file=sys.stderr):
            delay = wall0 + tick * 0.01 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            for s in SESSIONS:
                pos, lab = data[s]
                sp, cp = pubs[s]
                for i in range(tick * per_tick, (tick + 1) * per_tick):
                    stamp_ns = t_stamp0_ns + i * (1_000_000_000 // STATE_HZ)
                    sp.publish(pose.make(stamp_ns, pos[i]))
                    published[s][0] += 1
                    if i % (STATE_HZ // CMD_HZ) == 0:
                        cp.publish(twist.make(stamp_ns, lab[i // (STATE_HZ // CMD_HZ)]))
                        published[s][1] += 1
        wall = time.monotonic() - wall0
        cpu = cpu_seconds(proc.pid) - cpu0
        pub_cpu = time.process_time() - pub0
        kid_cpu = sum(cpu_seconds(k) for k in kids) - kid0
        # the final counters: a report of every session from an audit that copied its window
        # after the last message
        done = time.time() + 0.1
        end = time.monotonic() + 20
        while time.monotonic() < end:
            with lock:
                if all(max(report_stamps.get(s, [0.0])) > done for s in SESSIONS):
                    break
            time.sleep(0.1)
        with lock:
            final = {s: dict(latest[s]) | {f"d_{k}": v for k, v in details[s].items()}
                     for s in SESSIONS}
            ams = {s: list(v) for s, v in audit_ms.items()}
            cpus = list(audit_cpu)
            trips = list(batches.values())
    finally:
        proc.terminate()
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    per_session = {}
    for i, s in enumerate(SESSIONS):
        v = final[s]
        per_session[s] = {
            "label_lead": LEADS[i], "shift_frames": v["shift_frames"], "decision": v["decision"],
            "level": int(v["_level"]), "message": v["_message"],
            "state_published": published[s][0], "state_received": int(v["d_state_received"]),
            "command_published": published[s][1],
            "command_received": int(v["d_command_received"]),
            "buffer_drops": int(v["d_buffer_drops"]), "window_samples": int(v["window_samples"]),
            "state_samples_in_window": int(v["d_state_samples"]),
            "audit_ms_median": round(float(np.median(ams[s])), 2) if ams[s] else None,
            "audit_ms_max": round(max(ams[s]), 2) if ams[s] else None,
            "n_full_window_audits": len(ams[s]),
            # transport health as the status shows it, against what was published
            "state_rate_hz": _num(v.get("state_rate_hz")),
            "command_rate_hz": _num(v.get("command_rate_hz")),
            "state_rate_error": _rel(v.get("state_rate_hz"), STATE_HZ),
            "command_rate_error": _rel(v.get("command_rate_hz"), CMD_HZ),
            "stamp_latency_ms": _num(v.get("stamp_latency_ms")),
            "stamp_latency_p95_ms": _num(v.get("stamp_latency_p95_ms")),
            "dropped": _num(v.get("dropped")), "gaps": _num(v.get("gaps")),
        }
    all_ms = [x for v in ams.values() for x in v]
    trip = [t for t, _ in trips]
    pipe = [p for _, p in trips]

    def pct(xs: list[float]) -> dict[str, Any]:
        return {"median": round(float(np.median(xs)), 2) if xs else None,
                "p95": round(float(np.percentile(xs, 95)), 2) if xs else None,
                "max": round(max(xs), 2) if xs else None, "n": len(xs)}

    return {
        "audits_in": "worker process" if worker else "the node's audit thread",
        "seconds_published": round(wall, 1),
        "node_cpu_share_of_one_core": round(cpu / wall, 3),
        "worker_cpu_share_of_one_core": round(kid_cpu / wall, 3) if kids else None,
        "publisher_cpu_share_of_one_core": round(pub_cpu / wall, 3),
        "buffer_drops_total": sum(p["buffer_drops"] for p in per_session.values()),
        "messages_lost_before_node": sum(
            p["state_published"] - p["state_received"] + p["command_published"]
            - p["command_received"] for p in per_session.values()),
        "audit_ms_per_window_under_load": pct(all_ms),
        # the same audits' CPU time in the worker: the wall time less the waits for a core
        "audit_cpu_ms_per_window_under_load": pct(cpus),
        "batch_of_4_round_trip_ms": pct(trip),
        "batch_of_4_transfer_ms": pct(pipe) if worker else None,
        "transport_rate_error_max": max(
            (max(p["state_rate_error"] or 0.0, p["command_rate_error"] or 0.0)
             for p in per_session.values()), default=None),
        "sessions": per_session,
    }


def _num(text: str | None) -> float | None:
    try:
        return float(text) if text is not None else None
    except ValueError:
        return None


def _rel(text: str | None, want: float) -> float | None:
    """Relative error of a shown rate against the published one."""
    x = _num(text)
    return None if x is None else round(abs(x - want) / want, 4)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=45.0, help="real-time seconds to publish")
    p.add_argument("--in-process", action="store_true",
                   help="audit in the node's audit thread (audit_worker: false)")
    p.add_argument("--qos-depth", type=int, default=MonitorConfig.qos_depth,
                   help="the node's subscription queue depth (default: the node's, "
                        f"{MonitorConfig.qos_depth})")
    p.add_argument("--repeat", type=int, default=1,
                   help="live runs in a row (each summarised under 'runs'; 'live' is the last)")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/bench_monitor.json")
    args = p.parse_args(argv)
    load0 = os.getloadavg()
    offline = offline_audit_ms()
    cpu0 = time.process_time()
    logic = session_logic_ms()
    logic["process_cpu_s"] = round(time.process_time() - cpu0, 2)
    logic["loadavg_at_end"] = [round(x, 2) for x in os.getloadavg()]
    runs = []
    for _ in range(args.repeat):    # runs in a row, each with the load average around it
        before = os.getloadavg()
        live = run_live(args.seconds, worker=not args.in_process, depth=args.qos_depth)
        after = os.getloadavg()
        runs.append({"loadavg_at_start": [round(x, 2) for x in before],
                     "loadavg_at_end": [round(x, 2) for x in after],
                     **{k: v for k, v in live.items() if k != "sessions"}})
    load1 = os.getloadavg()
    result = {
        "benchmark": "bench_monitor",
        "command": "python benchmarks/bench_monitor.py " + " ".join(argv or sys.argv[1:]),
        "setup": {"sessions": len(SESSIONS), "state_hz": STATE_HZ, "command_hz": CMD_HZ,
                  "window_s": WINDOW_S, "audit_period_s": 2.0, "qos_depth": args.qos_depth,
                  "state_msg": "geometry_msgs/msg/PoseStamped",
                  "command_msg": "geometry_msgs/msg/TwistStamped"},
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                    "loadavg_at_start": [round(x, 2) for x in load0],
                    "loadavg_at_end": [round(x, 2) for x in load1],
                    "note": "2 cores shared with other work; the publisher runs on the same "
                            "machine"},
        "offline_audit_ms_per_window": offline,
        # the session logic alone (no ROS), on a sliding stream: the audit p95 without load
        "session_logic_audit_ms_p95": logic["audit_ms"]["p95"],
        "session_logic": logic,
        "target_audit_ms_p95": 25.0,                 # issue 25, under 4 x 1 kHz
        "target_audit_ms_p95_issue_27": 10.0,
        "live": live,
        "runs": runs,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(result, indent=2) + "\n")
    os.replace(tmp, args.out)
    print(json.dumps({k: result[k] for k in ("offline_audit_ms_per_window", "session_logic")},
                     indent=1))
    print(json.dumps({k: v for k, v in live.items() if k != "sessions"}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
