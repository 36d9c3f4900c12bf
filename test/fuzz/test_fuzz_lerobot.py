"""Fuzzing the LeRobot reader and writer: malformed ``meta/info.json``, parquet columns of the
wrong type, width or length, episode metadata that disagrees with the data, and byte-level
mutations of the parquet files, through `audit`, `repair` and `convert` on the real command
line (reader name ``lerobot`` in the `make fuzz` tally).

The property is the contract's (test/fuzz/promise.py); through the Python API only the
documented errors may escape.
"""
from __future__ import annotations

import json
import shutil
import tempfile
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from actsync_ros import audit, load
from actsync_ros.core import CoreError
from actsync_ros.io.lerobot_write import write_lerobot
from test.builders import target_episodes

from .promise import check, fuzz_examples, record

NAMES = ["shoulder", "elbow", "hand"]


def _settings(default: int) -> settings:
    return settings(max_examples=fuzz_examples(default), deadline=None, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow, HealthCheck.data_too_large])


@pytest.fixture(scope="module")
def bases(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Small valid datasets in both layouts (5 episodes of 30-40 frames, 3 named joints)."""
    root = tmp_path_factory.mktemp("fuzz_lerobot")
    S, A = target_episodes(5, (30, 40))
    return {v: write_lerobot(root / v, S, A, fps=20, version=v, state_names=NAMES,
                             action_names=NAMES) for v in ("v2.1", "v3.0")}


@contextmanager
def _case_dir() -> Iterator[Path]:
    d = Path(tempfile.mkdtemp(prefix="actsync_fuzz_lr_"))
    try:
        yield d
    finally:
        shutil.rmtree(d, ignore_errors=True)


json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=True)
    | st.text(max_size=12) | st.sampled_from(["v2.1", "v3.0", "v2.0", "float32", "video"]),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner,
                                                                max_size=3),
    max_leaves=8)

INFO_KEYS = ["codebase_version", "fps", "features", "total_episodes", "total_frames",
             "data_path", "chunks_size", "features/action", "features/action/shape",
             "features/action/names", "features/action/dtype", "features/observation.state",
             "features/observation.state/shape", "features/observation.state/names",
             "features/observation.state/dtype", "video_path"]


@st.composite
def info_mutation(draw: st.DrawFn) -> tuple[str, tuple[Any, ...]]:
    op = draw(st.sampled_from(["set", "set", "delete", "bytes", "json"]))
    if op == "bytes":
        return op, (draw(st.binary(max_size=64)),)
    if op == "json":
        return op, (draw(json_values),)
    return op, (draw(st.sampled_from(INFO_KEYS)), draw(json_values))


def _apply_info(root: Path, op: str, args: tuple[Any, ...]) -> None:
    path = root / "meta" / "info.json"
    if op == "bytes":
        path.write_bytes(args[0])
        return
    if op == "json":
        path.write_text(json.dumps(args[0]))
        return
    try:
        info = json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError):
        return
    if not isinstance(info, dict):
        return
    *parents, last = args[0].split("/")
    node: Any = info
    for k in parents:
        node = node.get(k) if isinstance(node, dict) else None
    if not isinstance(node, dict):
        return
    if op == "delete":
        node.pop(last, None)
    else:
        node[last] = args[1]
    path.write_text(json.dumps(info))


TABLE_OPS = ["drop", "rename", "ints", "strings", "wider", "narrower", "nulls", "nan", "inf",
             "huge", "fewer_rows", "more_rows", "episode_index", "scalar", "list_ints",
             "ragged", "empty"]
COLUMNS = ["action", "observation.state", "episode_index", "frame_index", "index", "timestamp",
           "task_index"]


@st.composite
def table_mutation(draw: st.DrawFn) -> tuple[str, str, int]:
    return (draw(st.sampled_from(TABLE_OPS)), draw(st.sampled_from(COLUMNS)),
            draw(st.integers(0, 2**16)))


def _mutate_table(t: pa.Table, op: str, col: str, seed: int) -> pa.Table:
    rng = np.random.default_rng(seed)
    n = t.num_rows
    if col not in t.column_names:
        return t
    i = t.column_names.index(col)
    if op == "drop":
        return t.remove_column(i)
    if op == "rename":
        return t.rename_columns([c if c != col else col + "_x" for c in t.column_names])
    if op == "fewer_rows":
        return t.slice(0, max(n - int(rng.integers(1, 5)), 0))
    if op == "more_rows":
        return pa.concat_tables([t, t.slice(0, int(rng.integers(1, 5)))])
    if op == "empty":
        return t.slice(0, 0)
    if op == "episode_index":
        if "episode_index" not in t.column_names:
            return t
        return t.set_column(t.column_names.index("episode_index"), "episode_index",
                            pa.array(rng.integers(-2, 8, n), type=pa.int64()))
    width = 3
    if op in ("wider", "narrower"):
        width = 5 if op == "wider" else 1
    if op == "ints":
        new = pa.array(rng.integers(0, 5, n))
    elif op == "strings":
        new = pa.array([str(x) for x in range(n)])
    elif op == "scalar":
        new = pa.array(rng.normal(size=n))
    elif op == "list_ints":
        new = pa.array([list(map(int, r)) for r in rng.integers(0, 3, (n, 3))])
    elif op == "ragged":
        new = pa.array([list(rng.normal(size=int(rng.integers(0, 5)))) for _ in range(n)],
                       type=pa.list_(pa.float32()))
    elif op == "nulls":
        vals = [list(rng.normal(size=3)) if rng.random() > 0.3 else None for _ in range(n)]
        new = pa.array(vals, type=pa.list_(pa.float32()))
    else:
        v = rng.normal(size=(n, width))
        if op == "nan" and n:
            v[n // 2, 0] = np.nan
        elif op == "inf" and n:
            v[:, 1 % width] = np.inf
        elif op == "huge":
            v *= 1e300
        new = pa.array(list(v), type=pa.list_(pa.float64()))
    return t.set_column(i, col, new)


META_OPS = ["length", "index", "delete", "garbage", "duplicate", "types"]


@st.composite
def meta_mutation(draw: st.DrawFn) -> tuple[str, int, int]:
    return draw(st.sampled_from(META_OPS)), draw(st.integers(0, 6)), draw(st.integers(-50, 50))


def _apply_meta(root: Path, op: str, row: int, value: int) -> None:
    jl = root / "meta" / "episodes.jsonl"
    if jl.exists():
        lines = jl.read_text().splitlines()
        row = row % max(len(lines), 1)
        try:
            rec = json.loads(lines[row])
        except (IndexError, ValueError):
            return
        if op == "length" and isinstance(rec.get("length"), int):
            rec["length"] = rec["length"] + value
        elif op == "index":
            rec["episode_index"] = value
        elif op == "types":
            rec["length"] = str(value)
        if op == "delete":
            del lines[row]
        elif op == "garbage":
            lines[row] = "{not json"
        elif op == "duplicate":
            lines.append(lines[row])
        else:
            lines[row] = json.dumps(rec)
        jl.write_text("\n".join(lines) + "\n")
        return
    path = sorted((root / "meta" / "episodes").rglob("*.parquet"))[0]
    try:
        t = pq.read_table(path)
    except pa.ArrowException:  # an earlier mutation broke it already
        return
    rows = t.to_pylist()
    row = row % max(len(rows), 1)
    if op == "length" and rows and isinstance(rows[row].get("length"), int):
        rows[row]["length"] += value
    elif op == "index" and rows:
        rows[row]["episode_index"] = value
    elif op == "delete" and rows:
        del rows[row]
    elif op == "duplicate" and rows:
        rows.append(dict(rows[row]))
    if op == "garbage":
        path.write_bytes(b"PAR1\x00garbage")
        return
    if op == "types" and "length" in t.column_names:
        t = t.set_column(t.column_names.index("length"), "length",
                         pa.array([str(x) for x in t.column("length").to_pylist()]))
        pq.write_table(t, path)
        return
    try:
        pq.write_table(pa.Table.from_pylist(rows, schema=t.schema), path)
    except (pa.ArrowException, TypeError):  # an earlier mutation changed the types
        return


COMMANDS = st.sampled_from(["audit", "audit", "audit-json", "audit-target", "repair",
                            "convert", "corrupt"])


def _api(path: Path) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            audit(load(path))
        except CoreError:
            pass


def _run(path: Path, command: str, api: bool) -> None:
    out = path.parent / "out"
    argv: list[str]
    if command == "audit":
        argv = ["audit", str(path)]
    elif command == "audit-json":
        argv = ["audit", str(path), "--json", str(out.with_suffix(".json"))]
        out = out.with_suffix(".json")
    elif command == "audit-target":
        argv = ["audit", str(path), "--action-model", "target", "--max-shift", "3",
                "--expected-shift", "0"]
    elif command == "repair":
        argv = ["repair", str(path), str(out), "--shift", "1", "--force"]
    elif command == "corrupt":
        argv = ["corrupt", str(path), str(out), "--shift", "-2"]
    else:
        out = out.with_suffix(".hdf5")
        argv = ["convert", str(path), "-o", str(out)]
    outcome = record("lerobot", check(argv, reads=[path], writes=[out]))
    assert not outcome.broken, str(outcome)
    if api:
        _api(path)


def _data_files(root: Path) -> list[Path]:
    return sorted((root / "data").rglob("*.parquet"))


@_settings(40)
@given(version=st.sampled_from(["v2.1", "v3.0"]),
       muts=st.lists(info_mutation(), min_size=1, max_size=3), command=COMMANDS,
       api=st.booleans())
def test_fuzz_lerobot_info(bases: dict[str, Path], version: str,
                           muts: list[tuple[str, tuple[Any, ...]]], command: str,
                           api: bool) -> None:
    with _case_dir() as d:
        root = d / "ds"
        shutil.copytree(bases[version], root)
        for op, args in muts:
            _apply_info(root, op, args)
        _run(root, command, api)


@_settings(50)
@given(version=st.sampled_from(["v2.1", "v3.0"]),
       muts=st.lists(table_mutation(), min_size=1, max_size=3), which=st.integers(0, 10),
       meta=st.lists(meta_mutation(), max_size=2), command=COMMANDS, api=st.booleans())
def test_fuzz_lerobot_tables_and_episode_metadata(
        bases: dict[str, Path], version: str, muts: list[tuple[str, str, int]], which: int,
        meta: list[tuple[str, int, int]], command: str, api: bool) -> None:
    with _case_dir() as d:
        root = d / "ds"
        shutil.copytree(bases[version], root)
        files = _data_files(root)
        path = files[which % len(files)]
        t = pq.read_table(path)
        for op, col, seed in muts:
            t = _mutate_table(t, op, col, seed)
        pq.write_table(t, path)
        for op, row, value in meta:
            _apply_meta(root, op, row, value)
        _run(root, command, api)


@st.composite
def byte_edits(draw: st.DrawFn, size: int) -> list[tuple[str, int, int, bytes]]:
    edits = []
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["flip", "flip", "zero", "random", "truncate", "insert",
                                     "delete"]))
        # parquet keeps its footer (schema, row groups) at the end: aim there half the time
        off = (draw(st.integers(max(size - 600, 0), size - 1)) if draw(st.booleans())
               else draw(st.integers(0, size - 1)))
        n = draw(st.integers(1, 32))
        edits.append((kind, off, n, draw(st.binary(min_size=n, max_size=n))))
    return edits


def _mutate_bytes(data: bytearray, edits: list[tuple[str, int, int, bytes]]) -> bytearray:
    for kind, off, n, payload in edits:
        off = min(off, max(len(data) - 1, 0))
        if kind == "flip" and data:
            data[off] ^= 1 << (payload[0] % 8)
        elif kind == "zero":
            data[off:off + n] = bytes(len(data[off:off + n]))
        elif kind == "random":
            data[off:off + n] = payload[:len(data[off:off + n])]
        elif kind == "truncate":
            del data[off:]
        elif kind == "insert":
            data[off:off] = payload
        elif kind == "delete":
            del data[off:off + n]
    return data


@_settings(50)
@given(version=st.sampled_from(["v2.1", "v3.0"]), which=st.integers(0, 10),
       meta_file=st.booleans(), data=st.data(), command=COMMANDS, api=st.booleans())
def test_fuzz_lerobot_parquet_bytes(bases: dict[str, Path], version: str, which: int,
                                    meta_file: bool, data: st.DataObject, command: str,
                                    api: bool) -> None:
    with _case_dir() as d:
        root = d / "ds"
        shutil.copytree(bases[version], root)
        files = _data_files(root)
        if meta_file and version == "v3.0":
            files = sorted((root / "meta").rglob("*.parquet"))
        path = files[which % len(files)]
        raw = bytearray(path.read_bytes())
        path.write_bytes(bytes(_mutate_bytes(raw, data.draw(byte_edits(len(raw))))))
        _run(root, command, api)
