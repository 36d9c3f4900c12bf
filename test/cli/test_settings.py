"""One command line, one settings record: the ``--config`` file is read once per command."""
import json
import subprocess
import sys
from pathlib import Path

from test.conftest import ROOT

# An audit hook sees every file the command opens; it counts the opens of the config file
# over one whole `actsync` run, in a process of its own.
COUNT_OPENS = """
import os, sys
from actsync_ros.cli.main import main
config = os.path.realpath(sys.argv[1])
opens = []
def hook(event, args):
    if event == "open" and isinstance(args[0], (str, bytes, os.PathLike)):
        if os.path.realpath(os.fsdecode(args[0])) == config:
            opens.append(args[0])
sys.addaudithook(hook)
code = main(sys.argv[2:])
print("OPENS", len(opens), file=sys.stderr)
sys.exit(code)
"""


def _opens(config: Path, *argv: str) -> tuple[subprocess.CompletedProcess[str], int]:
    proc = subprocess.run([sys.executable, "-c", COUNT_OPENS, str(config), *argv],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("OPENS ")]
    assert lines, proc.stderr
    return proc, int(lines[-1].split()[1])


def test_audit_reads_its_config_file_once(tmp_path, clean_file):
    config = tmp_path / "settings.yaml"
    config.write_text("audit:\n  tau: 0.2\n  channels: \"arm=0-5;gripper=6\"\nbags:\n"
                      "  gap_s: 0.5\n")
    proc, opens = _opens(config, "audit", str(clean_file), "--config", str(config),
                         "--json", "-")
    assert proc.returncode in (0, 1), proc.stderr
    report = json.loads(proc.stdout)
    assert report["tau"] == 0.2 and [c["name"] for c in report["channels"]] == ["arm", "gripper"]
    assert opens == 1


def test_repair_by_parts_reads_its_config_file_once(tmp_path, clean_file):
    config = tmp_path / "settings.yaml"
    config.write_text("audit:\n  seed: 3\n")
    proc, opens = _opens(config, "repair", str(clean_file), "--config", str(config),
                         str(tmp_path / "out.hdf5"), "--per-channel")
    assert proc.returncode in (0, 3), proc.stderr
    assert opens == 1
