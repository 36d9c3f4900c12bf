"""`actsync audit --fail-on DECISIONS --summary-md PATH`: the audit as a CI gate, with a
Markdown summary whose repair command does what it says."""
from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from actsync_ros.core.perturb import label_shift
from actsync_ros.core.synthetic import synthetic_corpus
from test.conftest import ROOT, run_cli, write_corpus

LIFT = ROOT / "actsync_ros" / "data" / "lift_sample.hdf5"


@pytest.fixture(scope="module")
def shifted(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """150 synthetic episodes with a +3 label shift: the audit decides repair, shift -3."""
    path = tmp_path_factory.mktemp("gate") / "shifted.hdf5"
    return write_corpus(path, label_shift(synthetic_corpus(150, seed=11), 3))


def _run(*args: str, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    full = dict(os.environ, PYTHONWARNINGS="ignore", **env)
    return subprocess.run([sys.executable, "-m", "actsync_ros", *args], capture_output=True,
                          text=True, timeout=120, cwd=ROOT, env=full)


def test_fail_on_exits_4_only_for_a_listed_decision(shifted):
    r = run_cli("audit", str(shifted), "--fail-on", "repair,inspect")
    assert r.returncode == 4, r.stderr
    assert "decision: REPAIR" in r.stdout        # the usual text report still comes
    assert run_cli("audit", str(shifted), "--fail-on", "inspect,warn").returncode == 0
    assert run_cli("audit", str(LIFT), "--fail-on", "repair").returncode == 0
    assert run_cli("audit", str(LIFT), "--fail-on", " Clean ").returncode == 4


def test_fail_on_with_json_to_stdout_keeps_the_json_and_the_status(shifted):
    r = run_cli("audit", str(shifted), "--fail-on", "repair", "--json", "-")
    assert r.returncode == 4
    assert json.loads(r.stdout)["decision"] == "repair"


@pytest.mark.parametrize("value", ["repair,fix", "", ",", "REPAIRS"])
def test_unknown_decision_is_exit_2_in_one_line_before_reading(tmp_path, value):
    missing = tmp_path / "never-read.hdf5"   # the flag is judged before the input
    r = run_cli("audit", str(missing), "--fail-on", value)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.count("\n") == 1
    assert "--fail-on expects a comma list of clean, repair, inspect, warn, abstain" in r.stderr


def test_summary_has_decision_shift_confidence_channels_segments_and_repair(shifted, tmp_path):
    md = tmp_path / "s.md"
    r = run_cli("audit", str(shifted), "--summary-md", str(md))
    assert r.returncode == 0, r.stderr
    text = md.read_text()
    assert text.startswith("### actsync audit: REPAIR\n")
    assert "| shift | -3 frames (-150 ms) |" in text
    assert "| confidence | " in text and "(needed: 0.10)" in text
    assert "| channel | action dims | shift | confidence | decision |" in text
    assert "| arm | 0-5 | -3 (-150 ms) |" in text
    assert "| segment (episodes) | shift | confidence |" in text and "| 0..149 | -3" in text
    # the repair command it gives writes the repaired copy
    cmd = text.split("```\n")[1].strip()
    out = tmp_path / "shifted_repaired.hdf5"
    assert cmd == f"actsync repair {shifted} {shifted.parent / 'shifted_repaired.hdf5'}"
    argv = shlex.split(cmd)[1:]
    argv[2] = str(out)
    done = run_cli(*argv)
    assert done.returncode == 0, done.stderr
    assert json.loads(run_cli("audit", str(out), "--json", "-").stdout)["shift"] == 0


def test_summary_of_an_inspect_gives_the_reviewed_repair_and_the_reasons(tmp_path):
    small = run_cli("corrupt", str(LIFT), str(tmp_path / "lift.hdf5"), "--shift", "4")
    assert small.returncode == 0, small.stderr
    r = run_cli("audit", str(tmp_path / "lift.hdf5"), "--summary-md", "-")
    assert r.returncode == 0
    assert r.stdout.startswith("### actsync audit: INSPECT\n")
    assert "| shift | -4 frames (-200 ms) |" in r.stdout
    assert "Reasons:\n- confident shift -4 on 25 episodes" in r.stdout
    assert "Repair after review:" in r.stdout
    assert (f"actsync repair {tmp_path / 'lift.hdf5'} {tmp_path / 'lift_repaired.hdf5'} "
            f"--shift -4 --force") in r.stdout


def test_clean_summary_says_nothing_to_repair():
    r = run_cli("audit", str(LIFT), "--summary-md", "-")
    assert r.returncode == 0 and r.stdout.startswith("### actsync audit: CLEAN")
    assert r.stdout.rstrip().endswith("Nothing to repair.") and "```" not in r.stdout


def test_step_summary_is_appended_to_and_other_files_are_not_replaced(shifted, tmp_path):
    step = tmp_path / "step.md"
    step.write_text("# earlier step\n")
    env = {"GITHUB_STEP_SUMMARY": str(step)}
    for src in (LIFT, shifted):
        r = _run("audit", str(src), "--summary-md", str(step), env=env)
        assert r.returncode == 0, r.stderr
    text = step.read_text()
    assert text.startswith("# earlier step\n")
    assert text.index("actsync audit: CLEAN") < text.index("actsync audit: REPAIR")
    other = tmp_path / "other.md"
    other.write_text("keep")
    r = _run("audit", str(LIFT), "--summary-md", str(other), env=env)
    assert r.returncode == 2 and "already exists" in r.stderr
    assert other.read_text() == "keep"
    r = _run("audit", str(LIFT), "--summary-md", str(other), "--overwrite", env=env)
    assert r.returncode == 0 and other.read_text().startswith("### actsync audit: CLEAN")


def test_json_and_summary_cannot_both_take_stdout():
    r = run_cli("audit", str(LIFT), "--json", "-", "--summary-md", "-")
    assert r.returncode == 2 and "both write to stdout" in r.stderr and r.stdout == ""


def test_summary_of_a_bag_converts_then_repairs_and_the_commands_work(tmp_path):
    from test.io.test_bags import POSE, TWIST, synth, write

    st, cm = synth(seed=1, latency_s=0.15)
    bag = write(tmp_path / "teleop.mcap", "bare-mcap",
                {"/arm/eef_pose": (POSE, st, True), "/arm/cmd": (TWIST, cm, True)})
    r = run_cli("audit", str(bag), "--summary-md", "-", "--fail-on", "warn")
    assert r.returncode == 4 and "| shift | +3 frames (+150 ms) |" in r.stdout
    cmd = r.stdout.split("```\n")[1].strip()
    assert cmd == (f"actsync convert {bag} -o {tmp_path / 'teleop.hdf5'} && actsync repair "
                   f"{tmp_path / 'teleop.hdf5'} {tmp_path / 'teleop_repaired.hdf5'} "
                   f"--shift 3 --force")
    for part in cmd.split(" && "):
        done = run_cli(*shlex.split(part)[1:])
        assert done.returncode == 0, done.stderr
    after = run_cli("audit", str(tmp_path / "teleop_repaired.hdf5"), "--json", "-")
    assert json.loads(after.stdout)["shift"] == 0
