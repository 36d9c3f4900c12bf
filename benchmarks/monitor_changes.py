"""Change alarms of the live monitor's session logic on replayed robosuite teleoperation.

Replays scripted-expert Lift episodes (a RoboMimic HDF5, e.g. `actsync generate --task Lift`)
as the live streams `sim_teleop` publishes: end-effector position and the 6-D command at 20 Hz
with the same stamps, a 1 s pause between episodes, the commands leading the state by `lead`
control steps. The streams go straight into `SessionMonitor` (no DDS), audited every
`audit_period_s` of stream time, with the parameters of config/monitor.yaml (window 30 s;
`--set window_s=60` for the window of docs/monitor.md). Counted per run (one random order of
`--episodes` episodes): "shift changed" alarms on streams whose lead is 0, 2 or 4 throughout
(false alarms), and, on a stream whose lead goes from 2 to 4 half-way, whether and how fast
the change is reported. Writes JSON (default benchmarks/results/monitor_changes.json).

    .venv/bin/actsync generate --task Lift --demos 200 -o out/lift_200.hdf5 --seed 0 --workers 1
    .venv/bin/python benchmarks/monitor_changes.py --dataset out/lift_200.hdf5 [--runs 24]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from actsync_ros.eval.monitor_replay import (  # noqa: E402
    change_alarms, load_episodes, monitor_params, replay, teleop_stream)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dataset", type=Path, default=ROOT / "out" / "lift_200.hdf5")
    ap.add_argument("--runs", type=int, default=12, help="episode orders per scenario")
    ap.add_argument("--first-run", type=int, default=0,
                    help="seed of the first run's episode order (runs use consecutive seeds)")
    ap.add_argument("--episodes", type=int, default=80, help="episodes per run")
    ap.add_argument("--out", type=Path,
                    default=ROOT / "benchmarks" / "results" / "monitor_changes.json")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a monitor parameter (YAML value), e.g. change_confirm=3")
    args = ap.parse_args(argv)
    import yaml

    params = monitor_params()
    for kv in args.set:
        key, _, value = kv.partition("=")
        params[key] = yaml.safe_load(value)
    episodes = load_episodes(args.dataset)
    scenarios = {"steady_lead2": 2, "steady_lead0": 0, "steady_lead4": 4}
    change_runs = []
    steady: dict[str, list[int]] = {k: [] for k in scenarios}
    for run in range(args.first_run, args.first_run + args.runs):
        rng = np.random.default_rng(run)
        order = rng.choice(len(episodes), size=args.episodes, replace=False)
        for name, lead in scenarios.items():
            ev, _ = teleop_stream(episodes, order, lambda t, k=lead: k)
            found = change_alarms(replay(ev, params))
            steady[name].append(len(found))
            print(f"run {run} {name}: {len(found)} false change alarm(s) "
                  f"{[f'{t:.0f}s {m}' for t, m in found]}", flush=True)
        _, starts = teleop_stream(episodes, order, lambda t: 2)
        switch = starts[len(starts) // 2]
        ev, _ = teleop_stream(episodes, order, lambda t, s=switch: 2 if t < s else 4)
        rows = replay(ev, params)
        found = change_alarms(rows)
        right = [t for t, m in found if t >= switch and m.endswith("to -4")]
        wrong = [m for t, m in found if not (t >= switch and m.endswith("to -4"))]
        change_runs.append({"run": run, "switch_s": switch,
                            "detected": bool(right),
                            "delay_s": round(right[0] - switch, 2) if right else None,
                            "other_alarms": wrong})
        print(f"run {run} change -2 -> -4 at {switch:.0f}s: "
              f"{'detected after %.0f s' % (right[0] - switch) if right else 'missed'}; "
              f"other alarms {wrong}", flush=True)
    delays = [r["delay_s"] for r in change_runs if r["delay_s"] is not None]
    result = {
        "schema": "actsync.monitor_changes/1",
        "command": " ".join(["python benchmarks/monitor_changes.py",
                             *(argv if argv is not None else sys.argv[1:])]),
        "dataset": str(args.dataset.name), "runs": args.runs, "first_run": args.first_run,
        "episodes_per_run": args.episodes,
        "params": params,
        "false_alarms": {k: {"total": sum(v), "runs_with_any": sum(1 for n in v if n),
                             "per_run": v} for k, v in steady.items()},
        "change": {"detected": sum(r["detected"] for r in change_runs),
                   "of": len(change_runs),
                   "median_delay_s": round(float(np.median(delays)), 2) if delays else None,
                   "max_delay_s": max(delays) if delays else None,
                   "runs": change_runs},
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=args.out.parent, suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        json.dump(result, fh, indent=1)
    os.chmod(tmp, 0o644)
    os.replace(tmp, args.out)
    fa = result["false_alarms"]
    print("false alarms: " + ", ".join(f"{k} {v['total']} ({v['runs_with_any']}/{args.runs} "
                                       f"runs)" for k, v in fa.items()))
    ch = result["change"]
    print(f"change -2 -> -4 detected {ch['detected']}/{ch['of']}, median delay "
          f"{ch['median_delay_s']} s; wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
