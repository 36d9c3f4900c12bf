"""Readers reach the engine's workers with the job: a worker process that imported nothing
but the engine reads a raw robosuite demo (the replay needs the simulator adapter), and
``io``'s own table refuses it with one line instead of depending on what was imported."""
from __future__ import annotations

import json
import pickle
import subprocess
import sys
from pathlib import Path

import pytest

from actsync_ros.api import READERS, readers
from actsync_ros.engine.shards import LoadJob, load_shard
from actsync_ros.io import ReaderError
from actsync_ros.io.load import FORMATS
from actsync_ros.io.load import load as io_load
from test.builders import write_raw_robosuite

WORKER = """
import json, pickle, sys
from actsync_ros.engine.shards import load_shard
job = pickle.loads(open(sys.argv[1], "rb").read())
before = sorted(m for m in sys.modules if m.startswith("actsync_ros.sim"))
info, corpus = load_shard(job)
print(json.dumps({"before": before, "error": info.error, "episodes": info.n_episodes,
                  "steps": list(info.n_steps), "keys": list(info.state_keys),
                  "period": info.period_s}))
"""


def test_a_worker_that_imported_only_the_engine_reads_raw_robosuite(tmp_path: Path) -> None:
    raw = write_raw_robosuite(tmp_path / "demo.hdf5", T=40)
    job = LoadJob(str(raw), {"session": None}, None, None, readers=readers())
    (tmp_path / "job.pkl").write_bytes(pickle.dumps(job))
    out = subprocess.run([sys.executable, "-c", WORKER, str(tmp_path / "job.pkl")],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["before"] == [] and got["error"] is None
    here, _ = load_shard(job)  # the same read in this process
    assert (got["episodes"], got["steps"], got["keys"]) == (
        here.n_episodes, list(here.n_steps), list(here.state_keys))
    assert got["episodes"] >= 1 and sum(got["steps"]) == 40
    assert got["period"] == pytest.approx(0.05)


def test_io_alone_refuses_raw_robosuite_in_one_line(tmp_path: Path) -> None:
    raw = write_raw_robosuite(tmp_path / "demo.hdf5", T=40)
    info, corpus = load_shard(LoadJob(str(raw), {"session": None}, None, None))
    assert corpus is None and info.error_kind == "ReaderError"
    assert "actsync_ros.api.READERS" in (info.error or "") and "\n" not in (info.error or "")
    with pytest.raises(ReaderError, match="replayed in the simulator"):
        io_load(raw)


def test_the_reader_table_names_every_format_once() -> None:
    assert set(READERS) == set(FORMATS)
    assert READERS["robomimic"] is FORMATS["robomimic"]
    assert READERS["robosuite-raw"] is not FORMATS["robosuite-raw"]


def test_the_sharded_command_line_audit_reads_raw_robosuite(tmp_path: Path) -> None:
    raw = write_raw_robosuite(tmp_path / "demo.hdf5", T=200)
    out = subprocess.run([sys.executable, "-m", "actsync_ros", "audit", str(raw), "--workers",
                          "2", "--json", "-"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    rep = json.loads(out.stdout)
    assert rep["n_samples"] == 200 and rep["engine"]["workers"] == 2
