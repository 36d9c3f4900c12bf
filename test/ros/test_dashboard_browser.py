"""The dashboard page in a real headless Chromium: it renders one card per session from real
DiagnosticArrays sent over DDS, and updates when a new status arrives."""
from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import pytest

from ..browser import Browser, browser_or_skip
from .dashboard_proc import Dashboard, StatusPublisher, result
from .test_dashboard import check_status_schema

rclpy = pytest.importorskip("rclpy")


@pytest.fixture()
def browser() -> Iterator[Browser]:
    yield from browser_or_skip()


def _card(b: Browser, name: str) -> dict[str, Any]:
    return b.evaluate(f"""(() => {{
      const c = document.querySelector('.card[data-session="{name}"]');
      if (!c) return null;
      const t = s => c.querySelector(s).textContent;
      return {{level: c.dataset.level, badge: t('.badge'), shift: t('.shift'),
               latency: t('.latency'), direction: t('.direction'),
               confidence: t('.confidence'), decision: t('.decision'),
               message: t('.message'), reason: t('.reason'), updated: t('.updated'),
               line: c.querySelector('path.latency-line')?.getAttribute('d') || '',
               colour: getComputedStyle(c).borderLeftColor}};
    }})()""")


def test_page_renders_the_sessions_and_follows_new_statuses(browser: Browser) -> None:
    pub = StatusPublisher()
    dash = Dashboard()
    try:
        url = dash.wait_url()
        pub.wait_for_subscriber()
        t0 = time.time()
        lead = "commands lead the state by 2 frames (100 ms), confidence 0.51: repair before " \
               "training"
        for i in range(3):
            pub.publish([result("arm", 1, -2, 0.51234, "inspect", lead),
                         result("gripper", 0, 0, 0.4, "clean",
                                "aligned: no shift between commands and state, confidence "
                                "0.40")], t0 + 2 * i)
        browser.navigate(url)
        browser.wait_for("document.querySelectorAll('.card').length === 2", 20)
        browser.wait_for("(document.querySelector('.card[data-session=\"arm\"] "
                         "path.latency-line')?.getAttribute('d') || '').split('L').length "
                         ">= 3", 20)
        arm = _card(browser, "arm")
        assert (arm["level"], arm["badge"], arm["shift"], arm["latency"], arm["confidence"],
                arm["decision"], arm["message"]) == (
            "WARN", "WARN", "-2 frames", "-100 ms", "0.512", "inspect", lead)
        assert arm["direction"] == "commands lead the state by 2 frames"
        assert arm["colour"] == "rgb(239, 143, 0)"          # the WARN colour, as rendered
        grip = _card(browser, "gripper")
        assert (grip["level"], grip["shift"], grip["decision"]) == ("OK", "0 frames", "clean")
        assert grip["colour"] == "rgb(46, 125, 50)"
        polls = int(browser.evaluate("document.body.dataset.polls"))

        # a new status arrives: the shift changed; the page follows without a reload
        pub.publish([result("arm", 2, -4, 0.3, "inspect",
                            "shift changed from -2 to -4; now: commands lead the state by 4 "
                            "frames (200 ms)"),
                     result("gripper", 0, 0, 0.41, "clean", "aligned")], t0 + 6)
        browser.wait_for("document.querySelector('.card[data-session=\"arm\"]')"
                         ".dataset.level === 'ERROR'", 20)
        arm = _card(browser, "arm")
        assert (arm["shift"], arm["latency"], arm["badge"]) == ("-4 frames", "-200 ms", "ERROR")
        assert arm["message"].startswith("shift changed from -2 to -4")
        assert int(browser.evaluate("document.body.dataset.polls")) > polls
        alarms = browser.evaluate("[...document.querySelectorAll('#alarms tbody tr')]"
                                  ".map(r => [...r.cells].map(c => c.textContent))")
        assert [a[1:3] for a in alarms] == [["arm", "ERROR"], ["arm", "WARN"]]

        # the page's own view of /status.json matches the contract too
        doc = browser.evaluate("fetch('status.json').then(r => r.json())")
        check_status_schema(doc)
        assert doc["sessions"]["arm"]["shift_frames"] == -4
        last = doc["sessions"]["arm"]["history"][-1]
        assert last["stamp"] == pytest.approx(t0 + 6, abs=1e-6)
        assert {k: v for k, v in last.items() if k != "stamp"} == {
            "shift_frames": -4, "confidence": 0.3, "level": "ERROR", "shift_s": -0.2}
        assert browser.console == [], browser.console

        # the dashboard goes away: the page says so instead of showing old numbers as live
        rc, out = dash.stop()
        assert rc == 0 and "Traceback" not in out, out[-3000:]
        browser.wait_for("document.getElementById('conn').className === 'down'", 20)
    finally:
        dash.stop()
        pub.close()
