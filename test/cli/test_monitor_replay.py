"""`actsync monitor-replay`: the live session logic on the bundled Lift sample replayed as
timed streams, as a user rehearses a session; the JSON is the contract's
``actsync.monitor_replay/1``."""
import json
from pathlib import Path

import pytest

from test.conftest import run_cli

SAMPLE = Path(__file__).resolve().parents[2] / "actsync_ros" / "data" / "lift_sample.hdf5"


def _replay(tmp_path: Path, *args: str) -> dict:
    out = tmp_path / "replay.json"
    proc = run_cli("monitor-replay", str(SAMPLE), *args, "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    assert doc["schema"] == "actsync.monitor_replay/1"
    s = doc["summary"]
    assert s["n_audits"] == len(doc["audits"]) == sum(s["levels"].values())
    for a in doc["audits"]:
        assert set(a) == {"t", "level", "shift_frames", "confidence", "decision", "message"}
    doc["stdout"] = proc.stdout
    return doc


def test_aligned_stream_holds_ok_without_flicker(tmp_path: Path) -> None:
    doc = _replay(tmp_path, "--minutes", "4")
    late = [a for a in doc["audits"] if a["t"] > 60]
    assert all(a["level"] == "OK" for a in late), {a["message"] for a in late}
    assert all(a["shift_frames"] == 0 for a in late)
    assert doc["summary"]["level_changes"] == 0
    assert doc["summary"]["first_correct_warn_s"] is None
    assert "no confident estimate yet (0 s of motion)" in doc["audits"][0]["message"]


def test_a_constant_lead_is_a_steady_warn_with_its_shift(tmp_path: Path) -> None:
    doc = _replay(tmp_path, "--minutes", "4", "--lead", "2")
    late = [a for a in doc["audits"] if a["t"] > 60]
    assert all(a["level"] == "WARN" and a["shift_frames"] == -2 for a in late)
    s = doc["summary"]
    assert s["first_correct_warn_s"] is not None and s["first_correct_warn_s"] <= 60
    assert s["level_changes"] == 1                       # OK while collecting, then WARN
    assert "commands lead the state by 2 frames (100 ms)" in late[-1]["message"]
    assert "first WARN with shift -2:" in doc["stdout"]


def test_a_change_of_lead_is_an_error_then_the_new_shift(tmp_path: Path) -> None:
    doc = _replay(tmp_path, "--minutes", "5", "--change-at", "120", "--change-to", "3")
    s = doc["summary"]
    assert s["error_after_change_s"] is not None and s["error_after_change_s"] <= 60
    err = [a for a in doc["audits"] if a["level"] == "ERROR"]
    assert err[0]["message"].startswith("shift changed from +0 to -3")
    assert doc["audits"][-1]["level"] == "WARN" and doc["audits"][-1]["shift_frames"] == -3
    before = [a for a in doc["audits"] if 60 < a["t"] < s["change_at_s"]]
    assert before and all(a["level"] == "OK" for a in before)


@pytest.mark.parametrize("args, words", [
    (["--change-at", "10"], "--change-at and --change-to go together"),
    (["--minutes", "0"], "--minutes must be > 0"),
    (["--minutes", "2", "--change-at", "500", "--change-to", "1"], "outside the 2 min"),
    (["--lead", "12"], "outside the monitor's search range"),
])
def test_bad_options_are_one_line_and_exit_2(args: list, words: str) -> None:
    proc = run_cli("monitor-replay", str(SAMPLE), *args)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and words in lines[0], proc.stderr


def test_the_params_file_is_the_nodes_and_is_checked_like_the_node(tmp_path: Path) -> None:
    good = tmp_path / "monitor.yaml"
    good.write_text("actsync_monitor:\n  ros__parameters:\n    sessions: [arm]\n"
                    "    arm.state_topic: /s\n    arm.state_type: geometry_msgs/msg/PoseStamped\n"
                    "    arm.command_topic: /c\n"
                    "    arm.command_type: std_msgs/msg/Float64MultiArray\n"
                    "    arm.control_period_s: 0.05\n    evidence_horizon_s: 60.0\n")
    proc = run_cli("monitor-replay", str(SAMPLE), "--minutes", "1.5", "--params-file", str(good))
    assert proc.returncode == 0, proc.stderr
    assert "actsync monitor-replay:" in proc.stdout
    bad = tmp_path / "typo.yaml"
    bad.write_text(good.read_text().replace("evidence_horizon_s", "evidence_horizon"))
    proc = run_cli("monitor-replay", str(SAMPLE), "--params-file", str(bad))
    assert proc.returncode == 2 and "unknown parameter evidence_horizon" in proc.stderr
    notros = tmp_path / "plain.yaml"
    notros.write_text("window_s: 30\n")
    proc = run_cli("monitor-replay", str(SAMPLE), "--params-file", str(notros))
    assert proc.returncode == 2 and "not a ROS 2 params file" in proc.stderr
