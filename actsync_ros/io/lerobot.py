"""Local LeRobot dataset directories (codebase_version v2.x and v3.0), read with pyarrow.

Layouts, detected from ``meta/info.json``:

- v2.0/v2.1: one parquet file per episode (``data_path`` template, usually
  ``data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet``), episodes listed in
  ``meta/episodes.jsonl`` (``episode_index``, ``length``).
- v3.0: parquet files holding many episodes (``data/chunk-*/file-*.parquet``, split by
  ``episode_index``), episodes listed in ``meta/episodes/chunk-*/file-*.parquet``.

Only the needed columns are read (the state features, the action, ``episode_index``); videos
are never opened and nothing is downloaded. ``fps`` gives the period. A directory is one
session. Every structural problem is a ``ReaderError`` naming the file and what is wrong.
"""
from __future__ import annotations

import fnmatch
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.corpus import Corpus, Episode
from ..core.joints import match_joints
from .errors import ReaderError
from .lerobot_meta import (VERSIONS, LeRobotInfo, count_warnings, feature_names, feature_width,
                           meta_text, read_info, strict_int, template_warnings)

__all__ = ["LeRobotInfo", "Selection", "selection", "is_lerobot", "read_info", "read_lerobot",
           "episode_files", "episode_list", "count_warnings", "template_warnings", "read_table",
           "column_matrix", "DEFAULT_STATE", "DEFAULT_ACTION", "VERSIONS"]

DEFAULT_STATE = "observation.state"
DEFAULT_ACTION = "action"




def arrow() -> Any:
    """pyarrow, with its own SIGINT handling off: Arrow's handler ends the process by the
    signal itself, past the command's interrupt guard (no cleanup, no exit 130)."""
    import pyarrow as pa

    pa.enable_signal_handlers(False)
    return pa

def is_lerobot(path: Path) -> bool:
    return Path(path).is_dir() and (Path(path) / "meta" / "info.json").is_file()


def _select(info: LeRobotInfo, spec: str) -> tuple[str, list[int], list[str] | None]:
    """``feature`` or ``feature:PATTERN[+PATTERN]``: the feature and the dims whose names match
    (fnmatch patterns on the feature's ``names``)."""
    key, _, pats = spec.partition(":")
    width = feature_width(info, key)
    names = feature_names(info.features[key], width)
    if not pats:
        return key, list(range(width)), names
    if names is None:
        raise ReaderError(f"{info.root / 'meta' / 'info.json'}: feature {key!r} has no "
                          f"dimension names to select {pats!r} from")
    wanted = [p for p in pats.split("+") if p]
    dims = [i for i, n in enumerate(names) if any(fnmatch.fnmatchcase(n, p) for p in wanted)]
    if not dims:
        raise ReaderError(f"{info.root / 'meta' / 'info.json'}: no dimension of {key!r} "
                          f"matches {pats!r} (names: {', '.join(names[:8])}...)")
    return key, dims, [names[i] for i in dims]


def read_table(path: Path, columns: Sequence[str] | None = None) -> Any:
    """A parquet file (only ``columns``) as a pyarrow table; any damage is a ReaderError."""
    pa = arrow()
    import pyarrow.parquet as pq

    if not path.is_file():
        raise ReaderError(f"{path}: no such file (listed by the dataset's metadata)")
    try:
        # One open for the schema and the data (ParquetFile skips the dataset layer of
        # pq.read_table, which costs as much as the read itself on small files).
        with pq.ParquetFile(path) as pf:
            names = pf.schema_arrow.names
            if columns is not None:
                missing = [c for c in columns if c not in names]
                if missing:
                    raise ReaderError(f"{path}: missing column(s) {', '.join(missing)} (has "
                                      f"{', '.join(names)})")
            return pf.read(columns=list(columns) if columns is not None else None)
    except ReaderError:
        raise
    except (pa.ArrowException, OSError, MemoryError, IndexError, KeyError,
            UnicodeDecodeError) as err:  # a mangled footer can decode as bad UTF-8 metadata
        msg = " ".join(str(err).split())[:200] or type(err).__name__
        raise ReaderError(f"{path}: not a readable parquet file ({msg})") from err


