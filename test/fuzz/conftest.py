"""Fuzz session: write the per-reader tally when ACTSYNC_FUZZ_REPORT names a file."""
from __future__ import annotations

import json
import os
from pathlib import Path

from .promise import TALLY


def pytest_sessionfinish(session, exitstatus):  # type: ignore[no-untyped-def]
    dest = os.environ.get("ACTSYNC_FUZZ_REPORT")
    if not dest or not TALLY:
        return
    rows = {k: dict(v) for k, v in sorted(TALLY.items())}
    Path(dest).write_text(json.dumps({"schema": "actsync.fuzz/1", "readers": rows}, indent=2)
                          + "\n")
