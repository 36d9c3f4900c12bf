"""RoboMimic low-dim HDF5: read into a Corpus, write relabelled (repaired/corrupted) copies.

Layout: ``data/demo_N/{obs/*, next_obs/*, actions, states, rewards, dones}`` with the
``num_samples`` attribute, ``data.attrs["total"]``, ``data.attrs["env_args"]`` (JSON), and
``mask/*`` lists of demo names.
"""
from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from numpy.typing import NDArray

from .._version import __version__
from ..core.corpus import Corpus
from ..core.errors import CorpusError
from ..core.repair import check_shift_keeps, kept_range, relabel_actions, relabel_indices
from .atomic import refuse_same_file, sha256_of
from .errors import ReaderError, WriterError
from .hdf5_read import (DEFAULT_STATE_KEYS, check_tree, demo_names, is_raw_robosuite,
                        is_robomimic, open_hdf5, period_from_env_args)
from .hdf5_read import read_robomimic as _read_file
from .h5write import hdf5_output
from .interrupt import raise_if_interrupted

__all__ = ["DemoRecord", "demos_from_corpus", "write_demos", "open_hdf5", "demo_names",
           "is_robomimic", "is_raw_robosuite", "read_robomimic",
           "write_relabelled", "period_from_env_args", "DEFAULT_STATE_KEYS", "GRIPPER_STATE_KEY"]

_DEMO = re.compile(r"^demo_(\d+)$")
#: the gripper's state in RoboMimic observations: with 7-D actions it makes a channel
GRIPPER_STATE_KEY = "robot0_gripper_qpos"


def read_robomimic(path: Path, state_keys: Sequence[str] | None = None,
                   session: str | None = None) -> Corpus:
    """Read a RoboMimic HDF5 file (see ``hdf5_read.read_robomimic`` for what is checked).

    With 7-D actions (OSC_POSE: six arm deltas and the gripper command) and a
    ``robot0_gripper_qpos`` observation that is not one of the state features, the gripper
    state is read as well and ``meta["channels"]`` names the default channels: ``arm``
    (dims 0-5, the state features) and ``gripper`` (dim 6, the gripper state), audited apart
    (``core/channels.py``). A file whose demos do not all hold the gripper state is read
    without them."""
    corpus = _read_file(path, state_keys=state_keys, session=session,
                        optional=(GRIPPER_STATE_KEY,))  # in every demo or in none
    eps = corpus.episodes
    if GRIPPER_STATE_KEY in corpus.state_keys or not eps or GRIPPER_STATE_KEY not in eps[0].states:
        return corpus
    if int(eps[0].actions.shape[1]) != 7:  # no gripper command to pair the state with
        return corpus.with_episodes([
            dataclasses.replace(e, states={k: v for k, v in e.states.items()
                                           if k != GRIPPER_STATE_KEY}) for e in eps])
    keys = ",".join(corpus.state_keys)
    meta = {**corpus.meta, "channels": f"arm=0-5:{keys};gripper=6:{GRIPPER_STATE_KEY}"}
    return dataclasses.replace(corpus, meta=meta)


def _copy_attrs(src: h5py.AttributeManager, dst: h5py.AttributeManager) -> None:
    for k, v in src.items():
        dst[k] = v


def _copy_trimmed(src: h5py.Group, dst: h5py.Group, T: int, keep: NDArray[np.int64],
                  source: NDArray[np.int64] | None, is_demo_root: bool,
                  actions: NDArray[Any] | None = None) -> None:
    """Copy a demo group, trimming every per-step array (first dim == T) to ``keep``; the
    ``actions`` dataset takes rows ``source`` instead (or is ``actions``, when given)."""
    _copy_attrs(src.attrs, dst.attrs)
    for name, item in src.items():
        if isinstance(item, h5py.Group):
            _copy_trimmed(item, dst.create_group(name), T, keep, source, False)
            continue
        if item.shape and item.shape[0] == T:
            root_actions = is_demo_root and name == "actions"
            if root_actions and actions is not None:
                arr = np.asarray(actions, dtype=item.dtype)
            else:
                rows = source if (root_actions and source is not None) else keep
                arr = item[()][rows]
            ds = dst.create_dataset(name, data=arr, compression=item.compression,
                                    compression_opts=item.compression_opts)
            _copy_attrs(item.attrs, ds.attrs)
        else:
            src.copy(item, dst, name=name)


