"""Per-channel audit: are an arm and a gripper shifted by different amounts both recovered?

    .venv/bin/python benchmarks/channels.py [--demos 20] [--seed 0] [--regrasps 3] \
        [--workers 2] [--data PATH.hdf5] [--out benchmarks/results/channels.json]

Three inputs, each audited with its default channels (``arm`` = action dims 0-5 against
``robot0_eef_pos``, ``gripper`` = dim 6 against ``robot0_gripper_qpos``):

- scripted robosuite Lift demos that re-grasp the cube ``--regrasps`` times per episode
  (``actsync generate --task Lift --regrasps 3``), so the gripper opens and closes several
  times per episode; generated into ``--data`` unless that file exists;
- the bundled sample (``actsync_ros/data/lift_sample.hdf5``: one closing per episode);
- the real human demonstrations in ``../shared/data/robosuite-human-demos`` (one demo per
  file, replayed through forward kinematics, cut into pseudo-episodes of 60 steps).

On the scripted data and the sample, label shifts are injected per channel (a'_t[dims] =
a_{t+k}[dims]) and the audit must answer -k for each channel (exact). On the human demos,
where clean is a convention to be measured, each channel's estimate must move by -k when k
is injected into that channel alone (relative exactness). For comparison, every gripper row
also records what the arm's model (the delta ridge with its motion filter) says about the
gripper channel.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from actsync_ros import load  # noqa: E402
from actsync_ros.core import audit  # noqa: E402
from actsync_ros.core.action_models import group_corpus  # noqa: E402
from actsync_ros.core.channels import label_shift_channels, parse_channels  # noqa: E402
from actsync_ros.data import sample_path  # noqa: E402

ARM, GRIPPER = tuple(range(6)), (6,)
#: (arm, gripper) label shifts; the first three are the issue's acceptance cases
CASES = ((0, 0), (0, 3), (2, -2), (-1, 4), (3, 0), (0, -3), (-2, 2), (1, 1))
HUMAN_SHIFTS = (-2, 2)
DEFAULT = "arm=0-5:robot0_eef_pos;gripper=6:robot0_gripper_qpos"


def _channels(rep: Any) -> dict[str, dict[str, Any]]:
    return {c["name"]: {"shift": c["shift"], "shift_subframe": c["shift_subframe"],
                        "confidence": round(c["confidence"], 3), "decision": c["decision"],
                        "action_model": c["action_model"]} for c in rep.channels}


def _delta_on_gripper(corpus: Any) -> dict[str, Any]:
    """The arm's model (delta ridge, motion filter) on the gripper channel alone."""
    sub = group_corpus(corpus, parse_channels(DEFAULT)[1])
    r = audit(sub, action_model="delta")
    return {"shift": r.shift, "confidence": round(r.confidence, 3), "decision": r.decision}


def _exact_cases(name: str, corpus: Any) -> list[dict[str, Any]]:
    rows = []
    for arm, grip in CASES:
        c = label_shift_channels(corpus, {ARM: arm, GRIPPER: grip})
        rep = audit(c)
        ch = _channels(rep)
        rows.append({"data": name, "label_shifts": {"arm": arm, "gripper": grip},
                     "expected": {"arm": -arm, "gripper": -grip}, "channels": ch,
                     "top_level_shift": rep.shift,
                     "exact": ch["arm"]["shift"] == -arm and ch["gripper"]["shift"] == -grip,
                     "gripper_with_delta_model": _delta_on_gripper(c)})
    return rows


def _human(root: Path) -> list[dict[str, Any]]:
    rows = []
    for path in sorted(root.glob("*.hdf5")):
        corpus = load(path)
        clean = _channels(audit(corpus))
        row: dict[str, Any] = {"data": f"human/{path.name}", "n_episodes": corpus.n_episodes,
                               "n_steps": corpus.n_samples, "clean": clean,
                               "gripper_changes": int(sum(
                                   (e.actions[1:, 6] != e.actions[:-1, 6]).sum()
                                   for e in corpus.episodes)),
                               "injected": []}
        for which, dims in (("arm", ARM), ("gripper", GRIPPER)):
            for k in HUMAN_SHIFTS:
                ch = _channels(audit(label_shift_channels(corpus, {dims: k})))
                moved = ch[which]["shift"] - clean[which]["shift"]
                other = "gripper" if which == "arm" else "arm"
                row["injected"].append({
                    "channel": which, "label_shift": k, "channels": ch,
                    "relative_exact": moved == -k,
                    "other_channel_unmoved": ch[other]["shift"] == clean[other]["shift"]})
        rows.append(row)
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--demos", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--regrasps", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--data", type=Path, default=None,
                    help="the scripted dataset (generated here when the file is missing)")
    ap.add_argument("--human", type=Path,
                    default=ROOT.parent / "shared" / "data" / "robosuite-human-demos")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/channels.json")
    args = ap.parse_args()
    data = args.data or Path(tempfile.mkdtemp(prefix="channels_")) / "lift_regrasp.hdf5"
    gen: dict[str, Any] = {"path": "(reused)" if data.exists() else "(generated)"}
    if not data.exists():
        from actsync_ros.sim.generate import generate_dataset

        t0 = time.monotonic()
        rep = generate_dataset("Lift", args.demos, data, seed=args.seed, workers=args.workers,
                               progress=False, regrasps=args.regrasps)
        gen.update({k: rep[k] for k in ("n_demos", "attempts", "n_samples", "episode_length",
                                        "regrasps", "seed")})
        gen["seconds"] = round(time.monotonic() - t0, 1)
    scripted = load(data)
    g = [e.actions[:, 6] for e in scripted.episodes]
    gen["gripper_changes_per_episode"] = round(
        sum(int((x[1:] != x[:-1]).sum()) for x in g) / len(g), 2)
    rows = _exact_cases("scripted-regrasp", scripted) + _exact_cases("bundled-sample",
                                                                     load(sample_path()))
    human = _human(args.human) if args.human.is_dir() else []
    acceptance = {f"{r['data']} arm {r['label_shifts']['arm']:+d} gripper "
                  f"{r['label_shifts']['gripper']:+d}": r["exact"]
                  for r in rows if (r["label_shifts"]["arm"], r["label_shifts"]["gripper"])
                  in CASES[:3]}
    summary = {
        "acceptance": acceptance,
        "exact": {name: f"{sum(r['exact'] for r in rows if r['data'] == name)}/"
                        f"{sum(r['data'] == name for r in rows)}"
                  for name in ("scripted-regrasp", "bundled-sample")},
        "gripper_with_delta_model_exact": sum(
            r["gripper_with_delta_model"]["shift"] == -r["label_shifts"]["gripper"]
            for r in rows),
        "human_relative_exact": {
            r["data"]: {f"{i['channel']} {i['label_shift']:+d}": i["relative_exact"]
                        for i in r["injected"]} for r in human},
        "human_clean_gripper": {r["data"]: r["clean"]["gripper"] for r in human},
    }
    cmd = (f"python benchmarks/channels.py --demos {args.demos} --seed {args.seed} "
           f"--regrasps {args.regrasps} --workers {args.workers}")
    out = {"command": cmd, "scripted_data": gen, "summary": summary, "rows": rows,
           "human": human}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
