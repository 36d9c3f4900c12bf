"""Writing LeRobot datasets: relabelled copies (repair, corrupt) and new datasets from arrays.

A relabelled copy keeps the source's version and layout. Per episode, the steps whose label
source t + offset lies inside the episode are kept; the action column takes a_{t+offset},
every other column the kept rows, so ``timestamp`` values stay those of the original frames
and videos still line up (LeRobot seeks ``from_timestamp + timestamp`` in v3.0 and
``timestamp`` in v2.x; both stay valid, so v3.0's ``videos/*/from_timestamp`` is kept and
``to_timestamp`` is narrowed to the last kept frame). ``frame_index`` and ``index`` are
renumbered; lengths, ``dataset_from_index``/``dataset_to_index``, totals, per-episode stats and
``meta/stats.json`` are recomputed; videos are hard-linked (copied across file systems), never
re-encoded; ``meta/info.json`` gets ``actsync_provenance``. The dataset is built in a hidden
sibling directory and renamed into place, so an interrupted run leaves nothing behind.
"""
from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.repair import relabel_indices
from .atomic import atomic_output
from .errors import ReaderError, WriterError
from .lerobot import (DEFAULT_ACTION, DEFAULT_STATE, LeRobotInfo, arrow, episode_files,
                      episode_list, read_info, read_table)
from .lerobot_meta import strict_int
from .lerobot_files import (LEROBOT_VERSIONS, _copy_file, _global_stats, _jsonl, _link_tree,
                            _values, _write_parquet, _write_text, episode_stats)

__all__ = ["write_lerobot_relabelled", "write_lerobot", "episode_stats", "LEROBOT_VERSIONS"]

def _relabel_table(table: Any, action: str, offset: int, start: int, where: str) -> Any:
    """One episode's rows relabelled: the action column from t + offset, every other column
    the kept rows; frame_index from 0, index from ``start``."""
    pa = arrow()

    n = table.num_rows
    idx = relabel_indices(n, offset)
    if len(idx.keep) == 0:
        raise WriterError(f"{where}: a shift of {offset:+d} would empty this {n}-frame episode; "
                          f"LeRobot episodes are not dropped, choose a smaller shift")
    try:
        return _relabelled(table, action, idx, start)
    except (pa.ArrowException, TypeError) as err:
        msg = " ".join(str(err).split())[:160]
        raise ReaderError(f"{where}: cannot relabel its columns ({msg})") from err


def _relabelled(table: Any, action: str, idx: Any, start: int) -> Any:
    pa = arrow()

    keep = pa.array(idx.keep)
    out = table.take(keep)
    cols = {name: out.column(name) for name in out.column_names}
    cols[action] = table.column(action).take(pa.array(idx.source))
    m = len(idx.keep)
    if "frame_index" in cols:
        cols["frame_index"] = pa.chunked_array([pa.array(np.arange(m, dtype=np.int64),
                                                         type=cols["frame_index"].type)])
    if "index" in cols:
        cols["index"] = pa.chunked_array([pa.array(np.arange(start, start + m, dtype=np.int64),
                                                   type=cols["index"].type)])
    return pa.Table.from_arrays([cols[c] for c in out.column_names], schema=out.schema)


def write_lerobot_relabelled(src: Path, dst: Path, offset: int, provenance: Mapping[str, Any],
                             action_key: str | None = None, overwrite: bool = False,
                             state_keys: Sequence[str] | None = None) -> int:
    """Write ``src`` relabelled by ``offset`` (a_t <- a_{t+offset}) to the new dataset ``dst``,
    same version and layout. Returns the number of frames written. The source is validated
    by the reader first (what the audit reads), so a malformed dataset is a ReaderError
    before anything is written."""
    from .lerobot import read_lerobot

    src, dst = Path(src), Path(dst)
    read_lerobot(src, state_keys=state_keys, action_key=action_key)
    info = read_info(src)
    action = action_key.partition(":")[0] if action_key else DEFAULT_ACTION
    if action not in info.features:
        raise ReaderError(f"{src / 'meta' / 'info.json'}: no feature {action!r}")
    eps = episode_list(info)
    with atomic_output(dst, "dir", overwrite) as tmp:
        if info.major == 2:
            total = _relabel_v2(info, eps, tmp, action, offset)
        else:
            total = _relabel_v3(info, eps, tmp, action, offset)
        if (src / "videos").is_dir():
            _link_tree(src / "videos", tmp / "videos")
        for extra in ("README.md", "LICENSE"):
            if (src / extra).is_file():
                _copy_file(src / extra, tmp / extra)
        new_info = dict(info.raw)
        new_info["total_frames"] = total
        new_info["total_episodes"] = len(eps)   # a stale count in the source is not copied
        prov = dict(provenance)
        prov.setdefault("source", str(src))
        new_info["actsync_provenance"] = prov
        _write_text(tmp / "meta" / "info.json", json.dumps(new_info, indent=4) + "\n")
    return total


