import json

from actsync_ros.core.synthetic import synthetic_corpus
from actsync_ros.eval.sections import (SECTIONS, chunking, negative_controls, sessions,
                                       wrong_direction, with_gripper)
from test.conftest import run_cli, write_corpus


def test_every_section_runs_at_toy_size_through_the_cli(tmp_path):
    a = write_corpus(tmp_path / "lift.hdf5", synthetic_corpus(40, seed=1))
    b = write_corpus(tmp_path / "can.hdf5", synthetic_corpus(40, seed=2, lag=0.4))
    out = tmp_path / "results"
    proc = run_cli("eval", "all", "-o", str(out), "--data", f"lift={a}", "--data", f"can={b}",
                   "--tasks", "lift,can", "--toy", timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    res = json.loads((out / "audit_eval.json").read_text())
    for name in ("ridge_eef", "ridge_eef_gripper", "correlation", "insample", "vote", "random"):
        assert {"exact", "within1"} <= set(res["shift_grid"]["estimators"][name])
    assert res["shift_grid"]["estimators"]["ridge_eef"]["exact"] == 1.0
    assert res["clean_full"] | {"cases": 2, "zero": 2} == res["clean_full"]
    nc = res["negative_controls"]
    assert nc["abstain_tau_0.10"] == nc["cases"] == 4
    assert {"homogeneous", "homogeneous_exact", "mixed", "mixed_abstain"} <= set(res["sessions"])
    assert {"full_dataset_s", "ten_demo_s", "reference_full_dataset_s"} <= set(res["runtime"])
    assert set(res["meta"]["sections"]) == set(SECTIONS)
    frac, jit = res["robustness"]["fractional"], res["robustness"]["jitter"]
    for probe in (frac, jit):
        assert {"median_abs_error", "median_relative_error", "covers", "covers_relative",
                "median_interval_width"} <= set(probe["subframe"])
        row = probe["rows"][0]
        assert {"shift_subframe", "interval", "subframe_error", "covers", "segments"} <= set(row)
    assert set(frac["clean"]) == {"lift", "can"} and "multi_segment" in jit
    report = (tmp_path / "REPORT.md").read_text()
    assert "Shift grid" in report and "paper" in report
    assert "fractional delay, `shift_subframe` (audit)" in report
    assert "jittered delay, `shift_subframe` (audit)" in report
    assert (out / "eval_estimated_vs_expected.png").stat().st_size > 0


def test_missing_dataset_names_the_generate_command(tmp_path):
    proc = run_cli("eval", "grid", "-o", str(tmp_path), "--data", f"lift={tmp_path}/none.hdf5",
                   "--tasks", "lift")
    assert proc.returncode == 2 and "actsync generate" in proc.stderr


def test_wrong_direction_repair_is_worse_than_none():
    c = {"t": with_gripper(synthetic_corpus(20, seed=4))}
    wd = wrong_direction(c)["wrong_direction"]
    assert wd["mean_mse_expected"] == 0.0
    assert wd["mean_mse_opposite"] > wd["mean_mse_no_repair"] > 0


def test_sessions_section_abstains_on_every_mixed_case():
    c = {"t": with_gripper(synthetic_corpus(60, seed=5))}
    se = sessions(c, offsets=(3,))["sessions"]
    assert se["homogeneous_exact"] == se["homogeneous"] == 1
    assert se["mixed_abstain"] == se["mixed"] == 2


def test_negative_controls_and_chunking_at_toy_size():
    c = {"t": with_gripper(synthetic_corpus(40, seed=6))}
    nc = negative_controls(c, per_task=2, demos=30)["negative_controls"]
    assert nc["abstain_tau_0.10"] == 2
    ch = chunking(c, horizons=(4,))["chunking"]
    assert ch["horizons"]["4"]["repaired_equals_oracle"]
    assert ch["horizons"]["4"]["corrupted_mse"] > 0


def test_subframe_row_scores_error_and_coverage_absolute_and_relative_to_clean():
    from types import SimpleNamespace

    from actsync_ros.eval.sections import _subframe_row, _subframe_summary

    rep = SimpleNamespace(shift=-2, decision="repair", shift_subframe=-1.7,
                          shift_interval=(-2.0, -1.6), stability=0.9, segments=({},))
    row = _subframe_row(rep, truth=-1.5, clean=-0.2)    # delay +1.5, clean estimate -0.2
    assert row["subframe_error"] == 0.2 and not row["covers"]
    assert row["relative_subframe_error"] == 0.0 and row["covers_relative"]
    none = _subframe_row(SimpleNamespace(shift=0, decision="abstain", shift_subframe=None,
                                         shift_interval=None, stability=None, segments=()),
                         truth=-1.5, clean=None)
    assert none["subframe_error"] is None and not none["covers"]
    summary = _subframe_summary([row, none])
    assert summary["covers"] == 0 and summary["covers_relative"] == 1
    assert summary["no_estimate"] == 1 and summary["median_abs_error"] == 0.2
    assert summary["within_0.25"] == 1 and summary["decisions"] == {"abstain": 1, "repair": 1}
