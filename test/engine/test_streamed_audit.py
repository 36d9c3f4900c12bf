"""The streamed audit: one input audited part by part is the in-memory audit of the same
corpus, through the API and the command line; bad input is one line and exit 2."""
from __future__ import annotations

import json
import re

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from actsync_ros import audit, load
from actsync_ros.core.config import AuditConfig
from actsync_ros.engine.stream import audit_stream
from actsync_ros.io.stream import open_stream
from test.conftest import run_cli
from test.io.test_stream import DAMAGE, streaming_dataset


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):  # type: ignore[no-untyped-def]
    return streaming_dataset(tmp_path_factory.mktemp("stream") / "ds", "v3.0")


def _scores(report) -> dict[int, float]:  # type: ignore[no-untyped-def]
    return {s.shift: s.score for s in report.scores}


def _same_audit(a, b) -> None:  # type: ignore[no-untyped-def]
    assert (a.shift, a.decision, a.action_model) == (b.shift, b.decision, b.action_model)
    sa, sb = _scores(a), _scores(b)
    assert sa.keys() == sb.keys()
    for k in sa:
        if np.isfinite(sb[k]):
            assert abs(sa[k] - sb[k]) <= 1e-9 * abs(sb[k]), k
        else:
            assert not np.isfinite(sa[k])
    assert a.confidence == pytest.approx(b.confidence, rel=1e-9, abs=1e-12)
    assert a.n_episodes == b.n_episodes and a.n_samples == b.n_samples


@pytest.mark.parametrize("workers, spill", [(1, False), (1, True), (2, True)])
def test_streamed_audit_equals_the_in_memory_audit(dataset, workers, spill):  # type: ignore[no-untyped-def]
    mem = audit(load(dataset))
    assert mem.shift == -2 and mem.decision != "abstain"
    stream = open_stream(dataset, part_frames=400)
    report, engine, rows = audit_stream(stream, AuditConfig(), workers=workers, spill=spill,
                                        per_episode=True)
    _same_audit(report, mem)
    assert report.inputs == mem.inputs
    assert engine["stream"]["parts"] == len(stream.parts) >= 4
    assert engine["stream"]["row_groups"] > engine["stream"]["files"]
    assert engine["stream"]["spilled"] is spill and engine["workers"] == workers
    assert rows is not None and [r["id"] for r in rows] == [e.episode_id for e in
                                                            load(dataset).episodes]


def test_command_line_streams_on_request_with_the_same_report(dataset):  # type: ignore[no-untyped-def]
    plain = run_cli("audit", str(dataset), "--json", "-")
    streamed = run_cli("audit", str(dataset), "--json", "-", "--stream", "on",
                       "--part-frames", "400")
    assert plain.returncode == 0 and streamed.returncode == 0, streamed.stderr
    a, b = json.loads(streamed.stdout), json.loads(plain.stdout)
    assert "stream" not in b["engine"] and a["engine"]["stream"]["parts"] >= 4
    assert (a["shift"], a["decision"], a["inputs"]) == (b["shift"], b["decision"], b["inputs"])
    sa = {x["shift"]: x["score"] for x in a["scores"]}
    sb = {x["shift"]: x["score"] for x in b["scores"]}
    assert all(abs(sa[k] - sb[k]) <= 1e-9 * abs(sb[k]) for k in sb if sb[k] is not None)


def _nan_late(root) -> None:  # type: ignore[no-untyped-def]
    """A NaN in the last file: planning passes, the first pass that reads it refuses."""
    f = sorted((root / "data").rglob("*.parquet"))[-1]
    t = pq.read_table(f)
    a = np.stack(t.column("action").to_numpy(zero_copy_only=False)).astype(np.float32)
    a[-5, 0] = np.nan
    col = pa.FixedSizeListArray.from_arrays(pa.array(a.ravel()), a.shape[1])
    pq.write_table(t.set_column(t.column_names.index("action"), "action", col), f,
                   row_group_size=500)


@pytest.mark.parametrize("mutate, pattern", [
    *DAMAGE, (_nan_late, r"file-001\.parquet: episode \d+, column 'action': 1 row\(s\) with NaN")])
def test_bad_input_is_one_line_and_exit_2(tmp_path, mutate, pattern):  # type: ignore[no-untyped-def]
    root = streaming_dataset(tmp_path / "ds", "v3.0")
    mutate(root)
    out = tmp_path / "report.json"
    proc = run_cli("audit", str(root), "--stream", "on", "--part-frames", "400",
                   "--json", str(out))
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "Traceback" not in proc.stderr
    assert re.search(pattern, lines[0]), lines[0]
    assert not out.exists()


def test_stream_on_refuses_what_it_cannot_stream(dataset, tmp_path):  # type: ignore[no-untyped-def]
    proc = run_cli("audit", str(dataset), str(dataset), "--stream", "on")
    assert proc.returncode == 2 and "--stream on needs a single input" in proc.stderr
    proc = run_cli("audit", str(dataset), "--stream", "on", "--part-frames", "0")
    assert proc.returncode == 2 and "--part-frames expects an integer >= 1" in proc.stderr


def test_streamed_hdf5_audit_equals_the_in_memory_audit():
    from test.io.test_stream import LIFT

    keys = ["robot0_eef_pos", "robot0_gripper_qpos"]  # one state: no channels, reduced
    mem = audit(load(LIFT, state_keys=keys))
    stream = open_stream(LIFT, {"state_keys": keys}, part_frames=300)
    report, engine, _ = audit_stream(stream, AuditConfig())
    assert engine["stream"]["parts"] > 1
    _same_audit(report, mem)
