"""Atomic file writing: write to a temporary sibling, then rename over the target."""
from __future__ import annotations

import contextlib
import hashlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from .errors import WriterError
from .interrupt import raise_if_interrupted, signals_blocked

__all__ = ["atomic_output", "refuse_same_file", "sha256_of", "write_bytes", "TMP_SUFFIX",
           "sibling_tmp", "replace_tree"]

#: temporary files are ``.NAME.<random>.tmp`` next to NAME; a run killed by SIGKILL can leave
#: one behind, which no later run reads, reuses or mistakes for an output
TMP_SUFFIX = ".tmp"
_CHUNK = 4 << 20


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
    with signals_blocked():  # an interrupt between mkstemp and the try would leak the file
        fd, tmp_name = tempfile.mkstemp(prefix=f".{dst.name}.", suffix=TMP_SUFFIX, dir=parent)
        os.close(fd)
    tmp = Path(tmp_name)
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 would make outputs private to the writer
        yield tmp
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        raise_if_interrupted()  # an interrupt swallowed by a C extension's cleanup stops here
        os.replace(tmp, dst)
    except BaseException:
        with signals_blocked(), contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def sibling_tmp(dst: Path, tag: str) -> Path:
    """A hidden name next to ``dst`` for building a replacement (``.NAME.PID.TAG.tmp``)."""
    dst = Path(dst)
    return dst.with_name(f".{dst.name}.{os.getpid()}.{tag}{TMP_SUFFIX}")


def replace_tree(new: Path, dst: Path) -> None:
    """Put the finished file or directory ``new`` in the place of the existing ``dst``
    (``--overwrite`` of an output that is a directory, such as a bag): the old one is moved
    aside, the new one renamed in, the old one deleted."""
    import shutil

    new, dst = Path(new), Path(dst)
    if not os.path.lexists(dst) or (new.is_file() and not dst.is_dir()):
        os.replace(new, dst)
        return
    old = sibling_tmp(dst, "old")
    with signals_blocked():
        os.rename(dst, old)
        os.rename(new, dst)
    if old.is_dir() and not old.is_symlink():
        shutil.rmtree(old, ignore_errors=True)
    else:
        old.unlink()


def write_bytes(path: Path, data: bytes | memoryview) -> None:
    """Write ``data`` to ``path`` in chunks (an interrupt is noticed between chunks); a full
    disk raises ``OSError`` from here, not from inside a C library."""
    view = memoryview(data)
    with open(path, "wb") as fh:
        for i in range(0, len(view), _CHUNK):
            fh.write(view[i:i + _CHUNK])
            raise_if_interrupted()
        fh.flush()


def sha256_of(path: Path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while True:
            b = fh.read(chunk)
            if not b:
                break
            h.update(b)
    return h.hexdigest()
