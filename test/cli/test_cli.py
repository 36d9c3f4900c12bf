import json

import h5py
import numpy as np
import pytest

from actsync_ros.io import write_relabelled
from test.conftest import run_cli


def _one_line_error(proc):
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("actsync: error:")
    return lines[0]


def test_audit_json_to_stdout_is_the_contract_report(clean_file):
    proc = run_cli("audit", str(clean_file), "--json", "-")
    assert proc.returncode == 0, proc.stderr
    rep = json.loads(proc.stdout)
    assert rep["schema"] == "actsync.audit/1" and rep["decision"] == "clean"
    assert rep["inputs"] == [str(clean_file)]


def test_audit_human_summary_and_json_file(tmp_path, clean_file):
    out = tmp_path / "r.json"
    proc = run_cli("audit", str(clean_file), "--json", str(out))
    assert proc.returncode == 0
    assert "decision: CLEAN" in proc.stdout
    assert json.loads(out.read_text())["shift"] == 0


def test_repair_writes_oracle_when_confident_and_refuses_when_clean(tmp_path, clean_file):
    bad = tmp_path / "k2.hdf5"
    assert run_cli("corrupt", str(clean_file), str(bad), "--shift", "2").returncode == 0
    fixed = tmp_path / "fixed.hdf5"
    proc = run_cli("repair", str(bad), str(fixed))
    assert proc.returncode == 0, proc.stderr
    with h5py.File(fixed) as f, h5py.File(clean_file) as g:
        a = g["data/demo_3/actions"][()]
        np.testing.assert_array_equal(f["data/demo_3/actions"][()], a[2:len(a) - 2])
    no = tmp_path / "no.hdf5"
    proc = run_cli("repair", str(clean_file), str(no))
    assert proc.returncode == 3 and not no.exists()
    assert "refused, nothing written" in proc.stderr


def test_repair_with_wrong_explicit_shift_is_refused_unless_forced(tmp_path, clean_file):
    bad = tmp_path / "k2.hdf5"
    write_relabelled(clean_file, bad, 2, {})
    out = tmp_path / "o.hdf5"
    assert run_cli("repair", str(bad), str(out), "--shift", "3").returncode == 3
    assert not out.exists()
    assert run_cli("repair", str(bad), str(out), "--shift", "3", "--force").returncode == 0
    assert out.exists()


def test_repair_refuses_to_overwrite_input(clean_file):
    err = _one_line_error(run_cli("repair", str(clean_file), str(clean_file)))
    assert "is the input file" in err


@pytest.fixture(scope="module")
def bad_inputs(tmp_path_factory, clean_file):
    """Five bad inputs, made once for the module (the audit only reads them)."""
    tmp_path = tmp_path_factory.mktemp("bad_inputs")
    notes = tmp_path / "notes.hdf5"
    notes.write_text("not hdf5")
    nodata = tmp_path / "nodata.hdf5"
    with h5py.File(nodata, "w") as f:
        f.create_group("stuff")
    short = tmp_path / "short.hdf5"
    write_relabelled(clean_file, short, 0, {})
    with h5py.File(short, "a") as f:
        g = f["data/demo_0"]
        for key in ("actions", "rewards", "dones"):
            arr = g[key][:5]
            del g[key]
            g[key] = arr
        for grp in ("obs", "next_obs"):
            for k in list(g[grp].keys()):
                arr = g[grp][k][:5]
                del g[grp][k]
                g[grp][k] = arr
    nan = tmp_path / "nan.hdf5"
    write_relabelled(clean_file, nan, 0, {})
    with h5py.File(nan, "a") as f:
        f["data/demo_1/actions"][3, 0] = np.nan
    return {"missing": (tmp_path / "missing.hdf5", "no such file"),
            "not-hdf5": (notes, "unsupported input"),
            "no-data": (nodata, "no 'data' group"),
            "short": (short, "not more than the maximum shift"),
            "nan": (nan, "NaN")}


@pytest.mark.parametrize("case", ["missing", "not-hdf5", "no-data", "short", "nan"])
def test_bad_input_exits_2_with_one_line(bad_inputs, case):
    path, match = bad_inputs[case]
    assert match in _one_line_error(run_cli("audit", str(path)))


def test_unknown_state_key_exits_2(clean_file):
    err = _one_line_error(run_cli("audit", str(clean_file), "--state-keys", "nope"))
    assert "unknown state key" in err


def test_bad_config_file_exits_2(tmp_path, clean_file):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("audit:\n  tua: 0.2\n")
    assert "unknown audit setting" in _one_line_error(
        run_cli("audit", str(clean_file), "--config", str(cfg)))


def test_usage_errors_exit_2():
    proc = run_cli("audit")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert run_cli("--help").returncode == 0
    for sub in ("audit", "repair", "corrupt", "convert", "generate", "validate"):
        assert run_cli(sub, "--help").returncode == 0


def test_package_config_file_is_accepted(clean_file):
    from test.conftest import ROOT

    proc = run_cli("audit", str(clean_file), "--config", str(ROOT / "config" / "audit.yaml"),
                   "--json", "-")
    assert proc.returncode == 0 and json.loads(proc.stdout)["decision"] == "clean"


@pytest.mark.parametrize("command", [["generate", "--demos", "1", "-o", "x.hdf5"],
                                     ["record-sim", "--demos", "1", "-o", "x_bag"],
                                     ["sim-teleop"]])
def test_an_unknown_task_is_one_line_before_anything_starts(command):
    proc = run_cli(*command, "--task", "Stack")
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.strip().splitlines() == [
        "actsync: error: argument --task: invalid choice: 'Stack' (choose from 'Lift', 'Can', "
        "'Square') (see actsync --help)"]
