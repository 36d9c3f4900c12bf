"""Fuzzing the HDF5 readers: malformed RoboMimic files, malformed raw robosuite demo.hdf5, and
byte-level mutations of valid small files, each audited through the real command line.

The property is the contract's (test/fuzz/promise.py): exit 0, 2 or 3 only, one stderr line on
exit 2, no traceback, no warning, the input unchanged, no output unless the command succeeded.
Some cases also go through the Python API, where only the documented errors may escape.
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from actsync_ros import audit, load
from actsync_ros.core import CoreError, Corpus, Episode
from actsync_ros.core.synthetic import synthetic_corpus
from actsync_ros.io import demos_from_corpus, write_demos
from test.builders import write_raw_robosuite

from .promise import check, fuzz_examples, mutate_bytes, record

ENV_ARGS = {"env_name": "Lift", "type": 1, "env_kwargs": {"control_freq": 20}}
EEF = "robot0_eef_pos"
N_DEMOS = 5


def _settings(default: int, share: float = 1.0) -> settings:
    """``default`` examples, or ``share`` of ACTSYNC_FUZZ_EXAMPLES when that is set (a reader
    fuzzed by two properties still gets at least that many cases in all)."""
    n = default if "ACTSYNC_FUZZ_EXAMPLES" not in os.environ else \
        max(1, int(round(fuzz_examples(default) * share)))
    return settings(max_examples=n, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow, HealthCheck.data_too_large])


@pytest.fixture(scope="module")
def bases(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The valid files every case starts from: a RoboMimic file with all state features, a
    compact one (end-effector position only) for byte mutations, and a tiny raw robosuite one."""
    root = tmp_path_factory.mktemp("fuzz_bases")
    full = synthetic_corpus(N_DEMOS, seed=1, min_len=20, max_len=28)
    write_demos(root / "full.hdf5", demos_from_corpus(full), ENV_ARGS)
    eps = [Episode({EEF: e.states[EEF]}, e.actions, e.episode_id) for e in full.episodes[:4]]
    compact = Corpus(tuple(eps), (EEF,))
    write_demos(root / "compact.hdf5", demos_from_corpus(compact), ENV_ARGS)
    write_raw_robosuite(root / "raw.hdf5", T=24)
    return {"full": root / "full.hdf5", "compact": root / "compact.hdf5",
            "raw": root / "raw.hdf5"}


@contextmanager
def _case_dir() -> Iterator[Path]:
    d = Path(tempfile.mkdtemp(prefix="actsync_fuzz_"))
    try:
        yield d
    finally:
        shutil.rmtree(d, ignore_errors=True)


# --- values -----------------------------------------------------------------------------------

def _value(kind: str, rows: int, width: int, rng: np.random.Generator) -> Any:
    """A replacement dataset value of the given malformed (or valid but odd) kind."""
    if kind == "strings":
        return np.full((rows, width), b"x1")
    if kind == "vlen":
        return np.array([str(i) for i in range(max(rows, 1))], dtype=object)
    if kind == "compound":
        return np.zeros(rows, dtype=[("x", "f8"), ("y", "i4")])
    if kind == "complex":
        return np.ones((rows, width), dtype=np.complex128)
    if kind == "opaque":
        return np.zeros(rows, dtype="V8")
    if kind == "scalar":
        return np.float64(1.0)
    if kind == "empty":
        return h5py.Empty("f8")
    if kind == "zero_rows":
        return np.zeros((0, width))
    if kind == "zero_cols":
        return np.zeros((rows, 0))
    if kind == "1d":
        return rng.normal(size=rows)
    if kind == "3d":
        return rng.normal(size=(rows, width, 2))
    if kind == "fewer_rows":
        return rng.normal(size=(max(rows - 3, 0), width))
    if kind == "more_rows":
        return rng.normal(size=(rows + 5, width))
    if kind == "wider":
        return rng.normal(size=(rows, width + 2))
    if kind == "huge":
        return rng.normal(size=(rows, width)) * 1e300
    if kind == "tiny":
        return rng.normal(size=(rows, width)) * 1e-310
    if kind == "nan":
        out = rng.normal(size=(rows, width))
        out[rows // 2:rows // 2 + 1] = np.nan
        return out
    if kind == "inf":
        return np.full((rows, width), np.inf)
    if kind == "ints":
        return rng.integers(-5, 5, size=(rows, width))
    if kind == "bool":
        return rng.integers(0, 2, size=(rows, width)).astype(bool)
    if kind == "f16":
        return rng.normal(size=(rows, width)).astype(np.float16)
    if kind == "constant":
        return np.ones((rows, width))
    raise AssertionError(kind)


VALUE_KINDS = ["strings", "vlen", "compound", "complex", "opaque", "scalar", "empty",
               "zero_rows", "zero_cols", "1d", "3d", "fewer_rows", "more_rows", "wider", "huge",
               "tiny", "nan", "inf", "ints", "bool", "f16", "constant"]

json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10**30, 10**30)
    | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner,
                                                                max_size=3),
    max_leaves=6)