def column_matrix(table: Any, name: str, width: int, path: Path) -> NDArray[np.float64]:
    """A list/fixed-size-list float column as a (rows, width) float64 array."""
    pa = arrow()

    col = table.column(name)
    if col.null_count:
        raise ReaderError(f"{path}: column {name!r} has {col.null_count} null row(s)")
    arr = col.combine_chunks() if col.num_chunks != 1 else col.chunk(0)
    t = arr.type
    if not (pa.types.is_list(t) or pa.types.is_large_list(t) or pa.types.is_fixed_size_list(t)):
        raise ReaderError(f"{path}: column {name!r} is {t}, not a list of floats")
    vt = t.value_type
    if not pa.types.is_floating(vt):
        raise ReaderError(f"{path}: column {name!r} holds {vt}, not floats")
    n = len(arr)
    if pa.types.is_fixed_size_list(t):
        if t.list_size != width:
            raise ReaderError(f"{path}: column {name!r} has width {t.list_size}, "
                              f"meta/info.json says {width}")
        flat = arr.flatten()
    else:
        lengths = np.asarray(arr.value_lengths().fill_null(0), dtype=np.int64)
        bad = np.flatnonzero(lengths != width)
        if len(bad):
            raise ReaderError(f"{path}: column {name!r} row {int(bad[0])} has width "
                              f"{int(lengths[bad[0]])}, meta/info.json says {width}")
        flat = arr.flatten()
    if flat.null_count:
        raise ReaderError(f"{path}: column {name!r} has null values")
    values = np.asarray(flat.to_numpy(zero_copy_only=False), dtype=np.float64)
    if values.size != n * width:
        raise ReaderError(f"{path}: column {name!r} holds {values.size} values for {n} rows "
                          f"of width {width}")
    return values.reshape(n, width)