def _relabel_plan(src: Path, din: h5py.Group, offset: int | Mapping[str, NDArray[Any]]
                  ) -> dict[str, int]:
    """Steps of every demo to relabel (name -> T), refusing a shift that would drop all of
    them or more than half."""
    plan: dict[str, int] = {}
    for name in din.keys():
        g = din.get(name)
        if not _DEMO.match(name) or not isinstance(g, h5py.Group) or "actions" not in g:
            continue
        acts = g.get("actions")
        if not isinstance(acts, h5py.Dataset) or not acts.shape:
            raise ReaderError(f"{src}: {name}/actions is not a per-step dataset")
        plan[name] = int(acts.shape[0])
    if isinstance(offset, Mapping):
        emptied = []
        for n, T in plan.items():
            lo, hi = kept_range(T, offset[n]) if n in offset else (0, T)
            if lo == hi:
                emptied.append(n)
        if len(emptied) * 2 > len(plan):
            raise CorpusError(f"the repair by parts would drop {len(emptied)} of {len(plan)} "
                              f"demos (too short for their shifts)")
    else:
        check_shift_keeps(list(plan.values()), offset, what="demos")
    return plan



def write_relabelled(src: Path, dst: Path, offset: int | Mapping[str, NDArray[Any]],
                     provenance: Mapping[str, Any]) -> dict[str, Any]:
    """Write a copy of ``src`` whose step t is labelled by a_{t+offset}, trimming invalid steps
    in every per-step array. Demos that become empty are dropped (and removed from masks); a
    shift that drops all demos or more than half of them is refused (``CorpusError``).
    ``offset`` may also map demo names to one offset per action dimension (a repair by
    parts, `core.parts`; real offsets interpolate); demos it does not name are copied.
    Atomic; refuses to overwrite the input. Returns the provenance record written."""
    src, dst = Path(src), Path(dst)
    refuse_same_file(src, dst)
    by_demo = offset if isinstance(offset, Mapping) else None
    offset = 0 if isinstance(offset, Mapping) else int(offset)
    with open_hdf5(src) as fin:
        if not is_robomimic(fin) and not is_raw_robosuite(fin):
            raise ReaderError(f"{src}: not a RoboMimic dataset (no data/demo_N groups)")
        check_tree(fin, str(src))  # everything copied below resolves inside the file
        plan = _relabel_plan(src, fin["data"], offset if by_demo is None else by_demo)
        record = {"tool": "actsync_ros", "version": __version__, **provenance,
                  "offset": offset if by_demo is None else "by parts",
                  "source": str(src), "source_sha256": sha256_of(src),
                  "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")}
        dropped: list[str] = []
        with hdf5_output(dst) as fout:
            _copy_attrs(fin.attrs, fout.attrs)
            for name, item in fin.items():
                if name != "data":
                    fin.copy(item, fout, name=name)
            din, dout = fin["data"], fout.create_group("data")
            _copy_attrs(din.attrs, dout.attrs)
            total = 0
            for name in din.keys():
                raise_if_interrupted()
                if name not in plan:
                    din.copy(din[name], dout, name=name)
                    continue
                g, T = din[name], plan[name]
                new_actions = None
                if by_demo is not None and name in by_demo and np.any(by_demo[name] != 0):
                    keep, new_actions = relabel_actions(g["actions"][()], by_demo[name])
                    source = None
                else:
                    idx = relabel_indices(T, offset)
                    keep, source = idx.keep, idx.source
                if len(keep) == 0:
                    dropped.append(name)
                    continue
                out = dout.create_group(name)
                _copy_trimmed(g, out, T, keep, source, True, new_actions)
                out.attrs["num_samples"] = len(keep)
                total += len(keep)
            dout.attrs["total"] = total
            record["dropped_demos"] = dropped
            dout.attrs["actsync_provenance"] = json.dumps(record)
            if dropped and "mask" in fout:
                for mname in list(fout["mask"].keys()):
                    vals = [v for v in fout["mask"][mname][()]
                            if (v.decode() if isinstance(v, bytes) else v) not in dropped]
                    del fout["mask"][mname]
                    fout["mask"].create_dataset(mname, data=np.array(vals, dtype="S"))
    return record


