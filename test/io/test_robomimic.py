import json

import h5py
import numpy as np
import pytest

from actsync_ros.core import audit, label_shift
from actsync_ros.io import (ReaderError, WriterError, load, read_robomimic, sha256_of,
                            write_relabelled)
from test.conftest import write_corpus


def test_write_then_read_round_trip(tmp_path, clean_corpus):
    small = clean_corpus.subset(clean_corpus.episodes[:4])
    path = write_corpus(tmp_path / "d.hdf5", small)
    back = read_robomimic(path)
    assert back.n_episodes == 4 and back.period_s == pytest.approx(0.05)
    for a, b in zip(back.episodes, small.episodes):
        np.testing.assert_array_equal(a.actions, b.actions)
        np.testing.assert_array_equal(a.states["robot0_eef_pos"], b.states["robot0_eef_pos"])


def test_relabelled_copy_trims_everything_and_records_provenance(tmp_path, clean_file):
    out = tmp_path / "k3.hdf5"
    write_relabelled(clean_file, out, 3, {"operation": "corrupt"})
    with h5py.File(clean_file) as fin, h5py.File(out) as fout:
        for name in ("demo_0", "demo_7"):
            T = fin[f"data/{name}/actions"].shape[0]
            g = fout[f"data/{name}"]
            assert g.attrs["num_samples"] == T - 3
            np.testing.assert_array_equal(g["actions"][()], fin[f"data/{name}/actions"][3:])
            np.testing.assert_array_equal(g["obs/robot0_eef_pos"][()],
                                          fin[f"data/{name}/obs/robot0_eef_pos"][:T - 3])
            np.testing.assert_array_equal(g["next_obs/robot0_eef_pos"][()],
                                          fin[f"data/{name}/next_obs/robot0_eef_pos"][:T - 3])
            assert g["rewards"].shape[0] == T - 3 and g["dones"].shape[0] == T - 3
        total = sum(fout[f"data/{n}"].attrs["num_samples"] for n in fout["data"])
        assert fout["data"].attrs["total"] == total
        assert fout["data"].attrs["env_args"] == fin["data"].attrs["env_args"]
        np.testing.assert_array_equal(fout["mask/train"][()], fin["mask/train"][()])
        prov = json.loads(fout["data"].attrs["actsync_provenance"])
    assert prov["offset"] == 3 and prov["source_sha256"] == sha256_of(clean_file)


def test_repaired_copy_equals_oracle_and_audits_clean(tmp_path, clean_file, clean_corpus):
    bad = tmp_path / "k4.hdf5"
    write_relabelled(clean_file, bad, 4, {"operation": "corrupt"})
    report = audit(load(bad))
    assert report.shift == -4 and report.decision == "repair"
    fixed = tmp_path / "fixed.hdf5"
    write_relabelled(bad, fixed, report.shift, {"operation": "repair"})
    back = read_robomimic(fixed)
    for got, orig in zip(back.episodes, clean_corpus.episodes):
        np.testing.assert_array_equal(got.actions, orig.actions[4:orig.n_steps - 4])
    assert audit(back).decision == "clean"


def test_relabelled_copy_refuses_to_overwrite_its_input(clean_file):
    with pytest.raises(WriterError, match="is the input file"):
        write_relabelled(clean_file, clean_file, 1, {})


def test_failed_write_leaves_no_output_and_no_temporary(tmp_path):
    with pytest.raises(ReaderError):
        write_relabelled(tmp_path / "missing.hdf5", tmp_path / "out.hdf5", 1, {})
    assert list(tmp_path.iterdir()) == []


def test_demos_shorter_than_the_shift_are_dropped_from_data_and_masks(tmp_path, clean_corpus):
    from actsync_ros.core import Episode

    eps = list(clean_corpus.episodes[:3])
    e = eps[0]
    eps[0] = Episode({k: v[:4] for k, v in e.states.items()}, e.actions[:3], "demo_0")
    path = write_corpus(tmp_path / "d.hdf5", clean_corpus.with_episodes(eps))
    with h5py.File(path, "a") as f:
        del f["mask/train"], f["mask/valid"]
        f["mask/train"] = np.array([b"demo_0", b"demo_1", b"demo_2"])
    out = tmp_path / "o.hdf5"
    rec = write_relabelled(path, out, 5, {})
    assert rec["dropped_demos"] == ["demo_0"]
    with h5py.File(out) as f:
        assert "demo_0" not in f["data"]
        assert list(f["mask/train"][()]) == [b"demo_1", b"demo_2"]


