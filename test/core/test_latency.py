"""Latency past one integer: sub-frame estimate and interval, runs of constant shift, and the
repair by parts, on real RoboMimic HDF5 files through the command line."""
from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from actsync_ros.core import audit, label_shift
from actsync_ros.core.evidence import vertex
from actsync_ros.core.perturb import fractional_delay, mix_sessions
from actsync_ros.core.repair import relabel_actions
from actsync_ros.core.synthetic import synthetic_corpus
from test.conftest import run_cli, write_corpus


@pytest.fixture(scope="module")
def base():  # type: ignore[no-untyped-def]
    return synthetic_corpus(120, seed=5, min_len=100, max_len=180)


def drift(c, at: int, k_before: int, k_after: int):  # type: ignore[no-untyped-def]
    eps = (list(label_shift(c.subset(c.episodes[:at]), k_before).episodes)
           + list(label_shift(c.subset(c.episodes[at:]), k_after).episodes))
    return c.with_episodes(eps)


def test_every_report_carries_a_subframe_estimate_interval_and_stability(base):
    r = audit(label_shift(base, 2))
    d = r.to_dict()
    assert d["shift"] == -2
    lo, hi = d["shift_interval"]
    assert lo <= d["shift_subframe"] <= hi and lo <= -2 <= hi
    assert abs(d["shift_subframe"] + 2) < 0.3
    assert 0.9 <= d["stability"] <= 1.0
    assert d["subframe"]["method"].startswith("parabola")
    assert [s["shift"] for s in d["segments"]] == [-2]
    assert d["segments"][0]["episodes"] == [0, base.n_episodes - 1]


@pytest.mark.parametrize("delay", [1.5, -2.5, 0.75])
def test_fractional_delay_lies_in_the_interval(base, delay):
    r = audit(fractional_delay(base, delay))
    lo, hi = r.shift_interval
    assert lo <= -delay <= hi
    assert abs(r.shift_subframe + delay) < 0.3
    assert hi - lo < 1.5


def test_a_flat_curve_is_not_stable():
    rng = np.random.default_rng(0)
    c = synthetic_corpus(30, seed=2)
    eps = [type(e)(states=e.states, actions=rng.permutation(e.actions), episode_id=e.episode_id)
           for e in c.episodes]  # actions unrelated to the motion
    r = audit(c.with_episodes(eps))
    assert r.decision == "abstain"
    assert r.stability is not None and r.stability < 0.9


def test_a_corpus_below_half_the_coupling_floor_is_not_searched_for_runs(monkeypatch):
    import importlib

    est = importlib.import_module("actsync_ros.core.stats")
    calls: list[int] = []
    scored = est.training_losses

    def spy(*args, **kwargs):  # type: ignore[no-untyped-def]
        calls.append(1)
        return scored(*args, **kwargs)

    monkeypatch.setattr(est, "training_losses", spy)
    rng = np.random.default_rng(1)
    c = synthetic_corpus(60, seed=1)
    eps = [type(e)(states=e.states, actions=rng.permutation(e.actions), episode_id=e.episode_id)
           for e in c.episodes]  # actions unrelated to the motion
    c = c.with_episodes(eps)
    # a fixed range: widened, the search would look further for the coupling it lacks
    ungated = audit(c, min_coupling=0.0, max_shift=10)
    assert calls, "without a floor the flat curve sets off the change-point search"
    calls.clear()
    r = audit(c, max_shift=10)
    assert r.coupling is not None and r.coupling < 0.025 and r.decision == "abstain"
    assert not calls      # the training rows' per-episode losses were never computed
    assert [s["shift"] for s in r.segments] == [r.shift] == [ungated.shift]
    assert r.segments[0]["episodes"] == [0, c.n_episodes - 1]


def test_vertex_of_a_parabola_is_exact_and_edges_stay_put():
    x = np.arange(-3, 4, dtype=float)
    assert vertex(x, (x - 0.3) ** 2) == pytest.approx(0.3)
    assert vertex(x, (x + 3.4) ** 2) == -3.0


