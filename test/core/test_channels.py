"""Channels: groups of action dimensions audited apart, each with the state it drives; the
gripper's state-conditioned model; the RoboMimic default channels on the bundled sample."""
from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from actsync_ros import audit, load
from actsync_ros.core import AuditConfig, ConfigError, Corpus, CorpusError, Episode, build_design
from actsync_ros.core.action_models import action_groups, group_corpus
from actsync_ros.core.channels import (ActionGroup, format_channels, label_shift_channels,
                                       parse_channels)
from actsync_ros.core.conditioned import ConditionedEstimator
from actsync_ros.core.search import select_shift
from actsync_ros.data import sample_path

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = sample_path()
DEFAULT = "arm=0-5:robot0_eef_pos;gripper=6:robot0_gripper_qpos"
ENTRY_KEYS = {"name", "action_dims", "state_keys", "shift", "shift_subframe", "confidence",
              "decision"}


@pytest.fixture(scope="module")
def sample() -> Corpus:
    return load(SAMPLE)


def _by_name(report) -> dict[str, dict]:
    return {c["name"]: c for c in report.channels}


# --- the text form ----------------------------------------------------------------------------

def test_parse_channels_reads_ranges_lists_and_keys():
    got = parse_channels(" arm = 0-2, 4 : robot0_eef_pos , robot0_eef_quat ; gripper=6;")
    assert got == (ActionGroup("arm", (0, 1, 2, 4), (), ("robot0_eef_pos", "robot0_eef_quat")),
                   ActionGroup("gripper", (6,), (), (), "gripper"))
    assert parse_channels(DEFAULT)[1].kind == "gripper" and parse_channels(DEFAULT)[0].kind == ""
    assert format_channels(parse_channels(DEFAULT)) == DEFAULT
    assert format_channels(got) == "arm=0-2,4:robot0_eef_pos,robot0_eef_quat;gripper=6"


@pytest.mark.parametrize("text, why", [
    ("", "it is empty"),
    (";;", "names no channel"),
    ("arm:0-5", "does not start with a channel name"),
    ("=0-5", "does not start with a channel name"),
    ("arm=0-x", "'0-x' is not a dimension"),
    ("arm=5-2", "runs backwards"),
    ("arm=0-5:", "no state key after ':'"),
    ("arm=0-5;arm=6", "two channels have the same name"),
    ("arm=0-5;grip=5", "dimension 5 is in channels arm and grip"),
    ("arm=0,0", "names a dimension twice"),
])
def test_parse_channels_refuses_malformed_text(text, why):
    with pytest.raises(ConfigError, match="channels expects NAME=DIMS") as err:
        parse_channels(text)
    assert why in str(err.value)
    with pytest.raises(ConfigError, match="non-empty string" if not text else "NAME=DIMS"):
        AuditConfig(channels=text)  # the setting is checked when the config is made


def test_channels_setting_is_a_string_or_null():
    assert AuditConfig.from_mapping({"channels": None}).channels is None
    with pytest.raises(ConfigError, match="channels expects a non-empty string"):
        AuditConfig.from_mapping({"channels": 6})


# --- where the channels come from -------------------------------------------------------------

def test_robomimic_reader_names_arm_and_gripper_and_reads_the_gripper_state(sample):
    assert sample.meta["channels"] == DEFAULT
    assert sample.state_keys == ("robot0_eef_pos",)
    e = sample.episodes[0]
    assert e.states["robot0_gripper_qpos"].shape == (e.n_steps + 1, 2)
    # a gripper state chosen as a state feature: the corpus is audited whole, as before
    both = load(SAMPLE, state_keys=["robot0_eef_pos", "robot0_gripper_qpos"])
    assert "channels" not in both.meta and action_groups(both) == []


def test_given_channels_win_over_the_readers_and_are_checked(sample):
    groups = action_groups(sample, "grip=6:robot0_gripper_qpos;arm=0-2")
    assert [g.name for g in groups] == ["grip", "arm"]
    assert [g.name for g in action_groups(sample)] == ["arm", "gripper"]
    with pytest.raises(ConfigError, match=r"channel arm names action dimension\(s\) 7, 8"):
        action_groups(sample, "arm=0-8")
    one = group_corpus(sample, groups[0])
    assert one.state_keys == ("robot0_gripper_qpos",) and one.meta["group"] == "grip"
    assert one.episodes[0].actions.shape[1] == 1 and "channels" not in one.meta
    assert action_groups(one) == []  # a channel is not split again


