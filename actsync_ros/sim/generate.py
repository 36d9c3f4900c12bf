"""Scripted demonstrations in robosuite, written as a RoboMimic low-dim dataset.

``iter_expert_episode`` runs one seeded episode step by step (the ROS recorder and the live
teleop publisher build on it); ``generate_dataset`` runs many in worker processes, keeps the
successful ones and writes them with ``actsync_ros.io.write_demos``.

robomimic's convention holds: ``obs[t]`` and ``states[t]`` are before ``actions[t]``,
``next_obs[t]`` is after it, ``rewards[t]`` is the (sparse) reward for reaching ``next_obs[t]``
and ``dones[t]`` is 1 on the last step only. Recording goes on for ``POST_SUCCESS_STEPS`` steps
after the task first succeeds, so trimming a few steps for a label shift keeps the success.
"""
from __future__ import annotations

import math
import multiprocessing as mp
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypedDict

import numpy as np

from .env import CONTROL_FREQ, HORIZON, env_args, make_env, observation, task_env_name
from .experts import make_expert

__all__ = ["Step", "EpisodeResult", "iter_expert_episode", "run_episode", "generate_dataset",
           "POST_SUCCESS_STEPS", "episode_seed"]

POST_SUCCESS_STEPS = 15


class Step(TypedDict):
    """One control step: everything before the action, the action, and what it led to."""

    obs: dict[str, np.ndarray]       # low-dim observation before the action (dataset keys)
    raw_obs: dict[str, np.ndarray]   # robosuite's full observation dict before the action
    action: np.ndarray               # (7,) OSC_POSE delta + gripper, in [-1, 1]
    state: np.ndarray                # flattened MuJoCo state before the action
    next_obs: dict[str, np.ndarray]  # low-dim observation after the action
    reward: float                    # sparse reward after the action
    success: bool                    # task solved after the action
    time: float                      # step * control period (s)
    phase: str                       # the expert's phase when it chose the action


