"""Audit speed: the engine against a straightforward per-shift reference, same run.

    .venv/bin/python benchmarks/bench_audit.py [--repeats 21] \
        [--out benchmarks/results/bench_audit.json]

A 200-episode, ~30,000-step synthetic corpus of 7-D delta-pose + gripper commands, K = 10, as
the RoboMimic reader gives it: the default channels (``arm=0-5:robot0_eef_pos;gripper=6:
robot0_gripper_qpos``), so the audit is the arm's ridge fit and the gripper's
state-conditioned model. Prints the median wall time of that audit and of the reference, their
ratio, and checks that the ridge scores are equal. The audit's time is the whole report: the
echo screen, the sub-frame estimate with its resampled interval, the stability, the
change-point search and every channel included. The same corpus without channels (all seven
action dims against the end effector, what the reference scores) is timed as ``arm_only``.
A second corpus of the same size whose latency changes once (episodes 0-119 aligned, 120-199
logged 3 frames late) times the audit when that search finds and refits two segments."""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from actsync_ros.core import AuditReport, Corpus, audit, build_design, label_shift, make_estimator
from actsync_ros.core.config import AuditConfig
from actsync_ros.core.synthetic import synthetic_corpus
from actsync_ros.eval.reference import reference_scores


DRIFT_AT, DRIFT_SHIFT = 120, 3
#: the channels the RoboMimic reader names (``io/robomimic.py``)
ROBOMIMIC_CHANNELS = "arm=0-5:robot0_eef_pos;gripper=6:robot0_gripper_qpos"


def as_robomimic(corpus: Corpus) -> Corpus:
    """The corpus as the RoboMimic reader gives it: its default channels named."""
    return dataclasses.replace(corpus, meta={**corpus.meta, "channels": ROBOMIMIC_CHANNELS})


def drift_corpus(corpus: Corpus) -> Corpus:
    """Episodes from DRIFT_AT on logged DRIFT_SHIFT frames late, the rest aligned."""
    late = label_shift(corpus.subset(corpus.episodes[DRIFT_AT:]), DRIFT_SHIFT)
    return corpus.with_episodes([*corpus.episodes[:DRIFT_AT], *late.episodes])


def timed(corpus: Corpus, cfg: AuditConfig, repeats: int) -> tuple[float, AuditReport]:
    """Median wall time of ``repeats`` audits after one warm-up, and the report."""
    report = audit(corpus, config=cfg)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        report = audit(corpus, config=cfg)
        times.append(time.perf_counter() - t0)
    return statistics.median(times), report


def _num(x: float | None) -> float | None:
    return None if x is None else round(float(x), 3)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=21)
    ap.add_argument("--reference-repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/bench_audit.json"))
    args = ap.parse_args()

    load0 = os.getloadavg()   # the machine's load (shared machines): beside the timings
    clean = synthetic_corpus(200, seed=42, min_len=100, max_len=200)
    corpus = label_shift(clean, 4)
    cfg = AuditConfig(max_shift=10)
    print(f"corpus: {corpus.n_episodes} episodes, {corpus.n_samples} steps, K={cfg.max_shift}",
          file=sys.stderr)
    robomimic = as_robomimic(corpus)
    med_fast, report = timed(robomimic, cfg, args.repeats)
    med_arm, arm_report = timed(corpus, cfg, args.repeats)
    drift = drift_corpus(clean)
    med_drift, drift_report = timed(drift, cfg, args.repeats)
    ref = []
    for _ in range(args.reference_repeats):
        t0 = time.perf_counter()
        ref_scores = reference_scores(corpus, cfg)
        ref.append(time.perf_counter() - t0)
    est = make_estimator("ridge", **cfg.estimator_params()).fit(build_design(corpus), 10)
    max_rel = float(np.nanmax(np.abs(est.scores_ - ref_scores) / np.abs(ref_scores)))
    equal = bool(np.allclose(est.scores_, ref_scores, rtol=1e-9, atol=0))
    med_ref = statistics.median(ref)
    interval = None if report.shift_interval is None else [_num(x) for x in report.shift_interval]
    result = {
        "command": "python benchmarks/bench_audit.py",
        "audited": "default channels (arm ridge, gripper state-conditioned)",
        "machine": f"{platform.machine()} {platform.python_version()}",
        "loadavg_at_end": [round(x, 2) for x in os.getloadavg()],
        "loadavg_at_start": [round(x, 2) for x in load0],
        "n_episodes": corpus.n_episodes, "n_samples": corpus.n_samples, "max_shift": 10,
        "audit_median_s": round(med_fast, 5), "audit_runs": args.repeats,
        "reference_median_s": round(med_ref, 4), "reference_runs": args.reference_repeats,
        "speedup": round(med_ref / med_fast, 1), "scores_equal": equal,
        "max_relative_score_difference": max_rel, "shift": report.shift,
        "decision": report.decision, "shift_subframe": _num(report.shift_subframe),
        "shift_interval": interval, "stability": _num(report.stability),
        "segments": len(report.segments),
        "channels": [{"name": ch["name"], "shift": ch["shift"], "decision": ch["decision"],
                      "action_model": ch["action_model"]} for ch in report.channels],
        "arm_only": {"audit_median_s": round(med_arm, 5), "audit_runs": args.repeats,
                     "speedup": round(med_ref / med_arm, 1), "shift": arm_report.shift,
                     "decision": arm_report.decision},
        "drift": {
            "n_episodes": drift.n_episodes, "n_samples": drift.n_samples,
            "changed_at_episode": DRIFT_AT, "repair_shifts": [0, -DRIFT_SHIFT],
            "audit_median_s": round(med_drift, 5), "audit_runs": args.repeats,
            "shift": drift_report.shift, "decision": drift_report.decision,
            "segments": [{"episodes": sg["episodes"], "shift": sg["shift"]}
                         for sg in drift_report.segments]},
    }
    chans = ", ".join(f"{ch['name']} {ch['shift']:+d} ({ch['decision']})"
                      for ch in report.channels)
    print(f"audit      median {med_fast * 1e3:8.1f} ms over {args.repeats} runs "
          f"(channels {chans}; shift_subframe {_num(report.shift_subframe)}, "
          f"interval {interval})")
    print(f"arm only   median {med_arm * 1e3:8.1f} ms over {args.repeats} runs "
          f"({med_ref / med_arm:.1f}x the reference)")
    print(f"reference  median {med_ref * 1e3:8.1f} ms over {args.reference_repeats} runs")
    print(f"speedup {med_ref / med_fast:.1f}x; scores equal: {equal} (max rel diff {max_rel:.2e});"
          f" estimate {report.shift:+d} ({report.decision})")
    segs = ", ".join(f"{sg['episodes']} {sg['shift']:+d}" for sg in drift_report.segments)
    print(f"drift      median {med_drift * 1e3:8.1f} ms over {args.repeats} runs "
          f"({drift.n_samples} steps): {drift_report.decision}, segments {segs}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    return 0 if equal else 1


if __name__ == "__main__":
    sys.exit(main())