def test_a_channel_without_state_keys_pairs_same_named_state_dims():
    rng = np.random.default_rng(0)
    eps = tuple(Episode({"observation.state": rng.normal(size=(31, 3))},
                        rng.normal(size=(30, 3)), f"e{i}") for i in range(3))
    meta = {"action_names": ["elbow", "wrist", "gripper"],
            "state_names": ["gripper", "elbow", "wrist"]}
    c = Corpus(eps, ("observation.state",), 1 / 30, (), meta)
    arm, grip = action_groups(c, "arm=0-1;grip=2")
    assert (arm.state_dims, grip.state_dims, grip.kind) == ((1, 2), (0,), "gripper")
    sub = group_corpus(c, grip)
    np.testing.assert_array_equal(sub.episodes[0].states["observation.state"][:, 0],
                                  eps[0].states["observation.state"][:, 0])
    assert sub.meta["state_names"] == ["gripper"]
    # a named state feature is taken whole
    (whole,) = action_groups(c, "arm=0-1:observation.state")
    assert whole.state_dims == () and group_corpus(c, whole).episodes[0].states[
        "observation.state"].shape == (31, 3)


def test_a_channel_whose_state_is_missing_abstains_and_the_others_are_audited(sample):
    r = audit(sample, channels="arm=0-5;hand=6:robot0_hand_qpos")
    ch = _by_name(r)
    assert ch["hand"]["decision"] == "abstain" and ch["hand"]["confidence"] == 0.0
    assert "no state feature robot0_hand_qpos for channel hand" in ch["hand"]["reasons"][0]
    assert ch["arm"]["decision"] == "clean" and r.decision == "clean"


def test_a_channel_with_non_finite_state_abstains(sample):
    eps = list(sample.episodes)
    bad = dict(eps[3].states)
    bad["robot0_gripper_qpos"] = bad["robot0_gripper_qpos"].copy()
    bad["robot0_gripper_qpos"][5, 0] = np.nan
    eps[3] = dataclasses.replace(eps[3], states=bad)
    ch = _by_name(audit(sample.with_episodes(eps)))
    assert ch["gripper"]["decision"] == "abstain"
    assert "contains NaN or inf" in ch["gripper"]["reasons"][0]
    assert ch["arm"]["shift"] == 0


def test_whole_corpus_errors_still_raise(sample):
    eps = list(sample.episodes)
    acts = eps[0].actions.copy()
    acts[2, 1] = np.inf
    eps[0] = dataclasses.replace(eps[0], actions=acts)
    with pytest.raises(CorpusError, match="actions contain NaN or inf"):
        audit(sample.with_episodes(eps))


# --- label shifts per channel -----------------------------------------------------------------

def test_label_shift_channels_moves_each_group_and_trims_every_array():
    T = 12
    a = np.arange(T * 3, dtype=float).reshape(T, 3)
    s = np.arange(T + 1, dtype=float)[:, None]
    c = Corpus((Episode({"s": s}, a, "e0"),), ("s",))
    out = label_shift_channels(c, {(0, 1): 2, (2,): -1}).episodes[0]
    keep = np.arange(1, T - 2)
    np.testing.assert_array_equal(out.actions[:, :2], a[keep + 2][:, :2])
    np.testing.assert_array_equal(out.actions[:, 2], a[keep - 1][:, 2])
    np.testing.assert_array_equal(out.states["s"][:, 0], np.arange(1, T - 1))
    with pytest.raises(ConfigError, match="not columns of 3-dimensional actions"):
        label_shift_channels(c, {(3,): 1})
    with pytest.raises(CorpusError, match="leave no episode"):
        label_shift_channels(c, {(0,): 6, (1,): -6})


# --- the acceptance cases on the bundled sample ------------------------------------------------

def test_bundled_sample_gripper_audits_zero_when_clean(sample):
    r = audit(sample)
    ch = _by_name(r)
    assert [c["name"] for c in r.channels] == ["arm", "gripper"]
    for c in r.channels:
        assert ENTRY_KEYS <= set(c)
    g = ch["gripper"]
    assert (g["shift"], g["decision"], g["action_model"]) == (0, "clean", "conditioned")
    assert g["action_dims"] == [6] and g["state_keys"] == ["robot0_gripper_qpos"]
    assert g["confidence"] >= 0.10 and abs(g["shift_subframe"]) < 0.5
    # the top level is the arm's
    a = ch["arm"]
    assert (r.shift, r.decision, round(r.confidence, 6)) == (a["shift"], a["decision"],
                                                              a["confidence"])
    assert a["action_dims"] == [0, 1, 2, 3, 4, 5] and a["action_model"] == "delta"
    doc = r.to_dict()
    assert doc["channels"][1]["name"] == "gripper"
    assert doc["input_meta"]["channels"] == DEFAULT
    json.dumps(doc)