def test_repaired_file_loads_in_robomimic_sequence_dataset(tmp_path, clean_file):
    import robomimic.utils.obs_utils as ObsUtils
    from robomimic.utils.dataset import SequenceDataset

    out = tmp_path / "rep.hdf5"
    write_relabelled(clean_file, out, -2, {"operation": "repair"})
    ObsUtils.initialize_obs_utils_with_obs_specs(
        {"obs": {"low_dim": ["robot0_eef_pos", "robot0_gripper_qpos"], "rgb": []}})
    ds = SequenceDataset(hdf5_path=str(out), obs_keys=("robot0_eef_pos", "robot0_gripper_qpos"),
                         dataset_keys=("actions", "rewards", "dones"), load_next_obs=True,
                         frame_stack=1, seq_length=1, pad_frame_stack=True, pad_seq_length=True,
                         get_pad_mask=False, goal_mode=None, hdf5_cache_mode=None,
                         hdf5_use_swmr=False, hdf5_normalize_obs=False,
                         filter_by_attribute=None)
    with h5py.File(out) as f:
        assert len(ds) == f["data"].attrs["total"]
        first = f["data/demo_0/actions"][0]
    item = ds[0]
    np.testing.assert_array_equal(item["actions"][0], first)
    assert item["obs"]["robot0_eef_pos"].shape == (1, 3)


def test_state_keys_can_combine_features(clean_file):
    c = load(clean_file, state_keys=["robot0_eef_pos", "robot0_gripper_qpos"])
    assert c.state_keys == ("robot0_eef_pos", "robot0_gripper_qpos")
    assert audit(c).shift == 0


def test_several_inputs_are_sessions(tmp_path, clean_corpus):
    a = write_corpus(tmp_path / "shard_a.hdf5", clean_corpus.subset(clean_corpus.episodes[:60]))
    b = write_corpus(tmp_path / "shard_b.hdf5",
                     label_shift(clean_corpus.subset(clean_corpus.episodes[60:]), 2))
    report = audit(load(a, b))
    assert {s.id for s in report.sessions} == {"shard_a", "shard_b"}
    assert report.decision == "abstain" and not report.sessions_agree


@pytest.mark.parametrize("maker,match", [
    ("missing", "no such file"),
    ("text", "unsupported input"),
    ("nodata", "no 'data' group"),
])
def test_unreadable_inputs_raise_reader_errors(tmp_path, maker, match):
    p = tmp_path / "x.hdf5"
    if maker == "text":
        p.write_text("hello")
    elif maker == "nodata":
        with h5py.File(p, "w") as f:
            f.create_group("other")
    with pytest.raises(ReaderError, match=match):
        load(p)


def test_unknown_state_key_names_what_is_available(clean_file):
    with pytest.raises(ReaderError, match="unknown state key.*robot0_eef_pos"):
        load(clean_file, state_keys=["joint_torque"])


def test_written_files_get_normal_permissions(tmp_path, clean_file):
    import os
    import stat

    out = tmp_path / "c.hdf5"
    write_relabelled(clean_file, out, 1, {})
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(out.stat().st_mode) == 0o666 & ~umask


def _rewrite(path, name, actions):  # type: ignore[no-untyped-def]
    with h5py.File(path, "a") as f:
        del f[f"data/{name}/actions"]
        f[f"data/{name}/actions"] = actions


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_actions_are_refused_by_the_reader(tmp_path, clean_corpus, bad):
    path = write_corpus(tmp_path / "d.hdf5", clean_corpus.subset(clean_corpus.episodes[:4]))
    acts = clean_corpus.episodes[2].actions.copy()
    acts[5, 1] = bad
    _rewrite(path, "demo_2", acts)
    with pytest.raises(ReaderError, match=r"data/demo_2/actions contain NaN or inf values"):
        read_robomimic(path)


def test_a_one_step_demo_is_refused_by_the_reader(tmp_path, clean_corpus):
    from actsync_ros.core import Episode

    eps = list(clean_corpus.episodes[:4])
    e = eps[1]
    eps[1] = Episode({k: v[:2] for k, v in e.states.items()}, e.actions[:1], "demo_1")
    path = write_corpus(tmp_path / "d.hdf5", clean_corpus.with_episodes(eps))
    with pytest.raises(ReaderError, match=r"data/demo_1 has 1 step; a demo needs at least 2"):
        read_robomimic(path)


def test_the_gripper_state_comes_from_the_same_read_only_when_every_demo_has_it(
        tmp_path, clean_corpus):
    path = write_corpus(tmp_path / "d.hdf5", clean_corpus.subset(clean_corpus.episodes[:4]))
    both = read_robomimic(path)
    assert "channels" in both.meta
    assert all("robot0_gripper_qpos" in e.states for e in both.episodes)
    with h5py.File(path, "a") as f:
        del f["data/demo_3/obs/robot0_gripper_qpos"]
    arm = read_robomimic(path)
    assert "channels" not in arm.meta
    assert all(set(e.states) == {"robot0_eef_pos"} for e in arm.episodes)
    for a, b in zip(arm.episodes, both.episodes):
        np.testing.assert_array_equal(a.states["robot0_eef_pos"], b.states["robot0_eef_pos"])
