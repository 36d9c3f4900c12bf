"""The contract's promise, checked for one `actsync` run on one (possibly malformed) input.

The promise (CONTRACT.md, "Command line"): exit 0, 2 or 3 only; exit 2 prints exactly one line on
stderr; no traceback and no warning ever reaches the user; nothing a command reads changes;
no temporary file is left behind; no output exists unless the command succeeded.

`check` runs the real command line in-process (``actsync_ros.cli.main.main``) so that thousands
of cases fit in minutes; `TALLY` counts cases and broken promises per reader for `make fuzz`.
"""
from __future__ import annotations

import contextlib
import hashlib
import io
import os
import traceback
import warnings
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from actsync_ros.cli.main import main

__all__ = ["Outcome", "check", "digest", "TALLY", "record", "fuzz_examples", "mutate_bytes"]

ALLOWED_EXITS = (0, 2, 3)
#: reader name -> Counter({"cases": n, "broken": m, "exit_0": .., "exit_2": .., "exit_3": ..})
TALLY: dict[str, Counter[str]] = {}


def digest(path: Path) -> str:
    """Content hash of a file, or of every file under a directory (names included)."""
    path = Path(path)
    h = hashlib.sha256()
    if not path.exists() and not path.is_symlink():
        return "absent"
    if path.is_dir():
        for p in sorted(path.rglob("*")):
            h.update(str(p.relative_to(path)).encode())
            if p.is_file():
                h.update(p.read_bytes())
        return h.hexdigest()
    if not path.is_file():  # FIFO, device: identity only, never read
        st = path.stat()
        return f"special:{st.st_mode}:{st.st_ino}"
    h.update(path.read_bytes())
    return h.hexdigest()


def _tmp_files(dirs: Iterable[Path]) -> set[Path]:
    out: set[Path] = set()
    for d in dirs:
        if d.is_dir():
            out |= {p for p in d.iterdir() if p.name.endswith(".tmp") or ".tmp" in p.name}
    return out


@dataclass
class Outcome:
    argv: list[str]
    code: int | None
    stdout: str
    stderr: str
    broken: list[str] = field(default_factory=list)

    def __str__(self) -> str:
        return (f"actsync {' '.join(self.argv)} -> exit {self.code}\n"
                f"broken: {self.broken}\nstderr:\n{self.stderr[-3000:]}")


def check(argv: Sequence[str], *, reads: Sequence[Path], writes: Sequence[Path] = (),
          allowed: Sequence[int] = ALLOWED_EXITS) -> Outcome:
    """Run ``actsync ARGV`` in-process and list every broken promise in ``Outcome.broken``.

    ``reads``: every path the command reads (inputs, configs, session maps), checked unchanged.
    ``writes``: every path it may write; none may appear unless it exits 0.
    """
    argv = [str(a) for a in argv]
    reads = [Path(p) for p in reads]
    writes = [Path(p) for p in writes]
    before = {p: digest(p) for p in reads}
    existed = {p: p.exists() for p in writes}
    dirs = {p.parent for p in [*reads, *writes]} | {p for p in reads if p.is_dir()}
    tmp_before = _tmp_files(dirs)
    out, err = io.StringIO(), io.StringIO()
    broken: list[str] = []
    code: int | None
    with warnings.catch_warnings(record=True) as caught, \
            contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        warnings.simplefilter("always")
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
        except BaseException as exc:  # noqa: BLE001 - an escaping exception is the finding
            code = None
            broken.append(f"raised {type(exc).__name__}: {exc}".splitlines()[0][:300])
            err.write(traceback.format_exc())
    stderr = err.getvalue()
    if code is not None and code not in allowed:
        broken.append(f"exit {code} not in {tuple(allowed)}")
    if "Traceback (most recent call last)" in stderr and code is not None:
        broken.append("traceback on stderr")
    if code == 2:
        lines = [ln for ln in stderr.splitlines() if ln.strip()]
        if len(lines) != 1:
            broken.append(f"exit 2 with {len(lines)} stderr lines, expected 1")
    for w in caught:
        broken.append(f"warning {w.category.__name__}: {str(w.message)[:200]}")
    for p, d in before.items():
        if digest(p) != d:
            broken.append(f"input {p} was modified")
    if code != 0:
        for p, was in existed.items():
            if not was and p.exists():
                broken.append(f"output {p} exists after exit {code}")
    leftover = _tmp_files(dirs) - tmp_before
    if leftover:
        broken.append(f"temporary files left: {sorted(str(p) for p in leftover)}")
    return Outcome(argv, code, out.getvalue(), stderr, broken)


def record(reader: str, outcome: Outcome) -> Outcome:
    """Count one case for ``reader`` (for the `make fuzz` summary) and return it."""
    t = TALLY.setdefault(reader, Counter())
    t["cases"] += 1
    t[f"exit_{outcome.code}"] += 1
    if outcome.broken:
        t["broken"] += 1
    return outcome


def fuzz_examples(default: int) -> int:
    """Examples per property: ``ACTSYNC_FUZZ_EXAMPLES`` (set by `make fuzz`) or the default."""
    return int(os.environ.get("ACTSYNC_FUZZ_EXAMPLES", default))


def mutate_bytes(data: bytearray, edits: list[tuple[str, int, int, bytes]]) -> bytearray:
    """Apply byte edits ``(kind, offset, length, payload)`` in order: flip a bit, zero, set to
    0xff, overwrite with the payload, truncate, insert or delete; offsets past the end land on
    the last byte. An emptied buffer takes no further edits."""
    for kind, off, n, payload in edits:
        if not data:
            break
        off = min(off, len(data) - 1)
        if kind == "flip":
            data[off] ^= 1 << (payload[0] % 8)
        elif kind == "zero":
            data[off:off + n] = bytes(len(data[off:off + n]))
        elif kind == "ones":
            data[off:off + n] = b"\xff" * len(data[off:off + n])
        elif kind == "random":
            data[off:off + n] = payload[:len(data[off:off + n])]
        elif kind == "truncate":
            del data[off:]
        elif kind == "insert":
            data[off:off] = payload
        elif kind == "delete":
            del data[off:off + n]
    return data