def test_relabel_actions_integer_and_real_offsets():
    a = np.arange(20, dtype=float).reshape(10, 2)
    keep, out = relabel_actions(a, np.array([2.0, 2.0]))
    assert keep.tolist() == list(range(8)) and np.array_equal(out, a[2:])
    keep, out = relabel_actions(a, np.array([0.0, -3.0]))      # per channel
    assert keep.tolist() == list(range(3, 10))
    assert np.array_equal(out[:, 0], a[3:, 0]) and np.array_equal(out[:, 1], a[:7, 1])
    keep, out = relabel_actions(a, np.array([1.5, 1.5]))       # interpolated
    assert keep.tolist() == list(range(8))
    assert np.allclose(out, (a[1:9] + a[2:10]) / 2)


def test_a_latency_change_gives_two_segments_and_inspect(base):
    r = audit(drift(base, 70, 0, 3))
    segs = r.to_dict()["segments"]
    assert len(segs) == 2
    assert abs(segs[1]["episodes"][0] - 70) <= 3
    assert segs[0]["episodes"][0] == 0 and segs[1]["episodes"][1] == base.n_episodes - 1
    assert [s["shift"] for s in segs] == [0, -3]
    assert r.decision == "inspect"
    assert any(f"episode {segs[1]['episodes'][0]}" in why for why in r.reasons)


@pytest.mark.parametrize("k", [0, 2])
def test_constant_latency_is_one_segment(base, k):
    r = audit(label_shift(base, k))
    assert len(r.segments) == 1 and r.segments[0]["shift"] == -k


def test_repair_per_segment_through_the_cli(tmp_path, base):
    src = write_corpus(tmp_path / "drift.hdf5", drift(base, 70, 0, 3))
    out = tmp_path / "fixed.hdf5"
    p = run_cli("repair", str(src), str(out), "--per-segment")
    assert p.returncode == 3 and not out.exists()   # segment 2 alone is only inspect
    assert "--force" in p.stderr
    p = run_cli("repair", str(src), str(out), "--per-segment", "--force")
    assert p.returncode == 0, p.stderr
    with h5py.File(out) as f:
        prov = json.loads(f["data"].attrs["actsync_provenance"])
        a70 = f["data/demo_75/actions"][()]
        a10 = f["data/demo_10/actions"][()]
    assert prov["by"] == "segment" and len(prov["parts"]) == 2
    assert [p["repaired"] for p in prov["parts"]] == [False, True]
    orig = base.episodes
    assert np.array_equal(a10, orig[10].actions)                     # clean part kept
    assert np.allclose(a70, orig[75].actions[3:orig[75].n_steps - 3])  # the oracle, trimmed
    p = run_cli("audit", str(out), "--json", "-")
    rep = json.loads(p.stdout)
    assert len(rep["segments"]) == 1 and rep["shift"] == 0


def test_repair_per_session_through_the_cli(tmp_path, base):
    half = base.n_episodes // 2
    mixed = mix_sessions({"late": label_shift(base.subset(base.episodes[:half]), 2),
                          "ok": base.subset(base.episodes[half:])})
    src = write_corpus(tmp_path / "mixed.hdf5", mixed)
    p = run_cli("audit", str(src), "--json", "-")
    assert json.loads(p.stdout)["decision"] == "abstain"            # sessions disagree
    out = tmp_path / "fixed.hdf5"
    p = run_cli("repair", str(src), str(out), "--per-session", "--force")
    assert p.returncode == 0, p.stderr
    p = run_cli("audit", str(out), "--json", "-")
    rep = json.loads(p.stdout)
    assert rep["sessions_agree"] and {s["shift"] for s in rep["sessions"]} == {0}


def test_parts_options_are_checked(tmp_path, base):
    src = write_corpus(tmp_path / "c.hdf5", base.subset(base.episodes[:40]))
    for extra in (["--per-segment", "--per-session"], ["--per-segment", "--shift", "2"]):
        p = run_cli("repair", str(src), str(tmp_path / "o.hdf5"), *extra)
        assert p.returncode == 2 and "Traceback" not in p.stderr
        assert len(p.stderr.strip().splitlines()) == 1
