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


def _obs_key(names: Sequence[str], key: str, where: str) -> str:
    for k in _ALIASES.get(key, (key,)):
        if k in names:
            return k
    raise LearnError(f"{where}: no obs/{key} (has: {', '.join(sorted(names))}); "
                     f"behaviour cloning needs {', '.join(OBS_KEYS)}")


def load_bc_dataset(path: Path, obs_keys: Sequence[str] = OBS_KEYS) -> BCDataset:
    """Read every demo's low-dim observations and actions plus ``data.attrs['env_args']``,
    through the RoboMimic reader of ``io`` (and its checks)."""
    from ..io.atomic import sha256_of
    from ..io.errors import ReaderError
    from ..io.hdf5_read import read_robomimic, robomimic_header

    path = Path(path)
    try:
        raw, names = robomimic_header(path)
    except ReaderError as err:
        raise LearnError(str(err)) from err
    if raw is None:
        raise LearnError(f"{path}: data has no env_args attribute, so the robosuite "
                         f"environment cannot be rebuilt for rollouts")
    try:
        env_args = json.loads(raw)
    except ValueError as err:
        raise LearnError(f"{path}: data.attrs['env_args'] is not JSON ({err})") from err
    if not isinstance(env_args, dict) or "env_name" not in env_args:
        raise LearnError(f"{path}: env_args has no env_name")
    keys = [_obs_key(names, k, str(path)) for k in obs_keys]
    try:
        corpus = read_robomimic(path, state_keys=keys)
    except ReaderError as err:
        raise LearnError(f"{err}; behaviour cloning needs {', '.join(OBS_KEYS)}") from err
    obs = tuple(np.concatenate([e.states[k][:e.n_steps] for k in keys], axis=1)
                for e in corpus.episodes)
    return BCDataset(str(path), sha256_of(path), env_args, tuple(obs_keys), obs,
                     tuple(np.asarray(e.actions, dtype=np.float64) for e in corpus.episodes),
                     tuple(e.episode_id for e in corpus.episodes))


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
