"""Reading RoboMimic HDF5, and the structure checks shared with raw robosuite demos.

Every object the readers touch is checked before use, one small function per level (file,
``data`` group, demo names, masks, ``env_args``, demo, array; the object checks are in
:mod:`.hdf5_objects`), so a damaged or malformed file is a `ReaderError` naming the object and
what was expected, never an h5py or numpy exception.
"""
from __future__ import annotations

import dataclasses
import json
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from numpy.typing import NDArray

from ..core.corpus import Corpus, Episode
from .errors import ReaderError
from .hdf5_objects import (_dtype, _read, _shape, _type_name, _why, attr_text, check_tree,
                           has_member, member, members, numeric_array, open_hdf5, read_attr)

__all__ = ["DEFAULT_STATE_KEYS", "open_hdf5", "demo_names", "is_robomimic", "is_raw_robosuite",
           "read_robomimic", "robomimic_header", "MIN_STEPS", "period_from_env_args",
           "control_period", "member", "has_member", "members", "numeric_array", "read_attr",
           "attr_text", "json_attr", "check_masks", "check_tree", "file_header"]

DEFAULT_STATE_KEYS = ("robot0_eef_pos",)
#: the fewest steps a demo may hold: one step has no state change after it
MIN_STEPS = 2
_DEMO = re.compile(r"^demo_([0-9]{1,18})$")


# --- levels -----------------------------------------------------------------------------------

def demo_names(group: h5py.Group, where: str = "data") -> list[str]:
    """Demo group names in numeric order (demo_2 before demo_10). Two names with the same
    number (demo_1 and demo_01) are refused: their order would be ambiguous."""
    by_number: dict[int, str] = {}
    for n in members(group, where):
        m = _DEMO.match(n)
        if m is None:
            continue
        i = int(m.group(1))
        if i in by_number:
            a, b = sorted((by_number[i], n))
            raise ReaderError(f"{where}: {a} and {b} are the same demo number, so their order "
                              f"is ambiguous; rename one")
        by_number[i] = n
    return [by_number[i] for i in sorted(by_number)]


def _data_group(f: h5py.File, where: str, what: str) -> h5py.Group:
    if not has_member(f, "data", where):
        raise ReaderError(f"{where}: HDF5 file has no 'data' group (not a {what})")
    group: h5py.Group = member(f, "data", "group", where)
    return group


def _first_demo_kinds(f: h5py.File) -> tuple[str, ...] | None:
    """Names of the members of the first demo group, or None when there is none (the reader
    then says what is wrong)."""
    if not has_member(f, "data", ""):
        return None
    try:
        data = member(f, "data", "group", "")
        names = demo_names(data)
        first = member(data, names[0], "group", "data") if names else None
    except ReaderError:
        return None
    return None if first is None else tuple(members(first, f"data/{names[0]}"))


def is_robomimic(f: h5py.File) -> bool:
    kinds = _first_demo_kinds(f)
    return kinds is not None and "obs" in kinds


def is_raw_robosuite(f: h5py.File) -> bool:
    kinds = _first_demo_kinds(f)
    return (kinds is not None and "obs" not in kinds and "states" in kinds
            and "actions" in kinds)


def check_masks(f: h5py.File, names: Sequence[str], where: str) -> None:
    """``mask/*``: a group of 1-D string datasets that name only demos ``data`` holds."""
    if not has_member(f, "mask", where):
        return
    mask = member(f, "mask", "group", where)
    known = set(names)
    for m in members(mask, f"{where}:mask"):
        path = f"{where}: mask/{m}"
        ds = member(mask, m, "dataset", f"{where}: mask")
        dt = _dtype(ds, path)
        if h5py.check_string_dtype(dt) is None:
            raise ReaderError(f"{path}: holds {_type_name(dt)}, expected demo names (strings)")
        shape = _shape(ds, path)
        if len(shape) != 1:
            raise ReaderError(f"{path}: has shape {shape}, expected a 1-D list of demo names")
        vals = _read(ds, path, shape[0] * max(dt.itemsize, 16))
        listed = []
        for v in np.ravel(vals):
            try:
                listed.append(v.decode("utf-8") if isinstance(v, bytes) else str(v))
            except UnicodeDecodeError as err:
                raise ReaderError(f"{path}: a demo name is not UTF-8 text") from err
        missing = sorted(set(listed) - known)
        if missing:
            more = f" and {len(missing) - 3} more" if len(missing) > 3 else ""
            raise ReaderError(f"{path}: lists demo(s) that data does not hold: "
                              f"{', '.join(missing[:3])}{more}; fix or remove the mask")


def control_period(freq: Any, where: str) -> float:
    """The control period 1/freq of a ``control_freq`` value, which must be a positive finite
    number of Hz (0, negative, NaN, inf, text or booleans are refused, never ignored)."""
    if isinstance(freq, bool) or not isinstance(freq, (int, float)):
        raise ReaderError(f"{where}: control_freq must be a positive number of Hz, got "
                          f"{str(freq)[:40]!r}; fix it or remove it (the period is then "
                          f"unknown)")
    try:
        f = float(freq)
    except OverflowError:  # a JSON integer beyond float range
        f = math.inf
    try:
        period = 1.0 / f if f > 0 else math.nan
    except (OverflowError, ZeroDivisionError):
        period = math.nan
    if not (math.isfinite(f) and f > 0 and math.isfinite(period) and period > 0):
        raise ReaderError(f"{where}: control_freq must be a positive finite number of Hz, got "
                          f"{str(freq)[:40]}; fix it or remove it (the period is then "
                          f"unknown)")
    return period


