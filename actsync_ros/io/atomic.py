"""Atomic file writing: write to a temporary sibling, then rename over the target."""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Literal

from .errors import WriterError
from .interrupt import raise_if_interrupted, signals_blocked
from .paths import refuse_existing

__all__ = ["atomic_output", "refuse_same_file", "sha256_of", "write_bytes", "write_json",
           "TMP_SUFFIX", "sibling_tmp", "replace_tree"]

#: temporary files are ``.NAME.<random>.tmp`` next to NAME; a run killed by SIGKILL can leave
#: one behind, which no later run reads, reuses or mistakes for an output
TMP_SUFFIX = ".tmp"
_CHUNK = 4 << 20


def refuse_same_file(src: Path, dst: Path) -> None:
    """Never overwrite an input: refuse when dst is src (same path or same file)."""
    if src.resolve() == dst.resolve() or (dst.exists() and os.path.samefile(src, dst)):
        raise WriterError(f"output {dst} is the input file; choose a different OUTPUT path")


#: what ``atomic_output`` yields: a new empty file, a new empty directory, or a free name
Kind = Literal["file", "dir", "name"]


@contextlib.contextmanager
def atomic_output(dst: Path, kind: Kind = "file", overwrite: bool = True,
                  keep: str | None = None) -> Iterator[Path]:
    """Yield a temporary sibling of ``dst``; on success it takes the place of ``dst`` in one
    rename (after an fsync), on any error or interrupt it is removed and ``dst`` is untouched.

    ``kind`` is what the caller writes: ``"file"`` (an empty file is made), ``"dir"`` (an
    empty directory is made) or ``"name"`` (nothing is made: the writer creates a file or a
    directory there itself, such as a bag); those two replace an existing ``dst`` with
    ``replace_tree``. ``overwrite=False`` refuses an existing ``dst`` (an empty directory may
    be filled). With ``keep`` (``kind="dir"`` only), the yielded directory is a workspace and
    only ``tmp / keep``, a file or directory the writer made in it, becomes ``dst`` (a bag
    library that names its files after the directory it is given writes there)."""
    dst = Path(dst)
    if keep is not None and kind != "dir":
        raise ValueError("atomic_output: keep needs kind='dir'")
    parent = dst.parent if str(dst.parent) else Path(".")
    if not parent.is_dir():
        raise WriterError(f"output directory {parent} does not exist")
    if not overwrite and not (dst.is_dir() and not any(dst.iterdir())):
        refuse_existing(dst, overwrite)  # an empty directory may be filled
    with signals_blocked():  # an interrupt between making it and the try would leak it
        if kind == "file":
            fd, tmp_name = tempfile.mkstemp(prefix=f".{dst.name}.", suffix=TMP_SUFFIX,
                                            dir=parent)
            os.close(fd)
            tmp = Path(tmp_name)
        else:
            tmp = Path(tempfile.mkdtemp(prefix=f".{dst.name}.", suffix=TMP_SUFFIX, dir=parent))
            if kind == "name":
                tmp.rmdir()  # a fresh name no other writer holds; the caller makes it
    try:
        umask = os.umask(0)
        os.umask(umask)
        if kind != "name":  # mkstemp's 0600 / mkdtemp's 0700 would make outputs private
            os.chmod(tmp, (0o666 if kind == "file" else 0o777) & ~umask)
        yield tmp
        done = tmp if keep is None else tmp / keep
        if keep is not None and not os.path.lexists(done):
            raise WriterError(f"{dst}: the writer made no {keep} to put in its place; "
                              f"nothing was written")
        _fsync(done)
        raise_if_interrupted()  # an interrupt swallowed by a C extension's cleanup stops here
        if kind == "file":
            os.replace(tmp, dst)
        else:
            replace_tree(done, dst)
        if keep is not None:
            with signals_blocked():
                _remove(tmp)
    except BaseException:
        with signals_blocked():
            _remove(tmp)
        raise


def _fsync(path: Path) -> None:
    """Flush a written file, or every file of a written tree and the tree itself, to disk."""
    if path.is_symlink() or not os.path.lexists(path):
        return
    if path.is_file():
        with open(path, "rb+") as fh:
            os.fsync(fh.fileno())
        return
    for root, _, files in os.walk(path):
        for name in files:
            p = Path(root) / name
            if p.is_file() and not p.is_symlink():
                with open(p, "rb") as fh:
                    os.fsync(fh.fileno())
        fd = os.open(root, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _remove(path: Path) -> None:
    import shutil

    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()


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


def write_json(obj: Any, path: Path, indent: int = 2) -> None:
    """Write ``obj`` as indented JSON to ``path``, atomically; a failed write is one
    ``WriterError`` and leaves nothing."""
    text = json.dumps(obj, indent=indent) + "\n"
    try:
        with atomic_output(Path(path)) as tmp:
            tmp.write_text(text)
    except OSError as err:
        raise WriterError(f"{path}: could not write ({err.strerror or err}); nothing was "
                          f"written") from err


def sha256_of(path: Path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while True:
            b = fh.read(chunk)
            if not b:
                break
            h.update(b)
    return h.hexdigest()