def _relabel_v2(info: LeRobotInfo, eps: Sequence[tuple[int, int]], tmp: Path, action: str,
                offset: int) -> int:
    src = info.root
    files = episode_files(info, eps)
    stats_path = src / "meta" / "episodes_stats.jsonl"
    old_stats = ({strict_int(r.get("episode_index")): r.get("stats")
                  for r in _jsonl(stats_path)} if stats_path.is_file() else {})
    ep_rows = {strict_int(r.get("episode_index")): r for r in _jsonl(src / "meta" /
                                                                 "episodes.jsonl")}
    start = 0
    lines, stat_lines, tables = [], [], []
    for (ep, n), path in zip(eps, files):
        t = read_table(path)
        if action not in t.column_names:
            raise ReaderError(f"{path}: missing column {action!r}")
        if t.num_rows != n:
            raise ReaderError(f"{path}: {t.num_rows} rows, meta/episodes.jsonl says {n}")
        new = _relabel_table(t, action, offset, start, str(path))
        _write_parquet(new, tmp / path.relative_to(src))
        m = new.num_rows
        start += m
        row = dict(ep_rows.get(ep, {"episode_index": ep}))
        row["length"] = m
        lines.append(json.dumps(row))
        st = episode_stats(new, info.features, old_stats.get(ep))
        stat_lines.append(json.dumps({"episode_index": ep, "stats": st}))
        tables.append(new)
    _write_text(tmp / "meta" / "episodes.jsonl", "\n".join(lines) + "\n")
    if stats_path.is_file():
        _write_text(tmp / "meta" / "episodes_stats.jsonl", "\n".join(stat_lines) + "\n")
    for name in os.listdir(src / "meta"):
        p = src / "meta" / name
        if p.is_file() and not (tmp / "meta" / name).exists() and name != "info.json":
            _copy_file(p, tmp / "meta" / name)
    _update_global_stats(src, tmp, tables, info)
    return start


def _update_global_stats(src: Path, tmp: Path, tables: Sequence[Any], info: LeRobotInfo) -> None:
    p = src / "meta" / "stats.json"
    if not p.is_file():
        return
    from .lerobot_meta import json_object

    old = json_object(p, "LeRobot stats.json")
    new = _global_stats(tables, info.features, old)
    _write_text(tmp / "meta" / "stats.json", json.dumps(new, indent=4) + "\n")


def _relabel_v3(info: LeRobotInfo, eps: Sequence[tuple[int, int]], tmp: Path, action: str,
                offset: int) -> int:
    pa = arrow()

    src = info.root
    want = dict(eps)
    new_len: dict[int, int] = {}
    per_ep: dict[int, Any] = {}
    files = sorted((src / "data").glob("chunk-*/file-*.parquet"))
    if not files:
        raise ReaderError(f"{src / 'data'}: no chunk-*/file-*.parquet data files")
    # Global index in episode order: lengths first, then write.
    for path in files:
        t = read_table(path, ["episode_index"])
        idx = np.asarray(t.column("episode_index").to_numpy(), dtype=np.int64)
        for e in np.unique(idx):
            n = int((idx == e).sum())
            if int(e) not in want or want[int(e)] != n:
                raise ReaderError(f"{path}: episode {int(e)} has {n} rows, meta/episodes says "
                                  f"{want.get(int(e))}")
            r = relabel_indices(n, offset)
            new_len[int(e)] = len(r.keep)
    starts, acc = {}, 0
    for e, _ in eps:
        if e not in new_len:
            raise ReaderError(f"{src / 'data'}: no rows for episode {e}")
        starts[e] = acc
        acc += new_len[e]
    for path in files:
        t = read_table(path)
        if action not in t.column_names or "episode_index" not in t.column_names:
            raise ReaderError(f"{path}: missing column {action!r} or 'episode_index'")
        idx = np.asarray(t.column("episode_index").to_numpy(), dtype=np.int64)
        parts = []
        for e in list(dict.fromkeys(idx.tolist())):
            rows = np.flatnonzero(idx == e)
            part = _relabel_table(t.take(pa.array(rows)), action, offset, starts[e],
                                  f"{path} episode {e}")
            parts.append(part)
            per_ep[e] = part
        _write_parquet(pa.concat_tables(parts), tmp / path.relative_to(src))
    # Episode metadata: lengths, index ranges, stats, video end times.
    for path in sorted((src / "meta" / "episodes").glob("chunk-*/file-*.parquet")):
        t = read_table(path)
        rows = t.to_pylist()
        for row in rows:
            e = int(row["episode_index"])
            part = per_ep[e]
            row["length"] = part.num_rows
            if "dataset_from_index" in row:
                row["dataset_from_index"] = starts[e]
            if "dataset_to_index" in row:
                row["dataset_to_index"] = starts[e] + part.num_rows
            old: dict[str, dict[str, Any]] = {}
            for k in row:
                if k.startswith("stats/"):
                    f, _, s = k[len("stats/"):].rpartition("/")
                    old.setdefault(f, {})[s] = row[k]
            st = episode_stats(part, info.features, old)
            for f, d in st.items():
                for s, v in d.items():
                    if f"stats/{f}/{s}" in row:
                        row[f"stats/{f}/{s}"] = v
            ts = _values(part, "timestamp") if "timestamp" in part.column_names else None
            for k in list(row):
                if k.startswith("videos/") and k.endswith("/to_timestamp") and ts is not None:
                    base = row.get(k[:-len("to_timestamp")] + "from_timestamp")
                    if isinstance(base, (int, float)):
                        row[k] = float(base) + float(ts[-1, 0]) + 1.0 / info.fps
        try:
            new_meta = pa.Table.from_pylist(rows, schema=t.schema)
        except (pa.ArrowException, TypeError) as err:
            msg = " ".join(str(err).split())[:160]
            raise ReaderError(f"{path}: cannot rewrite its episode rows ({msg})") from err
        _write_parquet(new_meta, tmp / path.relative_to(src))
    for p in (src / "meta").rglob("*"):
        rel = p.relative_to(src)
        if p.is_file() and not (tmp / rel).exists() and rel != Path("meta/info.json"):
            _copy_file(p, tmp / rel)
    _update_global_stats(src, tmp, list(per_ep.values()), info)
    return acc