def json_attr(obj: h5py.HLObject, name: str, where: str) -> dict[str, Any] | None:
    """A text attribute holding a JSON object, or None when the attribute is absent."""
    raw = read_attr(obj, name, where)
    if raw is None:
        return None
    label = f"{where}: attribute {name}"
    text = attr_text(raw, label)
    try:
        doc = json.loads(text)
    except (ValueError, RecursionError) as err:
        raise ReaderError(f"{label} is not valid JSON ({_why(err)})") from err
    if not isinstance(doc, dict):
        raise ReaderError(f"{label} must be a JSON object, got {type(doc).__name__}")
    return doc


def period_from_env_args(data: h5py.Group, where: str) -> float | None:
    """The control period from ``data.attrs["env_args"]["env_kwargs"]["control_freq"]``; None
    when env_args or control_freq is absent. A malformed value is an error."""
    env_args = json_attr(data, "env_args", where)
    if env_args is None:
        return None
    kwargs = env_args.get("env_kwargs", {})
    if not isinstance(kwargs, dict):
        raise ReaderError(f"{where}: env_args env_kwargs must be a JSON object, got "
                          f"{type(kwargs).__name__}")
    if "control_freq" not in kwargs:
        return None
    return control_period(kwargs["control_freq"], f"{where}: env_args")


def _pick_state_keys(obs_keys: Sequence[str], wanted: Sequence[str] | None, where: str
                     ) -> tuple[str, ...]:
    if wanted:
        missing = [k for k in wanted if k not in obs_keys]
        if missing:
            raise ReaderError(f"{where}: unknown state key(s) {', '.join(missing)} "
                              f"(obs has: {', '.join(sorted(obs_keys))})")
        return tuple(wanted)
    for k in DEFAULT_STATE_KEYS:
        if k in obs_keys:
            return (k,)
    eef = sorted(k for k in obs_keys if k.endswith("eef_pos"))
    if eef:
        return (eef[0],)
    raise ReaderError(f"{where}: no end-effector position in obs (has: "
                      f"{', '.join(sorted(obs_keys))}); choose state features with --state-keys")


def _rows(arr: NDArray[np.float64], T: int, path: str, what: str) -> NDArray[np.float64]:
    """A per-step array as (T, d), d >= 1."""
    if arr.shape[0] != T:
        raise ReaderError(f"{path}: has {arr.shape[0]} rows but the demo has {T} actions "
                          f"({what} needs one row per step)")
    out = arr.reshape(T, -1)
    if out.shape[1] == 0:
        raise ReaderError(f"{path}: has 0 columns, expected at least one value per step")
    return out


def _read_feature(obs: h5py.Group, nxt: h5py.Group | None, k: str, T: int, base: str
                  ) -> NDArray[np.float64]:
    """``obs/<k>`` as (T, d), with the final ``next_obs/<k>`` row appended when present."""
    if not has_member(obs, k, f"{base}/obs"):
        raise ReaderError(f"{base} lacks obs/{k}")
    s = _rows(numeric_array(member(obs, k, "dataset", f"{base}/obs"), f"{base}/obs/{k}"),
              T, f"{base}/obs/{k}", "obs")
    if nxt is not None and has_member(nxt, k, f"{base}/next_obs"):
        path = f"{base}/next_obs/{k}"
        n = _rows(numeric_array(member(nxt, k, "dataset", f"{base}/next_obs"), path),
                  T, path, "next_obs")
        if n.shape[1] != s.shape[1]:
            raise ReaderError(f"{path}: has {n.shape[1]} columns but obs/{k} has "
                              f"{s.shape[1]}")
        s = np.concatenate([s, n[-1:]])
    return s


