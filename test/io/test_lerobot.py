"""LeRobot datasets: reading both layouts, refusing bad input in one line, the writer, and the
repair/convert round trips through the real command line."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from actsync_ros import audit, load
from actsync_ros.core.action_models import action_groups
from actsync_ros.io import ReaderError
from actsync_ros.io.lerobot import read_lerobot
from actsync_ros.io.lerobot_write import absolute_target_episodes, write_lerobot
from test.conftest import ROOT, SHARED, run_cli

G1 = SHARED / "data" / "lerobot-g1-pick-bottle"
LIFT = ROOT / "actsync_ros" / "data" / "lift_sample.hdf5"
NAMES = ["eef_x", "eef_y", "eef_z", "gripper"]

needs_g1 = pytest.mark.skipif(not (G1 / "meta" / "info.json").is_file(),
                              reason="the shared G1 dataset is not here")


def _shift(states: list[np.ndarray], actions: list[np.ndarray], k: int
           ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The contract's label shift k on per-frame arrays: a_t <- a_{t+k}, trimmed."""
    S, A = [], []
    for s, a in zip(states, actions):
        lo, hi = max(0, -k), len(a) - max(0, k)
        S.append(s[lo:hi])
        A.append(a[lo + k:hi + k])
    return S, A


@pytest.fixture(scope="module")
def g1_clean():  # type: ignore[no-untyped-def]
    """The audit of the shared G1 dataset with no settings, which several tests start from."""
    return audit(load(G1))


@pytest.fixture(scope="module")
def lift_targets() -> tuple[list[np.ndarray], list[np.ndarray]]:
    c = load(LIFT, state_keys=["robot0_eef_pos", "robot0_gripper_qpos"])
    return absolute_target_episodes(c)


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory, lift_targets) -> dict[str, Path]:  # type: ignore[no-untyped-def]
    root = tmp_path_factory.mktemp("lerobot")
    S, A = lift_targets
    return {v: write_lerobot(root / v, S, A, fps=20, version=v, state_names=NAMES,
                             action_names=NAMES) for v in ("v2.1", "v3.0")}


@needs_g1
def test_g1_reads_with_period_names_and_arm_hand_groups():
    c = load(G1)
    assert c.n_episodes == 100 and c.n_samples == 35965
    assert c.period_s == pytest.approx(1 / 30)
    assert c.episodes[0].actions.shape == (479, 26)
    assert c.episodes[0].states["observation.state"].shape == (479, 26)
    groups = action_groups(c)
    assert [(g.name, g.action_dims) for g in groups] == [("arms", tuple(range(14))),
                                                         ("hands", tuple(range(14, 26)))]


@needs_g1
def test_state_and_action_dims_are_selected_by_joint_name():
    c = read_lerobot(G1, state_keys=["observation.state:kLeft*+kRight*"],
                     action_key="action:kLeftShoulder*")
    assert c.episodes[0].states["observation.state:kLeft*+kRight*"].shape[1] == 26
    assert c.episodes[0].actions.shape[1] == 3
    with pytest.raises(ReaderError, match="no dimension of 'action' matches"):
        read_lerobot(G1, action_key="action:kTail*")


@pytest.mark.parametrize("version", ["v2.1", "v3.0"])
def test_writer_round_trip_both_layouts(small, lift_targets, version):  # type: ignore[no-untyped-def]
    S, A = lift_targets
    c = load(small[version])
    assert c.n_episodes == len(A) and c.period_s == pytest.approx(0.05)
    for e, s, a in zip(c.episodes, S, A):
        np.testing.assert_allclose(e.actions, a.astype(np.float32))
        np.testing.assert_allclose(e.states["observation.state"], s.astype(np.float32))
    assert c.meta["lerobot"]["codebase_version"] == version  # type: ignore[index]


@pytest.mark.parametrize("version", ["v2.1", "v3.0"])
def test_absolute_targets_from_scripted_lift_clean_zero_and_shifts_exact(
        tmp_path, lift_targets, version):  # type: ignore[no-untyped-def]
    S, A = lift_targets
    got = {}
    for k in (0, -5, -4, -3, -2, -1, 1, 2, 3, 4, 5):
        Sk, Ak = _shift(S, A, k)
        r = audit(load(write_lerobot(tmp_path / f"k{k}", Sk, Ak, fps=20, version=version,
                                     state_names=NAMES, action_names=NAMES)))
        assert r.action_model == "target"
        got[k] = r.shift
    assert got == {k: -k for k in got}


def _mutate_info(path: Path, **changes: object) -> None:
    info = json.loads((path / "meta" / "info.json").read_text())
    info.update(changes)
    (path / "meta" / "info.json").write_text(json.dumps(info))


def _bad_copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def _first_data_file(root: Path) -> Path:
    return sorted((root / "data").rglob("*.parquet"))[0]