def _features(ds: int, da: int, s_names: Sequence[str] | None,
              a_names: Sequence[str] | None, nested: bool) -> dict[str, Any]:
    def names(n: Sequence[str] | None, d: int) -> Any:
        lst = list(n) if n is not None else [f"q{i}" for i in range(d)]
        return [lst] if nested else lst

    f: dict[str, Any] = {
        DEFAULT_STATE: {"dtype": "float32", "shape": [ds], "names": names(s_names, ds)},
        DEFAULT_ACTION: {"dtype": "float32", "shape": [da], "names": names(a_names, da)},
        "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    }
    for k in ("frame_index", "episode_index", "index", "task_index"):
        f[k] = {"dtype": "int64", "shape": [1], "names": None}
    return f


def _episode_table(state: NDArray[Any], action: NDArray[Any], ep: int, start: int,
                   fps: float) -> Any:
    pa = arrow()

    T = len(action)
    ds, da = state.shape[1], action.shape[1]
    st = np.ascontiguousarray(state, dtype=np.float32)
    ac = np.ascontiguousarray(action, dtype=np.float32)
    return pa.table({
        DEFAULT_STATE: pa.FixedSizeListArray.from_arrays(pa.array(st.ravel()), ds),
        DEFAULT_ACTION: pa.FixedSizeListArray.from_arrays(pa.array(ac.ravel()), da),
        "timestamp": pa.array(np.arange(T, dtype=np.float32) / np.float32(fps)),
        "frame_index": pa.array(np.arange(T, dtype=np.int64)),
        "episode_index": pa.array(np.full(T, ep, dtype=np.int64)),
        "index": pa.array(np.arange(start, start + T, dtype=np.int64)),
        "task_index": pa.array(np.zeros(T, dtype=np.int64)),
    })


def write_lerobot(dst: Path, states: Sequence[NDArray[Any]], actions: Sequence[NDArray[Any]],
                  fps: float, version: str = "v3.0", task: str = "task",
                  state_names: Sequence[str] | None = None,
                  action_names: Sequence[str] | None = None, robot_type: str = "unknown",
                  overwrite: bool = False, episodes_per_file: int = 1000) -> Path:
    """A new LeRobot dataset (``v2.1`` or ``v3.0``) from per-episode state and action arrays
    of equal length (one state per frame)."""
    if version not in LEROBOT_VERSIONS:
        raise WriterError(f"version must be one of {', '.join(LEROBOT_VERSIONS)}, got "
                          f"{version!r}")
    if not states or len(states) != len(actions):
        raise WriterError("write_lerobot needs one state array per action array, at least one")
    for i, (s, a) in enumerate(zip(states, actions)):
        if s.ndim != 2 or a.ndim != 2 or len(s) != len(a) or len(a) < 1:
            raise WriterError(f"episode {i}: state {s.shape} and action {a.shape} must be 2-D "
                              f"with the same number of frames")
    ds, da = states[0].shape[1], actions[0].shape[1]
    feats = _features(ds, da, state_names, action_names, nested=version == "v2.1")
    with atomic_output(Path(dst), "dir", overwrite) as tmp:
        if version == "v2.1":
            _write_new_v21(tmp, states, actions, fps, task, feats)
        else:
            _write_new_v30(tmp, states, actions, fps, task, feats, episodes_per_file)
        total = int(sum(len(a) for a in actions))
        info: dict[str, Any] = {
            "codebase_version": version, "robot_type": robot_type,
            "total_episodes": len(actions), "total_frames": total, "total_tasks": 1,
            "chunks_size": 1000, "fps": fps, "splits": {"train": f"0:{len(actions)}"},
            "features": feats,
        }
        if version == "v2.1":
            info.update(total_videos=0, total_chunks=(len(actions) - 1) // 1000 + 1,
                        data_path="data/chunk-{episode_chunk:03d}/"
                                  "episode_{episode_index:06d}.parquet",
                        video_path=None)
        else:
            info.update(data_files_size_in_mb=100, video_files_size_in_mb=500,
                        data_path="data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
                        video_path=None)
        _write_text(tmp / "meta" / "info.json", json.dumps(info, indent=4) + "\n")
    return Path(dst)


def _write_new_v21(tmp: Path, states: Sequence[NDArray[Any]], actions: Sequence[NDArray[Any]],
                   fps: float, task: str, feats: Mapping[str, Any]) -> None:
    start = 0
    eps, stats = [], []
    for i, (s, a) in enumerate(zip(states, actions)):
        t = _episode_table(s, a, i, start, fps)
        _write_parquet(t, tmp / "data" / f"chunk-{i // 1000:03d}" / f"episode_{i:06d}.parquet")
        eps.append(json.dumps({"episode_index": i, "tasks": [task], "length": len(a)}))
        stats.append(json.dumps({"episode_index": i, "stats": episode_stats(t, feats)}))
        start += len(a)
    _write_text(tmp / "meta" / "episodes.jsonl", "\n".join(eps) + "\n")
    _write_text(tmp / "meta" / "episodes_stats.jsonl", "\n".join(stats) + "\n")
    _write_text(tmp / "meta" / "tasks.jsonl", json.dumps({"task_index": 0, "task": task}) + "\n")


def _write_new_v30(tmp: Path, states: Sequence[NDArray[Any]], actions: Sequence[NDArray[Any]],
                   fps: float, task: str, feats: Mapping[str, Any], per_file: int) -> None:
    pa = arrow()

    start = 0
    rows: list[dict[str, Any]] = []
    batch: list[Any] = []
    file_index = 0

    def flush() -> None:
        nonlocal batch, file_index
        if batch:
            _write_parquet(pa.concat_tables(batch),
                           tmp / "data" / "chunk-000" / f"file-{file_index:03d}.parquet")
            batch = []
            file_index += 1

    for i, (s, a) in enumerate(zip(states, actions)):
        t = _episode_table(s, a, i, start, fps)
        row: dict[str, Any] = {
            "episode_index": i, "tasks": [task], "length": len(a),
            "data/chunk_index": 0, "data/file_index": file_index,
            "dataset_from_index": start, "dataset_to_index": start + len(a),
            "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0}
        for f, d in episode_stats(t, feats).items():
            for k, v in d.items():
                row[f"stats/{f}/{k}"] = v
        rows.append(row)
        batch.append(t)
        start += len(a)
        if len(batch) >= per_file:
            flush()
    flush()
    _write_parquet(pa.Table.from_pylist(rows),
                   tmp / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    _write_parquet(pa.table({"task_index": [0], "task": [task]}), tmp / "meta" / "tasks.parquet")


def absolute_target_episodes(corpus: Any, scale: float = 0.05
                             ) -> tuple[list[NDArray[np.float64]], list[NDArray[np.float64]]]:
    """Absolute end-effector targets from a delta-command RoboMimic corpus (state
    ``robot0_eef_pos`` and ``robot0_gripper_qpos``): target = eef_t + scale * a_t[:3], the
    gripper command kept; state = [eef position, first gripper finger]. What an
    absolute-target teleoperation stack would have logged for the same motion."""
    states, actions = [], []
    for e in corpus.episodes:
        p = np.asarray(e.states["robot0_eef_pos"], dtype=np.float64)
        g = np.asarray(e.states["robot0_gripper_qpos"], dtype=np.float64)[:, :1]
        a = np.asarray(e.actions, dtype=np.float64)
        T = min(len(a), len(p))
        states.append(np.concatenate([p[:T], g[:T]], axis=1))
        actions.append(np.concatenate([p[:T] + scale * a[:T, :3], a[:T, 6:7]], axis=1))
    return states, actions
