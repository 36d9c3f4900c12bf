"""Ring buffers: bounded, preallocated, copies out the window, counts what they drop."""
from __future__ import annotations

import numpy as np

from actsync_ros.monitor.buffers import RingBuffer


def test_window_returns_rows_in_order_after_wrapping() -> None:
    buf = RingBuffer(capacity=8, window_s=100.0)
    for i in range(13):
        buf.append(float(i), np.array([i, -i], dtype=float))
    t, x = buf.window(since=-np.inf)
    assert t.tolist() == [5.0, 6, 7, 8, 9, 10, 11, 12]
    assert x[:, 1].tolist() == [-5.0, -6, -7, -8, -9, -10, -11, -12]
    assert buf.dropped == 5  # those five were still inside the 100 s window


def test_rows_older_than_the_window_are_not_drops() -> None:
    buf = RingBuffer(capacity=4, window_s=2.0)
    for i in range(10):
        buf.append(float(i), np.zeros(1))
    assert buf.dropped == 0
    t, _ = buf.window(since=7.0)
    assert t.tolist() == [7.0, 8.0, 9.0]


def test_storage_is_allocated_once() -> None:
    buf = RingBuffer(capacity=16, window_s=1.0, width=3)
    store = buf._x
    for i in range(40):
        buf.append(i * 0.1, np.ones(3))
    assert buf._x is store and len(buf) == 16
    buf.clear()
    assert len(buf) == 0 and buf.window(-np.inf)[0].size == 0
