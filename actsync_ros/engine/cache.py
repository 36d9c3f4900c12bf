"""The incremental cache: one entry per input, holding what its reader produced.

An entry is keyed by the input's content hash, every reader setting (state keys, topics,
action feature, bag settings, the session name it is read under), the package version and
this format's version, so an entry is never used after any of them changes. What it holds is
each episode's arrays and the reader's metadata; the audit's statistics are computed from
them on every run, because the motion cut and the standardisation are corpus-wide (a
statistic reduced per input would not stay exact once the archive grows).

Entries are written atomically (a temporary sibling renamed over the name), so concurrent
runs never see half an entry; a corrupt, truncated or foreign entry is a miss and is
rewritten. ``max_bytes`` bounds the directory: the least recently used entries go first.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..core.corpus import Corpus, Episode

__all__ = ["CACHE_FORMAT", "content_hash", "entry_key", "read_entry", "write_entry", "evict"]

CACHE_FORMAT = 2   # 2: episodes keep their substates (the finer grid)
_SUFFIX = ".actsync-cache.npz"


def content_hash(path: Path) -> str:
    """sha256 of a file, or of a directory's relative paths, sizes and contents."""
    h = hashlib.sha256()
    path = Path(path)
    files = ([path] if path.is_file() else
             sorted(p for p in path.rglob("*") if p.is_file() and not p.is_symlink()))
    for f in files:
        rel = "" if f == path else f.relative_to(path).as_posix()
        h.update(rel.encode() + b"\0" + str(f.stat().st_size).encode() + b"\0")
        with open(f, "rb") as fh:
            while True:
                b = fh.read(1 << 20)
                if not b:
                    break
                h.update(b)
    return h.hexdigest()


def entry_key(digest: str, settings: Mapping[str, Any]) -> str:
    from .. import __version__

    doc = json.dumps({"format": CACHE_FORMAT, "version": __version__, "content": digest,
                      "settings": settings}, sort_keys=True, default=str)
    return hashlib.sha256(doc.encode()).hexdigest()


def _entry_path(cache_dir: Path, key: str) -> Path:
    return Path(cache_dir) / f"{key}{_SUFFIX}"


def write_entry(cache_dir: Path, key: str, corpus: Corpus) -> bool:
    """Store ``corpus``; False (nothing stored) when its metadata is not plain JSON or the
    directory cannot be written: the cache only ever saves work."""
    from ..io.atomic import atomic_output
    from ..io.errors import WriterError

    eps = []
    arrays: dict[str, Any] = {}
    for i, e in enumerate(corpus.episodes):
        arrays[f"a{i}"] = np.asarray(e.actions)
        keys = list(e.states)
        for j, k in enumerate(keys):
            arrays[f"s{i}_{j}"] = np.asarray(e.states[k])
        if e.timestamps is not None:
            arrays[f"t{i}"] = np.asarray(e.timestamps)
        subs = [k for k in keys if e.substates is not None and k in e.substates]
        for j, k in enumerate(keys):
            if k in subs:
                arrays[f"u{i}_{j}"] = np.asarray(e.substates[k])  # type: ignore[index]
        eps.append({"id": e.episode_id, "session": e.session, "states": keys,
                    "timestamps": e.timestamps is not None, "substates": subs})
    if any(a.dtype.kind not in "biuf" for a in arrays.values()):
        return False
    try:
        header = json.dumps({"key": key, "format": CACHE_FORMAT, "episodes": eps,
                             "state_keys": list(corpus.state_keys), "period_s": corpus.period_s,
                             "inputs": list(corpus.inputs), "meta": dict(corpus.meta)},
                            allow_nan=True)
    except (TypeError, ValueError):
        return False
    arrays["header"] = np.frombuffer(header.encode(), dtype=np.uint8)
    dst = _entry_path(cache_dir, key)
    try:
        Path(cache_dir).mkdir(parents=True, exist_ok=True)
        with atomic_output(dst) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
    except (OSError, WriterError):
        return False
    return True


def read_entry(cache_dir: Path, key: str) -> Corpus | None:
    """The stored corpus, or None for a missing or untrustworthy entry."""
    path = _entry_path(cache_dir, key)
    if not path.is_file():
        return None
    try:
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:
            header = json.loads(bytes(z["header"]).decode())
            if header.get("key") != key or header.get("format") != CACHE_FORMAT:
                return None
            eps = []
            for i, e in enumerate(header["episodes"]):
                states = {k: z[f"s{i}_{j}"] for j, k in enumerate(e["states"])}
                subs = {k: z[f"u{i}_{j}"] for j, k in enumerate(e["states"])
                        if k in e["substates"]}
                eps.append(Episode(states=states, actions=z[f"a{i}"],
                                   episode_id=str(e["id"]), session=str(e["session"]),
                                   timestamps=z[f"t{i}"] if e["timestamps"] else None,
                                   substates=subs or None))
            corpus = Corpus(tuple(eps), tuple(header["state_keys"]), header["period_s"],
                            tuple(header["inputs"]), header["meta"])
    except (OSError, ValueError, KeyError, TypeError, IndexError, EOFError,
            zipfile.BadZipFile, UnicodeDecodeError):
        return None  # corrupt or foreign: a miss, rewritten by this run
    with contextlib.suppress(OSError):
        os.utime(path)  # recently used: evicted last
    return corpus


def evict(cache_dir: Path, max_bytes: int) -> None:
    """Remove the least recently used entries until the directory holds at most
    ``max_bytes`` of them."""
    entries = []
    for p in Path(cache_dir).glob(f"*{_SUFFIX}"):
        with contextlib.suppress(OSError):
            st = p.stat()
            entries.append((st.st_mtime, st.st_size, p))
    total = sum(e[1] for e in entries)
    for _, size, p in sorted(entries, key=lambda e: e[0]):
        if total <= max_bytes:
            break
        with contextlib.suppress(FileNotFoundError):
            p.unlink()
        total -= size
