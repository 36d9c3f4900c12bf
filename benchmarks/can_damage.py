"""Why does a label shift hurt a pick-and-place policy, and by how much? Geometry of the demos
and failure modes of behaviour-cloned policies, clean against shifted.

    .venv/bin/python benchmarks/can_damage.py --dataset out/gen/can200.hdf5 --shift 4 \
        [--seed 0] [--rollouts 40] [--steps 8000] [--workers 2] [--out PATH.json]

Two parts:

- **demo geometry** (no simulation): for each demo, the first gripper-close command; the end
  effector's height above the object's centre at that step and |K| steps earlier; how far the
  end effector travelled in those |K| steps; the steps from the close to the start of the lift;
  the demo length; the arm's commanded speed before the close. A policy trained on labels
  shifted by +K closes about K steps early, so where the demos were K steps before the close
  says where such a policy grasps.
- **failure modes** (robosuite physics): a clean and a shifted policy (the same training rows,
  the same seed and budget as ``actsync validate``), rolled out on matched env seeds; each
  rollout is classified by what the object did: ``success``, ``no_grasp`` (never lifted 3 cm),
  ``dropped`` (lifted, then fell back below 3 cm) or ``held`` (carried, never placed), and
  the end effector's height above the object when the policy first commands a close within
  3 cm (horizontally) of it.

Works for the pick tasks whose object state starts with the object's position (Lift: cube,
PickPlaceCan: the can after its 7-value relative pose).
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from actsync_ros.learn.bc import BCBudget, load_bc_dataset, train_bc  # noqa: E402
from actsync_ros.learn.conditions import build_conditions  # noqa: E402
from actsync_ros.learn.rollout import Roller  # noqa: E402
from actsync_ros.learn.validate import env_seeds  # noqa: E402

#: where the object's world position sits in the dataset's ``object`` observation
OBJECT_POS = {"Lift": slice(0, 3), "PickPlaceCan": slice(7, 10)}
#: the object's robosuite observation key, for the rollouts
OBJECT_KEY = {"Lift": "cube_pos", "PickPlaceCan": "Can_pos"}
LIFTED = 0.03


def demo_geometry(path: Path, k: int) -> dict[str, Any]:
    import h5py

    with h5py.File(path, "r") as f:
        env_name = json.loads(f["data"].attrs["env_args"])["env_name"]
        sl = OBJECT_POS[env_name]
        rows = []
        for name in f["data"]:
            g = f["data"][name]
            a = g["actions"][()]
            e = g["obs/robot0_eef_pos"][()]
            o = g["obs/object"][()][:, sl]
            grip = a[:, 6]
            closes = np.flatnonzero((grip[1:] > 0) & (grip[:-1] <= 0)) + 1
            if closes.size == 0 or closes[0] < k:
                continue
            t = int(closes[0])
            z = e[:, 2]
            up = next((u for u in range(t, len(z)) if z[u] > z[t] + 0.01), len(z))
            rows.append([e[t, 2] - o[t, 2], e[t - k, 2] - o[t - k, 2],
                         float(np.linalg.norm(e[t] - e[t - k])),
                         float(np.linalg.norm(a[t - k:t, :3], axis=1).mean()),
                         up - t, len(a), len(closes)])
    r = np.asarray(rows)
    names = ["eef_above_object_at_close", f"eef_above_object_{k}_before", f"travel_{k}_before",
             f"arm_command_{k}_before", "close_to_lift_steps", "demo_steps", "closes"]
    return {"env_name": env_name, "demos": len(r), "k": k,
            **{n: {"p10": round(float(np.percentile(r[:, i], 10)), 4),
                   "median": round(float(np.median(r[:, i])), 4),
                   "p90": round(float(np.percentile(r[:, i], 90)), 4)}
               for i, n in enumerate(names)}}


_ROLLER: Roller | None = None


def _start(env_args: dict[str, Any], horizon: int) -> None:
    global _ROLLER
    _ROLLER = Roller(env_args, horizon)


def _rollout(args: tuple[str, str, int]) -> dict[str, Any]:
    """One instrumented rollout in this worker's environment (``_start``)."""
    env_name, policy_path, env_seed = args
    assert _ROLLER is not None
    key = OBJECT_KEY[env_name]
    seen: dict[str, Any] = {"z0": None, "peak": 0.0, "h": 0.0, "close_at": None,
                            "close_h": None, "t": 0}

    def watch(obs: Any, act: np.ndarray, nxt: Any) -> None:
        if seen["z0"] is None:
            seen["z0"] = float(obs[key][2])
        near = np.linalg.norm(obs["robot0_eef_pos"][:2] - obs[key][:2]) < 0.03
        if seen["close_at"] is None and act[6] > 0 and near:
            seen["close_at"] = seen["t"]
            seen["close_h"] = float(obs["robot0_eef_pos"][2] - obs[key][2])
        seen["h"] = float(nxt[key][2]) - seen["z0"]
        seen["peak"] = max(seen["peak"], seen["h"])
        seen["t"] += 1

    res = _ROLLER.run(policy_path, env_seed, on_step=watch)
    if res.success:
        outcome = "success"
    elif seen["peak"] < LIFTED:
        outcome = "no_grasp"
    elif seen["h"] < LIFTED:
        outcome = "dropped"
    else:
        outcome = "held"
    close_h = seen["close_h"]
    return {"env_seed": env_seed, "outcome": outcome, "steps": res.steps,
            "first_close": seen["close_at"],
            "eef_above_object_at_close": None if close_h is None else round(close_h, 4),
            "peak_lift": round(seen["peak"], 4)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dataset", type=Path, required=True)
    ap.add_argument("--shift", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rollouts", type=int, default=40)
    ap.add_argument("--steps", type=int, default=8000)
    ap.add_argument("--horizon", type=int, default=400)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--geometry-only", action="store_true")
    ap.add_argument("--out", type=Path)
    a = ap.parse_args()

    result: dict[str, Any] = {"dataset": str(a.dataset), "shift": a.shift,
                              "geometry": demo_geometry(a.dataset, abs(a.shift))}
    print(json.dumps(result["geometry"], indent=1))
    if not a.geometry_only:
        ds = load_bc_dataset(a.dataset)
        sets = build_conditions(ds, a.shift, -a.shift, names=("clean", "corrupt"))
        budget = BCBudget(steps=a.steps)
        ctx = mp.get_context("spawn")
        tmp = Path("out/can_damage") / f"{Path(a.dataset).stem}_s{a.seed}_k{a.shift}"
        tmp.mkdir(parents=True, exist_ok=True)
        paths = {}
        t0 = time.time()
        for name, data in sets.items():
            p = tmp / f"{name}-{data.digest[:12]}-{a.steps}.npz"
            if not p.exists():
                train_bc(data.x, data.y, budget, a.seed, progress=name).save(p)
            paths[name] = p
        print(f"trained in {time.time() - t0:.0f} s", flush=True)
        seeds = env_seeds(a.seed, a.rollouts)
        result["rollouts"] = {}
        with ctx.Pool(a.workers, initializer=_start, initargs=(ds.env_args, a.horizon)) as pool:
            for name, p in paths.items():
                rows = pool.map(_rollout, [(ds.task, str(p), s) for s in seeds])
                counts: dict[str, int] = {}
                for r in rows:
                    counts[r["outcome"]] = counts.get(r["outcome"], 0) + 1
                h = [r["eef_above_object_at_close"] for r in rows
                     if r["eef_above_object_at_close"] is not None]
                result["rollouts"][name] = {
                    "counts": counts, "median_eef_above_object_at_first_close":
                    round(float(np.median(h)), 4) if h else None, "rows": rows}
                print(name, counts, "first close at", result["rollouts"][name][
                    "median_eef_above_object_at_first_close"], flush=True)
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
