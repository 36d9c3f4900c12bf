"""The live window audit gives the results it gave before it was made faster: every audit of
a replayed stream (a fast jittered state stream, dropped ticks, a silence, a publisher
restart, a reset) against the outcomes recorded then (``window_replay.py``)."""
from __future__ import annotations

import json
import math
from typing import Any

import pytest

from .window_replay import CASES, GOLDEN, outcomes


def _same(got: Any, want: Any, where: str) -> None:
    """Equal, floats to 1e-9 relative (the core's promise for its scores)."""
    if isinstance(want, float) and isinstance(got, (int, float)):
        assert math.isclose(got, want, rel_tol=1e-9, abs_tol=1e-12) or (
            math.isnan(got) and math.isnan(want)), f"{where}: {got!r} != {want!r}"
    elif isinstance(want, dict):
        assert isinstance(got, dict) and sorted(got) == sorted(want), f"{where}: keys differ"
        for k in want:
            _same(got[k], want[k], f"{where}.{k}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), f"{where}: lengths differ"
        for i, (g, w) in enumerate(zip(got, want)):
            _same(g, w, f"{where}[{i}]")
    else:
        assert got == want, f"{where}: {got!r} != {want!r}"


@pytest.mark.parametrize("case", sorted(CASES))
def test_every_audit_of_a_replayed_stream_is_as_recorded(case: str) -> None:
    want = json.loads(GOLDEN.read_text())[case]
    got = outcomes(case)
    assert len(got) == len(want)
    assert sum(w["report"] is not None for w in want) >= 10    # the stream gets audited
    for i, (g, w) in enumerate(zip(got, want)):
        _same(g, w, f"{case} audit {i}")