freq_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**400, 10**400),
    st.booleans(), st.none(), st.text(max_size=6), st.lists(st.integers(), max_size=2),
    st.just(20), st.just(1e-320), st.just(1e308))


def _env_args_text(draw: st.DrawFn) -> str | bytes | Any:
    kind = draw(st.sampled_from(["freq", "json", "text", "bytes", "nonstring", "deep"]))
    if kind == "freq":
        env: Any = {"env_name": "Lift", "env_kwargs": {"control_freq": draw(freq_values)}}
        return json.dumps(env, allow_nan=True)
    if kind == "json":
        return json.dumps(draw(json_values), allow_nan=True)
    if kind == "text":
        return draw(st.text(max_size=30))
    if kind == "bytes":
        return np.void(draw(st.binary(min_size=1, max_size=30)))
    if kind == "nonstring":
        return draw(st.sampled_from([np.arange(3), np.float64(2.0), np.int64(7)]))
    return "[" * draw(st.integers(10, 100_000))


# --- RoboMimic structure mutations ------------------------------------------------------------

DEMO_PATHS = ["actions", "obs", f"obs/{EEF}", "obs/robot0_gripper_qpos", "next_obs",
              f"next_obs/{EEF}", "rewards", "dones"]


@st.composite
def robomimic_mutation(draw: st.DrawFn) -> tuple[str, tuple[Any, ...]]:
    demo = f"data/demo_{draw(st.integers(0, N_DEMOS - 1))}"
    target = draw(st.sampled_from([demo, *(f"{demo}/{p}" for p in DEMO_PATHS), "data",
                                   "mask", "mask/train", "mask/valid"]))
    op = draw(st.sampled_from(["value", "value", "value", "group", "dataset", "delete",
                               "soft", "external", "copy_demo", "rename_demo", "attr", "mask",
                               "session"]))
    if op == "value":
        return op, (target, draw(st.sampled_from(VALUE_KINDS)))
    if op == "soft":
        dest = draw(st.sampled_from(["/nowhere", f"/{demo}/actions", f"/{demo}", "/data",
                                     f"/{target}"]))
        return op, (target, dest)
    if op == "copy_demo":
        name = draw(st.sampled_from(["demo_01", "demo_001", "demo_4", "demo_99", "demo_x",
                                     "demo_", "demo_-1", "demo_\u0661", "demo_" + "9" * 30]))
        return op, (demo, name)
    if op == "rename_demo":
        return op, (demo, draw(st.sampled_from(["demo_00", "demo_7", "Demo_1", "demo_1 "])))
    if op == "attr":
        return op, ("data", "env_args", _env_args_text(draw))
    if op == "mask":
        names = draw(st.lists(st.sampled_from([b"demo_0", b"demo_1", b"demo_99", b"\xff\xfe",
                                               b"", b"data"]), max_size=4))
        return op, (draw(st.sampled_from(["train", "valid", "new"])), names)
    if op == "session":
        value = draw(st.sampled_from([np.int64(3), b"\xff", "", "s1", np.arange(2),
                                      np.float64(1.5), "a" * 300]))
        return op, (demo, value)
    return op, (target,)


def _apply(f: h5py.File, op: str, args: tuple[Any, ...], rng: np.random.Generator) -> None:
    """One mutation; a mutation that does not apply to the current file is skipped."""
    try:
        _apply_one(f, op, args, rng)
    except (KeyError, ValueError, TypeError, OSError, RuntimeError):
        pass  # e.g. the target was deleted by an earlier mutation


