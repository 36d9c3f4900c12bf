"""Where the sub-frame estimate's bias on interpolated delays comes from: label smoothing.

The fractional-delay probe (``core/perturb.fractional_delay``) makes a'_t = a(t + d) by
linear interpolation, so a non-integer d also low-pass filters the labels (a'_t mixes two
neighbouring actions). This measures, per dataset, the sub-frame repair shift of

- ``integer``: the labels shifted by +2 frames (no interpolation);
- ``fractional``: delays of +2.5 and -2.5 frames (interpolated: the probe);
- ``smooth``: the labels filtered by the symmetric kernel [1/4, 1/2, 1/4] (a delay of +0.5
  then -0.5, so the centroid does not move), alone and followed by a +2 shift;

each against the clean corpus's own sub-frame estimate s0 (the ideal answer is s0 - d), once
with the default model and once without the previous-state-change covariate
(``velocity_covariate=False``; delta-action datasets only: the target model always has it).

    .venv/bin/python benchmarks/label_smoothing.py --out benchmarks/results/label_smoothing.json

The scripted datasets are the audit tables' inputs (``actsync generate --task T --demos 200
--seed 0 -o out/gen/T200.hdf5``, T in lift, can, square); a missing one is skipped.
"""
from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from actsync_ros import audit, load
from actsync_ros.cli.common import write_json
from actsync_ros.core.corpus import Corpus
from actsync_ros.core.perturb import fractional_delay, label_shift
from actsync_ros.eval.sections import eef_only

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"


def smooth(c: Corpus) -> Corpus:
    """Labels filtered by [1/4, 1/2, 1/4]: half a frame later, then half a frame earlier."""
    return fractional_delay(fractional_delay(c, 0.5), -0.5)


#: name -> (the corpus transform, its delay d in frames: the ideal repair is s0 - d)
CASES: dict[str, tuple[Callable[[Corpus], Corpus], float]] = {
    "integer +2": (lambda c: label_shift(c, 2), 2.0),
    "fractional +2.5": (lambda c: fractional_delay(c, 2.5), 2.5),
    "fractional -2.5": (lambda c: fractional_delay(c, -2.5), -2.5),
    "smooth": (smooth, 0.0),
    "smooth, then +2": (lambda c: label_shift(smooth(c), 2), 2.0),
}


def datasets(gen_dir: Path) -> dict[str, tuple[Corpus, bool]]:
    """name -> (corpus, whether the delta-model variant without the covariate applies)."""
    out: dict[str, tuple[Corpus, bool]] = {}
    for task in ("lift", "can", "square"):
        p = gen_dir / f"{task}200.hdf5"
        if p.is_file():
            out[f"scripted {task}"] = (eef_only(load(p)), True)
    for task in ("pick-place", "stack"):
        p = SHARED / "robosuite-human-demos" / f"{task}.hdf5"
        if p.is_file():
            out[f"human {task}"] = (load(p), True)
    g1 = SHARED / "lerobot-g1-pick-bottle"
    if (g1 / "meta" / "info.json").is_file():
        out["G1 (target model, arms)"] = (load(g1), False)
    return out


def measure(c: Corpus, velocity: bool) -> dict[str, Any]:
    def run(x: Corpus) -> dict[str, Any]:
        r = audit(x, seed=0, velocity_covariate=velocity)
        return {"shift": r.shift, "shift_subframe": _r(r.shift_subframe),
                "confidence": _r(r.confidence), "decision": r.decision}

    rows: dict[str, Any] = {"clean": run(c)}
    s0 = rows["clean"]["shift_subframe"]
    for name, (make, d) in CASES.items():
        row = run(make(c))
        sf = row["shift_subframe"]
        row["error"] = None if sf is None or s0 is None else _r(sf - (s0 - d))
        rows[name] = row
    return rows


def _r(x: float | None) -> float | None:
    return None if x is None else round(float(x), 3)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gen-dir", type=Path, default=ROOT / "out" / "gen")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    results: dict[str, Any] = {
        "benchmark": "label_smoothing",
        "command": " ".join(["python", "benchmarks/label_smoothing.py", *sys.argv[1:]]),
        "error": "shift_subframe - (clean shift_subframe - delay): 0 is the ideal repair",
        "datasets": {},
    }
    for name, (c, delta) in datasets(args.gen_dir).items():
        t0 = time.perf_counter()
        entry = {"episodes": c.n_episodes, "default": measure(c, True)}
        if delta:
            entry["no_velocity_covariate"] = measure(c, False)
        results["datasets"][name] = entry
        print(f"{name}: {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    write_json(results, "-")
    if args.out:
        write_json(results, str(args.out))  # atomic: a stopped run leaves the old file
    return 0


if __name__ == "__main__":
    sys.exit(main())
