"""Bounded, preallocated ring buffers of timestamped vectors, one per stream.

Subscription callbacks call :meth:`RingBuffer.append` (a couple of array stores, no allocation
after the first message fixes the width), a decoded batch :meth:`RingBuffer.extend`; the audit
thread calls :meth:`RingBuffer.window`, which copies the rows inside the window out under the
same lock. Overwriting a row that is still inside the window is a drop by our own buffer and
is counted (``dropped``), so the benchmark can show it never happens at the configured rates.
"""
from __future__ import annotations

import threading

import numpy as np
from numpy.typing import NDArray

__all__ = ["RingBuffer"]

FloatArray = NDArray[np.float64]


def _sorted(t: FloatArray) -> bool:
    return bool(len(t) < 2 or np.all(t[1:] >= t[:-1]))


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

    def extend(self, t: FloatArray, x: FloatArray) -> None:
        """Store rows in stamp order, as :meth:`append` does one by one (the same drops), in
        a few array stores; the caller has checked the width."""
        n = len(t)
        if n > self.capacity:   # more than the buffer holds: row by row
            for k in range(n):
                self.append(float(t[k]), x[k])
            return
        if n == 0:
            return
        with self.lock:
            if self._x is None:
                self._allocate(x.shape[1])
            assert self._x is not None
            idx = (self._head + np.arange(n)) % self.capacity
            free = self.capacity - self._size      # rows written before one is overwritten
            if n > free:
                old = self._t[idx[free:]]
                self.dropped += int(np.count_nonzero(old >= t[free:] - self.window_s))
            self._t[idx] = t
            self._x[idx] = x
            self._size = min(self.capacity, self._size + n)
            self._head = int((self._head + n) % self.capacity)
            if t[-1] > self.newest:
                self.newest = float(t[-1])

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
            end = start + self._size
            if end <= self.capacity:          # one contiguous run: slices, no index arrays
                t, x = self._t[start:end], self._x[start:end]
            else:
                t = np.concatenate((self._t[start:], self._t[:end - self.capacity]))
                x = np.concatenate((self._x[start:], self._x[:end - self.capacity]))
            first = int(np.searchsorted(t, since, side="left")) if _sorted(t) else None
            if first is not None:
                return t[first:].copy(), x[first:].copy()
            keep = t >= since
            return t[keep], x[keep]
