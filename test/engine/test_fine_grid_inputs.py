"""The finer state grid survives every path that rebuilds episodes: several bags read
together, a session map, the sharded engine on Ray, the cache, and a label shift all give the
single-bag audit's sub-frame shift with the fine-grid method (real MCAP bags, 200 Hz poses and
20 Hz commands stamped 1.37 periods late)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from actsync_ros.core import audit
from actsync_ros.core.config import AuditConfig
from actsync_ros.core.perturb import label_shift
from actsync_ros.engine import EngineOptions, audit_inputs
from actsync_ros.io import load
from test.io.test_subframe_grid import Streams, plant, write

READER = {"state_keys": None, "state_topic": None, "action_topic": None, "bag_config": None,
          "action_key": None}
LATENCY = 1.37


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The same 16 episodes as one bag, and split after the eighth into two bags."""
    root = tmp_path_factory.mktemp("fine")
    s = plant(41, LATENCY, n_ep=16, steps=(160, 200))
    cut = int(s.episode_end_ns[7]) + 500_000_000

    def part(first: bool) -> Streams:
        p, c = (s.pose_ns < cut, s.cmd_ns < cut) if first else (s.pose_ns >= cut,
                                                                   s.cmd_ns >= cut)
        return Streams(s.pose_ns[p], s.pose[p], s.cmd_ns[c], s.cmd[c], s.episode_end_ns)

    return {"all": write(root / "all.mcap", "bare-mcap", s),
            "a": write(root / "a.mcap", "bare-mcap", part(True)),
            "b": write(root / "b.mcap", "bare-mcap", part(False))}


@pytest.fixture(scope="module")
def alone(bags: dict[str, Path]) -> float:
    r = audit(load(bags["all"])).to_dict()
    assert "fine grid" in r["subframe"]["method"]
    assert r["shift_subframe"] == pytest.approx(LATENCY, abs=0.1)
    return float(r["shift_subframe"])


def _fine(report: dict, alone: float) -> None:  # type: ignore[type-arg]
    assert "fine grid" in report["subframe"]["method"], report["subframe"]
    assert report["shift_subframe"] == pytest.approx(alone, abs=0.02)


def test_several_bags_together_keep_the_fine_grid(bags, alone):  # type: ignore[no-untyped-def]
    corpus = load(bags["a"], bags["b"])
    assert all(e.substates is not None for e in corpus.episodes)
    assert corpus.n_episodes == 16 and corpus.sessions == ("a", "b")
    _fine(audit(corpus).to_dict(), alone)


def test_a_session_map_keeps_the_fine_grid(bags, alone):  # type: ignore[no-untyped-def]
    corpus = load(bags["a"], bags["b"], sessions={"a": "arm", "b": "arm"})
    assert corpus.sessions == ("arm",)
    assert all(e.substates is not None for e in corpus.episodes)
    _fine(audit(corpus).to_dict(), alone)


def test_the_sharded_engine_on_ray_searches_the_fine_grid(bags, alone, ray_runtime):  # type: ignore[no-untyped-def]
    report, engine, _ = audit_inputs([str(bags["a"]), str(bags["b"])], AuditConfig(),
                                     EngineOptions(engine="ray", workers=2), READER)
    assert engine["name"] == "ray" and engine["workers"] == 2
    local = audit(load(bags["a"], bags["b"]))
    assert report.shift_subframe == pytest.approx(local.shift_subframe, abs=1e-9)
    _fine(report.to_dict(), alone)


def test_cached_inputs_keep_the_fine_grid(bags, alone, tmp_path):  # type: ignore[no-untyped-def]
    opts = EngineOptions(workers=2, cache_dir=str(tmp_path / "cache"))
    paths = [str(bags["a"]), str(bags["b"])]
    first, e1, _ = audit_inputs(paths, AuditConfig(), opts, READER)
    again, e2, _ = audit_inputs(paths, AuditConfig(), opts, READER)
    assert (e1["cache_misses"], e2["cache_hits"]) == (2, 2)
    assert again.shift_subframe == first.shift_subframe
    _fine(again.to_dict(), alone)


@pytest.mark.parametrize("k", [-2, 3])
def test_a_label_shift_moves_the_fine_estimate_by_whole_frames(bags, alone, k):  # type: ignore[no-untyped-def]
    shifted = label_shift(load(bags["all"]), k)
    assert all(e.substates is not None and
               all(np.asarray(e.substates[key]).shape[0] == np.asarray(e.states[key]).shape[0]
                   for key in e.states) for e in shifted.episodes)
    r = audit(shifted).to_dict()
    assert "fine grid" in r["subframe"]["method"]
    assert r["shift_subframe"] == pytest.approx(alone - k, abs=0.05)