def _read_demo(data: h5py.Group, name: str, keys: Sequence[str], where: str,
               widths: dict[str, int], session: str, optional: Sequence[str] = (),
               absent: set[str] | None = None) -> Episode:
    """One demo: ``actions`` (T, d) with T >= 2 finite rows and d >= 1, ``obs/<key>`` with T
    rows, and ``next_obs/<key>`` (when present) with T rows of the same width. An
    ``optional`` feature this demo cannot give (missing or malformed) is added to
    ``absent`` instead of refusing the file."""
    g = member(data, name, "group", f"{where}: data")
    base = f"{where}: data/{name}"
    if not has_member(g, "actions", base):
        raise ReaderError(f"{base} has no 'actions' dataset")
    acts = numeric_array(member(g, "actions", "dataset", base), f"{base}/actions", ndim=(2,))
    T, d = acts.shape
    if T == 0 or d == 0:
        raise ReaderError(f"{base}/actions has shape {acts.shape}: expected (T, d) with at "
                          f"least one step and one action dimension")
    if T < MIN_STEPS:
        raise ReaderError(f"{base} has {T} step; a demo needs at least {MIN_STEPS} (one step "
                          f"holds no state change to learn from)")
    if not np.isfinite(acts).all():
        raise ReaderError(f"{base}/actions contain NaN or inf values")
    widths.setdefault("actions", d)
    if d != widths["actions"]:
        raise ReaderError(f"{base}/actions has {d} columns, the first demo has "
                          f"{widths['actions']}: demos disagree on the action dimension")
    if not has_member(g, "obs", base):
        raise ReaderError(f"{base} has no 'obs' group")
    obs = member(g, "obs", "group", base)
    nxt = member(g, "next_obs", "group", base) if has_member(g, "next_obs", base) else None
    states = {}
    for k in (*keys, *optional):
        try:
            s = _read_feature(obs, nxt, k, T, base)
            widths.setdefault(k, s.shape[1])
            if s.shape[1] != widths[k]:
                raise ReaderError(f"{base}/obs/{k} has {s.shape[1]} columns, the first demo "
                                  f"has {widths[k]}: demos disagree on the width of {k}")
        except ReaderError:
            if k in keys or absent is None:
                raise
            absent.add(k)
            continue
        states[k] = s
    raw = read_attr(g, "session", base)
    sess = session if raw is None else _session_text(raw, f"{base}: attribute session")
    return Episode(states=states, actions=acts, episode_id=name, session=sess)


def _session_text(raw: Any, where: str) -> str:
    if isinstance(raw, (int, np.integer)) and not isinstance(raw, (bool, np.bool_)):
        return str(int(raw))
    text = attr_text(raw, where)
    if not text.strip():
        raise ReaderError(f"{where}: is empty; name the session or remove the attribute")
    return text


def robomimic_header(path: Path) -> tuple[str | None, tuple[str, ...]]:
    """The text of ``data.attrs["env_args"]`` (None when absent) and the observation names of
    the first demo of a RoboMimic file; `ReaderError` for anything else."""
    path = Path(path)
    where = str(path)
    with open_hdf5(path) as f:
        if not is_robomimic(f):
            raise ReaderError(f"{where}: not a RoboMimic low-dim dataset (no data/demo_N/obs)")
        data = _data_group(f, where, "RoboMimic dataset")
        raw = read_attr(data, "env_args", f"{where}: data")
        env = None if raw is None else attr_text(raw, f"{where}: data attribute env_args")
        name = demo_names(data, f"{where}: data")[0]
        first = member(data, name, "group", f"{where}: data")
        obs = member(first, "obs", "group", f"{where}: data/{name}")
        return env, tuple(members(obs, f"{where}: data/{name}/obs"))


def file_header(f: h5py.File, where: str, state_keys: Sequence[str] | None
                ) -> tuple[h5py.Group, list[str], float | None, tuple[str, ...]]:
    """A RoboMimic file's ``data`` group, demo names, control period and state features
    (the first demo's observations, checked)."""
    data = _data_group(f, where, "RoboMimic dataset")
    names = demo_names(data, f"{where}: data")
    if not names:
        raise ReaderError(f"{where}: 'data' holds no demo_N groups")
    check_masks(f, names, where)
    period = period_from_env_args(data, where)
    first = member(data, names[0], "group", f"{where}: data")
    if not has_member(first, "obs", f"{where}: data/{names[0]}"):
        raise ReaderError(f"{where}: {names[0]} has no 'obs' group; a raw robosuite demo "
                          f"needs forward kinematics (actsync convert it first)")
    obs0 = member(first, "obs", "group", f"{where}: data/{names[0]}")
    keys = _pick_state_keys(members(obs0, f"{where}: data/{names[0]}/obs"), state_keys, where)
    return data, names, period, keys


def read_robomimic(path: Path, state_keys: Sequence[str] | None = None,
                   session: str | None = None, optional: Sequence[str] = ()) -> Corpus:
    """Read a RoboMimic HDF5 file. The session of an episode is its ``session`` attribute when
    present, else ``session`` (default: the file's stem). Raises `ReaderError` for anything
    malformed: wrong kinds, dtypes or shapes, dangling or external links, duplicate demo
    numbers, masks naming missing demos, a control_freq that is not a positive number, a
    demo of one step, NaN or inf actions. ``optional`` observations are read into the
    episodes' states (not the state features) when every demo holds them well formed, and
    left out otherwise, in the same pass over the file."""
    path = Path(path)
    where = str(path)
    with open_hdf5(path) as f:
        data, names, period, keys = file_header(f, where, state_keys)
        default_session = session or path.stem
        widths: dict[str, int] = {}
        extra = [k for k in dict.fromkeys(optional) if k not in keys]
        absent: set[str] = set()
        eps = [_read_demo(data, name, keys, where, widths, default_session, extra, absent)
               for name in names]
    if absent:
        eps = [dataclasses.replace(e, states={k: v for k, v in e.states.items()
                                              if k not in absent}) for e in eps]
    return Corpus(tuple(eps), keys, period, (str(path),))
