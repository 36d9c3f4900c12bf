"""Issue 14: the engines give the local audit's report, the cache reads only what is new,
and a bad shard stops the audit or, with --skip-bad, is skipped and named."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from actsync_ros.core import audit
from actsync_ros.core.config import AuditConfig
from actsync_ros.core.perturb import label_shift
from actsync_ros.core.synthetic import synthetic_corpus
from actsync_ros.engine import EngineOptions, Shard, audit_inputs, audit_shards
from actsync_ros.engine.local import LocalEngine
from actsync_ros.engine.shards import LoadJob
from actsync_ros.io import load
from actsync_ros.io.lerobot_write import write_lerobot
from test.conftest import write_corpus
from test.fuzz.promise import check
from test.io.test_bags import POSE, TWIST, synth, write

READER = {"state_keys": None, "state_topic": None, "action_topic": None, "bag_config": None,
          "action_key": None}


@pytest.fixture(scope="module")
def six(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Seven inputs of 25 episodes, a label shift of 2 (the seventh is the one added)."""
    root = tmp_path_factory.mktemp("six")
    c = label_shift(synthetic_corpus(175, seed=21), 2)
    return [write_corpus(root / f"day{i}.hdf5", c.subset(c.episodes[i * 25:(i + 1) * 25]))
            for i in range(7)]


def _same(local, other) -> None:  # type: ignore[no-untyped-def]
    """Same shift, decision, sessions and scores (relative difference <= 1e-9)."""
    a = np.array([np.nan if s.score is None else s.score for s in local.scores])
    b = np.array([np.nan if s.score is None else s.score for s in other.scores])
    assert np.array_equal(np.isnan(a), np.isnan(b))
    ok = ~np.isnan(a)
    assert np.max(np.abs(a[ok] - b[ok]) / np.abs(a[ok])) <= 1e-9
    assert (other.shift, other.decision, other.action_model) == \
        (local.shift, local.decision, local.action_model)
    assert other.confidence == pytest.approx(local.confidence, rel=1e-9)
    # the sub-frame estimate and its episode-resampled interval travel as per-episode sums
    assert other.shift_subframe == pytest.approx(local.shift_subframe, abs=1e-9)
    assert other.shift_interval == pytest.approx(local.shift_interval, abs=1e-9)
    assert other.stability == local.stability
    assert [(s.id, s.n_episodes, s.shift) for s in other.sessions] == \
        [(s.id, s.n_episodes, s.shift) for s in local.sessions]
    da, db = local.to_dict(), other.to_dict()
    for key in ("n_episodes", "n_samples", "n_pairs", "sessions_agree", "reasons", "inputs",
                "input_meta", "period_s", "max_shift"):
        assert db.get(key) == da.get(key), key


def _engine(paths, opts: EngineOptions, **kw):  # type: ignore[no-untyped-def]
    return audit_inputs([str(p) for p in paths], AuditConfig(), opts, READER, **kw)


def test_ray_with_two_workers_equals_the_local_audit_on_six_inputs(six, ray_runtime):  # type: ignore[no-untyped-def]
    local = audit(load(*six[:6]))
    report, engine, _ = _engine(six[:6], EngineOptions(engine="ray", workers=2))
    assert local.shift == -2 and local.decision == "repair"
    _same(local, report)
    assert {k: engine[k] for k in ("name", "workers", "cache_hits", "cache_misses")} == \
        {"name": "ray", "workers": 2, "cache_hits": 0, "cache_misses": 0}
    _weighed(engine, 6)
    pooled, engine, _ = _engine(six[:6], EngineOptions(engine="local", workers=2))
    _same(local, pooled)
    assert engine["name"] == "local"
    _weighed(engine, 6)


def _weighed(engine: dict, n_shards: int) -> None:  # type: ignore[type-arg]
    """The engine block names what travelled and its bytes per shard: statistics are a few
    kilobytes; a corpus gathered for the in-memory audit moves its rows."""
    sent = engine["transfer_bytes"]
    assert len(sent) == n_shards and all(b > 0 for b in sent)
    assert engine["transfer_bytes_max"] == max(sent)
    assert engine["transfer"] in ("statistics", "rows")
    if engine["transfer"] == "statistics":
        assert max(sent) < 512 * 1024


def test_audit_shards_reduces_shards_an_engine_has_read(six):  # type: ignore[no-untyped-def]
    """The public entry of the reduction: shards read by an engine, audited as one corpus."""
    engine = LocalEngine(1)
    jobs = [LoadJob(str(p), READER, p.stem, None) for p in six[:3]]
    shards = [Shard(info, handle, job) for job, (info, handle) in zip(jobs, engine.load(jobs))]
    report = audit_shards(engine, shards, AuditConfig(), [], False, len(jobs), True)
    _same(audit(load(*six[:3])), report)


