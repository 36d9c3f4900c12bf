"""Behaviour cloning on RoboMimic low-dim observations (robomimic's BC low-dim setup: eef
position, eef quaternion, gripper joints and the object vector into an MLP trained with MSE).

Training is deterministic given ``seed``: the initialisation comes from ``torch.manual_seed``
and the minibatch order from a numpy generator, both seeded only by ``seed``, so two datasets
with the same number of samples see the same initial weights and the same index sequence.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import LearnError, require

__all__ = ["OBS_KEYS", "BCBudget", "BCDataset", "Policy", "load_bc_dataset", "train_bc",
           "data_digest"]

OBS_KEYS = ("robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos", "object")
_ALIASES = {"object": ("object", "object-state")}


@dataclass(frozen=True)
class BCBudget:
    hidden: int = 512          # width of each hidden layer
    layers: int = 2            # number of hidden layers (ReLU)
    steps: int = 10_000        # gradient steps
    batch: int = 256           # minibatch size
    lr: float = 1e-3           # Adam learning rate, cosine-decayed to 0 over ``steps``
    threads: int = 1           # torch intra-op threads (1 keeps runs bit-reproducible)

    def __post_init__(self) -> None:
        for name in ("hidden", "layers", "steps", "batch", "threads"):
            if int(getattr(self, name)) < 1:
                raise LearnError(f"budget {name} must be a positive integer, "
                                 f"got {getattr(self, name)!r}")
        if not self.lr > 0:
            raise LearnError(f"budget lr must be > 0, got {self.lr!r}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class BCDataset:
    """Per-episode observation features (T, d) and actions (T, da) of one RoboMimic file."""
    path: str
    sha256: str
    env_args: dict[str, Any]
    obs_keys: tuple[str, ...]
    obs: tuple[NDArray[np.float64], ...]
    actions: tuple[NDArray[np.float64], ...]
    names: tuple[str, ...]

    @property
    def task(self) -> str:
        return str(self.env_args.get("env_name", "?"))


def _obs_key(group: Any, key: str, where: str) -> str:
    for k in _ALIASES.get(key, (key,)):
        if k in group:
            return k
    raise LearnError(f"{where}: no obs/{key} (has: {', '.join(sorted(group.keys()))}); "
                     f"behaviour cloning needs {', '.join(OBS_KEYS)}")


def load_bc_dataset(path: Path, obs_keys: Sequence[str] = OBS_KEYS) -> BCDataset:
    """Read every demo's low-dim observations and actions plus ``data.attrs['env_args']``."""
    from ..io.atomic import sha256_of
    from ..io.robomimic import demo_names, is_robomimic, open_hdf5

    path = Path(path)
    with open_hdf5(path) as f:
        if not is_robomimic(f):
            raise LearnError(f"{path}: not a RoboMimic low-dim dataset (no data/demo_N/obs)")
        raw = f["data"].attrs.get("env_args")
        if raw is None:
            raise LearnError(f"{path}: data has no env_args attribute, so the robosuite "
                             f"environment cannot be rebuilt for rollouts")
        try:
            env_args = json.loads(raw if isinstance(raw, str) else raw.decode())
        except (ValueError, AttributeError) as err:
            raise LearnError(f"{path}: data.attrs['env_args'] is not JSON ({err})") from err
        if not isinstance(env_args, dict) or "env_name" not in env_args:
            raise LearnError(f"{path}: env_args has no env_name")
        obs, acts, names = [], [], []
        for name in demo_names(f["data"]):
            g = f["data"][name]
            a = np.asarray(g["actions"][()], dtype=np.float64)
            cols = []
            for k in obs_keys:
                v = np.asarray(g["obs"][_obs_key(g["obs"], k, f"{path}: {name}")][()],
                               dtype=np.float64)
                v = v.reshape(v.shape[0], -1)
                if v.shape[0] != a.shape[0]:
                    raise LearnError(f"{path}: {name}/obs/{k} has {v.shape[0]} rows but "
                                     f"actions have {a.shape[0]}")
                cols.append(v)
            obs.append(np.concatenate(cols, axis=1))
            acts.append(a)
            names.append(name)
    return BCDataset(str(path), sha256_of(path), env_args, tuple(obs_keys), tuple(obs),
                     tuple(acts), tuple(names))