def _rewrite(path: Path, fn) -> None:  # type: ignore[no-untyped-def]
    t = pq.read_table(path)
    pq.write_table(fn(t), path)


def _nan_row(t: pa.Table) -> pa.Table:
    a = np.stack(t.column("action").to_numpy(zero_copy_only=False)).astype(np.float32)
    a[3, 1] = np.nan
    col = pa.FixedSizeListArray.from_arrays(pa.array(a.ravel()), a.shape[1])
    return t.set_column(t.column_names.index("action"), "action", col)


def _narrow(t: pa.Table) -> pa.Table:
    a = np.stack(t.column("action").to_numpy(zero_copy_only=False)).astype(np.float32)[:, :3]
    col = pa.FixedSizeListArray.from_arrays(pa.array(a.ravel()), 3)
    return t.set_column(t.column_names.index("action"), "action", col)


def _list_twice(root: Path) -> None:
    """The episode index lists episode 0 twice (the index contradicts itself)."""
    if (root / "meta" / "episodes.jsonl").is_file():
        path = root / "meta" / "episodes.jsonl"
        lines = path.read_text().splitlines()
        path.write_text("\n".join([*lines, lines[0]]) + "\n")
        return
    path = sorted((root / "meta" / "episodes").rglob("*.parquet"))[0]
    t = pq.read_table(path)
    pq.write_table(pa.concat_tables([t, t.slice(0, 1)]), path)


BAD = {
    "no_info": (lambda p: (p / "meta" / "info.json").unlink(), "not a ROS 2 bag"),
    "version": (lambda p: _mutate_info(p, codebase_version="v9.9"),
                r"info.json: unknown codebase_version 'v9.9'"),
    "fps": (lambda p: _mutate_info(p, fps=0), r"info.json: fps must be a positive number"),
    "missing_column": (lambda p: _rewrite(_first_data_file(p), lambda t: t.drop(["action"])),
                       r"\.parquet: missing column\(s\) action"),
    "width": (lambda p: _rewrite(_first_data_file(p), _narrow),
              r"\.parquet: column 'action' has width 3, meta/info.json says 4"),
    "duplicate_episode": (lambda p: _list_twice(p), r"episode_index 0 is listed twice"),
    "nan": (lambda p: _rewrite(_first_data_file(p), _nan_row),
            r"\.parquet: episode 0, column 'action': 1 row\(s\) with NaN"),
    "not_parquet": (lambda p: _first_data_file(p).write_bytes(b"PAR1 garbage"),
                    r"\.parquet: not a readable parquet file"),
}


@pytest.mark.parametrize("version", ["v2.1", "v3.0"])
@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_exits_2_with_one_line_naming_file_and_problem(tmp_path, small, version,
                                                                 case):  # type: ignore[no-untyped-def]
    d = _bad_copy(small[version], tmp_path / "bad")
    mutate, pattern = BAD[case]
    mutate(d)
    proc = run_cli("audit", str(d))
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    import re

    assert re.search(pattern, lines[0]), lines[0]
    if case != "no_info":
        with pytest.raises(ReaderError):
            load(d)


def test_v21_episode_length_disagreeing_with_its_file_is_refused(tmp_path, small):  # type: ignore[no-untyped-def]
    d = _bad_copy(small["v2.1"], tmp_path / "bad")
    rows = [json.loads(x) for x in (d / "meta" / "episodes.jsonl").read_text().splitlines()]
    rows[0]["length"] += 1
    rows[1]["length"] -= 1
    (d / "meta" / "episodes.jsonl").write_text("\n".join(map(json.dumps, rows)) + "\n")
    with pytest.raises(ReaderError, match=r"episode_000000\.parquet: \d+ rows, meta/episodes"
                                          r"\.jsonl says episode 0 has"):
        load(d)


def _counts_agree(root: Path) -> None:
    """Every count in a LeRobot dataset agrees: info totals, episode lengths, rows, indices,
    per-episode stats counts."""
    info = json.loads((root / "meta" / "info.json").read_text())
    c = read_lerobot(root)
    lengths = [e.n_steps for e in c.episodes]
    assert info["total_episodes"] == len(lengths)
    assert info["total_frames"] == sum(lengths)
    tables = [pq.read_table(p) for p in sorted((root / "data").rglob("*.parquet"))]
    t = pa.concat_tables(tables)
    assert t.num_rows == sum(lengths)
    idx = np.asarray(t.column("index").to_numpy())
    assert np.array_equal(np.sort(idx), np.arange(len(idx)))
    ep = np.asarray(t.column("episode_index").to_numpy())
    fi = np.asarray(t.column("frame_index").to_numpy())
    for e, n in enumerate(lengths):
        assert np.array_equal(fi[ep == e], np.arange(n))
    if info["codebase_version"] == "v2.1":
        eps = [json.loads(x) for x in (root / "meta" / "episodes.jsonl").read_text().split("\n")
               if x]
        assert [r["length"] for r in eps] == lengths
        stats_path = root / "meta" / "episodes_stats.jsonl"
        if stats_path.exists():
            st = [json.loads(x) for x in stats_path.read_text().split("\n") if x]
            assert [s["stats"]["action"]["count"][0] for s in st] == lengths
    else:
        m = pa.concat_tables([pq.read_table(p) for p in
                              sorted((root / "meta" / "episodes").rglob("*.parquet"))])
        assert m.column("length").to_pylist() == lengths
        frm = m.column("dataset_from_index").to_pylist()
        to = m.column("dataset_to_index").to_pylist()
        assert frm == list(np.cumsum([0, *lengths[:-1]])) and to == list(np.cumsum(lengths))
        assert [x[0] for x in m.column("stats/action/count").to_pylist()] == lengths


