"""Latency that changes once during collection: is the change found, located and repaired?

    .venv/bin/python benchmarks/drift_segments.py [--seeds 10] \
        [--out benchmarks/results/drift_segments.json]

Synthetic corpora (120 episodes) whose label shift changes once, several seeds per case, and
the real Unitree G1 LeRobot dataset (../shared/data/lerobot-g1-pick-bottle, 100 episodes)
with a shift injected from one episode on (its own clean estimate is the reference there).
Per case: the segments the audit reports, the location error of the change, whether both
shifts are exact, the decision, and, for the synthetic cases, whether the file written by
`repair --per-segment --force` audits back as one segment at shift 0. Constant corpora (no
change) count false changes."""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from actsync_ros import load  # noqa: E402
from actsync_ros.core import audit, label_shift  # noqa: E402
from actsync_ros.core.synthetic import synthetic_corpus  # noqa: E402
from actsync_ros.io import demos_from_corpus, write_demos  # noqa: E402

CASES = ((70, 0, 3), (40, 0, 2), (60, 2, -2), (90, -1, 1))
ENV_ARGS = {"env_name": "Lift", "type": 1, "env_kwargs": {"control_freq": 20}}


def _drift(c: Any, at: int, k0: int, k1: int) -> Any:
    return c.with_episodes(list(label_shift(c.subset(c.episodes[:at]), k0).episodes)
                           + list(label_shift(c.subset(c.episodes[at:]), k1).episodes))


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "actsync_ros", *args], cwd=ROOT,
                          capture_output=True, text=True)


def _row(rep: Any, at: int | None, want: list[int]) -> dict[str, Any]:
    segs = [dict(s) for s in rep.segments]
    found = [s["episodes"][0] for s in segs[1:]]
    return {"segments": [[s["episodes"], s["shift"], round(s["confidence"], 3)] for s in segs],
            "decision": rep.decision, "change_found": len(segs) == 2,
            "location_error": abs(found[0] - at) if at is not None and len(found) == 1 else None,
            "shifts_exact": [s["shift"] for s in segs] == want}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/drift_segments.json")
    args = ap.parse_args()
    rows: list[dict[str, Any]] = []
    tmp = Path(tempfile.mkdtemp(prefix="drift_"))
    for seed in range(args.seeds):
        base = synthetic_corpus(120, seed=100 + seed, min_len=100, max_len=200)
        for at, k0, k1 in CASES:
            c = _drift(base, at, k0, k1)
            src = tmp / f"d{seed}_{at}.hdf5"
            write_demos(src, demos_from_corpus(c), ENV_ARGS)
            row = {"data": "synthetic", "seed": seed, "change_at": at, "label_shifts": [k0, k1],
                   **_row(audit(c), at, [-k0, -k1])}
            fixed = tmp / f"f{seed}_{at}.hdf5"
            p = _cli("repair", str(src), str(fixed), "--per-segment", "--force")
            if p.returncode == 0:
                back = json.loads(_cli("audit", str(fixed), "--json", "-").stdout)
                row["repaired_one_clean_segment"] = (len(back["segments"]) == 1
                                                     and back["shift"] == 0)
            else:
                row["repaired_one_clean_segment"] = False
            rows.append(row)
        for k in (0, 3):
            rep = audit(label_shift(base, k))
            rows.append({"data": "synthetic", "seed": seed, "change_at": None,
                         "label_shifts": [k, k], **_row(rep, None, [-k])})
        print(f"seed {seed + 1}/{args.seeds}", file=sys.stderr)
    g1_dir = ROOT.parent / "shared" / "data" / "lerobot-g1-pick-bottle"
    if g1_dir.is_dir():
        rows.extend(_g1(g1_dir))
    syn = [r for r in rows if r["data"] == "synthetic" and r["change_at"] is not None]
    const = [r for r in rows if r["change_at"] is None]
    loc = [r["location_error"] for r in syn if r["location_error"] is not None]
    summary = {
        "synthetic_changes": len(syn),
        "found": sum(r["change_found"] for r in syn),
        "located_within_3": sum(e <= 3 for e in loc),
        "median_location_error": statistics.median(loc) if loc else None,
        "max_location_error": max(loc) if loc else None,
        "shifts_exact": sum(r["shifts_exact"] for r in syn),
        "decision_inspect": sum(r["decision"] == "inspect" for r in syn),
        "repaired_one_clean_segment": sum(r.get("repaired_one_clean_segment", False)
                                          for r in syn),
        "constant_corpora": len(const),
        "false_changes": sum(len(r["segments"]) > 1 for r in const),
        "g1": [r for r in rows if r["data"] == "g1"],
    }
    out = {"command": "python benchmarks/drift_segments.py --seeds " + str(args.seeds),
           "summary": summary, "rows": rows}
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(summary, indent=1))
    return 0


def _g1(root: Path) -> list[dict[str, Any]]:
    """The real G1 dataset as read, with a label shift injected into the episodes from one
    episode on (in memory)."""
    clean = audit(load(str(root)))
    rows = [{"data": "g1", "change_at": None, "label_shifts": [0, 0],
             **_row(clean, None, [clean.shift])}]
    corpus = load(str(root))
    for at, k in ((50, 3), (30, -2), (70, 2)):
        c = corpus.with_episodes(list(corpus.episodes[:at])
                                 + list(label_shift(corpus.subset(corpus.episodes[at:]),
                                                    k).episodes))
        rows.append({"data": "g1", "change_at": at, "label_shifts": [0, k],
                     **_row(audit(c), at, [clean.shift, clean.shift - k])})
    return rows


if __name__ == "__main__":
    raise SystemExit(main())