def _apply_one(f: h5py.File, op: str, args: tuple[Any, ...], rng: np.random.Generator) -> None:
    if op in ("value", "group", "dataset", "delete", "soft", "external"):
        target = args[0]
        rows, width = 10, 3
        old = f.get(target)
        if isinstance(old, h5py.Dataset) and old.shape:
            rows = old.shape[0]
            width = int(np.prod(old.shape[1:])) if len(old.shape) > 1 else 1
        if target in f or f.get(target, getlink=True) is not None:
            del f[target]
        if op == "value":
            f.create_dataset(target, data=_value(args[1], rows, width, rng))
        elif op == "group":
            f.create_group(target).create_group("inner")
        elif op == "dataset":
            f.create_dataset(target, data=np.arange(6.0))
        elif op == "soft":
            f[target] = h5py.SoftLink(args[1])
        elif op == "external":
            f[target] = h5py.ExternalLink("missing_file.h5", "/data")
    elif op == "copy_demo":
        f.copy(f[args[0]], f["data"], name=args[1])
    elif op == "rename_demo":
        f.move(args[0], f"data/{args[1]}")
    elif op == "attr":
        f[args[0]].attrs[args[1]] = args[2]
    elif op == "mask":
        name = f"mask/{args[0]}"
        if name in f:
            del f[name]
        f.create_dataset(name, data=np.array(args[1], dtype="S"))
    elif op == "session":
        f[args[0]].attrs["session"] = args[1]


