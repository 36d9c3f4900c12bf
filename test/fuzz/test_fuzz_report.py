"""Fuzz `actsync report`: a real audit report with fields dropped, replaced by any JSON value
(nulls, strings, NaN, huge numbers, nested lists), nested fields mutated, or the text cut or
garbled. Every case keeps the promise: exit 0 with a complete page, or exit 2 with one line
and nothing written."""
from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from actsync_ros.core import audit
from actsync_ros.core.perturb import label_shift
from actsync_ros.core.synthetic import synthetic_corpus
from test.fuzz.promise import check, fuzz_examples, record

JSON = st.recursive(
    st.none() | st.booleans() | st.integers(-10**30, 10**30)
    | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=30),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner,
                                                                  max_size=4),
    max_leaves=12)


@pytest.fixture(scope="module")
def report() -> dict[str, Any]:
    rep = audit(label_shift(synthetic_corpus(40, seed=3), 2)).to_dict()
    rep.update(shift_interval=[-2.5, -1.5], channels=[{"name": "arm", "shift": -2}],
               segments=[{"episodes": [0, 39], "shift": -2, "confidence": 0.3}],
               input_meta={"skipped": [{"input": "x", "reason": "y"}]})
    return rep


def _mutate(doc: dict[str, Any], data: st.DataObject) -> str:
    how = data.draw(st.sampled_from(("drop", "replace", "nested", "cut", "garble")))
    keys = sorted(doc)
    if how == "drop":
        for k in data.draw(st.lists(st.sampled_from(keys), max_size=4, unique=True)):
            doc.pop(k, None)
    elif how == "replace":
        doc[data.draw(st.sampled_from(keys))] = data.draw(JSON)
    elif how == "nested":
        key = data.draw(st.sampled_from(("scores", "sessions", "channels", "segments",
                                         "input_meta", "shift_interval")))
        value = doc.get(key)
        if isinstance(value, list) and value:
            i = data.draw(st.integers(0, len(value) - 1))
            if isinstance(value[i], dict) and value[i]:
                value[i][data.draw(st.sampled_from(sorted(value[i])))] = data.draw(JSON)
            else:
                value[i] = data.draw(JSON)
        elif isinstance(value, dict):
            value["skipped"] = data.draw(JSON)
    text = json.dumps(doc, allow_nan=True)
    if how == "cut":
        text = text[:data.draw(st.integers(0, len(text)))]
    elif how == "garble":
        i = data.draw(st.integers(0, len(text) - 1))
        text = text[:i] + data.draw(st.text(min_size=1, max_size=5)) + text[i + 1:]
    return text


@settings(max_examples=fuzz_examples(120), deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data())
def test_any_report_file_keeps_the_promise(report: dict[str, Any], data: st.DataObject
                                           ) -> None:
    doc = json.loads(json.dumps(report))
    text = _mutate(doc, data)
    with tempfile.TemporaryDirectory() as tmp:
        src, out = Path(tmp) / "r.json", Path(tmp) / "r.html"
        src.write_text(text, encoding="utf-8")
        res = record("report-json", check(["report", src, "-o", out], reads=[src],
                                          writes=[out]))
        assert not res.broken, res
        assert res.code in (0, 2), res
        if res.code == 0:
            page = out.read_text(encoding="utf-8")
            assert page.startswith("<!DOCTYPE html>") and page.rstrip().endswith("</html>")
            assert "<script" not in page.lower()


def test_a_report_with_nan_and_infinite_scores_renders(report: dict[str, Any],
                                                       tmp_path: Path) -> None:
    doc = json.loads(json.dumps(report))
    doc["scores"][0]["score"] = math.nan
    doc["scores"][1]["score"] = math.inf
    src, out = tmp_path / "r.json", tmp_path / "r.html"
    src.write_text(json.dumps(doc, allow_nan=True))
    res = check(["report", src, "-o", out], reads=[src], writes=[out])
    assert not res.broken and res.code in (0, 2), res
