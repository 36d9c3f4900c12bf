"""False "shift changed" alarms and detection of a real change, on hours of replayed teleoperation.

Replays scripted-expert episodes of every task (RoboMimic HDF5s written by `actsync generate`)
as the live streams `sim_teleop` publishes: end-effector position and the 6-D command at 20 Hz
with the same stamps, a 1 s pause between episodes, the commands leading the state by `lead`
control steps. The streams go straight into the monitor's session logic (no DDS; stamps are
simulated, so the replay runs far faster than real time), audited every `audit_period_s` of
stream time with the defaults of config/monitor.yaml. Per task and seed (one random order of
all the task's episodes): streams whose lead is 0, 2 or 4 throughout (any "shift changed" alarm
is false), and a stream whose lead goes from 2 to 4 half-way (detected? after how long?).

Reports the hours of steady replay, the false alarms, the mean time between false alarms (or,
with none, the hours seen and a 95 % lower bound), the largest CUSUM statistic a steady stream
reached (against the threshold), the detection rate and the median and largest delay. The
change detector's settings were chosen on seeds 0-5 (all tasks); seeds >= 6 are held out and
reported apart. Writes JSON (default
benchmarks/results/monitor_changes.json) with the exact command.

    for t in Lift Can Square; do .venv/bin/actsync generate --task $t --demos 100 \\
        -o out/monitor/${t,,}_100.hdf5 --seed 0 --workers 1; done
    .venv/bin/python benchmarks/monitor_changes.py --seeds 12
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from actsync_ros.eval.monitor_replay import (  # noqa: E402
    change_alarms, load_episodes, monitor_params, replay, teleop_stream)

TASKS = ("lift", "can", "square")
TUNED_ON = {"tasks": ["lift", "can", "square"], "seeds": [0, 1, 2, 3, 4, 5]}
LEADS = (0, 2, 4)


def _held_out(task: str, seed: int) -> bool:
    return task not in TUNED_ON["tasks"] or seed not in TUNED_ON["seeds"]


def _steady_summary(runs: list[dict[str, Any]], threshold: float) -> dict[str, Any]:
    hours = sum(r["hours"] for r in runs)
    n = sum(len(r["alarms"]) for r in runs)
    out: dict[str, Any] = {"runs": len(runs), "hours": round(hours, 2), "false_alarms": n,
                           "max_change_statistic": round(max(
                               (r["max_statistic"] for r in runs), default=0.0), 3),
                           "threshold": threshold}
    if n:
        out["mean_hours_between_false_alarms"] = round(hours / n, 2)
    else:
        # no alarm in T hours: the rate is below 3/T with 95 % confidence (Poisson)
        out["mean_hours_between_false_alarms_lower_bound_95"] = round(hours / -math.log(0.05),
                                                                      2)
    return out


def _change_summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    delays = [r["delay_s"] for r in runs if r["delay_s"] is not None]
    return {"runs": len(runs), "detected": sum(r["detected"] for r in runs),
            "median_delay_s": round(float(np.median(delays)), 1) if delays else None,
            "max_delay_s": round(max(delays), 1) if delays else None,
            "other_alarms": sum(len(r["other_alarms"]) for r in runs)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data-dir", type=Path, default=ROOT / "out" / "monitor",
                    help="folder with lift_100.hdf5, can_100.hdf5, square_100.hdf5")
    ap.add_argument("--tasks", default=",".join(TASKS))
    ap.add_argument("--seeds", type=int, default=12, help="episode orders per task")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--out", type=Path,
                    default=ROOT / "benchmarks" / "results" / "monitor_changes.json")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a monitor parameter (YAML value), e.g. window_s=60")
    args = ap.parse_args(argv)
    import yaml

    from actsync_ros.monitor.config import parse_parameters

    params = monitor_params()
    for kv in args.set:
        key, _, value = kv.partition("=")
        params[key] = yaml.safe_load(value)
    cfg = parse_parameters(params)
    steady: list[dict[str, Any]] = []
    changes: list[dict[str, Any]] = []
    t_start = time.perf_counter()
    for task in args.tasks.split(","):
        episodes = load_episodes(args.data_dir / f"{task}_100.hdf5")
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            order = np.random.default_rng(seed).permutation(len(episodes))
            for lead in LEADS:
                ev, _ = teleop_stream(episodes, order, lambda t, k=lead: k)
                rows = replay(ev, params)
                found = change_alarms(rows)
                steady.append({"task": task, "seed": seed, "lead": lead,
                               "hours": rows[-1]["t"] / 3600,
                               "max_statistic": max(float(r["change_statistic"])
                                                    for r in rows),
                               "alarms": [f"{t:.0f}s {m}" for t, m in found]})
                print(f"{task} seed {seed} lead {lead}: {len(found)} false alarm(s) "
                      f"{steady[-1]['alarms']}", flush=True)
            _, starts = teleop_stream(episodes, order, lambda t: 2)
            switch = starts[len(starts) // 2]
            ev, _ = teleop_stream(episodes, order, lambda t, s=switch: 2 if t < s else 4)
            found = change_alarms(replay(ev, params))
            right = [t for t, m in found if t >= switch and m.endswith("to -4")]
            wrong = [f"{t:.0f}s {m}" for t, m in found
                     if not (t >= switch and m.endswith("to -4"))]
            changes.append({"task": task, "seed": seed, "switch_s": round(switch, 2),
                            "detected": bool(right),
                            "delay_s": round(right[0] - switch, 2) if right else None,
                            "other_alarms": wrong})
            print(f"{task} seed {seed} change -2 -> -4 at {switch:.0f}s: "
                  f"{'detected after %.0f s' % (right[0] - switch) if right else 'missed'}; "
                  f"other alarms {wrong}", flush=True)
    wall = time.perf_counter() - t_start
    replayed_h = sum(r["hours"] for r in steady)
    held = [r for r in steady if _held_out(r["task"], r["seed"])]
    held_c = [r for r in changes if _held_out(r["task"], r["seed"])]
    result = {
        "schema": "actsync.monitor_changes/2",
        "command": " ".join(["python benchmarks/monitor_changes.py",
                             *(argv if argv is not None else sys.argv[1:])]),
        "datasets": {t: f"{t}_100.hdf5 (actsync generate --task {t.capitalize()} --demos 100 "
                        f"--seed 0)" for t in args.tasks.split(",")},
        "seeds": [args.first_seed, args.first_seed + args.seeds - 1],
        "params": params,
        "detector": {"change_drift": cfg.change_drift, "change_threshold": cfg.change_threshold,
                     "settle_audits": cfg.settle_audits, "tuned_on": TUNED_ON},
        "replay": {"wall_s": round(wall, 1),
                   "steady_hours_per_wall_second": round(replayed_h / wall, 3)},
        "steady": {"all": _steady_summary(steady, cfg.change_threshold),
                   "held_out": _steady_summary(held, cfg.change_threshold),
                   "by_task": {t: _steady_summary([r for r in steady if r["task"] == t],
                                                  cfg.change_threshold)
                               for t in args.tasks.split(",")},
                   "runs": steady},
        "change_2_to_4": {"all": _change_summary(changes), "held_out": _change_summary(held_c),
                          "by_task": {t: _change_summary([r for r in changes if r["task"] == t])
                                      for t in args.tasks.split(",")},
                          "runs": changes},
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=args.out.parent, suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        json.dump(result, fh, indent=1)
    os.chmod(tmp, 0o644)
    os.replace(tmp, args.out)
    s, c = result["steady"]["all"], result["change_2_to_4"]["all"]
    bound = s.get("mean_hours_between_false_alarms",
                  f"> {s.get('mean_hours_between_false_alarms_lower_bound_95')} (95 % bound)")
    print(f"steady: {s['hours']} h, {s['false_alarms']} false alarms, mean time between false "
          f"alarms {bound} h, max statistic {s['max_change_statistic']} of "
          f"{s['threshold']}; held out: {result['steady']['held_out']['hours']} h, "
          f"{result['steady']['held_out']['false_alarms']} false alarms")
    print(f"change -2 -> -4: detected {c['detected']}/{c['runs']}, median delay "
          f"{c['median_delay_s']} s, max {c['max_delay_s']} s, other alarms "
          f"{c['other_alarms']}; replay {wall:.0f} s wall; wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
