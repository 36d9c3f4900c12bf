"""config/diagnostic_aggregator.yaml and config/foxglove_layout.json: both parse, and what they
name (topics, status names, keys) is what the monitor really publishes. The statuses here come
from the monitor's own session logic and conversion, fed a shifted teleoperation stream."""
from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest
import yaml

from actsync_ros.monitor.config import GLOBAL_DEFAULTS
from actsync_ros.ros.diagnostics import NUMERIC_KEYS, STATUS_KEYS, to_array

from ..monitor.streams import session_monitor, teleop

ROOT = Path(__file__).resolve().parents[2]
AGGREGATOR = ROOT / "config" / "diagnostic_aggregator.yaml"
LAYOUT = ROOT / "config" / "foxglove_layout.json"


@pytest.fixture(scope="module")
def published() -> Any:
    """A DiagnosticArray as the node publishes it, after a real audit of a shifted stream."""
    from builtin_interfaces.msg import Time

    mon = session_monitor()
    for e in teleop(5, 12.0, lead=2):
        mon.ingest(e.role, e.stamp, e.value, 0.0, e.stamp)
    res = mon.evaluate(12.0, 12.0)
    assert res.values["shift_frames"] == "-2"
    return to_array([res], Time(sec=12))


# ---- diagnostic_aggregator -------------------------------------------------------------------
def _generic_match(analyzer: dict[str, Any], name: str) -> bool:
    """GenericAnalyzer's match rule: name, startswith, contains or regex on the status name."""
    return (name in analyzer.get("name", []) or name in analyzer.get("expected", [])
            or any(name.startswith(p) for p in analyzer.get("startswith", []))
            or any(p in name for p in analyzer.get("contains", []))
            or any(re.fullmatch(p, name) for p in analyzer.get("regex", [])))


def test_aggregator_groups_every_actsync_status_under_one_path(published: Any) -> None:
    doc = yaml.safe_load(AGGREGATOR.read_text())
    params = doc["analyzers"]["ros__parameters"]
    assert isinstance(params["path"], str) and params["path"]
    analyzers = {k: v for k, v in params.items() if isinstance(v, dict)}
    assert list(analyzers) == ["actsync"]
    a = analyzers["actsync"]
    assert a["type"] == "diagnostic_aggregator/GenericAnalyzer" and a["path"] == "actsync"
    assert all(_generic_match(a, st.name) for st in published.status)
    for other in ("motor: left", "arm driver", "actsync_monitor", "/actsync/report"):
        assert not _generic_match(a, other), other
    # a silent monitor goes stale there, but never between two of its audits
    assert float(a["timeout"]) >= 3 * float(GLOBAL_DEFAULTS["audit_period_s"])
    assert a.get("discard_stale") is False


# ---- Foxglove ----------------------------------------------------------------------------------
SEGMENT = re.compile(r'(?P<field>\w+)(?P<slice>\[:\])?'
                     r'(?:\{(?P<key>\w+)==(?P<value>"[^"]*"|\$\w+|[-\w.]+)\})?')


def message_path(path: str, topics: dict[str, Any], variables: dict[str, Any]) -> list[Any]:
    """Foxglove's message-path syntax, the part the layout uses: /topic.field[:]{key==value}
    ... with quoted strings and $global variables. Returns the matching leaf values."""
    topic, _, rest = path.partition(".")
    items = [topics[topic]]
    for seg in rest.split("."):
        m = SEGMENT.fullmatch(seg)
        assert m, f"unsupported path segment {seg!r} in {path}"
        items = [getattr(i, m["field"]) for i in items]
        if m["slice"]:
            items = [x for i in items for x in i]
        if m["key"]:
            want = m["value"]
            want = (want[1:-1] if want.startswith('"') else
                    variables[want[1:]] if want.startswith("$") else want)
            items = [i for i in items if str(getattr(i, m["key"])) == str(want)]
    return items


def _panels(layout: Any) -> list[str]:
    if isinstance(layout, str):
        return [layout]
    return _panels(layout["first"]) + _panels(layout["second"])


def test_foxglove_layout_panels_read_what_the_node_publishes(published: Any) -> None:
    doc = json.loads(LAYOUT.read_text())
    panels = _panels(doc["layout"])
    assert sorted(panels) == sorted(doc["configById"])               # every panel is placed
    kinds = [p.split("!")[0] for p in panels]
    assert kinds.count("DiagnosticSummary") == 1 and kinds.count("DiagnosticStatusPanel") == 1
    assert kinds.count("Plot") == 2
    status = published.status[0]
    variables = doc["globalVariables"]
    assert variables["actsync_session"] == status.hardware_id        # the example session
    for pid, cfg in doc["configById"].items():
        kind = pid.split("!")[0]
        if kind == "DiagnosticSummary":
            assert cfg["topicToRender"] == "/diagnostics"
            # Foxglove filters on "<hardware_id>: <name>"
            label = f"{status.hardware_id}: {status.name}"
            assert cfg["hardwareIdFilter"] in label and cfg["minLevel"] == 0
        elif kind == "DiagnosticStatusPanel":
            assert cfg["topicToRender"] == "/diagnostics"
            assert (cfg["selectedHardwareId"], cfg["selectedName"]) == (status.hardware_id,
                                                                        status.name)
    plotted = []
    for pid, cfg in doc["configById"].items():
        if not pid.startswith("Plot!"):
            continue
        for p in cfg["paths"]:
            key = re.search(r'\{key=="(\w+)"\}', p["value"])
            assert key and key[1] in STATUS_KEYS and key[1] in NUMERIC_KEYS, p["value"]
            got = message_path(p["value"], {"/diagnostics": published}, variables)
            assert len(got) == 1, p["value"]
            float(got[0])                      # Foxglove plots the number in the string
            plotted.append(key[1])
    assert sorted(plotted) == ["confidence", "latency_ms"]
    vals = {kv.key: kv.value for kv in status.values}
    # the latency plotted is the sub-frame shift's (shift -2 at 50 ms: within 0.6 frame of -100)
    assert float(vals["latency_ms"]) == pytest.approx(float(vals["shift_subframe"]) * 50, abs=0.5)
    assert abs(float(vals["latency_ms"]) + 100.0) < 30.0
