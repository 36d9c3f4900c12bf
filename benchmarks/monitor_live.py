"""The live node over real DDS: `sim-teleop` and `actsync monitor` as processes, as in
docs/monitor.md, with a subscriber beside them recording the streams and every audit report.

Per label shift (default 2 and 0), 125 s of teleoperation on the commands' header stamps (a
loaded machine runs the simulator slower than real time; the run waits for it): the share of
the audits after a 60 s warm-up (stream time) at the right level and shift (WARN -2; OK +0),
the level changes, the stream time of the first correct WARN; then the recorded stream
replayed through the node's session logic offline (`eval.monitor_replay.replay`, the
messages' own stamps) and the same figures from that, so that the node and the replay can be
compared on one stream.

    PYTHONPATH=. python benchmarks/monitor_live.py

writes benchmarks/results/monitor_live.json (with the monitor's log, the load average and the
CPU time of the processes).
"""
from __future__ import annotations

import argparse
import json
import os
import random
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from actsync_ros.eval.monitor_replay import WARM_UP_S, monitor_params, replay  # noqa: E402

BIN = Path(sys.executable).parent
MONITOR = [str(BIN / "actsync"), "monitor", "--ros-args", "--params-file", "config/monitor.yaml"]


def _stamp(msg: Any) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


class Recorder:
    """/arm/eef_pose positions, /arm/cmd twists (header stamp, receive time, values) and the
    reports on /actsync/report (receive time, JSON)."""

    def __init__(self, node: Any) -> None:
        from geometry_msgs.msg import PoseStamped, TwistStamped
        from std_msgs.msg import String

        self.state: list[list[float]] = []
        self.cmd: list[list[float]] = []
        self.reports: list[tuple[float, dict[str, Any]]] = []
        node.create_subscription(PoseStamped, "/arm/eef_pose", self._state, 1000)
        node.create_subscription(TwistStamped, "/arm/cmd", self._cmd, 1000)
        node.create_subscription(String, "/actsync/report", self._report, 100)

    def _state(self, m: Any) -> None:
        p = m.pose.position
        self.state.append([_stamp(m), time.time(), p.x, p.y, p.z])

    def _cmd(self, m: Any) -> None:
        lin, ang = m.twist.linear, m.twist.angular
        self.cmd.append([_stamp(m), time.time(), lin.x, lin.y, lin.z, ang.x, ang.y, ang.z])

    def _report(self, m: Any) -> None:
        self.reports.append((time.time(), json.loads(m.data)))


def _figures(audits: list[tuple[float, str, Any]], shift: int) -> dict[str, Any]:
    """(stream time, level, shown shift) per audit -> the acceptance figures."""
    want = ("WARN" if shift else "OK", -shift)
    late = [a for a in audits if a[0] > WARM_UP_S]
    right = sum((a[1], a[2]) == want for a in late)
    first = next((a[0] for a in audits if shift and (a[1], a[2]) == want), None)
    return {"audits": len(audits), "after_warm_up": len(late),
            "right_after_warm_up": right,
            "right_share_after_warm_up": round(right / len(late), 4) if late else None,
            "level_changes": sum(a[1] != b[1] for a, b in zip(audits, audits[1:])),
            "first_correct_warn_s": None if first is None else round(first, 1),
            "shifts_after_warm_up": {str(k): sum(a[2] == k for a in late)
                                     for k in sorted({a[2] for a in late}, key=str)}}


def _number(v: Any) -> Any:
    try:
        return int(v)
    except (TypeError, ValueError):
        return None


def _spin(node: Any, seconds: float, load: list[float]) -> None:
    """Take the recorder's messages for ``seconds``, noting the load average every 10 s."""
    import rclpy

    end = time.monotonic() + seconds
    note = time.monotonic() + 10.0
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
        if time.monotonic() >= note:
            load.append(os.getloadavg()[0])
            note += 10.0


