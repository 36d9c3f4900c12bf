"""The window audits in a worker process, off the node's interpreter.

The node's callbacks and its audit thread share one interpreter (one GIL): an audit that runs
there is stalled by 1 kHz callbacks and stalls them in turn. :class:`AuditWorker` runs
:func:`~actsync_ros.monitor.session.run_audit` in a separate process: a fresh interpreter
(``python -m actsync_ros.monitor.worker``, so nothing of the caller's ``__main__`` is run
again there, and no fork of a process that runs DDS threads). The audit thread sends one
batch of :class:`AuditJob` per audit period through a socket pair (the windows' arrays,
pickled: one copy of ~1 MB for a 30 s window of 1 kHz state) and blocks, without the GIL,
until the outcomes come back. The worker ignores SIGINT (Ctrl-C reaches the whole process
group; the node stops it) and ends when its socket closes, so it never outlives the node.

The arrays do not go through the socket: the node copies a batch's arrays into one shared
memory file (``memfd``, inherited by the worker at start, grown when a batch needs more) and
sends only their offsets and shapes. Pickling megabytes into a socket costs the node's
interpreter dozens of GIL hand-offs per batch under load; one ``memcpy`` per array does not
(``benchmarks/bench_monitor.py`` measures both ways). The node writes the next batch only
after the worker has answered the last one, so the two never touch the memory at once.
"""
from __future__ import annotations

import mmap
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from .session import AuditJob, AuditOutcome, run_audit

__all__ = ["AuditWorker", "WorkerError"]


class WorkerError(RuntimeError):
    """The worker process died or failed an audit (a bug: the node stops and says so)."""


_ARRAYS = ("t_state", "x_state", "t_command", "x_command")


class _Ref(NamedTuple):
    """Where one array of a batch lies in the shared memory."""
    offset: int
    shape: tuple[int, ...]


class _Shared:
    """The batch memory: a memfd both processes map; the node grows it, the worker follows."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self.map: mmap.mmap | None = None

    def ensure(self, size: int, grow: bool) -> mmap.mmap:
        if self.map is None or len(self.map) < size:
            if grow:
                os.ftruncate(self.fd, max(size, 2 * (len(self.map) if self.map else 0),
                                          8 << 20))
            if self.map is not None:
                self.map.close()
            self.map = mmap.mmap(self.fd, os.fstat(self.fd).st_size)
        return self.map

    def put(self, jobs: Sequence[AuditJob]) -> list[tuple[AuditJob, tuple[_Ref, ...]]]:
        arrays = [np.ascontiguousarray(getattr(j, a), dtype=np.float64)
                  for j in jobs for a in _ARRAYS]
        total = sum(-(-a.nbytes // 8) * 8 for a in arrays)
        buf = np.frombuffer(self.ensure(total, grow=True), dtype=np.uint8)
        refs, at = [], 0
        for a in arrays:
            buf[at:at + a.nbytes] = a.reshape(-1).view(np.uint8)
            refs.append(_Ref(at, a.shape))
            at += -(-a.nbytes // 8) * 8
        e = np.zeros(0)
        k = len(_ARRAYS)
        return [(j._replace(t_state=e, x_state=e, t_command=e, x_command=e),
                 tuple(refs[i * k:(i + 1) * k])) for i, j in enumerate(jobs)]

    def get(self, batch: Sequence[tuple[AuditJob, tuple[_Ref, ...]]]) -> list[AuditJob]:
        end = max((r.offset + 8 * int(np.prod(r.shape)) for _, refs in batch for r in refs),
                  default=0)
        mem = self.ensure(end, grow=False)
        out = []
        for job, refs in batch:
            ts, xs, tc, xc = (np.frombuffer(mem, dtype=np.float64, count=int(np.prod(r.shape)),
                                            offset=r.offset).reshape(r.shape).copy()
                              for r in refs)
            out.append(job._replace(t_state=ts, x_state=xs, t_command=tc, x_command=xc))
        return out


def _serve(conn: Connection, shared: _Shared | None) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    while True:
        try:
            batch = conn.recv()
        except (EOFError, OSError):
            return                      # the node went away
        if batch is None:
            return
        try:
            jobs = batch if shared is None else shared.get(batch)
            out: Any = [run_audit(j) for j in jobs]
        except Exception as err:  # a process boundary: hand the bug back to the node
            out = f"{type(err).__name__}: {err}"
        conn.send(out)


class AuditWorker:
    """One worker process; :meth:`run` audits a batch of windows there, in order."""

    def __init__(self, shared_memory: bool = True) -> None:
        ours, theirs = socket.socketpair()
        root = str(Path(__file__).resolve().parents[2])   # the tree actsync_ros is in
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
        self._shared = _Shared(os.memfd_create("actsync-audit")) if shared_memory else None
        fds = (theirs.fileno(),) + ((self._shared.fd,) if self._shared else ())
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "actsync_ros.monitor.worker", *map(str, fds)],
            pass_fds=fds, stdin=subprocess.DEVNULL, env=env)
        theirs.close()
        self._conn = Connection(ours.detach())
        self.transfer_ms = 0.0          # the last batch: send + receive, minus the audits

    @property
    def pid(self) -> int | None:
        return self._proc.pid

    def run(self, jobs: Sequence[AuditJob]) -> list[AuditOutcome]:
        t0 = time.perf_counter()
        try:
            self._conn.send(list(jobs) if self._shared is None else self._shared.put(jobs))
            out = self._conn.recv()
        except (EOFError, OSError) as err:
            try:
                code = self._proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                code = None
            raise WorkerError(f"the audit worker process ended (exit code {code}): "
                              f"{err or 'connection closed'}") from err
        if isinstance(out, str):
            raise WorkerError(f"the audit worker failed: {out}")
        total = (time.perf_counter() - t0) * 1000
        self.transfer_ms = max(0.0, total - sum(o.audit_ms for o in out))
        return list(out)

    def close(self, timeout: float = 10.0) -> None:
        try:
            self._conn.send(None)
        except OSError:
            pass
        self._conn.close()
        try:
            self._proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self._proc.terminate()
            self._proc.wait(timeout)
        if self._shared is not None:
            if self._shared.map is not None:
                self._shared.map.close()
            os.close(self._shared.fd)
            self._shared = None


if __name__ == "__main__":
    _serve(Connection(int(sys.argv[1])),
           _Shared(int(sys.argv[2])) if len(sys.argv) > 2 else None)
