"""Reading RoboMimic HDF5, and the structure checks shared with raw robosuite demos.

Every object the readers touch is checked before use, one small function per level (file,
``data`` group, demo names, masks, ``env_args``, demo, array), so a damaged or malformed file is
a `ReaderError` naming the object and what was expected, never an h5py or numpy exception.
h5py reports a damaged file with OSError, RuntimeError, KeyError, ValueError or TypeError,
depending on which HDF5 call met it; those are caught only around the h5py calls themselves.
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

__all__ = ["DEFAULT_STATE_KEYS", "open_hdf5", "demo_names", "is_robomimic", "is_raw_robosuite",
           "read_robomimic", "robomimic_header", "MIN_STEPS", "period_from_env_args",
           "control_period", "member", "has_member", "members", "numeric_array", "read_attr",
           "attr_text", "json_attr", "check_masks", "check_tree", "file_header"]

DEFAULT_STATE_KEYS = ("robot0_eef_pos",)
#: the fewest steps a demo may hold: one step has no state change after it
MIN_STEPS = 2
_DEMO = re.compile(r"^demo_([0-9]{1,18})$")
#: what h5py raises when the HDF5 library meets a damaged or unsupported object
_H5_ERRORS = (OSError, RuntimeError, KeyError, ValueError, TypeError)
#: an array may claim at most this many bytes beyond 1000x the file's size (a damaged header
#: can claim terabytes; real datasets compress far less than 1000x)
_SLACK_BYTES = 64 << 20


def _why(err: BaseException) -> str:
    text = str(err).splitlines()[0] if str(err) else ""
    return f"{type(err).__name__}: {text}"[:160] if text else type(err).__name__


def open_hdf5(path: Path) -> h5py.File:
    """Open an HDF5 file for reading; only regular files (a FIFO or device would block)."""
    path = Path(path)
    if not path.exists():
        raise ReaderError(f"{path}: no such file")
    if path.is_dir():
        raise ReaderError(f"{path}: is a directory, not an HDF5 file")
    if not path.is_file():
        raise ReaderError(f"{path}: not a regular file (a FIFO or device?); give an HDF5 file")
    try:
        return h5py.File(path, "r")
    except _H5_ERRORS as err:
        raise ReaderError(f"{path}: not a readable HDF5 file ({_why(err)})") from err


# --- one object -------------------------------------------------------------------------------

def members(group: h5py.Group, where: str) -> list[str]:
    """The names in a group."""
    try:
        return list(group.keys())
    except _H5_ERRORS as err:
        raise ReaderError(f"{where}: cannot list its members ({_why(err)}); the file is "
                          f"damaged") from err


def has_member(group: h5py.Group, name: str, where: str) -> bool:
    """Whether ``group`` holds a link called ``name`` (even a dangling one)."""
    try:
        return group.get(name, getlink=True) is not None
    except _H5_ERRORS as err:
        raise ReaderError(f"{where}/{name}: cannot read the link ({_why(err)}); the file is "
                          f"damaged") from err


def _kind(obj: object) -> str:
    if isinstance(obj, h5py.Group):
        return "group"
    if isinstance(obj, h5py.Dataset):
        return "dataset"
    return "named datatype" if isinstance(obj, h5py.Datatype) else type(obj).__name__


def member(group: h5py.Group, name: str, kind: str, where: str) -> Any:
    """``group[name]``, checked to exist and to be a ``kind`` ("group" or "dataset"). External
    links are refused (only the named file is read); a dangling soft link is an error."""
    path = f"{where}/{name}"
    obj = _open(group, name, path, kind)
    want = h5py.Group if kind == "group" else h5py.Dataset
    if not isinstance(obj, want):
        raise ReaderError(f"{path}: is a {_kind(obj)}, expected a {kind}")
    return obj


def _open(group: h5py.Group, name: str, path: str, kind: str = "group or dataset") -> Any:
    """The object a link names, after refusing external and dangling links."""
    try:
        link = group.get(name, getlink=True)
    except _H5_ERRORS as err:
        raise ReaderError(f"{path}: cannot read the link ({_why(err)}); the file is "
                          f"damaged") from err
    if link is None:
        raise ReaderError(f"{path}: missing (expected a {kind})")
    if isinstance(link, h5py.ExternalLink):
        raise ReaderError(f"{path}: is an external link to {link.filename}; only the named "
                          f"file is read (copy the data in, e.g. with h5copy)")
    try:
        obj = group[name]
    except _H5_ERRORS as err:
        if isinstance(link, h5py.SoftLink):
            raise ReaderError(f"{path}: dangling soft link to {link.path}") from err
        raise ReaderError(f"{path}: cannot be opened ({_why(err)}); the file is "
                          f"damaged") from err
    if obj is None:  # h5py's answer for a link it cannot resolve
        raise ReaderError(f"{path}: link cannot be resolved; the file is damaged")
    return obj


def check_tree(f: h5py.File, where: str) -> None:
    """Every link in the file resolves inside it (no external link, no dangling soft link, no
    object that cannot be opened) and no group contains itself through a link. What a writer
    that copies the whole file needs to know before it starts (the audit reads only some
    objects)."""
    open_now: set[int] = set()   # groups on the current path
    done: set[int] = set()       # groups fully checked (a hard link may reach one twice)

    def visit(group: h5py.Group, path: str) -> None:
        key = hash(group.id)
        open_now.add(key)
        _check_attrs(group, f"{where}: {path or '/'}")
        for name in members(group, f"{where}: {path or '/'}"):
            child_path = f"{path}/{name}".lstrip("/")
            obj = _open(group, name, f"{where}: {child_path}")
            if not isinstance(obj, h5py.Group):
                _check_attrs(obj, f"{where}: {child_path}")
                continue
            child = hash(obj.id)
            if child in open_now:
                raise ReaderError(f"{where}: {child_path}: links back to a group that "
                                  f"contains it (a cycle); the file cannot be copied")
            if child not in done:
                if child_path.count("/") > 64:
                    raise ReaderError(f"{where}: {child_path}: groups nested too deeply")
                visit(obj, child_path)
        open_now.discard(key)
        done.add(key)

    visit(f, "")


def _dtype(ds: h5py.Dataset, path: str) -> np.dtype[Any]:
    try:
        dt: np.dtype[Any] = ds.dtype
        return dt
    except _H5_ERRORS as err:
        raise ReaderError(f"{path}: unsupported or damaged datatype ({_why(err)})") from err


def _shape(ds: h5py.Dataset, path: str) -> tuple[int, ...]:
    try:
        shape = ds.shape
    except _H5_ERRORS as err:
        raise ReaderError(f"{path}: damaged dataspace ({_why(err)})") from err
    if shape is None:
        raise ReaderError(f"{path}: has an empty dataspace (no values at all)")
    return tuple(int(n) for n in shape)


def _type_name(dt: np.dtype[Any]) -> str:
    if dt.names is not None:
        return "compound records"
    if h5py.check_string_dtype(dt) is not None:
        info = h5py.check_string_dtype(dt)
        return ("variable-length strings" if info is not None and info.length is None
                else "fixed-length strings")
    if dt.kind == "O":
        return "variable-length or reference values"
    return {"c": "complex numbers", "V": "opaque or array-typed values", "S": "byte strings",
            "U": "strings", "M": "dates", "m": "time deltas"}.get(dt.kind, f"{dt} values")


def _read(ds: h5py.Dataset, path: str, nbytes: int) -> Any:
    limit = _SLACK_BYTES + 1000 * _file_size(ds)
    if nbytes > limit:
        raise ReaderError(f"{path}: claims {nbytes} bytes of values, far more than the file "
                          f"holds; the file is damaged")
    try:
        return ds[()]
    except _H5_ERRORS as err:
        raise ReaderError(f"{path}: cannot read its values ({_why(err)}); the file is "
                          f"damaged") from err


def _file_size(obj: h5py.HLObject) -> int:
    try:
        return int(Path(obj.file.filename).stat().st_size)
    except (OSError, ValueError):
        return 0


def numeric_array(ds: h5py.Dataset, path: str, ndim: tuple[int, ...] = (1, 2, 3, 4)
                  ) -> NDArray[np.float64]:
    """The values of a dataset of numbers (integers, floats, booleans) as float64, with one of
    the allowed numbers of dimensions. Strings, compound, opaque and scalar data are refused."""
    dt = _dtype(ds, path)
    if dt.names is not None or dt.kind not in "biuf":
        raise ReaderError(f"{path}: holds {_type_name(dt)}, expected numbers")
    shape = _shape(ds, path)
    if len(shape) not in ndim:
        what = "a scalar" if not shape else f"{len(shape)}-D, shape {shape}"
        raise ReaderError(f"{path}: is {what}; expected "
                          + " or ".join(f"{n}-D" for n in ndim) + " (one row per step)")
    raw = _read(ds, path, math.prod(shape) * dt.itemsize)
    with np.errstate(over="ignore", invalid="ignore"):  # wider floats: inf, refused later
        return np.asarray(raw, dtype=np.float64)


def read_attr(obj: h5py.HLObject, name: str, where: str) -> Any | None:
    """An attribute's value, or None when it is absent."""
    try:
        if name not in obj.attrs:
            return None
        return obj.attrs[name]
    except _H5_ERRORS as err:
        raise ReaderError(f"{where}: attribute {name!r} cannot be read ({_why(err)})") from err


