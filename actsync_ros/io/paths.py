"""The one rule for what a command may write, checked before anything is read or written.

- Nothing a command reads is written: every output is compared with every input (and with
  every file inside an input directory, a bag's ``metadata.yaml``/``*.db3``/``*.mcap`` or a
  LeRobot dataset's files), the config file and the session map, by resolved path (symlinks)
  and by device and inode (hard links). An output may not lie inside an input directory, and
  an output directory may not contain an input.
- An existing output is replaced only with ``--overwrite``.
- Inputs must be regular files or directories: a FIFO or a device would block or never end.
- Small text inputs (configs, session maps) are read with a size bound.
"""
from __future__ import annotations

import os
import stat
from collections.abc import Iterable
from pathlib import Path

from ..core.errors import CoreError
from .errors import ReaderError, WriterError

__all__ = ["check_outputs", "refuse_existing", "require_regular", "read_small_text", "TEXT_LIMIT",
           "OVERWRITE_HINT"]

#: the most a config file or session map may hold (1 MiB)
TEXT_LIMIT = 1 << 20
#: how many entries of one input directory are compared at most
_DIR_LIMIT = 200_000
OVERWRITE_HINT = "add --overwrite to replace it, or choose another path"

PathLike = str | os.PathLike[str]


def _kind(mode: int) -> str:
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a file or directory"


