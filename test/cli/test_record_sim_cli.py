"""`actsync record-sim` as a user runs it: it shows progress (not silence), `--quiet` hushes it,
and an existing bag is replaced only with `--overwrite`, whole."""
from __future__ import annotations

from pathlib import Path

from test.conftest import run_cli


def test_record_sim_shows_progress_and_overwrites_a_bag_only_when_asked(tmp_path: Path) -> None:
    out = tmp_path / "bag"
    first = run_cli("record-sim", "--demos", "1", "-o", str(out), timeout=300)
    assert first.returncode == 0, first.stderr[-2000:]
    assert first.stderr.splitlines() == [
        "actsync record-sim: recording 1 Lift demo(s) with the scripted expert",
        "actsync record-sim: 1/1 demos recorded (1 attempts)"]
    old = {p.name: p.stat().st_size for p in out.iterdir()}
    refused = run_cli("record-sim", "--demos", "1", "-o", str(out), "--seed", "1")
    assert refused.returncode == 2 and "already exists; add --overwrite" in refused.stderr
    again = run_cli("record-sim", "--demos", "1", "-o", str(out), "--seed", "1", "--overwrite",
                    "--quiet", timeout=300)
    assert again.returncode == 0 and again.stderr == "", again.stderr[-2000:]
    assert {p.name: p.stat().st_size for p in out.iterdir()} != old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag"]  # nothing left beside it
    assert run_cli("convert", str(out), "-o", str(tmp_path / "x.hdf5")).returncode == 0
