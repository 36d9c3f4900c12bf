"""Atomic file writing: write to a temporary sibling, then rename over the target."""
from __future__ import annotations

import contextlib
import hashlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from .errors import WriterError

__all__ = ["atomic_output", "refuse_same_file", "sha256_of"]


def refuse_same_file(src: Path, dst: Path) -> None:
    """Never overwrite an input: refuse when dst is src (same path or same file)."""
    if src.resolve() == dst.resolve() or (dst.exists() and os.path.samefile(src, dst)):
        raise WriterError(f"output {dst} is the input file; choose a different OUTPUT path")


@contextlib.contextmanager
def atomic_output(dst: Path) -> Iterator[Path]:
    """Yield a temporary path next to ``dst``; on success it replaces ``dst`` in one rename,
    on any error (or interrupt) it is removed and ``dst`` is untouched."""
    dst = Path(dst)
    parent = dst.parent if str(dst.parent) else Path(".")
    if not parent.is_dir():
        raise WriterError(f"output directory {parent} does not exist")
    fd, tmp_name = tempfile.mkstemp(prefix=f".{dst.name}.", suffix=".tmp", dir=parent)
    os.close(fd)
    tmp = Path(tmp_name)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 would make outputs private to the writer
    try:
        yield tmp
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, dst)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def sha256_of(path: Path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while True:
            b = fh.read(chunk)
            if not b:
                break
            h.update(b)
    return h.hexdigest()
