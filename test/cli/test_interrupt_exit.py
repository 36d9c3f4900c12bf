"""A stop signal that a library swallows, after which something else fails (seen in CI: Ctrl-C
inside pyarrow's lazy import of pandas left pandas half-imported, and the run ended in an
AttributeError): the command still reports the interruption, 128 + the signal, in one line.
Without a signal the same failure is a bug and keeps its traceback."""
from __future__ import annotations

import argparse
import os
import signal
from collections.abc import Callable
from pathlib import Path

import pytest

from actsync_ros.cli import audit_cmds
from actsync_ros.cli.main import main


def _swallow_then_fail(signum: int | None) -> Callable[[argparse.Namespace], int]:
    def cmd(args: argparse.Namespace) -> int:
        try:
            if signum is not None:
                os.kill(os.getpid(), signum)  # delivered to this (the main) thread at once
        except BaseException:
            pass  # a library's broad except around an import
        raise AttributeError("partially initialized module 'pandas' has no attribute 'core'")
    return cmd


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM],
                         ids=lambda s: signal.Signals(s).name)
def test_a_failure_after_a_swallowed_signal_is_the_interruption(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path,
        signum: int) -> None:
    monkeypatch.setattr(audit_cmds, "cmd_repair", _swallow_then_fail(signum))
    before = signal.getsignal(signum)
    code = main(["repair", str(tmp_path / "in.hdf5"), str(tmp_path / "out.hdf5")])
    assert code == 128 + signum
    assert capsys.readouterr().err.splitlines() == [
        f"actsync: interrupted ({signal.Signals(signum).name}); nothing half-written was left "
        f"behind"]
    assert signal.getsignal(signum) is before  # the guard gave the handler back


def test_the_same_failure_without_a_signal_propagates(monkeypatch: pytest.MonkeyPatch,
                                                      tmp_path: Path) -> None:
    monkeypatch.setattr(audit_cmds, "cmd_repair", _swallow_then_fail(None))
    with pytest.raises(AttributeError, match="partially initialized"):
        main(["repair", str(tmp_path / "in.hdf5"), str(tmp_path / "out.hdf5")])
