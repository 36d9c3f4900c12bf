"""The timing-fault kinds (gripper lag, fractional delay, drift): their conditions' training
sets on matched timesteps, their runs in the results file, and each end to end through real
robosuite physics at the quick profile."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray

from actsync_ros.learn.bc import BCDataset
from actsync_ros.learn.conditions import (DRIFT_ALIGNED, GRIPPER_DIM, KINDS, Condition,
                                          ConditionData, Offset, build_training_sets,
                                          make_conditions)
from actsync_ros.learn.errors import LearnError
from actsync_ros.learn.results import merge_results, run_conditions
from actsync_ros.learn.summary import summarise
from actsync_ros.learn.validate import ValidateConfig

from ..conftest import run_cli

ROOT = Path(__file__).resolve().parents[2]


def _dataset(lengths: tuple[int, ...] = (30, 41, 25, 33, 28), width: int = 7) -> BCDataset:
    # obs row t of episode e is (e, t); action column j of row t is 100 j + t: a label shows
    # which step it comes from, also after interpolation
    obs = tuple(np.stack([np.full(T, e), np.arange(T)], axis=1).astype(float)
                for e, T in enumerate(lengths))
    acts = tuple(np.arange(T)[:, None] + 100.0 * np.arange(width)[None, :] for T in lengths)
    return BCDataset("mem", "0" * 64, {"env_name": "Lift"}, ("a", "b"), obs, acts,
                     tuple(f"demo_{i}" for i in range(len(lengths))))


def _sets(kind: str, k: float, actsync: float | None, finer: Offset | None = None
          ) -> tuple[BCDataset, dict[str, ConditionData]]:
    ds = _dataset()
    spec = KINDS[kind]
    names = spec.conditions(())
    conds = make_conditions(spec.corruption(ds, k), names, actsync, finer)
    return ds, build_training_sets(ds, conds, names)


def _source(c: ConditionData) -> NDArray[np.float64]:
    """The step each label column came from (labels are 100 j + source)."""
    return np.asarray(c.y - 100.0 * np.arange(c.y.shape[1])[None, :], dtype=np.float64)


def test_gripper_lag_corrupt_and_oracle_differ_only_in_the_gripper() -> None:
    _, s = _sets("gripper_lag", 4, 0, {f"demo_{i}": (0,) * 6 + (-4,) for i in range(5)})
    x = s["clean"].x
    for c in s.values():
        np.testing.assert_array_equal(c.x, x)  # matched timesteps
    t = x[:, 1]
    src = _source(s["corrupt"])
    np.testing.assert_array_equal(src[:, :GRIPPER_DIM], np.repeat(t[:, None], 6, axis=1))
    np.testing.assert_array_equal(src[:, GRIPPER_DIM], t + 4)
    diff = np.flatnonzero(np.any(s["corrupt"].y != s["oracle"].y, axis=0))
    assert diff.tolist() == [GRIPPER_DIM]
    np.testing.assert_array_equal(s["oracle"].y, s["clean"].y)
    # the whole-corpus audit that sees no arm shift leaves the gripper lag in place; the
    # per-channel repair of the gripper alone is the oracle
    assert s["actsync"].digest == s["corrupt"].digest
    assert s["per_channel"].digest == s["oracle"].digest == s["clean"].digest
    # the arm stays aligned: only the gripper's +4 trims steps, from both ends (oracle)
    assert len(x) == sum(T - 8 for T in (30, 41, 25, 33, 28))


def test_fractional_labels_interpolate_and_the_repairs_keep_the_common_steps() -> None:
    _, s = _sets("fractional", 2.5, -2, -2.5)
    t = s["clean"].x[:, 1]
    for c in s.values():
        np.testing.assert_array_equal(c.x, s["clean"].x)
    np.testing.assert_allclose(_source(s["corrupt"]), np.repeat(t[:, None] + 2.5, 7, axis=1))
    np.testing.assert_allclose(_source(s["actsync"]), np.repeat(t[:, None] + 0.5, 7, axis=1))
    # linear labels: the sub-frame repair and the oracle restore a_t exactly
    np.testing.assert_allclose(s["subframe"].y, s["clean"].y)
    np.testing.assert_allclose(s["oracle"].y, s["clean"].y)
    # common steps: t >= 3 (the repairs by -2.5 need t - 2.5 >= 0 after ceil) and t + 2.5
    # inside the episode: [3, T - 3)
    assert len(t) == sum(T - 6 for T in (30, 41, 25, 33, 28))


def test_drift_shifts_only_the_last_demos_and_per_segment_keeps_the_clean_part() -> None:
    ds = _dataset()
    first = int(np.floor(DRIFT_ALIGNED * 5 + 1e-9))
    assert first == 3
    plan = {f"demo_{i}": (0.0 if i < first else -4.0,) * 7 for i in range(5)}
    _, s = _sets("drift", 4, -4, plan)
    ep = s["clean"].x[:, 0]
    aligned = ep < first
    for c in s.values():
        np.testing.assert_array_equal(c.x, s["clean"].x)
    # the corruption leaves the aligned demos alone, so does the per-segment repair
    np.testing.assert_array_equal(s["corrupt"].y[aligned], s["clean"].y[aligned])
    np.testing.assert_array_equal(s["per_segment"].y, s["clean"].y)
    np.testing.assert_array_equal(_source(s["corrupt"])[~aligned],
                                  np.repeat(s["clean"].x[~aligned, 1:2] + 4, 7, axis=1))
    # the whole-corpus repair rewrites the clean part by -4
    np.testing.assert_array_equal(_source(s["actsync"])[aligned],
                                  np.repeat(s["clean"].x[aligned, 1:2] - 4, 7, axis=1))
    # matched steps per episode: an aligned demo loses its first 4 steps (the whole-corpus
    # repair's -4), a shifted one 4 at each end (the corruption and its repair)
    lengths = [o.shape[0] for o in ds.obs]
    assert len(ep) == sum(T - 4 for T in lengths[:first]) + sum(T - 8 for T in lengths[first:])


def test_the_common_steps_are_the_intersection_over_the_main_conditions() -> None:
    ds = _dataset((20,))
    conds = {"a": Condition("a", ((0,) * 6 + (3,),)), "b": Condition("b", (-2.5,)),
             "c": Condition("c", ({"demo_0": (1, 0, 0, 0, 0, 0, -1)},)),
             "late": Condition("late", (5,))}
    s = build_training_sets(ds, conds, ("a", "b", "c"))
    # a keeps [0, 17), b [3, 20), c [1, 19): common [3, 17); "late" is not matched and keeps
    # the common steps it can label, [3, 15)
    for n in ("a", "b", "c"):
        assert s[n].x[:, 1].tolist() == list(range(3, 17))
    assert s["late"].x[:, 1].tolist() == list(range(3, 15))
    with pytest.raises(LearnError, match="nothing is left to train on"):
        build_training_sets(_dataset((6,)), {"a": Condition("a", (4,)),
                                             "b": Condition("b", (-3,))}, ("a", "b"))


def test_the_command_line_offers_every_kind() -> None:
    from actsync_ros.cli.validate_cmd import KINDS as CLI_KINDS

    assert tuple(CLI_KINDS) == tuple(KINDS)


@pytest.mark.parametrize("kw,msg", [({"kind": "nope", "shift": 4}, "unknown --kind"),
                                    ({"kind": "drift", "shift": 2.5}, "whole number"),
                                    ({"kind": "fractional", "shift": 0.0}, "non-zero"),
                                    ({"kind": "fractional", "shift": 10.5}, "search range")])
def test_bad_kind_settings_are_refused(kw: dict, msg: str) -> None:  # type: ignore[type-arg]
    with pytest.raises(LearnError, match=msg):
        ValidateConfig(**kw)


def test_a_kind_run_merges_into_the_committed_results_without_touching_them(
        tmp_path: Path) -> None:
    path = tmp_path / "bc_validation.json"
    shutil.copy(ROOT / "benchmarks" / "results" / "bc_validation.json", path)
    before = json.loads(path.read_text())["runs"]
    cfg = ValidateConfig(shift=4, seeds=(0, 1), rollouts=10, kind="gripper_lag",
                         command="actsync validate x")
    names = cfg.conditions
    assert names == ("clean", "corrupt", "actsync", "per_channel", "oracle")
    cells = {f"{s}/{c}": {"seed": s, "condition": c, "successes": v}
             for s in (0, 1) for c, v in zip(names, (9, 3, 3, 8 + s, 9))}
    state = {"task": "Lift", "env_name": "Lift", "dataset": "d", "dataset_sha256": "0" * 64,
             "audit": {"shift": 0, "decision": "warn", "confidence": 0.2},
             "actsync_applied_shift": 0, "n_samples": {}, "cells": cells}
    summary = summarise(state, cfg)
    st = summary["stats"]
    assert st["per_channel_vs_actsync"]["n_pos"] == 2 and st["per_channel_recovery"] is not None
    doc = merge_results(path, summary)
    runs = doc["runs"]
    # every committed run (label shifts and earlier kinds) as it was, and the new one beside
    assert [r for r in runs if r in before] == before and len(runs) == len(before) + 1
    new = [r for r in runs if r.get("kind") == "gripper_lag" and r not in before]
    assert len(new) == 1 and run_conditions(new[0]) == names
    assert new[0]["seeds"][1] == {"seed": 1, "clean": 9, "corrupt": 3, "actsync": 3,
                                  "per_channel": 9, "oracle": 9}
    md = path.with_suffix(".md").read_text()
    assert "| Lift | gripper_lag | +4 | 2 x 10 |" in md and "per_channel: 17/20" in md


@pytest.fixture(scope="module")
def kind_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("kinds") / "cache"


@pytest.mark.parametrize("kind,shift,finer", [("gripper_lag", "4", "per_channel"),
                                              ("fractional", "2.5", "subframe"),
                                              ("drift", "4", "per_segment")])
def test_each_kind_end_to_end_in_robosuite(kind: str, shift: str, finer: str, lift_file: Path,
                                           kind_cache: Path, tmp_path: Path) -> None:
    results = tmp_path / "bc.json"
    proc = run_cli("validate", "--dataset", str(lift_file), "--kind", kind, "--shift", shift,
                   "--profile", "quick", "--rollouts", "1", "--horizon", "60",
                   "-o", str(tmp_path / "run"), "--cache", str(kind_cache),
                   "--results", str(results), timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    v = json.loads((tmp_path / "run" / "validation.json").read_text())
    names = ["clean", "corrupt", "actsync", finer, "oracle"]
    assert v["kind"] == kind and v["shift"] == float(shift) and v["complete"]
    assert v["conditions"] == names and v["finer"] == finer
    assert len(set(v["n_samples"].values())) == 1  # matched timesteps
    assert all(c["rollouts"] == 1 and 1 <= c["mean_steps"] <= 60 for c in v["cells"])
    plan = v["finer_plan"]
    assert plan["condition"] == finer and plan["parts"]
    models = {c["condition"]: c["model"] for c in v["cells"]}
    assert models["corrupt"] != models["clean"]
    if kind != "fractional":  # an integer fault undone exactly: the oracle is the clean set
        assert models["oracle"] == models["clean"]
    if not plan["repaired"]:
        assert models[finer] == models["corrupt"]
    if kind == "gripper_lag":
        assert [p["part"] for p in plan["parts"]] == ["corpus / arm", "corpus / gripper"]
    run = json.loads(results.read_text())["runs"]
    assert len(run) == 1 and run[0]["kind"] == kind
    assert set(run[0]["seeds"][0]) == {"seed", *names}
    assert f"{finer} - actsync" in proc.stdout