def run_one(shift: int, seconds: float, max_wall_s: float) -> dict[str, Any]:
    import rclpy

    rclpy.init()
    node = rclpy.create_node("monitor_live_recorder")
    rec = Recorder(node)
    load = [os.getloadavg()[0]]
    procs = []
    try:
        procs.append(subprocess.Popen(MONITOR, cwd=ROOT, stdout=subprocess.PIPE,
                                      stderr=subprocess.STDOUT, text=True))
        _spin(node, 4.0, load)
        procs.append(subprocess.Popen(
            [str(BIN / "actsync"), "sim-teleop", "--task", "Lift", "--shift", str(shift)],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True))
        # seconds of teleoperation on the commands' header stamps: a loaded machine runs the
        # simulator slower than real time, and the run waits for it (at most max_wall_s)
        end = time.monotonic() + max_wall_s
        while time.monotonic() < end and (
                len(rec.cmd) < 2 or rec.cmd[-1][0] - rec.cmd[0][0] < seconds):
            _spin(node, 1.0, load)
        procs[1].send_signal(signal.SIGINT)
        while procs[1].poll() is None:
            _spin(node, 0.5, load)
        _spin(node, 10.0, load)               # the last audits of the data, then STALE
        procs[0].send_signal(signal.SIGINT)
        log, _ = procs[0].communicate(timeout=60)
        procs[1].communicate()
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.communicate()
        node.destroy_node()
        rclpy.try_shutdown()
    state, cmd, reports = np.array(rec.state), np.array(rec.cmd), rec.reports
    t0 = float(cmd[0, 0])
    # stream time at a report: the newest command stamp received before it
    at = [float(cmd[max(0, int(np.searchsorted(cmd[:, 1], w)) - 1), 0]) - t0
          for w, _ in reports]
    live = [(t, r["level"], _number(r["details"].get("shift_frames")))
            for t, (_, r) in zip(at, reports)]
    events = sorted([(s[0] - t0, "state", s[2:5]) for s in state]
                    + [(c[0] - t0, "command", c[2:8]) for c in cmd],
                    key=lambda e: (e[0], e[1] != "state"))
    rows = replay(events, monitor_params())
    replayed = [(float(r["t"]), {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}[r["level"]],
                 _number(r.get("shift_frames"))) for r in rows]
    return {"shift": shift, "seconds": seconds, "max_wall_s": max_wall_s,
            "stream_s": round(float(cmd[-1, 0] - cmd[0, 0]), 1),
            "wall_s": round(float(cmd[-1, 1] - cmd[0, 1]), 1),
            "state_messages": len(state), "command_messages": len(cmd),
            "load_1min": [round(min(load), 2), round(max(load), 2)],
            "live": _figures(live, shift),
            "replay_of_the_recorded_stream": _figures(replayed, shift),
            "monitor_log": log.strip().splitlines()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shift", type=int, action="append",
                    help="label shift of sim-teleop (repeatable; default 2 and 0)")
    ap.add_argument("--seconds", type=float, default=125.0,
                    help="seconds of teleoperation per run (the commands' header stamps)")
    ap.add_argument("--max-wall", type=float, default=600.0,
                    help="wall-clock seconds a run may take at most")
    ap.add_argument("-o", "--output", default="benchmarks/results/monitor_live.json")
    args = ap.parse_args(argv)
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.SystemRandom().randint(120, 200)))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    t0 = time.perf_counter()
    runs = []
    for shift in args.shift or [2, 0]:
        r = run_one(shift, args.seconds, args.max_wall)
        runs.append(r)
        print(f"shift {shift:+d}: live {r['live']}; replayed {r['replay_of_the_recorded_stream']}"
              f"; load {r['load_1min']}", flush=True)
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    doc = {"command": " ".join(["PYTHONPATH=. python benchmarks/monitor_live.py",
                                *(sys.argv[1:] if argv is None else argv)]),
           "wall_s": round(time.perf_counter() - t0, 1),
           "children_cpu_s": round(usage.ru_utime + usage.ru_stime, 1),
           "warm_up_s": WARM_UP_S, "runs": runs}
    out = Path(args.output)
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n")
    tmp.replace(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
