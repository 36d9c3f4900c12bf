"""The finer state grid of bags (``Episode.substates``): real MCAP and ROS 1 bags with 200 Hz
poses and 20 Hz twist commands whose stamps carry a fractional latency, read back and checked
against the raw stream interpolated at every sub-step, the grid points, the size cap and the
bag record."""
from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np
import pytest

from actsync_ros.core import audit
from actsync_ros.core.errors import ConfigError
from actsync_ros.io.bags import BagConfig, read_bag
from actsync_ros.io.grid import sample_all, sample_subgrid
from test.builders import sample_bag

POSE, TWIST = "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TwistStamped"
PERIOD, SUB = 0.05, 10
STATE, CMD = "/arm/eef_pose", "/arm/cmd"


class Streams(NamedTuple):
    pose_ns: np.ndarray          # header stamps (= log times), int64 ns
    pose: np.ndarray             # (n, 3) positions
    cmd_ns: np.ndarray
    cmd: np.ndarray              # (m, 6) twists
    episode_end_ns: np.ndarray   # the last pose stamp of each episode


def _ou(rng: np.random.Generator, n: int, dim: int) -> np.ndarray:
    x = np.zeros((n, dim))
    x[0] = rng.normal(0, 0.3, dim)
    for t in range(1, n):
        x[t] = 0.85 * x[t - 1] + 0.15 * rng.normal(size=dim)
    return np.clip(x, -1, 1)


def plant(seed: int, latency: float, n_ep: int = 4, steps: tuple[int, int] = (100, 120),
          state_per_step: int = SUB) -> Streams:
    """Episodes of an end effector that moves by tanh(1.5 a_j) during control period j, its
    pose sampled ``state_per_step`` times a period; command j is stamped ``latency``
    periods after t_j (the repair shift that undoes it is +latency). 2 s pauses between
    episodes."""
    rng = np.random.default_rng(seed)
    pt, px, ct, cx, ends = [], [], [], [], []
    t0 = 100.0
    for _ in range(n_ep):
        n = int(rng.integers(*steps))
        a = _ou(rng, n, 6)
        k = n * state_per_step
        move = np.repeat(0.02 / state_per_step * np.tanh(1.5 * a[:, :3]), state_per_step,
                         axis=0) + rng.normal(0, 5e-5, (k, 3))
        start = rng.uniform(-0.1, 0.1, 3) + [0.4, 0.0, 1.0]
        # each sample, then the motion until the next one
        px.append(start + np.vstack([np.zeros(3), np.cumsum(move[:-1], axis=0)]))
        pt.append(t0 + np.arange(k) * PERIOD / state_per_step)
        ct.append(t0 + (np.arange(n) + latency) * PERIOD)
        cx.append(a)
        ends.append(pt[-1][-1])
        t0 += n * PERIOD + 2.0

    def ns(t: list[np.ndarray]) -> np.ndarray:
        return np.rint(np.concatenate(t) * 1e9).astype(np.int64)

    return Streams(ns(pt), np.concatenate(px), ns(ct), np.concatenate(cx),
                   np.rint(np.array(ends) * 1e9).astype(np.int64))


def write(path: Path, container: str, s: Streams) -> Path:
    return sample_bag(path, container, {STATE: POSE, CMD: TWIST},
                      [(int(t), STATE, v) for t, v in zip(s.pose_ns, s.pose)]
                      + [(int(t), CMD, v) for t, v in zip(s.cmd_ns, s.cmd)], ns=True)


def _origin(s: Streams) -> int:
    return int(min(s.pose_ns[0], s.cmd_ns[0]))   # the bag's first log time


def _rel(ns: np.ndarray, origin: int) -> np.ndarray:
    return (ns - origin) * 1e-9                  # the reader's clock


def _read(path: Path, **cfg: object):  # type: ignore[no-untyped-def]
    return read_bag(path, state_topic=STATE, action_topic=CMD, config=cfg or None,
                    progress=False)


@pytest.fixture(scope="module")
def late(tmp_path_factory) -> tuple[Streams, dict[str, Path]]:
    """Commands stamped 2.37 frames late, in an MCAP bag directory and a ROS 1 bag."""
    s = plant(3, 2.37)
    d = tmp_path_factory.mktemp("subframe")
    return s, {"mcap": write(d / "late", "mcap", s), "ros1": write(d / "late.bag", "ros1", s)}


