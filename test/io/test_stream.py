"""Streaming reads: a LeRobot dataset (v3.0 row groups, v2.1 files) or a RoboMimic HDF5 file
read part by part gives the whole-file reader's episodes, in its order, with its refusals."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from actsync_ros.io import ReaderError
from actsync_ros.io.lerobot import read_lerobot
from actsync_ros.io.lerobot_write import write_lerobot
from actsync_ros.io.robomimic import read_robomimic
from actsync_ros.io.stream import decoded_bytes, open_stream
from test.conftest import ROOT

LIFT = ROOT / "actsync_ros" / "data" / "lift_sample.hdf5"


def velocity_episodes(n: int, label_shift: int, seed: int = 0, dim: int = 4
                      ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Positions driven by smooth velocity commands; the logged commands lead the states by
    ``label_shift`` frames (the audit's repair shift is ``-label_shift``)."""
    rng = np.random.default_rng(seed)
    S, A = [], []
    for _ in range(n):
        T = int(rng.integers(80, 130))
        u = np.zeros((T + label_shift, dim))
        for t in range(1, len(u)):
            u[t] = 0.9 * u[t - 1] + rng.normal(size=dim)
        s = np.zeros((T, dim))
        s[1:] = np.cumsum(0.01 * u[:T - 1] + rng.normal(0, 1e-3, (T - 1, dim)), axis=0)
        S.append(s)
        A.append(u[label_shift:])
    return S, A


def streaming_dataset(root: Path, version: str, n: int = 40, label_shift: int = 2,
                      rows_per_group: int = 500) -> Path:
    """A LeRobot dataset whose state and action dims carry different names (velocity commands
    of position joints), v3.0 data files rewritten in row groups of ``rows_per_group``."""
    S, A = velocity_episodes(n, label_shift)
    d = S[0].shape[1]
    write_lerobot(root, S, A, fps=20, version=version, episodes_per_file=n // 2,
                  state_names=[f"pos{i}" for i in range(d)],
                  action_names=[f"vel{i}" for i in range(d)])
    if version == "v3.0":
        for f in sorted((root / "data").rglob("*.parquet")):
            pq.write_table(pq.read_table(f), f, row_group_size=rows_per_group)
    return root


def _same_episodes(a, b) -> None:  # type: ignore[no-untyped-def]
    assert [e.episode_id for e in a] == [e.episode_id for e in b]
    assert [e.session for e in a] == [e.session for e in b]
    for x, y in zip(a, b):
        assert x.states.keys() == y.states.keys()
        for k in x.states:
            np.testing.assert_array_equal(x.states[k], y.states[k])
        np.testing.assert_array_equal(x.actions, y.actions)


@pytest.mark.parametrize("version", ["v2.1", "v3.0"])
@pytest.mark.parametrize("spill", [False, True])
def test_parts_hold_the_whole_file_readers_episodes_in_order(tmp_path, version, spill):  # type: ignore[no-untyped-def]
    root = streaming_dataset(tmp_path / "ds", version)
    whole = read_lerobot(root)
    stream = open_stream(root, part_frames=400)
    if spill:
        import dataclasses

        (tmp_path / "spill").mkdir()
        stream = dataclasses.replace(stream, spill_dir=str(tmp_path / "spill"))
    assert len(stream.parts) >= 4
    got = [e for i in range(len(stream.parts)) for e in stream.read(i).episodes]
    _same_episodes(got, whole.episodes)
    if spill:  # the second read comes from the spilled values, the same ones
        again = [e for i in range(len(stream.parts)) for e in stream.read(i).episodes]
        assert isinstance(again[0].actions, np.memmap)
        _same_episodes(again, whole.episodes)
    first = stream.read(0)
    assert first.meta == whole.meta and first.state_keys == whole.state_keys
    assert first.period_s == whole.period_s and first.inputs == whole.inputs
    assert stream.episode_ids == tuple(e.episode_id for e in whole.episodes)
    assert stream.n_steps == tuple(e.n_steps for e in whole.episodes)
    assert stream.widths == ((4,), 4)


