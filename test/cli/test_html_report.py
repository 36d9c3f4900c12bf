"""`actsync report REPORT.json -o report.html` and `actsync audit ... --html out.html`: one
self-contained page per audit, checked as text and in a real headless Chromium."""
from __future__ import annotations

import json
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from test.browser import Browser, browser_or_skip
from test.conftest import ROOT, run_cli
from test.fuzz.promise import check

SAMPLE = ROOT / "actsync_ros" / "data" / "lift_sample.hdf5"


@pytest.fixture(scope="module")
def audited(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The bundled Lift sample with a label shift of 2, audited as a user would."""
    d = tmp_path_factory.mktemp("report")
    shifted = d / "lift_k2.hdf5"
    assert run_cli("corrupt", str(SAMPLE), str(shifted), "--shift", "2").returncode == 0
    proc = run_cli("audit", str(shifted), "--json", str(d / "k2.json"), "--html",
                   str(d / "audit.html"))
    assert proc.returncode == 0, proc.stderr
    proc = run_cli("report", str(d / "k2.json"), "-o", str(d / "k2.html"))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"actsync report: wrote {d / 'k2.html'} (decision inspect, " \
                                  f"shift -2)"
    return {"dir": d, "json": d / "k2.json", "html": d / "k2.html", "audit": d / "audit.html"}


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    yield from browser_or_skip()


def _self_contained(text: str) -> None:
    assert not re.search(r"<(script|img|link|iframe|object|embed)\b", text, re.I)
    assert set(re.findall(r"https?://[^\"' <]+", text)) <= {"http://www.w3.org/2000/svg"}


def test_audit_html_and_report_html_are_the_same_page(audited: dict[str, Path]) -> None:
    a, b = audited["audit"].read_text(), audited["html"].read_text()
    _self_contained(a)
    _self_contained(b)
    strip = re.compile(r", from [^<]*")           # `report` names the JSON it was made from
    assert strip.sub("", a) == strip.sub("", b)


def _page(browser: Browser, path: Path) -> dict[str, Any]:
    browser.navigate(path.as_uri())
    return browser.evaluate("""(() => {
      const q = s => document.querySelector(s);
      const v = q('#verdict');
      const chosen = q('#scores [data-role=chosen]');
      const pts = [...document.querySelectorAll('#scores circle.point')];
      return {decision: v.dataset.decision, shift: v.dataset.shift,
              badge: q('#verdict .decision').textContent,
              headline: q('#verdict .headline').textContent,
              reasons: [...document.querySelectorAll('#verdict li')].map(l => l.textContent),
              chosen: chosen && {shift: chosen.dataset.shift, x: +chosen.getAttribute('x1')},
              points: pts.map(p => ({shift: +p.dataset.shift, x: +p.getAttribute('cx'),
                                     y: +p.getAttribute('cy'),
                                     best: p.classList.contains('best')})),
              curve: document.querySelectorAll('#scores polyline.curve').length,
              interval: (() => { const r = q('#scores [data-role=interval]');
                                 return r && [+r.dataset.lo, +r.dataset.hi]; })(),
              sessions: [...document.querySelectorAll('#sessions tbody tr')]
                          .map(r => [...r.cells].map(c => c.textContent)),
              channels: [...document.querySelectorAll('#channels tbody tr')]
                          .map(r => [...r.cells].map(c => c.textContent)),
              segments: [...document.querySelectorAll('#segments tbody tr')]
                          .map(r => [...r.cells].map(c => c.textContent)),
              skipped: [...document.querySelectorAll('#skipped tbody tr')]
                          .map(r => [...r.cells].map(c => c.textContent)),
              plots: [...document.querySelectorAll('svg.plot')].map(s => s.id),
              scripts: document.scripts.length,
              width: document.documentElement.scrollWidth};
    })()""")


def test_report_renders_verdict_score_curve_and_sessions(audited: dict[str, Path],
                                                         browser: Browser) -> None:
    doc = json.loads(audited["json"].read_text())
    page = _page(browser, audited["html"])
    assert (page["decision"], page["shift"], page["badge"]) == ("inspect", "-2", "INSPECT")
    assert page["headline"].startswith("commands lead the state by 2 frames (100 ms), "
                                       "confidence ")
    assert page["reasons"] == doc["reasons"]
    # the curve: one point per finite score, the chosen shift marked at the lowest score
    finite = [s for s in doc["scores"] if s["score"] is not None]
    assert page["curve"] >= 1 and len(page["points"]) == len(finite)
    best = [p for p in page["points"] if p["best"]]
    assert [p["shift"] for p in best] == [-2] and page["chosen"]["shift"] == "-2"
    assert page["chosen"]["x"] == pytest.approx(best[0]["x"], abs=0.1)
    lowest = min(finite, key=lambda s: s["score"])["shift"]
    assert max(page["points"], key=lambda p: p["y"])["shift"] == lowest == -2  # y grows down
    assert [r[0] for r in page["sessions"]] == [s["id"] for s in doc["sessions"]]
    assert page["sessions"][0][2] == "-2"
    assert page["scripts"] == 0 and page["width"] <= 1280     # nothing runs, nothing overflows
    assert browser.console == []


def test_per_channel_per_segment_and_skipped_inputs_are_shown(audited: dict[str, Path],
                                                              browser: Browser,
                                                              tmp_path: Path) -> None:
    """A report with the wave-2 fields (channels, segments, interval, skipped inputs) and
    session names that are markup: every table and plot, and the names shown as text."""
    doc = json.loads(audited["json"].read_text())
    evil = '<script>document.title="owned"</script><img src=x onerror=alert(1)>'
    doc.update(
        shift_subframe=-1.8, shift_interval=[-2.4, -1.5], stability=0.9,
        sessions=[{"id": "day1", "n_episodes": 10, "shift": -2, "confidence": 0.3},
                  {"id": evil, "n_episodes": 9, "shift": -2, "confidence": 0.2},
                  {"id": "day3", "n_episodes": 6, "shift": None, "confidence": None}],
        channels=[{"name": "arm", "action_dims": "0-5", "state_keys": ["robot0_eef_pos"],
                   "shift": -2, "shift_subframe": -1.8, "confidence": 0.3,
                   "decision": "inspect"},
                  {"name": "gripper", "action_dims": "6", "state_keys": ["gripper_qpos"],
                   "shift": 0, "shift_subframe": 0.1, "confidence": 0.1, "decision": "warn"}],
        segments=[{"episodes": [0, 11], "shift": 0, "confidence": 0.2},
                  {"episodes": [12, 24], "shift": -2, "confidence": 0.3}],
        input_meta={"skipped": [{"input": "broken.hdf5", "reason": "not HDF5"}]},
        inputs=[f"/data/{evil}.hdf5"])
    doc["scores"][3]["score"] = None                       # a shift with no finite score
    src = tmp_path / "wave2.json"
    src.write_text(json.dumps(doc))
    out = tmp_path / "wave2.html"
    res = check(["report", str(src), "-o", str(out)], reads=[src], writes=[out])
    assert res.code == 0 and not res.broken, res
    _self_contained(out.read_text())
    page = _page(browser, out)
    assert page["interval"] == [-2.4, -1.5]
    assert [r[0] for r in page["sessions"]] == ["day1", evil, "day3"]
    assert page["sessions"][2][2:] == ["\u2013", "\u2013"]
    assert [r[0] for r in page["channels"]] == ["arm", "gripper"]
    assert page["channels"][1][1:4] == ["6", "gripper_qpos", "+0"]
    assert page["segments"] == [["0 .. 11", "+0", "0.2"], ["12 .. 24", "-2", "0.3"]]
    assert page["skipped"] == [["broken.hdf5", "not HDF5"]]
    assert {"scores", "sessions-plot", "channels-plot", "segments-plot"} <= set(page["plots"])
    assert len(page["points"]) == len(doc["scores"]) - 1
    assert page["curve"] == 2                              # the curve breaks at the gap
    assert page["scripts"] == 0 and browser.evaluate("document.title") != "owned"


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


@pytest.mark.parametrize("content, says", [
    ("{not json", "not JSON"),
    ("[1, 2]", "not an actsync audit report"),
    ('{"schema": "other/1"}', "schema is 'other/1', not 'actsync.audit/1'"),
    ('{"schema": "actsync.audit/1", "shift": 1}', "the report lacks confidence, decision"),
    ('{"schema": "actsync.audit/1", "shift": "1", "confidence": 0.1, "decision": "clean", '
     '"reasons": [], "scores": [{"shift": 0}], "sessions": []}', "shift is not an integer"),
    ('{"schema": "actsync.audit/1", "shift": 1, "confidence": 0.1, "decision": "clean", '
     '"reasons": [], "scores": [{"shift": 0, "score": "x"}], "sessions": []}',
     "scores is not a list of {shift, score}"),
])
def test_what_is_not_a_report_is_one_line_and_nothing_written(tmp_path: Path, content: str,
                                                              says: str) -> None:
    src = _write(tmp_path / "r.json", content)
    out = tmp_path / "r.html"
    res = check(["report", str(src), "-o", str(out)], reads=[src], writes=[out])
    assert res.code == 2 and not res.broken, res
    assert says in res.stderr and not out.exists()


def test_outputs_follow_the_one_rule(audited: dict[str, Path], tmp_path: Path) -> None:
    src = audited["json"]
    out = _write(tmp_path / "old.html", "old page")
    res = check(["report", str(src), "-o", str(out)], reads=[src, out])
    assert res.code == 2 and not res.broken and "already exists; add --overwrite" in res.stderr
    res = check(["report", str(src), "-o", str(out), "--overwrite"], reads=[src])
    assert res.code == 0 and not res.broken, res
    assert out.read_text().startswith("<!DOCTYPE html>")
    res = check(["report", str(src), "-o", str(src)], reads=[src])
    assert res.code == 2 and not res.broken and "is the input" in res.stderr
    missing = tmp_path / "missing.json"
    res = check(["report", str(missing), "-o", str(tmp_path / "m.html")], reads=[],
                writes=[tmp_path / "m.html"])
    assert res.code == 2 and not res.broken, res
    res = check(["report", str(src), "-o", str(tmp_path / "no" / "dir.html")], reads=[src])
    assert res.code == 2 and not res.broken and "does not exist" in res.stderr


def test_audit_html_refuses_an_existing_page(audited: dict[str, Path], tmp_path: Path
                                             ) -> None:
    shifted = audited["dir"] / "lift_k2.hdf5"
    out = _write(tmp_path / "page.html", "keep me")
    res = check(["audit", str(shifted), "--html", str(out)], reads=[shifted, out])
    assert res.code == 2 and not res.broken and "already exists" in res.stderr
    assert out.read_text() == "keep me"