def test_sessions_spanning_inputs_are_reduced_across_shards(six, tmp_path, ray_runtime):  # type: ignore[no-untyped-def]
    smap = {"day0": "A", "day1": "B", "day2": "A", "day3": "B", "day4": "A", "day5": "B"}
    local = audit(load(*six[:6], sessions=smap))
    report, _, _ = _engine(six[:6], EngineOptions(engine="ray", workers=2), session_map=smap)
    assert [s.id for s in local.sessions] == ["A", "B"]
    _same(local, report)


def _bag(path: Path, seed: int, latency_s: float, n_ep: int = 8) -> Path:
    """A pose stream at 100 Hz driven by twist commands at 20 Hz stamped latency_s late."""
    st, cm = synth(seed, n_ep=n_ep, latency_s=latency_s, lo=110, hi=140)
    return write(path, "mcap", {"/pose": (POSE, st, True), "/cmd": (TWIST, cm, True)})


def test_ray_equals_local_on_bags(tmp_path, ray_runtime):  # type: ignore[no-untyped-def]
    bags = [_bag(tmp_path / f"arm{i}", seed=30 + i, latency_s=0.10) for i in range(3)]
    local = audit(load(*bags))
    report, _, _ = _engine(bags, EngineOptions(engine="ray", workers=2))
    assert local.n_episodes == 24 and local.shift == 2
    _same(local, report)


def test_ray_equals_local_on_lerobot_datasets(tmp_path, ray_runtime):  # type: ignore[no-untyped-def]
    c = label_shift(synthetic_corpus(60, seed=8), -3)
    roots = []
    for i, version in enumerate(("v2.1", "v3.0", "v3.0")):
        eps = c.episodes[i * 20:(i + 1) * 20]
        states = [np.asarray(e.states["robot0_eef_pos"])[:e.n_steps] for e in eps]
        roots.append(write_lerobot(tmp_path / f"lr{i}", states, [e.actions for e in eps],
                                   fps=20, version=version))
    local = audit(load(*roots))
    report, _, _ = _engine(roots, EngineOptions(engine="ray", workers=2))
    assert local.n_episodes == 60 and local.shift == 3
    _same(local, report)


def _cli(argv: list[str], reads: list[Path], writes: list[Path]):  # type: ignore[no-untyped-def]
    out = check(argv, reads=reads, writes=writes)
    assert not out.broken, out
    return out