@pytest.mark.parametrize("container", ["mcap", "ros1"])
def test_substates_are_the_raw_stream_interpolated_at_each_sub_step(late, container):
    s, bags = late
    corpus = _read(bags[container])
    origin = _origin(s)
    t_raw, ends = _rel(s.pose_ns, origin), _rel(s.episode_end_ns, origin)
    offsets = np.arange(SUB) * (PERIOD / SUB)
    assert corpus.period_s == PERIOD and len(corpus.episodes) == 4
    held = 0
    for ep in corpus.episodes:
        sub = ep.substates["arm_eef_pos"]
        assert sub.shape == (ep.n_steps + 1, SUB, 3)
        grid = np.r_[ep.timestamps, ep.timestamps[-1] + PERIOD]
        fine = grid[:, None] + offsets[None, :]
        end = ends[np.searchsorted(ends, grid[0])]     # this episode's last pose
        inside = fine <= end
        want = np.stack([np.interp(fine, t_raw, s.pose[:, i]) for i in range(3)], axis=-1)
        np.testing.assert_allclose(sub[inside], want[inside], rtol=0, atol=1e-12)
        # past the episode's last pose (into the pause) the last pose is held, only ever in
        # the row after the final action
        last = s.pose[np.searchsorted(t_raw, end)]
        assert not (~inside)[:-1].any()
        np.testing.assert_array_equal(sub[~inside], np.broadcast_to(last, sub[~inside].shape))
        held += int((~inside).sum())
    rec = corpus.meta["bags"][0]["subframe"]
    assert held > 0 and rec["held"] == held


@pytest.mark.parametrize("container", ["mcap", "ros1"])
def test_grid_points_are_the_first_column_and_unchanged_bit_for_bit(late, container):
    _, bags = late
    fine, plain = _read(bags[container]), _read(bags[container], subframe_n=1)
    assert len(fine.episodes) == len(plain.episodes)
    for a, b in zip(fine.episodes, plain.episodes):
        assert b.substates is None
        np.testing.assert_array_equal(a.substates["arm_eef_pos"][:, 0], a.states["arm_eef_pos"])
        np.testing.assert_array_equal(a.states["arm_eef_pos"], b.states["arm_eef_pos"])
        np.testing.assert_array_equal(a.actions, b.actions)
        np.testing.assert_array_equal(a.timestamps, b.timestamps)
    assert plain.meta["bags"][0]["subframe"]["skipped"] == "bags.subframe_n is 1"


def test_bag_record_states_the_rates_the_size_and_no_reason(late):
    _, bags = late
    corpus = _read(bags["mcap"])
    rec = corpus.meta["bags"][0]["subframe"]
    n_grid = sum(ep.n_steps + 1 for ep in corpus.episodes)
    assert rec["n_sub"] == SUB and rec["skipped"] is None
    assert rec["state_rate_hz"] == pytest.approx(200.0, rel=1e-6)
    assert rec["command_rate_hz"] == pytest.approx(20.0)
    # every grid point of the command stream, covered or not, times the sub-steps
    assert rec["rows"] >= n_grid * SUB and rec["max_rows"] == 400_000


def test_over_the_row_cap_the_finer_grid_is_skipped_and_said_why(late):
    _, bags = late
    full = _read(bags["mcap"])
    rows = full.meta["bags"][0]["subframe"]["rows"]
    capped = _read(bags["mcap"], subframe_max_rows=rows - 1)
    rec = capped.meta["bags"][0]["subframe"]
    assert all(ep.substates is None for ep in capped.episodes)
    assert "subframe_max_rows" in rec["skipped"] and str(rows) in rec["skipped"]
    assert rec["state_rate_hz"] == pytest.approx(200.0, rel=1e-6) and rec["n_sub"] == SUB
    for a, b in zip(full.episodes, capped.episodes):
        np.testing.assert_array_equal(a.states["arm_eef_pos"], b.states["arm_eef_pos"])
    at_cap = _read(bags["mcap"], subframe_max_rows=rows)
    assert all(ep.substates is not None for ep in at_cap.episodes)