class DemoRecord:
    """One demo to write: per-step arrays of length T (``obs``: t before action t;
    ``next_obs``: after it), plus optional ``states`` (flattened simulator state, T rows) and
    group attributes."""

    __slots__ = ("obs", "next_obs", "actions", "rewards", "dones", "states", "attrs")

    def __init__(self, obs: Mapping[str, NDArray[Any]], next_obs: Mapping[str, NDArray[Any]],
                 actions: NDArray[Any], rewards: NDArray[Any] | None = None,
                 dones: NDArray[Any] | None = None, states: NDArray[Any] | None = None,
                 attrs: Mapping[str, Any] | None = None) -> None:
        T = int(np.asarray(actions).shape[0])
        self.obs = {k: np.asarray(v) for k, v in obs.items()}
        self.next_obs = {k: np.asarray(v) for k, v in next_obs.items()}
        self.actions = np.asarray(actions, dtype=np.float64)
        self.rewards = np.zeros(T) if rewards is None else np.asarray(rewards, dtype=np.float64)
        self.dones = (np.r_[np.zeros(T - 1), 1].astype(np.int64) if dones is None
                      else np.asarray(dones, dtype=np.int64))
        self.states = None if states is None else np.asarray(states, dtype=np.float64)
        self.attrs = dict(attrs or {})
        for k, v in [*self.obs.items(), *self.next_obs.items(),
                     ("rewards", self.rewards), ("dones", self.dones)]:
            if v.shape[0] != T:
                raise WriterError(f"demo array {k} has {v.shape[0]} rows, actions have {T}")


def demos_from_corpus(corpus: Corpus) -> list[DemoRecord]:
    """A corpus as demos: state features become obs (rows 0..T-1) and next_obs (rows 1..T;
    the last row repeats when the final next state is unknown)."""
    out = []
    several = len(corpus.sessions) > 1  # a single session is named by the file, not stored
    for e in corpus.episodes:
        T = e.n_steps
        obs, nxt = {}, {}
        for k, v in e.states.items():
            v = np.asarray(v, dtype=np.float64)
            full = v if v.shape[0] > T else np.concatenate([v, v[-1:]])
            obs[k], nxt[k] = full[:T], full[1:T + 1]
        attrs: dict[str, Any] = {"session": e.session} if several else {}
        if e.timestamps is not None:
            obs["timestamp"] = np.asarray(e.timestamps, dtype=np.float64)[:, None]
            nxt["timestamp"] = obs["timestamp"]
        out.append(DemoRecord(obs, nxt, e.actions, attrs=attrs))
    return out


def write_demos(dst: Path, demos: Sequence[DemoRecord], env_args: Mapping[str, Any],
                provenance: Mapping[str, Any] | None = None, valid_frac: float = 0.1,
                seed: int = 0) -> None:
    """Write a RoboMimic low-dim dataset atomically: demo_0..demo_{N-1}, ``total``,
    ``env_args`` (JSON), ``mask/train`` and ``mask/valid`` (a seeded ``valid_frac`` share)."""
    dst = Path(dst)
    if not demos:
        raise WriterError(f"{dst}: no demonstrations to write")
    with hdf5_output(dst) as f:
        data = f.create_group("data")
        total = 0
        for i, d in enumerate(demos):
            raise_if_interrupted()
            g = data.create_group(f"demo_{i}")
            for k, v in d.obs.items():
                g.create_dataset(f"obs/{k}", data=v)
            for k, v in d.next_obs.items():
                g.create_dataset(f"next_obs/{k}", data=v)
            g.create_dataset("actions", data=d.actions)
            g.create_dataset("rewards", data=d.rewards)
            g.create_dataset("dones", data=d.dones)
            if d.states is not None:
                g.create_dataset("states", data=d.states)
            for k, v in d.attrs.items():
                g.attrs[k] = v
            g.attrs["num_samples"] = int(d.actions.shape[0])
            total += int(d.actions.shape[0])
        data.attrs["total"] = total
        data.attrs["env_args"] = json.dumps(dict(env_args))
        if provenance:
            data.attrs["actsync_provenance"] = json.dumps(
                {"tool": "actsync_ros", "version": __version__, **provenance})
        names = [f"demo_{i}" for i in range(len(demos))]
        order = np.random.default_rng(seed).permutation(len(names))
        n_valid = int(round(valid_frac * len(names))) if len(names) > 1 else 0
        valid = sorted((names[j] for j in order[:n_valid]), key=lambda n: int(n[5:]))
        train = [n for n in names if n not in set(valid)]
        f.create_dataset("mask/train", data=np.array(train, dtype="S"))
        f.create_dataset("mask/valid", data=np.array(valid, dtype="S"))