@pytest.mark.parametrize("arm, grip", [(0, 3), (2, -2), (-1, 4)])
def test_bundled_sample_arm_and_gripper_shifted_apart_are_both_recovered(sample, arm, grip):
    shifted = label_shift_channels(sample, {tuple(range(6)): arm, (6,): grip})
    ch = _by_name(audit(shifted))
    assert (ch["arm"]["shift"], ch["gripper"]["shift"]) == (-arm, -grip)
    assert ch["gripper"]["confidence"] >= 0.10


def test_conditioned_model_dates_the_gripper_where_the_delta_ridge_does_not(sample):
    # the gripper channel alone: one command dim against the two finger joints
    grip = group_corpus(sample, ActionGroup("gripper", (6,), (), ("robot0_gripper_qpos",)))
    est = ConditionedEstimator().fit(build_design(grip), 10)
    sel = select_shift(est.shifts_, est.scores_)
    assert sel is not None and sel.shift == 0 and sel.confidence > 0.10
    assert est.baseline_ is not None and sel.best < 0.5 * est.baseline_  # strong coupling
    assert est.n_informative_ > 400 and est.degree_ == 2
    # the arm's model (delta ridge, motion filter) on the same channel: not 0, or not sure
    delta = audit(grip, action_model="delta")
    assert delta.shift != 0 or delta.confidence < 0.05


def test_a_gripper_command_that_never_changes_cannot_be_dated(sample):
    eps = [dataclasses.replace(e, actions=np.concatenate(
        [e.actions[:, :6], np.ones((e.n_steps, 1))], axis=1)) for e in sample.episodes]
    ch = _by_name(audit(sample.with_episodes(eps)))
    assert ch["gripper"]["decision"] == "abstain"
    assert "change of the gripper command" in ch["gripper"]["reasons"][0]


def test_conditioned_estimator_refuses_bad_parameters(sample):
    d = build_design(sample)
    for kw, msg in (({"alpha": -1.0}, "alpha must be >= 0"), ({"delta": 0.0}, "delta must be"),
                    ({"degree": 3}, "degree must be 1 or 2"),
                    ({"n_splits": 0}, "n_splits must be >= 1")):
        with pytest.raises(ConfigError, match=msg):
            ConditionedEstimator(**kw).fit(d, 5)


# --- the command line -------------------------------------------------------------------------

def _cli(*args: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "actsync_ros", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


def test_cli_channels_option_overrides_and_reads_the_named_state(tmp_path):
    spec = "pos=0-2:robot0_eef_pos;rot=3-5:robot0_eef_quat;gripper=6:robot0_gripper_qpos"
    r = _cli("audit", SAMPLE, "--channels", spec, "--json", "-")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert [c["name"] for c in doc["channels"]] == ["pos", "rot", "gripper"]
    assert doc["channels"][1]["state_keys"] == ["robot0_eef_quat"]
    assert doc["shift"] == doc["channels"][0]["shift"] == 0
    # the same option reaches repair (refused: the sample is clean) and convert
    out = tmp_path / "r.hdf5"
    r = _cli("repair", SAMPLE, out, "--channels", "arm=0-5")
    assert r.returncode == 3 and "decision clean" in r.stderr and not out.exists()
    r = _cli("convert", SAMPLE, "-o", tmp_path / "c.hdf5", "--repair", "--channels", "arm=0-5")
    assert "unrecognized arguments" not in r.stderr and "Traceback" not in r.stderr


def test_cli_channels_reach_the_sharded_engine():
    spec = "pos=0-2:robot0_eef_pos;gripper=6:robot0_gripper_qpos"
    r = _cli("audit", SAMPLE, "--channels", spec, "--workers", "2", "--json", "-")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert [c["name"] for c in doc["channels"]] == ["pos", "gripper"]
    assert doc["engine"]["workers"] == 2


@pytest.mark.parametrize("spec, msg", [
    ("arm=0-9", "channel arm names action dimension(s) 7, 8, 9"),
    ("arm:0-5", "channels expects NAME=DIMS"),
    ("arm=0-5:nope", "unknown state key(s) nope"),
])
def test_cli_bad_channels_is_one_line_and_exit_2(spec, msg):
    r = _cli("audit", SAMPLE, "--channels", spec)
    assert r.returncode == 2 and msg in r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
