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
    report = (tmp_path / "REPORT.md").read_text()
    assert "Shift grid" in report and "paper" in report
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
