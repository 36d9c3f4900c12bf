"""`actsync validate` end to end on a real robosuite dataset (quick profile), its outputs,
resuming from the cache, and the results file."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from actsync_ros.learn.errors import LearnError
from actsync_ros.learn.validate import SCHEMA, ValidateConfig, merge_results, summarise

from ..conftest import run_cli

RUN_KEYS = {"task", "shift", "rollouts_per_seed", "horizon", "actsync_shift",
            "actsync_decision", "command", "seeds"}


@pytest.fixture(scope="module")
def quick_run(lift_file: Path, tmp_path_factory: pytest.TempPathFactory
              ) -> tuple[Path, Path, str]:
    out = tmp_path_factory.mktemp("validate")
    results = out / "bc_validation.json"
    proc = run_cli("validate", "--dataset", str(lift_file), "--shift", "4", "--profile", "quick",
                   "-o", str(out / "run"), "--results", str(results), timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return out / "run", results, proc.stdout


def test_quick_profile_trains_rolls_out_and_reports(quick_run: tuple[Path, Path, str]) -> None:
    run, _, stdout = quick_run
    v = json.loads((run / "validation.json").read_text())
    assert v["task"] == "Lift" and v["shift"] == 4 and v["complete"]
    assert v["actsync_shift"] == -4  # the audit of the corrupted file finds the repair
    assert v["rollouts_per_seed"] == 2 and v["horizon"] == 400
    # four matched conditions on the same samples; clean/ActSync/oracle share one policy
    assert len(set(v["n_samples"].values())) == 1
    models = {c["condition"]: c["model"] for c in v["cells"]}
    assert models["clean"] == models["oracle"] == models["actsync"] != models["corrupt"]
    assert len(list((run / "cache" / "models").glob("*.npz"))) == 2
    assert all(c["rollouts"] == 2 and 1 <= c["mean_steps"] <= 400 for c in v["cells"])
    st = v["stats"]
    assert st["complete_seeds"] == 1 and set(st["totals"]) == {"clean", "corrupt", "actsync",
                                                              "oracle"}
    assert st["actsync_vs_corrupt"]["sign_test_p"] <= 1.0
    for suffix in (".csv", ".md", ".png"):
        assert (run / f"validation{suffix}").stat().st_size > 0
    assert "label shift +4: audit estimate -4" in stdout


def test_results_file_has_the_bc_schema(quick_run: tuple[Path, Path, str]) -> None:
    _, results, _ = quick_run
    doc = json.loads(results.read_text())
    assert doc["schema"] == SCHEMA and len(doc["runs"]) == 1
    run = doc["runs"][0]
    assert set(run) == RUN_KEYS
    assert run["command"].startswith("actsync validate --dataset")
    assert [set(s) for s in run["seeds"]] == [{"seed", "clean", "corrupt", "actsync", "oracle"}]
    assert all(isinstance(run["seeds"][0][c], int) for c in ("clean", "corrupt"))
    md = results.with_suffix(".md").read_text()
    assert "| Lift | +4 | 1 x 2 |" in md
    assert results.with_suffix(".csv").read_text().count("\n") == 1 + 4
    assert results.with_suffix(".png").exists()


def test_a_second_run_resumes_from_the_cache(quick_run: tuple[Path, Path, str]) -> None:
    run, results, _ = quick_run
    before = json.loads((run / "validation.json").read_text())
    ds = before["dataset"]
    proc = run_cli("validate", "--dataset", ds, "--shift", "4", "--profile", "quick",
                   "-o", str(run), "--results", str(results), timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "train Lift" not in proc.stderr and "roll Lift" not in proc.stderr
    after = json.loads((run / "validation.json").read_text())
    assert after["seeds"] == before["seeds"] and after["cells"] == before["cells"]
    assert len(json.loads(results.read_text())["runs"]) == 1


def test_missing_dataset_is_one_line_exit_2(tmp_path: Path) -> None:
    proc = run_cli("validate", "--dataset", str(tmp_path / "nope.hdf5"), "--shift", "4",
                   "-o", str(tmp_path / "o"))
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1].startswith("actsync: error:")
    assert "no such file" in proc.stderr and "Traceback" not in proc.stderr


def test_zero_shift_is_refused_on_the_command_line(lift_file: Path, tmp_path: Path) -> None:
    proc = run_cli("validate", "--dataset", str(lift_file), "--shift", "0", "-o", str(tmp_path))
    assert proc.returncode == 2 and "non-zero label shift" in proc.stderr


def _state(counts: list[tuple[int, int, int, int]]) -> dict:  # type: ignore[type-arg]
    cells = {}
    for s, row in enumerate(counts):
        for c, v in zip(("clean", "corrupt", "actsync", "oracle"), row):
            cells[f"{s}/{c}"] = {"seed": s, "condition": c, "successes": v}
    return {"task": "Lift", "env_name": "Lift", "dataset": "d", "dataset_sha256": "0" * 64,
            "audit": {"shift": -4, "decision": "repair", "confidence": 0.5},
            "actsync_status": "repaired", "actsync_applied_shift": -4,
            "n_samples": {}, "cells": cells}


def test_summary_statistics_over_eight_seeds() -> None:
    cfg = ValidateConfig(shift=4, seeds=tuple(range(8)), rollouts=50)
    s = summarise(_state([(40, 20, 38, 40)] * 8), cfg)
    st = s["stats"]
    assert st["recovery"] == pytest.approx(0.9)
    assert st["actsync_vs_corrupt"]["sign_test_p"] == pytest.approx(0.0078, abs=1e-4)
    assert st["actsync_beats_corrupt_every_seed"] and st["clean_gate"] == "ok"
    assert st["actsync_vs_corrupt"]["ci95"] == [0.36, 0.36]


def test_summary_of_a_partial_run_counts_only_complete_seeds() -> None:
    cfg = ValidateConfig(shift=4, seeds=(0, 1), rollouts=10)
    state = _state([(8, 2, 8, 8), (9, 1, 9, 9)])
    del state["cells"]["1/oracle"]
    s = summarise(state, cfg)
    assert not s["complete"] and s["stats"]["complete_seeds"] == 1
    assert s["seeds"][1]["oracle"] is None


def test_a_weak_clean_policy_makes_the_comparison_uninterpretable() -> None:
    s = summarise(_state([(2, 1, 2, 2)]), ValidateConfig(shift=4, seeds=(0,), rollouts=10))
    assert s["stats"]["clean_gate"] == "uninterpretable"


def test_merging_replaces_the_same_run_and_keeps_others(tmp_path: Path) -> None:
    path = tmp_path / "r.json"
    cfg = ValidateConfig(shift=4, seeds=(0,), rollouts=10, command="actsync validate x")
    a = summarise(_state([(8, 2, 8, 8)]), cfg)
    merge_results(path, a)
    b = dict(a, task="Can")
    merge_results(path, b)
    merge_results(path, summarise(_state([(9, 2, 9, 9)]), cfg))
    runs = json.loads(path.read_text())["runs"]
    assert [(r["task"], r["seeds"][0]["clean"]) for r in runs] == [("Can", 8), ("Lift", 9)]


def test_a_foreign_results_file_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "r.json"
    path.write_text(json.dumps({"schema": "other/1", "runs": []}))
    cfg = ValidateConfig(shift=4, seeds=(0,), rollouts=10)
    with pytest.raises(LearnError, match="not an actsync.bc/1 results file"):
        merge_results(path, summarise(_state([(8, 2, 8, 8)]), cfg))