def _episodes_v2(info: LeRobotInfo) -> list[tuple[int, int]]:
    """(episode_index, length) from meta/episodes.jsonl."""
    path = info.root / "meta" / "episodes.jsonl"
    if not path.is_file():
        raise ReaderError(f"{path}: no such file; a v2.x LeRobot dataset lists its episodes "
                          f"there")
    out: list[tuple[int, int]] = []
    for n, line in enumerate(meta_text(path, "LeRobot episodes.jsonl").splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as err:
            raise ReaderError(f"{path}: line {n} is not valid JSON ({err.msg})") from err
        idx = strict_int(row.get("episode_index")) if isinstance(row, dict) else None
        length = strict_int(row.get("length")) if isinstance(row, dict) else None
        if idx is None or length is None or idx < 0 or length < 0:
            raise ReaderError(f"{path}: line {n} needs integer episode_index and length")
        out.append((idx, length))
    return out


def _episodes_v3(info: LeRobotInfo) -> list[tuple[int, int]]:
    """(episode_index, length) from meta/episodes/chunk-*/file-*.parquet."""
    pa = arrow()

    files = sorted((info.root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    if not files:
        raise ReaderError(f"{info.root / 'meta' / 'episodes'}: no chunk-*/file-*.parquet; a "
                          f"v3.0 LeRobot dataset lists its episodes there")
    out: list[tuple[int, int]] = []
    for f in files:
        t = read_table(f, ["episode_index", "length"])
        cols = []
        for c in ("episode_index", "length"):
            col = t.column(c)
            if not pa.types.is_integer(col.type) or col.null_count:
                raise ReaderError(f"{f}: column {c!r} must hold integers without nulls, "
                                  f"got {col.type}")
            cols.append(np.asarray(col.to_numpy(), dtype=np.int64))
        if (cols[0] < 0).any() or (cols[1] < 0).any():
            raise ReaderError(f"{f}: negative episode_index or length")
        out.extend(zip(cols[0].tolist(), cols[1].tolist()))
    return out


def episode_list(info: LeRobotInfo) -> list[tuple[int, int]]:
    """The episodes the metadata lists (the totals in info.json are checked against them by
    `count_warnings`, once the data agree with the list)."""
    eps = _episodes_v2(info) if info.major == 2 else _episodes_v3(info)
    where = info.root / "meta" / ("episodes.jsonl" if info.major == 2 else "episodes")
    idx = [e for e, _ in eps]
    if len(set(idx)) != len(idx):
        dup = next(i for i in idx if idx.count(i) > 1)
        raise ReaderError(f"{where}: episode_index {dup} is listed twice")
    if not eps:
        raise ReaderError(f"{where}: the dataset has no episodes")
    return sorted(eps)


def episode_files(info: LeRobotInfo, episodes: Sequence[tuple[int, int]]) -> list[Path]:
    """v2.x: the data file of each episode, from the ``data_path`` template. ``{chunk_index}``
    stands for ``{episode_chunk}``; ``{file_index}`` for the episode (one file per episode:
    its index, or its place within its chunk, whichever file exists)."""
    tmpl = info.raw.get("data_path")
    if not isinstance(tmpl, str):
        tmpl = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
    chunks = max(strict_int(info.raw.get("chunks_size")) or 1000, 1)
    root = info.root.resolve()
    dirs: dict[Path, Path] = {}

    def real(p: Path) -> Path:
        """``p.resolve()``, resolving each directory once (hundreds of files per chunk)."""
        if p.name in ("", ".", "..") or p.is_symlink():
            return p.resolve()
        if p.parent not in dirs:
            dirs[p.parent] = p.parent.resolve()
        return dirs[p.parent] / p.name

    out = []
    for e, _ in episodes:
        chunk = e // chunks
        rels = []
        for file_index in dict.fromkeys((e, e % chunks)):
            try:
                rels.append(tmpl.format(episode_chunk=chunk, chunk_index=chunk,
                                        episode_index=e, file_index=file_index))
            except (KeyError, IndexError, ValueError) as err:
                raise ReaderError(f"{info.root / 'meta' / 'info.json'}: data_path {tmpl!r} is "
                                  f"not a usable template ({err})") from err
        paths = [info.root / rel for rel in dict.fromkeys(rels)]
        p = next((q for q in paths if q.is_file()), paths[0])
        if not real(p).is_relative_to(root):
            raise ReaderError(f"{info.root / 'meta' / 'info.json'}: data_path {tmpl!r} leaves "
                              f"the dataset directory")
        out.append(p)
    return out


def _check_rows(m: NDArray[np.float64], path: Path, name: str, ep: int) -> None:
    bad = ~np.isfinite(m).all(axis=1)
    if bad.any():
        raise ReaderError(f"{path}: episode {ep}, column {name!r}: {int(bad.sum())} row(s) "
                          f"with NaN or inf values (first at frame {int(np.flatnonzero(bad)[0])})")


def read_lerobot(root: Path, state_keys: Sequence[str] | None = None,
                 action_key: str | None = None, session: str | None = None) -> Corpus:
    """A LeRobot dataset directory as one corpus (one session, named by the directory)."""
    root = Path(root)
    sel = selection(root, state_keys, action_key)
    info = sel.info
    eps = episode_list(info)
    want = {e: n for e, n in eps}
    sess = session or root.resolve().name
    episodes: list[Episode] = []
    if info.major == 2:
        for (ep, n), path in zip(eps, episode_files(info, eps)):
            t = read_table(path, sel.columns)
            if t.num_rows != n:
                raise ReaderError(f"{path}: {t.num_rows} rows, meta/episodes.jsonl says episode "
                                  f"{ep} has {n}")
            episodes.append(sel.episode(ep, sel.matrices(t, path), path, sess))
    else:
        files = sorted((root / "data").glob("chunk-*/file-*.parquet"))
        if not files:
            raise ReaderError(f"{root / 'data'}: no chunk-*/file-*.parquet data files")
        seen: dict[int, Episode] = {}
        for path in files:
            t = read_table(path, [*sel.columns, "episode_index"])
            for ep, e in sel.split(t, path, want, sess):
                if ep in seen:
                    raise ReaderError(f"{path}: episode {ep} is split across data files")
                seen[ep] = e
        missing = [e for e, _ in eps if e not in seen]
        if missing:
            raise ReaderError(f"{root / 'data'}: no rows for episode(s) "
                              f"{', '.join(map(str, missing[:5]))} listed in meta/episodes")
        episodes = [seen[e] for e, _ in eps]
    return Corpus(tuple(episodes), tuple(sel.s_specs), info.period_s, (str(root),),
                  sel.meta(eps))


@dataclass(frozen=True)
class Selection:
    """What a read takes from a dataset: the state features and the action dimensions
    (``feature`` or ``feature:PATTERN``), the parquet columns holding them and their widths."""

    info: LeRobotInfo
    s_specs: list[str]
    sel_s: list[tuple[str, list[int], list[str] | None]]
    a_spec: str
    a_key: str
    a_dims: list[int]
    a_names: list[str] | None
    columns: list[str]
    widths: dict[str, int]

    def matrices(self, t: Any, path: Path) -> dict[str, NDArray[np.float64]]:
        """The read columns of a table as (rows, width) float64 arrays."""
        return {k: column_matrix(t, k, self.widths[k], path) for k in self.columns}

    def episode(self, ep: int, mats: Mapping[str, NDArray[np.float64]], path: Path,
                session: str) -> Episode:
        """One episode from its rows of the read columns (each checked finite)."""
        for k, m in mats.items():
            _check_rows(m, path, k, ep)
        states = {spec: mats[k][:, dims] for spec, (k, dims, _) in zip(self.s_specs, self.sel_s)}
        return Episode(states=states, actions=mats[self.a_key][:, self.a_dims],
                       episode_id=f"episode_{ep:06d}", session=session)

    def split(self, t: Any, path: Path, want: Mapping[int, int], session: str,
              only: Any = None) -> list[tuple[int, Episode]]:
        """The episodes of a table of v3.0 rows (with ``episode_index``), in episode order;
        each must be listed in ``want`` with its length. ``only`` (an integer array): keep
        the rows of those episodes alone (a part of a file)."""
        pa = arrow()

        col = t.column("episode_index")
        if not pa.types.is_integer(col.type) or col.null_count:
            raise ReaderError(f"{path}: column 'episode_index' must hold integers without "
                              f"nulls, got {col.type}")
        idx = np.asarray(col.to_numpy(), dtype=np.int64)
        if only is not None:
            keep = np.isin(idx, only)
            if not keep.all():
                t = t.filter(pa.array(keep))
                idx = idx[keep]
        mats = self.matrices(t, path)
        if len(idx) and (np.diff(idx) < 0).any():
            order = np.argsort(idx, kind="stable")
            idx = idx[order]
            mats = {k: v[order] for k, v in mats.items()}
        starts = (np.flatnonzero(np.r_[True, idx[1:] != idx[:-1]]) if len(idx)
                  else np.zeros(0, dtype=np.int64))
        bounds = [*map(int, starts), len(idx)]
        # Finiteness and the dimension selection once per table; each episode is then a row
        # slice (the per-episode check only runs when the table has a bad row).
        clean = all(bool(np.isfinite(v).all()) for v in mats.values())

        def pick(m: NDArray[np.float64], dims: list[int]) -> NDArray[np.float64]:
            # row-major, so that each episode's row slice is contiguous
            return m if dims == list(range(m.shape[1])) else np.ascontiguousarray(m[:, dims])

        f_states = {spec: pick(mats[k], dims) for spec, (k, dims, _) in zip(self.s_specs,
                                                                              self.sel_s)}
        f_actions = pick(mats[self.a_key], self.a_dims)
        eps = idx[starts].tolist()
        rows = np.diff(bounds)
        listed = np.array([want.get(e, -1) for e in eps], dtype=np.int64)
        bad = np.flatnonzero(listed != rows)
        if len(bad):  # the first episode the index does not list, or lists with another length
            ep, n = eps[int(bad[0])], int(rows[bad[0]])
            if ep not in want:
                raise ReaderError(f"{path}: episode_index {ep} is not listed in meta/episodes")
            raise ReaderError(f"{path}: episode {ep} has {n} rows, meta/episodes says "
                              f"{want[ep]}")
        if not clean:
            return [(ep, self.episode(ep, {k: v[a:b] for k, v in mats.items()}, path, session))
                    for ep, a, b in zip(eps, bounds[:-1], bounds[1:])]
        items = list(f_states.items())
        return [(ep, Episode(states={s: v[a:b] for s, v in items}, actions=f_actions[a:b],
                             episode_id=f"episode_{ep:06d}", session=session))
                for ep, a, b in zip(eps, bounds[:-1], bounds[1:])]

    def meta(self, eps: Sequence[tuple[int, int]]) -> dict[str, object]:
        """The corpus metadata of a read of the episodes ``eps``."""
        info = self.info
        meta: dict[str, object] = {
            "lerobot": {"codebase_version": info.version, "fps": info.fps,
                        "state_keys": self.s_specs, "action_key": self.a_spec},
        }
        warnings = [*template_warnings(info), *count_warnings(info, eps)]
        if warnings:
            meta["warnings"] = [f"{info.root}: {w}" for w in warnings]
        state_names: list[str] | None = []
        for _, _, names in self.sel_s:
            state_names = None if names is None or state_names is None else state_names + names
        if state_names is not None and self.a_names is not None:  # tuples: kept whole
            meta["state_names"] = tuple(state_names)
            meta["action_names"] = tuple(self.a_names)
            match = match_joints(self.a_names, state_names)
            if match is not None:  # the report's input_meta.joints (nothing is dropped here)
                meta["joints"] = match.record()
        return meta


def selection(root: Path, state_keys: Sequence[str] | None = None,
              action_key: str | None = None) -> Selection:
    """The features a read of ``root`` takes (defaults: ``observation.state``, ``action``)."""
    info = read_info(Path(root))
    s_specs = list(state_keys) if state_keys else [DEFAULT_STATE]
    a_spec = action_key or DEFAULT_ACTION
    sel_s = [_select(info, k) for k in s_specs]
    a_key, a_dims, a_names = _select(info, a_spec)
    s_cols = list(dict.fromkeys(k for k, _, _ in sel_s))
    columns = list(dict.fromkeys([*s_cols, a_key]))
    return Selection(info, s_specs, sel_s, a_spec, a_key, a_dims, a_names, columns,
                     {k: info.width(k) for k in columns})