def data_digest(x: NDArray[np.float64], y: NDArray[np.float64]) -> str:
    """Content hash of a training set (same samples in the same order = same digest)."""
    h = hashlib.sha256()
    for arr in (x, y):
        a = np.ascontiguousarray(arr, dtype=np.float64)
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


@dataclass(frozen=True)
class Policy:
    """A trained MLP as numpy arrays: normalise, (linear + ReLU) x layers, linear, clip."""
    weights: tuple[NDArray[np.float32], ...]
    biases: tuple[NDArray[np.float32], ...]
    x_mean: NDArray[np.float64]
    x_std: NDArray[np.float64]
    final_loss: float

    def act(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        h = ((np.asarray(x, dtype=np.float64) - self.x_mean) / self.x_std).astype(np.float32)
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = h @ w.T + b
            if i < len(self.weights) - 1:
                h = np.maximum(h, 0.0)
        return np.clip(h.astype(np.float64), -1.0, 1.0)

    def save(self, path: Path) -> None:
        from ..io.atomic import atomic_output

        arrays: dict[str, Any] = {"x_mean": self.x_mean, "x_std": self.x_std,
                                  "final_loss": np.array(self.final_loss)}
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            arrays[f"w{i}"], arrays[f"b{i}"] = w, b
        with atomic_output(Path(path)) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, **arrays)

    @classmethod
    def load(cls, path: Path) -> Policy:
        with np.load(Path(path)) as z:
            n = sum(1 for k in z.files if k.startswith("w"))
            return cls(tuple(z[f"w{i}"] for i in range(n)), tuple(z[f"b{i}"] for i in range(n)),
                       z["x_mean"], z["x_std"], float(z["final_loss"]))


def minibatch_indices(n: int, steps: int, batch: int, seed: int) -> NDArray[np.int64]:
    """(steps, batch) sample indices: shuffled epochs laid end to end, seeded by ``seed``."""
    rng = np.random.default_rng(np.random.SeedSequence(entropy=int(seed), spawn_key=(1,)))
    need = steps * batch
    perms = [rng.permutation(n) for _ in range(-(-need // n))]
    out: NDArray[np.int64] = np.concatenate(perms)[:need].reshape(steps, batch)
    return out


def train_bc(x: NDArray[np.float64], y: NDArray[np.float64], budget: BCBudget, seed: int,
             progress: str | None = None) -> Policy:
    """Fit an MLP x -> y with MSE, Adam and cosine decay; normalised inputs."""
    torch: Any = require("torch", "behaviour cloning")
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if x.ndim != 2 or y.ndim != 2 or x.shape[0] != y.shape[0] or x.shape[0] == 0:
        raise LearnError(f"training set needs matching (N, d) inputs and targets, got "
                         f"{x.shape} and {y.shape}")
    mean = x.mean(axis=0)
    std = np.maximum(x.std(axis=0), 1e-6)
    xt = torch.from_numpy(((x - mean) / std).astype(np.float32))
    yt = torch.from_numpy(y.astype(np.float32))
    order = torch.from_numpy(minibatch_indices(len(x), budget.steps, budget.batch, seed))

    old_threads = torch.get_num_threads()
    torch.set_num_threads(budget.threads)
    try:
        torch.manual_seed(int(seed))
        dims = [x.shape[1]] + [budget.hidden] * budget.layers
        mods: list[Any] = []
        for a, b in zip(dims[:-1], dims[1:]):
            mods += [torch.nn.Linear(a, b), torch.nn.ReLU()]
        mods.append(torch.nn.Linear(dims[-1], y.shape[1]))
        net = torch.nn.Sequential(*mods)
        opt = torch.optim.Adam(net.parameters(), lr=budget.lr)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=budget.steps)
        tail: list[float] = []
        steps: Any = range(budget.steps)
        if progress is not None:
            from tqdm import tqdm

            steps = tqdm(steps, desc=progress, leave=False, mininterval=2.0)
        for i in steps:
            idx = order[i]
            loss = torch.nn.functional.mse_loss(net(xt[idx]), yt[idx])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            if i >= budget.steps - 100:
                tail.append(float(loss.detach()))
        lin = [m for m in net if isinstance(m, torch.nn.Linear)]
        weights = tuple(m.weight.detach().numpy().copy() for m in lin)
        biases = tuple(m.bias.detach().numpy().copy() for m in lin)
    finally:
        torch.set_num_threads(old_threads)
    return Policy(weights, biases, mean, std, float(np.mean(tail)))