def test_cache_reads_only_the_new_input_and_gives_the_cold_result(six, tmp_path):  # type: ignore[no-untyped-def]
    cache = tmp_path / "cache"
    first, second, cold = tmp_path / "1.json", tmp_path / "2.json", tmp_path / "cold.json"
    _cli(["audit", *six[:6], "--cache", cache, "--json", first], six[:6], [first])
    assert json.loads(first.read_text())["engine"]["cache_misses"] == 6
    _cli(["audit", *six, "--cache", cache, "--json", second], six, [second])
    _cli(["audit", *six, "--json", cold], six, [cold])
    rep, ref = json.loads(second.read_text()), json.loads(cold.read_text())
    assert {k: rep["engine"][k] for k in ("name", "workers", "cache_hits", "cache_misses")} \
        == {"name": "local", "workers": 1, "cache_hits": 6, "cache_misses": 1}
    assert ref["engine"]["cache_hits"] == 0
    for key in ("shift", "decision", "confidence", "scores", "sessions", "n_samples",
                "input_meta", "reasons"):
        assert rep[key] == ref[key], key
    # a damaged entry is a miss (and is rewritten), never trusted
    entry = sorted(cache.iterdir())[0]
    entry.write_bytes(entry.read_bytes()[: entry.stat().st_size // 2])
    third = tmp_path / "3.json"
    _cli(["audit", *six, "--cache", cache, "--json", third], six, [third])
    rep3 = json.loads(third.read_text())
    assert (rep3["engine"]["cache_hits"], rep3["engine"]["cache_misses"]) == (6, 1)
    assert rep3["scores"] == ref["scores"]
    # the bound: a tiny one keeps at most one entry
    _cli(["audit", *six[:3], "--cache", cache, "--cache-max-gb", "0.000001", "--json", "-"],
         six[:3], [])
    assert len(list(cache.glob("*.npz"))) <= 1


def test_truncated_input_stops_the_audit_or_is_skipped_and_named(six, tmp_path):  # type: ignore[no-untyped-def]
    bad = tmp_path / "broken.hdf5"
    data = six[0].read_bytes()
    bad.write_bytes(data[: len(data) // 3])
    inputs = [*six[1:4], bad, six[4]]
    out = tmp_path / "r.json"
    res = _cli(["audit", *inputs, "--json", out], inputs, [out])
    assert res.code == 2 and "broken.hdf5" in res.stderr
    res = _cli(["audit", *inputs, "--engine", "local", "--workers", "2", "--json", out],
               inputs, [out])
    assert res.code == 2 and "broken.hdf5" in res.stderr and "--skip-bad" in res.stderr
    res = _cli(["audit", *inputs, "--skip-bad", "--json", out], inputs, [out])
    assert res.code == 0
    rep = json.loads(out.read_text())
    skipped = rep["input_meta"]["skipped"]
    assert [s["input"] for s in skipped] == [str(bad)] and "broken.hdf5" in skipped[0]["reason"]
    assert any("1 of 5 inputs skipped" in r for r in rep["reasons"])
    rest = audit(load(*six[1:5]))
    assert rep["shift"] == rest.shift and rep["decision"] == rest.decision
    assert [s["score"] for s in rep["scores"]] == \
        [s["score"] for s in rest.to_dict()["scores"]]


def test_per_episode_rows_only_when_asked(six, tmp_path):  # type: ignore[no-untyped-def]
    plain, rows = tmp_path / "p.json", tmp_path / "e.json"
    _cli(["audit", *six[:2], "--json", plain], six[:2], [plain])
    _cli(["audit", *six[:2], "--per-episode", "--workers", "2", "--json", rows], six[:2], [rows])
    assert "episodes" not in json.loads(plain.read_text())
    eps = json.loads(rows.read_text())["episodes"]
    assert len(eps) == 50 and eps[0]["id"] == "day0.hdf5:demo_0" and eps[0]["session"] == "day0"


def test_the_local_audit_does_not_import_ray():
    code = ("import sys; from actsync_ros.cli.main import build_parser; "
            "import actsync_ros.engine, actsync_ros.cli.audit_cmds; "
            "print('ray' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "False"


def test_ray_cli_reports_its_engine(six, tmp_path, ray_runtime):  # type: ignore[no-untyped-def]
    out = tmp_path / "ray.json"
    _cli(["audit", *six[:3], "--engine", "ray", "--workers", "2", "--json", out], six[:3], [out])
    rep = json.loads(out.read_text())
    assert rep["engine"]["name"] == "ray" and rep["shift"] == -2


def test_an_unreachable_cluster_address_is_a_one_line_error(six, tmp_path):  # type: ignore[no-untyped-def]
    import socket

    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "r.json"
    res = _cli(["audit", six[0], "--engine", "ray", "--ray-address", f"127.0.0.1:{port}",
                "--json", out], [six[0]], [out])
    assert res.code == 2 and "nothing answers" in res.stderr
    res = _cli(["audit", six[0], "--ray-address", "127.0.0.1:1", "--json", out], [six[0]], [out])
    assert res.code == 2 and "--engine ray" in res.stderr


def test_a_state_feature_echoing_the_command_is_gathered_and_named_by_the_engines(tmp_path):  # type: ignore[no-untyped-def]
    import dataclasses

    c = label_shift(synthetic_corpus(60, seed=23), 2)
    eps = [dataclasses.replace(e, states={**e.states, "cmd_echo": np.vstack(
        [e.actions[:1, :2], e.actions[:, :2]])}) for e in c.episodes]     # s_t = a_(t-1)
    c = c.with_episodes(eps)
    paths = [write_corpus(tmp_path / f"e{i}.hdf5", c.subset(c.episodes[i * 30:(i + 1) * 30]))
             for i in range(2)]
    keys = ["robot0_eef_pos", "robot0_gripper_qpos", "cmd_echo"]   # one channel: reduced
    local = audit(load(*paths, state_keys=keys))
    pooled, engine, _ = audit_inputs([str(p) for p in paths], AuditConfig(),
                                     EngineOptions(engine="local", workers=2),
                                     {**READER, "state_keys": keys})
    assert engine["workers"] == 2
    for rep in (local, pooled):
        assert "channels" not in rep.to_dict()
        assert rep.to_dict()["echo"] == [{"state_dims": [5, 6], "action_dims": [0, 1],
                                          "lag": 1}]
        assert rep.shift == -2
    assert pooled.confidence == pytest.approx(local.confidence, rel=1e-9)
