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


def _pass_args(corpus, target: bool, lags: int):  # type: ignore[no-untyped-def]
    """Every argument of the fit's passes for ``corpus`` (one part), as `fit_sharded` makes
    them: unit taming, motion scale, motion cut, split, standardisation and a solution."""
    from actsync_ros.core import stats
    from actsync_ros.core.design import demo_split, tame_exponents

    a_big, s_big = stats.maxima(corpus)
    exps = (tame_exponents(a_big), tame_exponents(s_big))
    sd = stats.delta_moments(corpus, exps).std()
    cut = float(np.percentile(stats.motion_values(corpus, exps, sd), 60.0))
    spec = stats.FitSpec(shifts=np.arange(-3, 4), exponents=exps, motion_sd=sd, threshold=cut,
                         target=target, lags=lags, state_covariate=True, velocity=True,
                         submodel=not target)
    train = demo_split(corpus.n_episodes, 0.7, 0)
    a, s, y, counts = stats.train_moments(corpus, spec, train)
    std = stats.Standard(*a.scale(), *s.scale(), *y.scale())
    M, sums, n, base = stats.gram(corpus, spec, train, std)
    pa = corpus.episodes[0].actions.shape[1] * (lags + 1)
    q = len(std.s_mu) + len(std.y_mu)
    sol = stats._solve(M, sums, n, base, int(counts[3]), pa, q, len(std.y_mu), 0.01,
                       spec.submodel)
    v = stats.motion_values(corpus, exps, sd)
    return exps, sd, spec, train, std, sol, float(np.median(v)), float(v.max())


@pytest.mark.parametrize("workers", [1, 2])
@pytest.mark.parametrize("target, lags", [(False, 0), (True, 1)])
def test_parts_kept_between_passes_give_the_passes_results(dataset, workers, target, lags):  # type: ignore[no-untyped-def]
    """Each part's design is built once and memory-mapped by the later passes, its motion
    values kept: every pass gives what `core.stats` gives on the part read afresh (the Gram
    pass in the few-rows form, equal to rounding)."""
    import dataclasses
    import tempfile

    from actsync_ros.core import stats
    from actsync_ros.engine.stream import StreamEngine

    stream = open_stream(dataset, part_frames=700)
    with tempfile.TemporaryDirectory() as spill:
        stream = dataclasses.replace(stream, spill_dir=spill)
        parts = [stream.shard(i) for i in range(len(stream.parts))]
        corpora = [p.read() for p in parts]
        engine = StreamEngine(workers)
        try:
            for corpus, part in zip(corpora, parts):
                exps, sd, spec, train, std, sol, lo, hi = _pass_args(corpus, target, lags)
                edges = np.linspace(lo, hi, 9)[1:-1]
                for fn, args in [(stats.delta_moments, (exps,)),
                                 (stats.motion_summary, (exps, sd)),
                                 (stats.motion_cells, (exps, sd, lo, hi, edges)),
                                 (stats.motion_between, (exps, sd, lo, hi)),
                                 (stats.train_moments, (spec, train)),
                                 (stats.gram, (spec, train, std)),
                                 (stats.huber, (spec, train, std, sol, 1.0))]:
                    for _ in range(2):  # the first builds the design, the second maps it
                        got = engine.run([part, part], [None, None], fn, [args, args])
                        want = fn(corpus, *args)
                        for g in got:
                            _close(g, want)
        finally:
            engine.close()


def _close(got, want) -> None:  # type: ignore[no-untyped-def]
    from actsync_ros.core.stats import Moments

    if isinstance(want, Moments):
        assert got.n == want.n
        got, want = (got.mean, got.m2), (want.mean, want.m2)
    if isinstance(want, (tuple, list)):
        assert len(got) == len(want)
        for g, w in zip(got, want):
            _close(g, w)
        return
    if want is None:
        assert got is None
        return
    g, w = np.asarray(got, dtype=np.float64), np.asarray(want, dtype=np.float64)
    assert g.shape == w.shape
    scale = max(float(np.nanmax(np.abs(w))) if w.size and np.isfinite(w).any() else 0.0, 1.0)
    np.testing.assert_allclose(g, w, rtol=0, atol=1e-12 * scale)


def test_a_worker_refusal_is_one_line_and_exit_2(tmp_path):  # type: ignore[no-untyped-def]
    """A NaN found by a worker process (parts in two workers) stops the audit as in one."""
    root = streaming_dataset(tmp_path / "ds", "v3.0")
    _nan_late(root)
    out = tmp_path / "report.json"
    proc = run_cli("audit", str(root), "--stream", "on", "--part-frames", "400",
                   "--workers", "2", "--json", str(out))
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "Traceback" not in proc.stderr
    assert re.search(r"file-001\.parquet: episode \d+, column 'action': 1 row\(s\) with NaN",
                     lines[0]), lines[0]
    assert not out.exists()