@pytest.mark.parametrize(("per_step", "fine"), [(2, True), (1, False)])
def test_state_needs_two_samples_per_command_period(tmp_path, per_step, fine):
    s = plant(5, 0.6, n_ep=2, steps=(60, 70), state_per_step=per_step)
    corpus = _read(write(tmp_path / "b.mcap", "bare-mcap", s))
    rec = corpus.meta["bags"][0]["subframe"]
    assert rec["state_rate_hz"] == pytest.approx(20.0 * per_step, rel=1e-6)
    assert all((ep.substates is not None) is fine for ep in corpus.episodes)
    if fine:
        assert rec["skipped"] is None
    else:
        assert "not sampled at least twice" in rec["skipped"] and STATE in rec["skipped"]


def test_unusable_commands_still_give_a_subframe_record(tmp_path):
    s = plant(6, 0.0, n_ep=1, steps=(30, 31))
    s = s._replace(cmd_ns=s.cmd_ns[:1], cmd=s.cmd[:1])   # one command: no control rate
    corpus = _read(write(tmp_path / "b.mcap", "bare-mcap", s))
    assert not corpus.episodes
    assert corpus.meta["bags"][0]["subframe"]["skipped"]


@pytest.mark.parametrize(("key", "value"), [("subframe_n", 0), ("subframe_max_rows", -5),
                                            ("subframe_n", 2.5)])
def test_subframe_settings_are_positive_integers(key, value):
    with pytest.raises(ConfigError, match=f"bags.{key} expects an integer >= 1"):
        BagConfig.from_mapping({key: value})


def test_spilled_streams_give_the_same_substates(late, monkeypatch):
    """A stream buffered on disk in many blocks is sampled block by block: same numbers,
    same rate."""
    from actsync_ros.io import bags as bags_mod

    _, bags = late
    whole = _read(bags["mcap"])
    monkeypatch.setattr(bags_mod._Growing, "SPILL_BYTES", 4096)
    spilled = _read(bags["mcap"])
    assert spilled.meta["bags"][0]["subframe"] == whole.meta["bags"][0]["subframe"]
    for a, b in zip(whole.episodes, spilled.episodes):
        np.testing.assert_array_equal(a.substates["arm_eef_pos"], b.substates["arm_eef_pos"])


def test_jittered_grid_points_closer_than_a_period_are_sampled_in_order():
    """Fine times of grid points closer than a period interleave; each still gets the
    stream at its own time, and column 0 is the plain sampler's."""
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0, 10, 4000))
    x = np.c_[np.sin(t), np.cos(3 * t)]
    times = np.sort(rng.uniform(0.5, 9.0, 300))        # gaps down to ~0, not one period
    blocks = [(t[i:i + 500], x[i:i + 500]) for i in range(0, len(t), 500)]
    smp, _, sub = sample_subgrid(times, 0.05, SUB, blocks, gap_s=0.5)
    fine = times[:, None] + np.arange(SUB) * (0.05 / SUB)
    want = np.stack([np.interp(fine, t, x[:, i]) for i in range(2)], axis=-1)
    assert sub.covered.all()
    np.testing.assert_allclose(sub.values, want, rtol=0, atol=1e-12)
    plain, _ = sample_all(times, blocks, gap_s=0.5)
    np.testing.assert_array_equal(sub.values[:, 0], plain.values)
    assert smp.median_period == pytest.approx(float(np.median(np.diff(t))), rel=0.05)


# --- end to end: needs the core's sub-frame search (report["shift_subframe"]) --------------

@pytest.mark.parametrize("latency", [2.37, 0.6, -1.62])
def test_audit_finds_a_fractional_latency_within_a_tenth_of_a_frame(tmp_path, latency):
    s = plant(31, latency, n_ep=30, steps=(160, 200))
    report = audit(_read(write(tmp_path / "b.mcap", "bare-mcap", s))).to_dict()
    assert report["shift"] == round(latency)
    assert report["shift_subframe"] is not None, "the audit gave no sub-frame shift"
    assert report["shift_subframe"] == pytest.approx(latency, abs=0.1)
