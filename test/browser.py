"""A real headless Chromium, driven over the DevTools protocol (websocket-client).

Used by the dashboard and HTML-report tests and by scripts/dashboard_screenshot.py. Chromium
comes from Debian's package (`make browser` installs it when missing); without it, or when it
cannot start here, :func:`start_browser` raises :class:`BrowserUnavailable` with the reason.
"""
from __future__ import annotations

import base64
import itertools
import json
import os
import shutil
import subprocess
import tempfile
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from .waiting import poll_until

__all__ = ["Browser", "BrowserUnavailable", "start_browser", "find_chromium"]

CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


class BrowserUnavailable(RuntimeError):
    """No usable Chromium here (not installed, or it would not start)."""


class BrowserError(RuntimeError):
    """The page or the protocol reported an error."""


def find_chromium() -> str | None:
    env = os.environ.get("ACTSYNC_CHROMIUM")
    if env:
        return env
    for name in CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    return None


def _no_proxy_get(url: str, timeout: float) -> Any:
    opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))
    with opener.open(url, timeout=timeout) as r:
        return json.loads(r.read())


class Browser:
    """One Chromium process with one page, talked to through the page's websocket."""

    def __init__(self, proc: subprocess.Popen[bytes], ws: Any, profile: str,
                 width: int, height: int) -> None:
        self.proc, self.ws, self.profile = proc, ws, profile
        self.width, self.height = width, height
        self._ids = itertools.count(1)
        self.console: list[str] = []

    def call(self, method: str, timeout: float = 20.0, **params: Any) -> dict[str, Any]:
        msg_id = next(self._ids)
        self.ws.settimeout(timeout)
        self.ws.send(json.dumps({"id": msg_id, "method": method, "params": params}))
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            reply = json.loads(self.ws.recv())
            if reply.get("method") == "Runtime.exceptionThrown":
                self.console.append(json.dumps(reply["params"].get("exceptionDetails", {}))[:500])
            if reply.get("method") == "Runtime.consoleAPICalled":
                args = reply["params"].get("args", [])
                self.console.append(" ".join(str(a.get("value", "")) for a in args))
            if reply.get("id") == msg_id:
                if "error" in reply:
                    raise BrowserError(f"{method}: {reply['error']}")
                result: dict[str, Any] = reply.get("result", {})
                return result
        raise BrowserError(f"{method}: no answer in {timeout} s")

    def evaluate(self, expression: str, timeout: float = 20.0) -> Any:
        """The value of a JavaScript expression in the page (promises are awaited)."""
        res = self.call("Runtime.evaluate", timeout=timeout, expression=expression,
                        returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in res:
            raise BrowserError(f"{expression[:80]}: {res['exceptionDetails']}")
        return res.get("result", {}).get("value")

    def navigate(self, url: str, timeout: float = 30.0) -> None:
        self.call("Page.navigate", url=url)
        self.wait_for("document.readyState === 'complete'", timeout)

    def wait_for(self, expression: str, timeout: float = 30.0, every: float = 0.2) -> Any:
        """Poll ``expression`` in the page until it is truthy; its value, or BrowserError."""
        value = poll_until(lambda: self.evaluate(expression), timeout, every)
        if value:
            return value
        raise BrowserError(f"timed out after {timeout} s waiting for {expression!r} "
                           f"(last value {value!r}; console: {self.console[-3:]})")

    def screenshot(self, path: Path, full_page: bool = True) -> None:
        height = self.height
        if full_page:
            height = max(height, int(self.evaluate(
                "Math.ceil(document.documentElement.scrollHeight)") or height))
        self.call("Emulation.setDeviceMetricsOverride", width=self.width, height=height,
                  deviceScaleFactor=1, mobile=False)
        shot = self.call("Page.captureScreenshot", format="png", captureBeyondViewport=True)
        Path(path).write_bytes(base64.b64decode(shot["data"]))
        self.call("Emulation.setDeviceMetricsOverride", width=self.width, height=self.height,
                  deviceScaleFactor=1, mobile=False)

    def close(self) -> None:
        try:
            self.ws.close()
        finally:
            if self.proc.poll() is None:
                self.proc.terminate()
                try:
                    self.proc.wait(10)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait(5)
            shutil.rmtree(self.profile, ignore_errors=True)

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def start_browser(width: int = 1280, height: int = 900, timeout: float = 30.0) -> Browser:
    """Start headless Chromium on a free DevTools port and attach to its page."""
    try:
        import websocket
    except ImportError as err:
        raise BrowserUnavailable("websocket-client is not installed (pip install -r "
                                 "requirements.txt)") from err
    exe = find_chromium()
    if exe is None:
        raise BrowserUnavailable("chromium not found; `make browser` installs Debian's "
                                 "chromium package (as root)")
    profile = tempfile.mkdtemp(prefix="actsync-chromium-")
    args = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
            "--no-first-run", "--no-default-browser-check", "--disable-extensions",
            "--disable-background-networking", "--disable-component-update",
            "--disable-sync", "--no-proxy-server", "--mute-audio", "--hide-scrollbars",
            f"--window-size={width},{height}", f"--user-data-dir={profile}",
            "--remote-debugging-port=0", "about:blank"]
    log_path = Path(profile) / "chromium.log"
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=log)
    port_file = Path(profile) / "DevToolsActivePort"
    end = time.monotonic() + timeout
    try:
        while not (port_file.exists() and port_file.read_text().count("\n") >= 1):
            if proc.poll() is not None:
                err = log_path.read_text(errors="replace").strip().splitlines()
                raise BrowserUnavailable(f"{exe} exited with {proc.returncode}: "
                                         f"{err[-1] if err else 'no output'}")
            if time.monotonic() > end:
                raise BrowserUnavailable(f"{exe} did not open its DevTools port in {timeout} s")
            time.sleep(0.1)
        port = int(port_file.read_text().splitlines()[0])
        pages: list[dict[str, Any]] = []
        while not pages:
            pages = [t for t in _no_proxy_get(f"http://127.0.0.1:{port}/json/list", 5)
                     if t.get("type") == "page"]
            if time.monotonic() > end:
                raise BrowserUnavailable(f"{exe} opened no page in {timeout} s")
            if not pages:
                time.sleep(0.1)
        ws = websocket.create_connection(pages[0]["webSocketDebuggerUrl"], timeout=timeout,
                                         suppress_origin=True)
    except BaseException:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
        shutil.rmtree(profile, ignore_errors=True)
        raise
    browser = Browser(proc, ws, profile, width, height)
    browser.call("Page.enable")
    browser.call("Runtime.enable")
    return browser


def browser_or_skip() -> Iterator[Browser]:
    """For a pytest fixture (``yield from browser_or_skip()``): a started browser, or the test
    skipped with the reason it cannot start here."""
    import pytest

    try:
        b = start_browser()
    except BrowserUnavailable as err:
        pytest.skip(f"no headless browser here: {err}")
    with b:
        yield b