@needs_g1
def test_repair_round_trip_on_shifted_g1_copy(tmp_path, g1_clean):  # type: ignore[no-untyped-def]
    clean = g1_clean
    shifted, fixed = tmp_path / "g1_p3", tmp_path / "g1_fixed"
    proc = run_cli("corrupt", str(G1), str(shifted), "--shift", "3")
    assert proc.returncode == 0, proc.stderr
    r = audit(load(shifted))
    assert r.shift == clean.shift - 3 and r.decision == "inspect"
    # target data without a declared offset is never rewritten automatically
    proc = run_cli("repair", str(shifted), str(fixed))
    assert proc.returncode == 3 and not fixed.exists()
    proc = run_cli("repair", str(shifted), str(fixed), "--shift", "-3", "--force")
    assert proc.returncode == 0, proc.stderr
    back = audit(load(fixed))
    assert back.shift == clean.shift
    _counts_agree(shifted)
    _counts_agree(fixed)
    info = json.loads((fixed / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v2.1"
    assert info["actsync_provenance"]["shift"] == -3
    # timestamps are those of the original frames: the first kept row of episode 0
    t = pq.read_table(fixed / "data" / "chunk-000" / "episode_000000.parquet")
    src = pq.read_table(G1 / "data" / "chunk-000" / "episode_000000.parquet")
    n = t.num_rows
    assert n == src.num_rows - 6
    assert t.column("timestamp").to_pylist() == src.column("timestamp").to_pylist()[3:3 + n]


@needs_g1
def test_repair_with_expected_shift_is_relative_to_it(tmp_path, g1_clean):  # type: ignore[no-untyped-def]
    clean = g1_clean
    shifted = tmp_path / "g1_m2"
    assert run_cli("corrupt", str(G1), str(shifted), "--shift", "-2").returncode == 0
    exp = str(clean.shift)
    r = audit(load(shifted), expected_shift=clean.shift)
    assert r.repair_shift == 2 and r.expected_shift == clean.shift
    assert r.decision == "repair"  # 100 episodes, confident, relative to the declared offset
    assert audit(load(G1), expected_shift=clean.shift).decision == "clean"
    fixed = tmp_path / "fixed"
    proc = run_cli("repair", str(shifted), str(fixed), "--expected-shift", exp)
    assert proc.returncode == 0, proc.stderr
    assert audit(load(fixed)).shift == clean.shift
    proc = run_cli("repair", str(shifted), str(tmp_path / "again"), "--expected-shift-s",
                   str(clean.shift / 30))
    assert proc.returncode == 0, proc.stderr


def test_v30_repair_round_trip_and_video_ranges(tmp_path, small, lift_targets):  # type: ignore[no-untyped-def]
    S, A = lift_targets
    Sk, Ak = _shift(S, A, 2)
    src = write_lerobot(tmp_path / "k2", Sk, Ak, fps=20, version="v3.0", state_names=NAMES,
                        action_names=NAMES)
    # a video feature and its episode ranges, as LeRobot v3.0 writes them
    m_path = src / "meta" / "episodes" / "chunk-000" / "file-000.parquet"
    m = pq.read_table(m_path)
    lengths = m.column("length").to_pylist()
    starts = np.cumsum([0, *lengths[:-1]]) / 20.0
    m = m.append_column("videos/observation.images.cam/from_timestamp", pa.array(starts))
    m = m.append_column("videos/observation.images.cam/to_timestamp",
                        pa.array(starts + np.asarray(lengths) / 20.0))
    pq.write_table(m, m_path)
    (src / "videos" / "observation.images.cam" / "chunk-000").mkdir(parents=True)
    (src / "videos" / "observation.images.cam" / "chunk-000" / "file-000.mp4").write_bytes(b"v")
    out = tmp_path / "fixed"
    proc = run_cli("repair", str(src), str(out), "--shift", "-2", "--force")
    assert proc.returncode == 0, proc.stderr
    assert audit(load(out)).shift == 0
    _counts_agree(out)
    video = out / "videos" / "observation.images.cam" / "chunk-000" / "file-000.mp4"
    assert video.read_bytes() == b"v"
    mo = pq.read_table(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    frm = mo.column("videos/observation.images.cam/from_timestamp").to_pylist()
    to = mo.column("videos/observation.images.cam/to_timestamp").to_pylist()
    assert frm == pytest.approx(list(starts))  # kept: LeRobot seeks from + timestamp
    ts0 = pq.read_table(out / "data" / "chunk-000" / "file-000.parquet").column("timestamp")
    assert ts0[0].as_py() == pytest.approx(2 / 20)  # original frame times are kept
    assert to[0] == pytest.approx(starts[0] + lengths[0] / 20, abs=1e-6)  # end kept

def test_repair_refuses_existing_output_and_never_touches_input(tmp_path, small):  # type: ignore[no-untyped-def]
    from test.fuzz.promise import digest

    src = small["v2.1"]
    before = digest(src)
    out = tmp_path / "exists"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    proc = run_cli("repair", str(src), str(out), "--shift", "1", "--force")
    assert proc.returncode == 2 and "already exists" in proc.stderr
    assert (out / "keep.txt").read_text() == "mine"
    proc = run_cli("repair", str(src), str(src / "meta" / "x"), "--shift", "1", "--force")
    assert proc.returncode == 2 and "input" in proc.stderr
    assert digest(src) == before
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_convert_writes_robomimic_hdf5(tmp_path, small):  # type: ignore[no-untyped-def]
    import h5py

    out = tmp_path / "out.hdf5"
    proc = run_cli("convert", str(small["v3.0"]), "-o", str(out))
    assert proc.returncode == 0, proc.stderr
    c = load(small["v3.0"])
    with h5py.File(out) as f:
        demos = sorted(f["data"], key=lambda k: int(k.split("_")[1]))
        assert len(demos) == c.n_episodes
        np.testing.assert_allclose(f["data"][demos[0]]["actions"][:], c.episodes[0].actions)
    r = load(out, state_keys=["observation.state"])
    assert r.n_episodes == c.n_episodes


@needs_g1
def test_audit_of_g1_with_no_flags_picks_the_target_model_and_reports_channels():
    proc = run_cli("audit", str(G1), "--json", "-")
    assert proc.returncode == 0, proc.stderr
    rep = json.loads(proc.stdout)
    assert rep["action_model"] == "target" and rep["action_model_reason"].startswith("auto")
    assert (rep["max_shift"], rep["max_shift_s"]) == (15, 0.5)
    assert rep["decision"] == "inspect" and rep["confidence"] >= 0.10
    assert [c["name"] for c in rep["channels"]] == ["arms", "hands"]
    assert rep["channels"][0]["shift"] == rep["shift"]
    proc = run_cli("audit", str(G1), "--json", "-", "--max-shift", "12", "--action-model",
                   "delta")
    rep = json.loads(proc.stdout)
    assert rep["max_shift"] == 12 and rep["max_shift_s"] == pytest.approx(0.4)
    assert rep["action_model"] == "delta"


def test_corrupt_validates_the_source_like_the_reader(tmp_path, small):  # type: ignore[no-untyped-def]
    # found by fuzzing: corrupt reads no corpus first, so the writer met an episode_index
    # column of lists
    d = _bad_copy(small["v3.0"], tmp_path / "bad")

    def lists(t: pa.Table) -> pa.Table:
        i = t.column_names.index("episode_index")
        v = np.stack([t.column(i).to_numpy()] * 2, axis=1)
        return t.set_column(i, "episode_index", pa.array(list(v)))

    _rewrite(_first_data_file(d), lists)
    proc = run_cli("corrupt", str(d), str(tmp_path / "out"), "--shift", "-2")
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "episode_index" in proc.stderr and not (tmp_path / "out").exists()


@needs_g1
def test_g1_hands_abstain_for_no_identified_shift_not_for_the_search_edge(g1_clean):  # type: ignore[no-untyped-def]
    """G1's hands barely move (their state changes on about a fifth of the frames): widened to
    its cap, the search still has resamples picking shifts at both ends, which is no lag at
    all, not a lag beyond the range; the arms keep their confident estimate."""
    rep = g1_clean.to_dict()
    ch = {c["name"]: c for c in rep["channels"]}
    hands = ch["hands"]
    assert hands["decision"] == "abstain"
    assert hands["search"]["widened"]
    assert "edge" not in hands["reasons"][0]
    assert "no shift stands out anywhere" in hands["reasons"][0]
    assert ch["arms"]["shift"] == -1 and ch["arms"]["confidence"] >= 0.05