def attr_text(value: Any, where: str) -> str:
    """An attribute that must be text (str, or UTF-8 bytes)."""
    if isinstance(value, np.ndarray) and value.shape in ((), (1,)):
        value = value.reshape(()).item()
    if isinstance(value, bytes):
        try:
            return value.decode("utf-8")
        except UnicodeDecodeError as err:
            raise ReaderError(f"{where}: is not UTF-8 text") from err
    if isinstance(value, str):
        if not _utf8(value):  # h5py keeps undecodable bytes as lone surrogates
            raise ReaderError(f"{where}: is not UTF-8 text")
        return value
    raise ReaderError(f"{where}: expected text, got {type(value).__name__}")


def _utf8(text: str) -> bool:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def _check_attrs(obj: h5py.HLObject, where: str) -> None:
    """Every attribute can be read, and its text is valid UTF-8 (it is copied verbatim)."""
    try:
        names = list(obj.attrs.keys())
    except _H5_ERRORS as err:
        raise ReaderError(f"{where}: attributes cannot be listed ({_why(err)})") from err
    for name in names:
        value = read_attr(obj, name, where)
        texts = (value,) if isinstance(value, str) else (
            value.ravel().tolist() if isinstance(value, np.ndarray) and value.dtype.kind == "O"
            else ())
        if any(isinstance(t, str) and not _utf8(t) for t in texts):
            raise ReaderError(f"{where}: attribute {name!r} is not UTF-8 text")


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
