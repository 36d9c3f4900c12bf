"""Ctrl-C and SIGTERM as one exception, and a check that an interrupt was not swallowed.

An interrupt that lands inside a C extension's cleanup (h5py deallocating an object, for one)
is printed as "Exception ignored" and the program carries on. The handler therefore also
remembers the signal, and a writer calls :func:`raise_if_interrupted` before it commits (the
final rename), so such a run still stops and leaves nothing behind.
"""
from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Iterator
from types import FrameType, TracebackType
from typing import Any

__all__ = ["Interrupted", "InterruptGuard", "raise_if_interrupted", "signals_blocked",
           "STOP_SIGNALS"]

#: the signals that stop a command (SIGKILL cannot be caught)
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """The run was stopped by SIGINT or SIGTERM; ``exit_code`` is 128 + the signal number."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


class InterruptGuard:
    """While active, SIGINT and SIGTERM raise :class:`Interrupted` and are remembered.

    Interrupts swallowed by a ``__del__``/``__dealloc__`` are not printed (the remembered
    signal is re-raised by :func:`raise_if_interrupted` instead)."""

    def __init__(self) -> None:
        self.pending: int | None = None
        self._previous: dict[int, Any] = {}
        self._hook: Any = None

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        if self.pending is None:
            self.pending = int(signum)
        raise Interrupted(signum)

    def _unraisable(self, unraisable: Any) -> None:
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            return  # remembered in self.pending; raised again before anything is committed
        self._hook(unraisable)

    def __enter__(self) -> InterruptGuard:
        if threading.current_thread() is not threading.main_thread():
            return self  # signals are delivered to the main thread only
        for s in STOP_SIGNALS:
            self._previous[s] = signal.signal(s, self)
        self._hook = sys.unraisablehook
        sys.unraisablehook = self._unraisable
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        for s, h in self._previous.items():
            signal.signal(s, signal.SIG_DFL if h is None else h)  # None: set outside Python
        self._previous.clear()
        if self._hook is not None:
            sys.unraisablehook = self._hook
            self._hook = None


def raise_if_interrupted() -> None:
    """Raise :class:`Interrupted` when an active guard saw a signal (even a swallowed one)."""
    for s in STOP_SIGNALS:
        h = signal.getsignal(s)
        if isinstance(h, InterruptGuard) and h.pending is not None:
            raise Interrupted(h.pending)


@contextlib.contextmanager
def signals_blocked() -> Iterator[None]:
    """Hold SIGINT/SIGTERM back for a few system calls that must not be separated (creating
    a temporary file and taking charge of it; removing it); they are delivered afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)