def _api(path: Path) -> None:
    """Through the Python API only documented errors may escape, and no warning."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            audit(load(path))
        except CoreError:
            pass


EXTRA_ARGS = st.sampled_from([[], [], ["--json", "-"], ["--max-shift", "3"],
                              ["--state-keys", f"{EEF},robot0_gripper_qpos"],
                              ["--state-keys", "nope"], ["--estimator", "correlation"],
                              ["--json", "{out}"], ["repair", "--shift", "1", "--force"],
                              ["corrupt", "--shift", "-2"], ["repair"]])


def _run(reader: str, path: Path, extra: list[str], api: bool) -> None:
    out_json = path.with_name("report.json")
    out_h5 = path.with_name("out.hdf5")
    if extra[:1] in (["repair"], ["corrupt"]):  # the writers read the same malformed file
        argv = [extra[0], str(path), str(out_h5), *extra[1:]]
    else:
        argv = ["audit", str(path), *(a.replace("{out}", str(out_json)) for a in extra)]
    outcome = record(reader, check(argv, reads=[path], writes=[out_json, out_h5]))
    assert not outcome.broken, str(outcome)
    # the API on the same file; a raw file the command line accepted is not replayed twice
    if api and (reader != "robosuite-raw" or outcome.code != 0):
        _api(path)


@_settings(100)
@given(muts=st.lists(robomimic_mutation(), min_size=1, max_size=4), extra=EXTRA_ARGS,
       api=st.booleans(), seed=st.integers(0, 2**16))
def test_fuzz_robomimic_structure(bases: dict[str, Path], muts: list[tuple[str, tuple[Any, ...]]],
                                  extra: list[str], api: bool, seed: int) -> None:
    rng = np.random.default_rng(seed)
    with _case_dir() as d:
        path = d / "demo.hdf5"
        shutil.copyfile(bases["full"], path)
        with h5py.File(path, "a") as f:
            for op, args in muts:
                _apply(f, op, args, rng)
        _run("robomimic", path, extra, api)


# --- byte-level mutations ---------------------------------------------------------------------

@st.composite
def byte_edits(draw: st.DrawFn, size: int) -> list[tuple[str, int, int, bytes]]:
    edits = []
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["flip", "flip", "zero", "ones", "random", "truncate",
                                     "insert", "delete"]))
        # half the edits land in the first 4 KiB, where the superblock and object headers are
        hi = 4095 if draw(st.booleans()) else size - 1
        off = draw(st.integers(0, min(hi, size - 1)))
        n = draw(st.integers(1, 64))
        edits.append((kind, off, n, draw(st.binary(min_size=n, max_size=n))))
    return edits


def _byte_case(reader: str, base: Path, edits: list[tuple[str, int, int, bytes]],
               extra: list[str], api: bool) -> None:
    with _case_dir() as d:
        path = d / "demo.hdf5"
        path.write_bytes(bytes(mutate_bytes(bytearray(base.read_bytes()), edits)))
        _run(reader, path, extra, api)


@_settings(100)
@given(data=st.data(), extra=EXTRA_ARGS, api=st.booleans())
def test_fuzz_robomimic_bytes(bases: dict[str, Path], data: st.DataObject, extra: list[str],
                              api: bool) -> None:
    size = bases["compact"].stat().st_size
    _byte_case("robomimic", bases["compact"], data.draw(byte_edits(size)), extra, api)


# --- raw robosuite demo.hdf5 ------------------------------------------------------------------

RAW_PATHS = ["data/demo_1", "data/demo_1/states", "data/demo_1/actions", "data"]


@st.composite
def raw_mutation(draw: st.DrawFn) -> tuple[str, tuple[Any, ...]]:
    target = draw(st.sampled_from(RAW_PATHS))
    op = draw(st.sampled_from(["value", "value", "value", "group", "dataset", "delete",
                               "soft", "external", "copy_demo", "raw_attr", "raw_attr"]))
    if op == "value":
        return op, (target, draw(st.sampled_from(VALUE_KINDS)))
    if op == "soft":
        return op, (target, draw(st.sampled_from(["/nowhere", "/data/demo_1/actions",
                                                  "/data/demo_1"])))
    if op == "copy_demo":
        return op, ("data/demo_1", draw(st.sampled_from(["demo_01", "demo_2", "demo_x"])))
    if op == "raw_attr":
        obj, name = draw(st.sampled_from([("data", "env"), ("data", "env_info"),
                                          ("data/demo_1", "model_file")]))
        value = draw(st.one_of(
            st.just(None),  # delete the attribute
            st.text(max_size=12), st.sampled_from([np.arange(3), np.int64(4), b"\xff\xfe",
                                                   "Lift", "NoSuchEnv", "Lift\nx"]),
            st.builds(lambda v: json.dumps({"control_freq": v}, allow_nan=True), freq_values),
            st.builds(lambda v: json.dumps(v, allow_nan=True), json_values)))
        return op, (obj, name, value)
    return op, (target,)


def _apply_raw(f: h5py.File, op: str, args: tuple[Any, ...], rng: np.random.Generator) -> None:
    if op != "raw_attr":
        _apply(f, op, args, rng)
        return
    obj, name, value = args
    try:
        if value is None:
            if name in f[obj].attrs:
                del f[obj].attrs[name]
        else:
            f[obj].attrs[name] = value
    except (KeyError, ValueError, TypeError, OSError, RuntimeError):
        pass


@_settings(40)
@given(muts=st.lists(raw_mutation(), min_size=1, max_size=3), api=st.booleans(),
       seed=st.integers(0, 2**16))
def test_fuzz_raw_robosuite_structure(bases: dict[str, Path],
                                      muts: list[tuple[str, tuple[Any, ...]]], api: bool,
                                      seed: int) -> None:
    rng = np.random.default_rng(seed)
    with _case_dir() as d:
        path = d / "demo.hdf5"
        shutil.copyfile(bases["raw"], path)
        with h5py.File(path, "a") as f:
            for op, args in muts:
                _apply_raw(f, op, args, rng)
        _run("robosuite-raw", path, [], api)


@_settings(12, share=0.25)
@given(data=st.data(), api=st.booleans())
def test_fuzz_raw_robosuite_bytes(bases: dict[str, Path], data: st.DataObject, api: bool
                                  ) -> None:
    base = bases["raw"]
    size = base.stat().st_size
    _byte_case("robosuite-raw", base, data.draw(byte_edits(size)), [], api)


def test_valid_bases_pass_the_promise(bases: dict[str, Path]) -> None:
    for name in ("full", "compact", "raw"):
        outcome = check(["audit", str(bases[name])], reads=[bases[name]])
        assert outcome.code == 0 and not outcome.broken, str(outcome)

