"""The real-data atlas script: one command over a data folder, progress on stderr, the JSON
and the Markdown table, on real LeRobot files."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from actsync_ros.io.lerobot_write import write_lerobot
from test.conftest import ROOT
from test.io.test_lerobot_untidy import JOINTS, _arm


def test_atlas_runs_every_dataset_of_a_folder_and_writes_json_and_table(tmp_path):  # type: ignore[no-untyped-def]
    data = tmp_path / "data"
    data.mkdir()
    S, A = _arm(5, 24, 2)
    write_lerobot(data / "arm", S, A, fps=30, state_names=JOINTS, action_names=JOINTS)
    echoed = [np.vstack([s[:1], a[:-1]]) for s, a in zip(S, A)]   # s_t = a_(t-1)
    write_lerobot(data / "copy", echoed, A, fps=30, state_names=JOINTS, action_names=JOINTS)
    out, md = tmp_path / "atlas.json", tmp_path / "atlas.md"
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "real_atlas.py"),
                           "--data", str(data), "--out", str(out), "--md", str(md)],
                          capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert "dataset 2/2: copy" in proc.stderr and "label shift +5" in proc.stderr
    got = {d["name"]: d for d in json.loads(out.read_text())["datasets"]}
    arm = got["arm"]
    base = arm["default"]["shift"]
    assert arm["relative"]["cases"] == 10 and arm["relative"]["exact"] == 10
    assert [r["shift"] for r in arm["relative"]["rows"]] == [base - k for k in
                                                            range(-5, 6) if k]
    assert arm["default"]["action_model"] == "target"
    assert arm["negative_control"]["abstains"]
    assert arm["state_evidence"]["all"]["xcorr_lag_1f"][0] > 0
    copy = got["copy"]
    assert copy["default"]["decision"] == "abstain" and copy["default"]["echo"][0]["lag"] == 1
    assert "echo: state dims [0, 1, 2, 3, 4, 5, 6] lag 1" in copy["verdict"]
    rows = md.read_text().splitlines()
    assert rows[0].startswith("| dataset | episodes | decision | shift | sub-frame")
    assert [r.split(" | ")[0] for r in rows[2:]] == ["| arm", "| copy"]
