"""Closed-loop rollouts of a BC policy in the robosuite environment described by a dataset's
``env_args`` (as robomimic stores it), success from the environment's own ``_check_success``.

Every rollout is seeded: the environment's generator (robot initialisation noise, object
placement and size) is replaced by ``numpy.random.default_rng(env_seed)`` before a hard reset,
so two policies rolled out on the same env seed start from the same scene. The environment
comes from the project's one robosuite wrapper, ``sim.env.make_robosuite_env``, with the
dataset's ``env_kwargs`` over its defaults (every key a robomimic file stores wins).
"""
from __future__ import annotations

import copy
import multiprocessing as mp
import queue
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .bc import OBS_KEYS, Policy
from .errors import LearnError

__all__ = ["RolloutResult", "StepHook", "Roller", "RolloutPool", "make_env", "reseed",
           "env_features", "rollout", "quiet_robosuite"]

_ENV_OBS = {"object": "object-state"}  # dataset obs key -> robosuite observation key
_OVERRIDES = {"has_renderer": False, "has_offscreen_renderer": False, "use_camera_obs": False,
              "use_object_obs": True, "ignore_done": True}


class RolloutResult(NamedTuple):
    env_seed: int
    success: bool
    steps: int


def quiet_robosuite() -> None:
    """Keep only robosuite's errors (it logs set-up advice on import and on every make)."""
    from ..sim.env import import_robosuite

    import_robosuite()


def make_env(env_args: Mapping[str, Any]) -> Any:
    """The environment of ``env_args`` (``sim.env.make_robosuite_env``: the dataset's
    ``env_kwargs`` over the project's Panda settings) without renderers or cameras."""
    from ..sim.env import SimError, make_robosuite_env

    if env_args.get("type", 1) != 1:
        raise LearnError(f"env_args type {env_args.get('type')!r} is not a robosuite "
                         f"environment (type 1)")
    name = env_args.get("env_name")
    kwargs = dict(copy.deepcopy(env_args.get("env_kwargs", {})))
    kwargs.pop("seed", None)
    kwargs.update(_OVERRIDES)
    try:
        return make_robosuite_env(str(name), overrides=kwargs)
    except SimError as err:  # robosuite raises many kinds on a bad config; name it once
        inner = err.__cause__ if err.__cause__ is not None else err
        raise LearnError(f"robosuite could not build {name!r} from the dataset's env_args "
                         f"({inner.__class__.__name__}: {inner})") from err


def _samplers(sampler: Any) -> Iterator[Any]:
    if sampler is None:
        return
    yield sampler
    for sub in getattr(sampler, "samplers", {}).values():
        yield from _samplers(sub)


def reseed(env: Any, env_seed: int) -> None:
    """Point every random source robosuite draws a scene from at one fresh generator."""
    rng = np.random.default_rng(int(env_seed))
    env.rng = rng
    for s in _samplers(getattr(env, "placement_initializer", None)):
        s.rng = rng


def env_features(obs: Mapping[str, Any], keys: Sequence[str] = OBS_KEYS) -> NDArray[np.float64]:
    """The policy input built from a robosuite observation dict, in dataset key order."""
    parts = []
    for k in keys:
        v = obs.get(k, obs.get(_ENV_OBS.get(k, k)))
        if v is None:
            raise LearnError(f"the environment has no observation {k!r} "
                             f"(has: {', '.join(sorted(obs))})")
        parts.append(np.asarray(v, dtype=np.float64).ravel())
    return np.concatenate(parts)


#: called after every rollout step with the observation before it, the action, and the
#: observation after it
StepHook = Callable[[Mapping[str, Any], NDArray[np.float64], Mapping[str, Any]], None]


def rollout(env: Any, policy: Policy, env_seed: int, horizon: int,
            keys: Sequence[str] = OBS_KEYS, on_step: StepHook | None = None) -> RolloutResult:
    """Run ``policy`` from the scene of ``env_seed`` until success or ``horizon`` steps;
    ``on_step`` sees every step (diagnostics such as ``benchmarks/can_damage.py``)."""
    reseed(env, env_seed)
    obs = env.reset()
    for t in range(horizon):
        act = policy.act(env_features(obs, keys))
        nxt, _, _, _ = env.step(act)
        if on_step is not None:
            on_step(obs, act, nxt)
        obs = nxt
        if env._check_success():
            return RolloutResult(int(env_seed), True, t + 1)
    return RolloutResult(int(env_seed), False, horizon)


