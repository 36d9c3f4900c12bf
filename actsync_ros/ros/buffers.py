"""Bounded, preallocated ring buffers of timestamped vectors, one per stream.

Subscription callbacks call :meth:`RingBuffer.append` (a couple of array stores, no allocation
after the first message fixes the width); the audit thread calls :meth:`RingBuffer.window`,
which copies the rows inside the window out under the same lock. Overwriting a row that is
still inside the window is a drop by our own buffer and is counted (``dropped``), so the
benchmark can show it never happens at the configured rates.
"""
from __future__ import annotations

import threading

import numpy as np
from numpy.typing import NDArray

__all__ = ["RingBuffer"]

FloatArray = NDArray[np.float64]


class RingBuffer:
    def __init__(self, capacity: int, window_s: float, width: int | None = None) -> None:
        if capacity < 2:
            raise ValueError(f"capacity must be >= 2, got {capacity}")
        self.capacity = int(capacity)
        self.window_s = float(window_s)
        self.lock = threading.Lock()
        self._t = np.zeros(self.capacity)
        self._x: FloatArray | None = None
        self.width: int | None = None
        if width is not None:
            self._allocate(width)
        self._head = 0          # next row to write
        self._size = 0
        self.newest = -np.inf
        self.dropped = 0        # rows overwritten while still inside the window

    def _allocate(self, width: int) -> None:
        self.width = int(width)
        self._x = np.zeros((self.capacity, self.width))

    def __len__(self) -> int:
        return self._size

    def append(self, t: float, x: FloatArray) -> None:
        """Store one row; the caller has checked that ``len(x) == width`` (or set it)."""
        with self.lock:
            if self._x is None:
                self._allocate(len(x))
            assert self._x is not None
            i = self._head
            if self._size == self.capacity:
                if self._t[i] >= t - self.window_s:
                    self.dropped += 1
            else:
                self._size += 1
            self._t[i] = t
            self._x[i] = x
            self._head = (i + 1) % self.capacity
            if t > self.newest:
                self.newest = t

    def clear(self) -> None:
        with self.lock:
            self._head = 0
            self._size = 0
            self.newest = -np.inf

    def window(self, since: float) -> tuple[FloatArray, FloatArray]:
        """Copies of the rows with stamp >= ``since``, oldest first."""
        with self.lock:
            if self._x is None or self._size == 0:
                return np.zeros(0), np.zeros((0, self.width or 0))
            start = (self._head - self._size) % self.capacity
            idx = (start + np.arange(self._size)) % self.capacity
            t = self._t[idx]
            keep = t >= since
            return t[keep], self._x[idx[keep]]