def test_v30_parts_read_row_groups_not_whole_files(tmp_path):  # type: ignore[no-untyped-def]
    root = streaming_dataset(tmp_path / "ds", "v3.0")
    files = sorted((root / "data").rglob("*.parquet"))
    groups = {i: pq.ParquetFile(f).metadata.num_row_groups for i, f in enumerate(files)}
    assert len(files) == 2 and min(groups.values()) >= 3
    stream = open_stream(root, part_frames=400)
    seen = set()
    for part in stream.parts:  # each part: a few row groups, never a whole file
        for f, rgs in part.reads:
            assert 0 < len(rgs) < groups[f]
            seen.update((f, g) for g in rgs)
    assert seen == {(f, g) for f, n in groups.items() for g in range(n)}
    # row groups read once per pass: each part closes where a row group ends, when it can
    assert stream.n_row_groups <= sum(groups.values()) + len(stream.parts)


def test_decoded_bytes_from_metadata(tmp_path):  # type: ignore[no-untyped-def]
    root = streaming_dataset(tmp_path / "ds", "v3.0")
    frames = sum(e.n_steps for e in read_lerobot(root).episodes)
    assert decoded_bytes(root) == 8 * (4 + 4) * frames
    c = read_robomimic(LIFT)
    width = sum(v.shape[1] for v in c.episodes[0].states.values()) + c.episodes[0].actions.shape[1]
    assert decoded_bytes(LIFT) == 8 * width * c.n_samples


def test_hdf5_parts_hold_the_robomimic_readers_demos_and_channels():
    whole = read_robomimic(LIFT)
    stream = open_stream(LIFT, part_frames=200)
    assert len(stream.parts) > 1
    got = [e for i in range(len(stream.parts)) for e in stream.read(i).episodes]
    _same_episodes(got, whole.episodes)
    assert stream.read(0).meta == whole.meta  # the arm and gripper channels
    e = whole.episodes[0]
    assert stream.widths == (tuple(e.states[k].shape[1] for k in whole.state_keys),
                             e.actions.shape[1])


def test_session_map_names_the_streamed_episodes(tmp_path):  # type: ignore[no-untyped-def]
    root = streaming_dataset(tmp_path / "ds", "v3.0")
    stream = open_stream(root, part_frames=400,
                         session_map={"episode_000000": "first", "episode_000039": "last"})
    eps = [e for i in range(len(stream.parts)) for e in stream.read(i).episodes]
    assert eps[0].session == "first" and eps[-1].session == "last"
    assert {e.session for e in eps[1:-1]} == {"ds"}
    assert stream.sessions == tuple(e.session for e in eps)


def _truncate(root: Path) -> None:
    f = sorted((root / "data").rglob("*.parquet"))[-1]
    data = f.read_bytes()
    f.write_bytes(data[:len(data) // 2])


def _drop_action(root: Path) -> None:
    f = sorted((root / "data").rglob("*.parquet"))[-1]
    pq.write_table(pq.read_table(f).drop(["action"]), f, row_group_size=500)


def _short_episode(root: Path) -> None:
    meta = sorted((root / "meta" / "episodes").rglob("*.parquet"))[0]
    t = pq.read_table(meta)
    lengths = t.column("length").to_pylist()
    lengths[5] += 1
    import pyarrow as pa

    pq.write_table(t.set_column(t.column_names.index("length"), "length",
                                pa.array(lengths, pa.int64())), meta)


#: damage that planning finds, and what it says
DAMAGE = [(_truncate, r"file-001\.parquet: not a readable parquet file"),
          (_drop_action, r"file-001\.parquet: missing column\(s\) action")]


@pytest.mark.parametrize("mutate, pattern", [
    *DAMAGE, (_short_episode, r"episode 5 has \d+ rows, meta/episodes says \d+")])
def test_planning_refuses_what_the_reader_refuses(tmp_path, mutate, pattern):  # type: ignore[no-untyped-def]
    root = streaming_dataset(tmp_path / "ds", "v3.0")
    mutate(root)
    with pytest.raises(ReaderError, match=pattern):
        read_lerobot(root)
    with pytest.raises(ReaderError, match=pattern):
        open_stream(root, part_frames=400)


def test_info_without_names_streams_too(tmp_path):  # type: ignore[no-untyped-def]
    root = streaming_dataset(tmp_path / "ds", "v3.0")
    info = json.loads((root / "meta" / "info.json").read_text())
    for k in ("observation.state", "action"):
        info["features"][k]["names"] = None
    (root / "meta" / "info.json").write_text(json.dumps(info))
    stream = open_stream(root, part_frames=400)
    assert "state_names" not in stream.meta
    _same_episodes([e for i in range(len(stream.parts)) for e in stream.read(i).episodes],
                   read_lerobot(root).episodes)
