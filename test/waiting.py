"""The one way tests wait: poll a condition until it holds or a deadline passes, never a
fixed sleep (on a loaded machine things take as long as they take)."""
from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any


def poll_until(predicate: Callable[[], Any], timeout: float, every: float = 0.05) -> Any:
    """``predicate()``'s first truthy value within ``timeout`` seconds (polled every
    ``every``), else its falsy value at the deadline."""
    end = time.monotonic() + timeout
    while True:
        value = predicate()
        if value or time.monotonic() >= end:
            return value
        time.sleep(every)