def episode_seed(seed: int, index: int) -> int:
    """The seed of demo attempt ``index`` of a run seeded with ``seed``."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def iter_expert_episode(task: str, seed: int, max_steps: int = HORIZON,
                        env: Any | None = None, regrasps: int = 0) -> Iterator[Step]:
    """Run the scripted expert for one episode, yielding one ``Step`` per control step. Stops
    ``POST_SUCCESS_STEPS`` steps after the first success, or after ``max_steps`` steps. Pass an
    ``env`` from ``make_env(task)`` to reuse it (it is re-seeded with ``seed``). ``regrasps``
    (Lift only): the expert re-grasps the cube that many times before lifting it."""
    own = env is None
    if env is None:
        env = make_env(task, seed=seed)
    # re-seed in place (robosuite's placement samplers hold a reference to env.rng), so a fresh
    # and a reused environment start the same episode from the same scene
    env.rng.bit_generator.state = np.random.default_rng(seed).bit_generator.state
    try:
        raw = env.reset()
        expert = make_expert(task, np.random.default_rng([seed, 1]), env=env,
                             regrasps=regrasps)
        period = 1.0 / CONTROL_FREQ
        left: int | None = None
        for t in range(max_steps):
            state = np.array(env.sim.get_state().flatten())
            obs = observation(raw)
            phase = expert.phase
            action = expert.act(raw)
            nxt, reward, _, _ = env.step(action)
            success = bool(env._check_success())
            yield Step(obs=obs, raw_obs=dict(raw), action=np.array(action), state=state,
                       next_obs=observation(nxt), reward=float(reward), success=success,
                       time=t * period, phase=phase)
            raw = nxt
            if success and left is None:
                left = POST_SUCCESS_STEPS
            elif left is not None:
                left -= 1
            if left is not None and left <= 0:
                return
    finally:
        if own:
            env.close()


@dataclass(frozen=True)
class EpisodeResult:
    """One finished attempt; arrays are per step (T rows)."""

    index: int
    seed: int
    success: bool
    obs: dict[str, np.ndarray]
    next_obs: dict[str, np.ndarray]
    actions: np.ndarray
    states: np.ndarray
    rewards: np.ndarray
    first_success: int  # step index of the first success, -1 if none


def run_episode(task: str, index: int, seed: int, env: Any | None = None,
                regrasps: int = 0) -> EpisodeResult:
    """One attempt, collected into arrays."""
    steps = list(iter_expert_episode(task, seed, env=env, regrasps=regrasps))
    succ = [s["success"] for s in steps]
    first = succ.index(True) if any(succ) else -1
    keys = steps[0]["obs"].keys()
    return EpisodeResult(
        index=index, seed=seed, success=first >= 0,
        obs={k: np.stack([s["obs"][k] for s in steps]) for k in keys},
        next_obs={k: np.stack([s["next_obs"][k] for s in steps]) for k in keys},
        actions=np.stack([s["action"] for s in steps]),
        states=np.stack([s["state"] for s in steps]),
        rewards=np.array([1.0 if s["success"] else 0.0 for s in steps]),
        first_success=first)


# worker processes keep one environment each (making one costs seconds, resetting does not)
_WORKER: dict[str, Any] = {}


def _worker_init(task: str, regrasps: int = 0) -> None:
    _WORKER["task"] = task
    _WORKER["regrasps"] = regrasps
    _WORKER["env"] = make_env(task)


def _worker_run(job: tuple[int, int]) -> EpisodeResult:
    index, seed = job
    return run_episode(_WORKER["task"], index, seed, env=_WORKER["env"],
                       regrasps=_WORKER["regrasps"])


def _summary(lengths: Sequence[int]) -> dict[str, float]:
    a = np.asarray(lengths, dtype=np.float64)
    if a.size == 0:
        return {}
    return {"min": float(a.min()), "p10": float(np.percentile(a, 10)),
            "median": float(np.median(a)), "mean": float(a.mean()),
            "p90": float(np.percentile(a, 90)), "max": float(a.max())}


def generate_dataset(task: str, n_demos: int, out_path: str | Path, seed: int = 0,
                     workers: int = 1, progress: bool = True, max_attempts: int | None = None,
                     compression: str | None = None, regrasps: int = 0) -> dict[str, Any]:
    """Generate ``n_demos`` successful scripted demos of ``task`` into a RoboMimic HDF5 file.

    Attempts are seeded ``episode_seed(seed, i)`` and kept in attempt order, so a run is
    reproducible whatever ``workers`` is. Gives up after ``max_attempts`` (default
    ``2 * n_demos + 10``) attempts. ``regrasps`` (Lift only) > 0: the expert re-grasps the
    cube that many times before lifting it, so the gripper opens and closes several times per
    episode (data for a per-channel audit). Returns the generation report (success rate, demos
    per minute, episode length distribution).
    """
    from ..io import DemoRecord, write_demos
    from .env import SimError

    env_name = task_env_name(task)
    if n_demos < 1:
        raise SimError(f"--demos must be at least 1, got {n_demos}")
    if workers < 1:
        raise SimError(f"--workers must be at least 1, got {workers}")
    if regrasps < 0:
        raise SimError(f"--regrasps must be at least 0, got {regrasps}")
    if regrasps and env_name != "Lift":
        raise SimError(f"--regrasps is available for the Lift task only, not {task}")
    max_attempts = max_attempts or 2 * n_demos + 10
    t0 = time.monotonic()
    kept: list[EpisodeResult] = []
    attempts = 0
    bar = _progress(n_demos, task, progress)

    def jobs() -> Iterator[tuple[int, int]]:
        for i in range(max_attempts):
            yield i, episode_seed(seed, i)

    def take(res: EpisodeResult) -> bool:
        nonlocal attempts
        attempts += 1
        if res.success:
            kept.append(res)
            bar.update(1)
        bar.set_postfix(attempts=attempts, refresh=False)
        return len(kept) >= n_demos

    try:
        if workers == 1:
            _worker_init(task, regrasps)
            try:
                for job in jobs():
                    if take(_worker_run(job)):
                        break
            finally:
                _WORKER.pop("env").close()
        else:
            ctx = mp.get_context("forkserver" if sys.platform.startswith("linux") else "spawn")
            with ctx.Pool(workers, initializer=_worker_init,
                          initargs=(task, regrasps)) as pool:
                for res in pool.imap(_worker_run, jobs(), chunksize=1):
                    if take(res):
                        pool.terminate()
                        break
    finally:
        bar.close()
    elapsed = time.monotonic() - t0
    if len(kept) < n_demos:
        raise SimError(f"only {len(kept)} of {n_demos} demos succeeded in {attempts} attempts; "
                       f"ask for fewer demos or raise max_attempts")
    kept.sort(key=lambda r: r.index)
    demos = [DemoRecord(obs=r.obs, next_obs=r.next_obs, actions=r.actions, rewards=r.rewards,
                        states=r.states, attrs={"seed": r.seed})
             for r in kept]
    lengths = [int(r.actions.shape[0]) for r in kept]
    report: dict[str, Any] = {
        "task": task, "env_name": env_name, "n_demos": n_demos, "attempts": attempts,
        "success_rate": len(kept) / attempts, "seed": seed, "workers": workers,
        "elapsed_s": round(elapsed, 2),
        "demos_per_min": round(60.0 * len(kept) / elapsed, 2) if elapsed > 0 else math.inf,
        "episode_length": _summary(lengths),
        "first_success_step": _summary([r.first_success for r in kept]),
        "post_success_steps": POST_SUCCESS_STEPS, "n_samples": int(sum(lengths)),
        "regrasps": regrasps,
        "output": str(out_path),
    }
    write_demos(Path(out_path), demos, env_args(task),
                provenance={"operation": "generate", "task": task, "seed": seed,
                            "n_demos": n_demos, "attempts": attempts,
                            **({"regrasps": regrasps} if regrasps else {})},
                seed=seed)
    if compression:
        _recompress(Path(out_path), compression)
    return report


def _recompress(path: Path, compression: str) -> None:
    """Rewrite the file with compressed datasets (for the bundled sample), atomically."""
    import h5py

    from ..io.h5write import hdf5_output
    from ..io.hdf5_read import open_hdf5

    with open_hdf5(path) as src, hdf5_output(path) as dst:
        def copy(name: str, obj: Any) -> None:
            if isinstance(obj, h5py.Dataset):
                kw = ({"compression": compression, "shuffle": True} if obj.shape
                      and obj.size > 16 else {})
                ds = dst.create_dataset(name, data=obj[()], **kw)
                for k, v in obj.attrs.items():
                    ds.attrs[k] = v
            else:
                g = dst.require_group(name)
                for k, v in obj.attrs.items():
                    g.attrs[k] = v
        for k, v in src.attrs.items():
            dst.attrs[k] = v
        src.visititems(copy)


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def set_postfix(self, **kw: Any) -> None:
        pass

    def close(self) -> None:
        pass


def _progress(total: int, task: str, enabled: bool) -> Any:
    if not enabled:
        return _NoBar()
    try:
        from tqdm import tqdm
    except ImportError:
        return _NoBar()
    return tqdm(total=total, desc=f"generate {task}", unit="demo", file=sys.stderr,
                dynamic_ncols=True)