class Roller:
    """One environment and the last policy loaded: runs rollouts for (policy file, seed)."""

    def __init__(self, env_args: Mapping[str, Any], horizon: int,
                 keys: Sequence[str] = OBS_KEYS) -> None:
        self.env = make_env(env_args)
        self.horizon = int(horizon)
        self.keys = tuple(keys)
        self._path: str | None = None
        self._policy: Policy | None = None

    def run(self, policy_path: str, env_seed: int,
            on_step: StepHook | None = None) -> RolloutResult:
        if policy_path != self._path:
            self._policy, self._path = Policy.load(Path(policy_path)), policy_path
        assert self._policy is not None
        return rollout(self.env, self._policy, env_seed, self.horizon, self.keys, on_step)

    def close(self) -> None:
        self.env.close()


def _worker(env_args: dict[str, Any], horizon: int, keys: tuple[str, ...],
            tasks: Any, results: Any) -> None:
    try:
        roller = Roller(env_args, horizon, keys)
    except Exception as err:  # reported to the parent, which raises it as one line
        results.put(("error", f"{err.__class__.__name__}: {err}"))
        return
    while True:
        task = tasks.get()
        if task is None:
            break
        try:
            results.put(("ok", roller.run(*task)))
        except Exception as err:
            results.put(("error", f"rollout of {task[0]} seed {task[1]}: "
                                  f"{err.__class__.__name__}: {err}"))
    roller.close()


class RolloutPool:
    """Rollouts in ``workers`` spawned processes (one environment each), or in this process
    when ``workers`` is 1. Use as a context manager; results arrive as they finish."""

    def __init__(self, env_args: Mapping[str, Any], horizon: int, workers: int = 1,
                 keys: Sequence[str] = OBS_KEYS) -> None:
        if int(workers) < 1:
            raise LearnError(f"workers must be >= 1, got {workers!r}")
        self.env_args, self.horizon = dict(env_args), int(horizon)
        self.workers, self.keys = int(workers), tuple(keys)
        self._local: Roller | None = None
        self._procs: list[Any] = []
        self._tasks: Any = None
        self._results: Any = None

    def __enter__(self) -> RolloutPool:
        if self.workers == 1:
            self._local = Roller(self.env_args, self.horizon, self.keys)
            return self
        ctx = mp.get_context("spawn")
        self._tasks, self._results = ctx.Queue(), ctx.Queue()
        for _ in range(self.workers):
            p = ctx.Process(target=_worker, daemon=True,
                            args=(self.env_args, self.horizon, self.keys, self._tasks,
                                  self._results))
            p.start()
            self._procs.append(p)
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if self._local is not None:
            self._local.close()
            self._local = None
        if exc_type is not None:  # interrupted or failed: queued work is not wanted
            for p in self._procs:
                p.terminate()
        for _ in self._procs:
            self._tasks.put(None)
        for p in self._procs:
            p.join(timeout=30)
            if p.is_alive():
                p.terminate()
        self._procs = []

    def run(self, policy_path: Path, env_seeds: Sequence[int]) -> Iterator[RolloutResult]:
        """Yield one result per env seed (in completion order when parallel)."""
        if self._local is not None:
            for s in env_seeds:
                yield self._local.run(str(policy_path), int(s))
            return
        if not self._procs:
            raise LearnError("RolloutPool used outside its with-block")
        for s in env_seeds:
            self._tasks.put((str(policy_path), int(s)))
        for _ in env_seeds:
            while True:
                try:
                    kind, value = self._results.get(timeout=5.0)
                    break
                except queue.Empty:
                    if not any(p.is_alive() for p in self._procs):
                        raise LearnError("every rollout worker died") from None
            if kind == "error":
                raise LearnError(f"rollout worker failed: {value}")
            yield value