def require_regular(path: PathLike, what: str = "input", allow_dir: bool = True) -> None:
    """Refuse a FIFO, socket or device (``ReaderError``); a missing path is left to the
    reader, which says so in its own words."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return
    except OSError as err:
        raise ReaderError(f"{path}: cannot read {what} ({err.strerror})") from err
    if stat.S_ISREG(st.st_mode) or (allow_dir and stat.S_ISDIR(st.st_mode)):
        return
    raise ReaderError(f"{path}: not a regular file ({_kind(st.st_mode)}); give the {what} "
                      f"as a file" + (" or a directory" if allow_dir else ""))


def read_small_text(path: PathLike, what: str, limit: int = TEXT_LIMIT,
                    error: type[CoreError] = ReaderError) -> str:
    """The UTF-8 text of a small regular file (a config, a session map). A FIFO or device,
    a file over ``limit`` bytes or one that is not UTF-8 text raises ``error`` in one line."""
    try:  # O_NONBLOCK: opening a FIFO must not wait for a writer
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as err:
        raise error(f"{path}: cannot read {what} ({err.strerror})") from err
    with os.fdopen(fd, "rb") as fh:
        st = os.fstat(fh.fileno())
        if stat.S_ISDIR(st.st_mode):
            raise error(f"{path}: is a directory, not a {what}")
        if not stat.S_ISREG(st.st_mode):
            raise error(f"{path}: not a regular file ({_kind(st.st_mode)}); give the {what} "
                        f"as a file")
        try:
            data = fh.read(limit + 1)
        except OSError as err:
            raise error(f"{path}: cannot read {what} ({err.strerror})") from err
    if len(data) > limit:
        raise error(f"{path}: larger than {limit // 1024} KiB, too big for a {what}")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise error(f"{path}: not a text file (byte {err.start} is not UTF-8); "
                    f"a {what} is YAML or JSON text") from err


class _Reads:
    """Identities of everything a command reads: resolved paths, (device, inode) pairs and
    the input directories."""

    def __init__(self, reads: Iterable[PathLike | None]) -> None:
        self.paths: dict[Path, str] = {}
        self.inodes: dict[tuple[int, int], str] = {}
        self.dirs: dict[Path, str] = {}
        from .hf_cache import is_hf_uri, resolve_hf

        for raw in reads:
            if raw is None or str(raw) == "-":
                continue
            if is_hf_uri(raw):  # the dataset's directory in the local cache
                self._add(resolve_hf(str(raw)), str(raw))
                continue
            self._add(Path(raw), str(raw))

    def _add(self, path: Path, label: str) -> None:
        require_regular(path)
        if not os.path.lexists(path):
            return
        resolved = path.resolve()
        self.paths.setdefault(resolved, label)
        try:
            st = os.stat(path)
        except OSError:
            return
        self.inodes.setdefault((st.st_dev, st.st_ino), label)
        if stat.S_ISDIR(st.st_mode):
            self.dirs.setdefault(resolved, label)
            self._add_tree(path, label)

    def _add_tree(self, root: Path, label: str) -> None:
        seen = 0
        for dirpath, dirnames, filenames in os.walk(root):
            for name in [*dirnames, *filenames]:
                seen += 1
                if seen > _DIR_LIMIT:
                    return
                p = Path(dirpath) / name
                self.paths.setdefault(p.resolve(), label)
                try:
                    st = os.stat(p)
                except OSError:
                    continue
                self.inodes.setdefault((st.st_dev, st.st_ino), label)

    def clash(self, out: Path) -> str | None:
        """Why writing ``out`` would touch an input, or None."""
        resolved = out.resolve()
        for d, inside in self.dirs.items():
            if resolved != d and resolved.is_relative_to(d):
                return f"is inside the input directory {inside}"
        if resolved in self.dirs:
            return f"is the input directory {self.dirs[resolved]}"
        label = self.paths.get(resolved)
        if label is None and os.path.exists(out):
            st = os.stat(out)
            label = self.inodes.get((st.st_dev, st.st_ino))
        if label is None:
            return None
        return "is the input file" if label == str(out) else f"is the input {label}"

    def inside(self, out_dir: Path) -> str | None:
        """An input that lies inside the output directory ``out_dir``, or None."""
        resolved = out_dir.resolve()
        for p, label in self.paths.items():
            if p == resolved or p.is_relative_to(resolved):
                return label
        return None


def check_outputs(reads: Iterable[PathLike | None], writes: Iterable[PathLike | None] = (),
                  *, overwrite: bool = False,
                  out_dirs: Iterable[PathLike | None] = (), make_parents: bool = False) -> None:
    """Refuse, before any work, a command whose outputs would touch its inputs.

    ``reads``: every path the command reads (inputs, config, session map); directories are
    expanded to the files inside them. ``writes``: every file it writes (``-`` and None are
    skipped). ``out_dirs``: every directory it fills. Raises ``ReaderError`` for an input that
    is a FIFO/device and ``WriterError`` when an output is an input, lies inside an input
    directory, contains an input, is named twice, has no parent directory (unless
    ``make_parents``: the command creates it), or exists and ``overwrite`` is false."""
    known = _Reads(reads)
    seen: dict[Path, str] = {}
    outs = [(Path(w), False) for w in writes if w is not None and str(w) != "-"]
    outs += [(Path(d), True) for d in out_dirs if d is not None]
    for out, is_dir in outs:
        why = known.clash(out)
        if why is not None:
            raise WriterError(f"output {out} {why}; choose a different output path "
                              f"(an input is never written)")
        if is_dir:
            holds = known.inside(out)
            if holds is not None:
                raise WriterError(f"output folder {out} contains the input {holds}; "
                                  f"choose a different output path (an input is never written)")
        resolved = out.resolve()
        if resolved in seen:
            raise WriterError(f"outputs {seen[resolved]} and {out} are the same path; "
                              f"give each output its own path")
        seen[resolved] = str(out)
        parent = out.parent if str(out.parent) else Path(".")
        if not make_parents and not parent.is_dir():
            raise WriterError(f"output directory {parent} does not exist")
        if not os.path.lexists(out):
            continue
        if is_dir:
            if not out.is_dir():
                raise WriterError(f"output {out} exists and is not a directory; "
                                  f"choose another path")
            if not overwrite and any(out.iterdir()):
                raise WriterError(f"output folder {out} already exists and is not empty; "
                                  f"{OVERWRITE_HINT}")
            continue
        if out.is_dir():
            raise WriterError(f"output {out} is a directory; give a file path")
        refuse_existing(out, overwrite)


def refuse_existing(out: PathLike, overwrite: bool) -> None:
    """The one message for an existing output without ``--overwrite``."""
    if not overwrite and os.path.lexists(out):
        raise WriterError(f"output {out} already exists; {OVERWRITE_HINT}")
