"""The pieces every LeRobot writer makes: parquet tables and text files (a failed write is one
`WriterError`), per-episode and global statistics, JSONL metadata rows, linked videos."""
from __future__ import annotations

import json
import os
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import ReaderError, WriterError
from .lerobot import arrow

__all__ = ["episode_stats", "LEROBOT_VERSIONS"]

LEROBOT_VERSIONS = ("v2.1", "v3.0")
_STAT_KEYS = ("min", "max", "mean", "std", "count")


def _write_parquet(table: Any, path: Path) -> None:
    arrow()
    import pyarrow.parquet as pq

    from .interrupt import raise_if_interrupted

    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        pq.write_table(table, path)
    except OSError as err:
        raise WriterError(f"{path}: cannot write ({err})") from err
    raise_if_interrupted()


def _write_text(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        path.write_text(text)
    except OSError as err:
        raise WriterError(f"{path}: cannot write ({err.strerror})") from err


def _values(table: Any, name: str) -> NDArray[np.float64] | None:
    """A numeric column as a (rows, d) float array, or None when it is not numeric."""
    pa = arrow()

    col = table.column(name)
    t = col.type
    if pa.types.is_integer(t) or pa.types.is_floating(t) or pa.types.is_boolean(t):
        return np.asarray(col.to_numpy(zero_copy_only=False), dtype=np.float64).reshape(-1, 1)
    if (pa.types.is_list(t) or pa.types.is_large_list(t) or pa.types.is_fixed_size_list(t)) \
            and (pa.types.is_integer(t.value_type) or pa.types.is_floating(t.value_type)):
        arr = col.combine_chunks()
        flat = np.asarray(arr.flatten().to_numpy(zero_copy_only=False), dtype=np.float64)
        n = len(arr)
        if n == 0 or flat.size % n:
            return None
        return flat.reshape(n, -1)
    return None


def _stat(v: NDArray[np.float64], key: str) -> list[float] | None:
    if key == "count":
        return [int(v.shape[0])]
    if v.shape[0] == 0:
        return None
    with np.errstate(all="ignore"):  # inf or huge values give inf/NaN stats, not warnings
        if key in ("min", "max", "mean", "std"):
            return [float(x) for x in getattr(np, key)(v, axis=0)]
        if key.startswith("q") and key[1:].isdigit() and int(key[1:]) <= 100:
            return [float(x) for x in np.quantile(v, int(key[1:]) / 100.0, axis=0)]
    return None


def episode_stats(table: Any, features: Mapping[str, Any],
                  template: Mapping[str, Any] | None = None) -> dict[str, dict[str, Any]]:
    """Per-feature stats of one episode's rows for every numeric feature; a ``template``
    (the source's stats) says which stats exist and keeps those that cannot be recomputed
    here (image and video stats)."""
    out: dict[str, dict[str, Any]] = {}
    names = set(table.column_names)
    template = template if isinstance(template, Mapping) else None
    for f in features:
        raw = template.get(f) if template else None
        old = dict(raw) if isinstance(raw, Mapping) else {}
        v = _values(table, f) if f in names else None
        if v is None:
            if old:
                out[f] = old
            continue
        keys = list(old) if old else list(_STAT_KEYS)
        new: dict[str, Any] = {}
        for k in keys:
            s = _stat(v, k)
            new[k] = s if s is not None else old.get(k)
        out[f] = new
    return out


def _link_tree(src: Path, dst: Path) -> None:
    """Hard-link every file of ``src`` under ``dst`` (copy where links are not possible)."""
    for dirpath, _, files in os.walk(src):
        rel = Path(dirpath).relative_to(src)
        (dst / rel).mkdir(parents=True, exist_ok=True)
        for name in files:
            a, b = Path(dirpath) / name, dst / rel / name
            try:
                os.link(a, b)
            except OSError:
                try:
                    shutil.copy2(a, b)
                except OSError as err:
                    raise WriterError(f"{b}: cannot copy video ({err.strerror})") from err


def _copy_file(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        shutil.copy2(src, dst)
    except OSError as err:
        raise WriterError(f"{dst}: cannot copy ({err.strerror})") from err


def _jsonl(path: Path) -> list[dict[str, Any]]:
    from .lerobot_meta import meta_text

    rows = []
    for n, line in enumerate(meta_text(path, "LeRobot metadata").splitlines(), 1):
        if line.strip():
            try:
                row = json.loads(line)
            except json.JSONDecodeError as err:
                raise ReaderError(f"{path}: line {n} is not valid JSON ({err.msg})") from err
            if not isinstance(row, dict):
                raise ReaderError(f"{path}: line {n} is not a JSON object")
            rows.append(row)
    return rows


def _global_stats(tables: Sequence[Any], features: Mapping[str, Any],
                  template: Mapping[str, Any] | None) -> dict[str, Any]:
    pa = arrow()

    if not tables:
        return dict(template or {})
    return episode_stats(pa.concat_tables(tables), features, template)
