"""The writers' promises, as a user meets them: an input is never written, an existing output
is replaced only with --overwrite, unsafe writes (baseline estimators, shifts that empty the
data, a full disk, FIFOs and endless configs) are refused in one line."""
from __future__ import annotations

import contextlib
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import h5py
import pytest

from actsync_ros.core.perturb import label_shift
from actsync_ros.core.synthetic import synthetic_corpus
from actsync_ros.data import sample_path
from actsync_ros.io import write_relabelled
from test.cli.test_convert import make_bag
from test.conftest import ROOT, run_cli, write_corpus
from test.fuzz.promise import check, digest

SAMPLE = sample_path()


def _refused(outcome, code: int = 2) -> str:  # type: ignore[no-untyped-def]
    assert not outcome.broken, outcome
    assert outcome.code == code, outcome
    return outcome.stderr.strip()


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("bags")
    return {"mcap": make_bag(d / "day_mcap", "mcap", n_ep=3)[0],
            "sqlite3": make_bag(d / "day_db3", "sqlite3", n_ep=3)[0],
            "bare": make_bag(d / "run.mcap", "bare-mcap", n_ep=3)[0]}


@pytest.fixture
def data(tmp_path: Path, clean_file: Path) -> Path:
    """A private copy of the clean 150-demo file (tests may link to it)."""
    return Path(shutil.copy(clean_file, tmp_path / "x.hdf5"))


# ------------------------------------------------------------------ inputs are never written

def test_audit_json_onto_its_own_input_is_refused(data: Path) -> None:
    err = _refused(check(["audit", data, "--json", data], reads=[data]))
    assert "is the input file" in err
    # also with --overwrite: an input is never an output
    _refused(check(["audit", data, "--json", data, "--overwrite"], reads=[data]))


@pytest.mark.parametrize("inside", ["metadata.yaml", "mcap"])
def test_audit_json_into_a_bag_directory_is_refused(bags: dict[str, Path], inside: str) -> None:
    bag = bags["mcap"]
    target = bag / "metadata.yaml" if inside == "metadata.yaml" else next(bag.glob("*.mcap"))
    err = _refused(check(["audit", bag, "--json", target, "--overwrite"], reads=[bag]))
    assert "inside the input directory" in err


def test_audit_json_onto_a_bare_mcap_input_is_refused(bags: dict[str, Path]) -> None:
    run = bags["bare"]
    err = _refused(check(["audit", run, "--json", run, "--overwrite"], reads=[run]))
    assert "is the input file" in err


@pytest.mark.parametrize("target", ["bag.mcap", "metadata.yaml", "bag.db3", "new.hdf5"])
def test_convert_never_writes_inside_the_input_bag(bags: dict[str, Path], target: str) -> None:
    bag = bags["sqlite3" if target == "bag.db3" else "mcap"]
    existing = {p.name: p for p in bag.iterdir()}
    out = existing.get(target) or next((p for p in existing.values()
                                        if p.suffix == Path(target).suffix), bag / target)
    err = _refused(check(["convert", bag, "-o", out, "--overwrite"], reads=[bag]))
    assert "inside the input directory" in err


def test_convert_output_equal_to_the_config_file_is_refused(data: Path, tmp_path: Path) -> None:
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("audit:\n  tau: 0.1\n")
    err = _refused(check(["convert", data, "-o", cfg, "--config", cfg, "--overwrite"],
                         reads=[data, cfg]))
    assert f"output {cfg} is the input file" in err


def test_repair_output_equal_to_the_session_map_is_refused(data: Path, tmp_path: Path) -> None:
    sessions = tmp_path / "sessions.json"
    sessions.write_text(json.dumps({"demo_0": "a"}))
    err = _refused(check(["repair", data, sessions, "--sessions", sessions, "--shift", "1",
                          "--force", "--overwrite"], reads=[data, sessions]))
    assert "is the input file" in err


@pytest.mark.parametrize("link", ["hard", "sym"])
@pytest.mark.parametrize("command", ["repair", "corrupt", "audit"])
def test_a_link_to_the_input_is_the_input(data: Path, tmp_path: Path, link: str,
                                          command: str) -> None:
    alias = tmp_path / "alias.hdf5"
    if link == "hard":
        os.link(data, alias)
    else:
        alias.symlink_to(data)
    argv = {"repair": ["repair", data, alias, "--shift", "1", "--force"],
            "corrupt": ["corrupt", data, alias, "--shift", "1"],
            "audit": ["audit", data, "--json", alias]}[command]
    err = _refused(check([*argv, "--overwrite"], reads=[data]))
    assert f"output {alias} is the input {data}" in err


def test_two_outputs_of_one_command_must_differ(tmp_path: Path) -> None:
    out = tmp_path / "g.hdf5"
    err = _refused(check(["generate", "--task", "Lift", "--demos", "1", "-o", out,
                          "--report", out], reads=[], writes=[out]))
    assert "are the same path" in err


def test_a_missing_output_folder_is_one_line_before_any_work(data: Path, tmp_path: Path) -> None:
    out = tmp_path / "nope" / "o.hdf5"
    err = _refused(check(["corrupt", data, out, "--shift", "1"], reads=[data], writes=[out]))
    assert "output directory" in err and "does not exist" in err


# ----------------------------------------------------------------- one rule for every writer

def _writers(data: Path, out: Path) -> dict[str, list[object]]:
    return {"repair": ["repair", data, out, "--shift", "1", "--force"],
            "corrupt": ["corrupt", data, out, "--shift", "1"],
            "convert": ["convert", data, "-o", out],
            "audit --json": ["audit", data, "--json", out],
            "generate": ["generate", "--task", "Lift", "--demos", "1", "-o", out]}


@pytest.mark.parametrize("command", ["repair", "corrupt", "convert", "audit --json",
                                     "generate"])
def test_an_existing_output_is_replaced_only_with_overwrite(data: Path, tmp_path: Path,
                                                           command: str) -> None:
    out = tmp_path / "existing.out"
    out.write_text("someone's file\n")
    argv = _writers(data, out)[command]
    err = _refused(check(argv, reads=[data, out]))
    assert err == (f"actsync: error: output {out} already exists; add --overwrite to replace "
                   f"it, or choose another path")
    if command == "generate":
        return  # the simulator run itself is covered in test/sim
    ok = check([*argv, "--overwrite"], reads=[data])
    assert ok.code == 0 and not ok.broken, ok
    assert out.read_bytes() != b"someone's file\n"


def test_record_sim_refuses_an_existing_output_in_the_same_words(tmp_path: Path) -> None:
    out = tmp_path / "bag"
    out.mkdir()
    err = _refused(check(["record-sim", "--demos", "1", "-o", out], reads=[out]))
    assert err.endswith(f"output {out} already exists; add --overwrite to replace it, or "
                        f"choose another path")


def test_validate_refuses_an_unrelated_output_folder(tmp_path: Path) -> None:
    out = tmp_path / "results"
    out.mkdir()
    (out / "notes.txt").write_text("mine\n")
    err = _refused(check(["validate", "--dataset", SAMPLE, "--shift", "4", "--profile", "quick",
                          "-o", out], reads=[SAMPLE, out]))
    assert "already exists and is not empty; add --overwrite" in err


def test_a_failed_validate_leaves_no_output_folder(tmp_path: Path) -> None:
    bad = tmp_path / "bad.hdf5"
    with h5py.File(bad, "w") as f:
        f.create_group("nothing")
    for dataset in (bad, tmp_path / "missing.hdf5"):
        out = tmp_path / "run"
        proc = run_cli("validate", "--dataset", str(dataset), "--shift", "4", "--profile",
                       "quick", "-o", str(out))
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
        assert not out.exists()


def test_an_interrupted_validate_leaves_no_empty_folders(tmp_path: Path) -> None:
    out = tmp_path / "a" / "run"
    proc = subprocess.Popen([sys.executable, "-m", "actsync_ros", "validate", "--dataset",
                             str(SAMPLE), "--shift", "4", "--profile", "quick", "-o", str(out)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    proc.stderr.readline()  # the run has started: its folders are being made
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode in (0, 130), err
    # what is left holds work (a cached policy, the reports), never a tree of empty folders
    left = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert left or not (tmp_path / "a").exists()


# ------------------------------------------------------------------------------ unsafe writes

@pytest.fixture(scope="module")
def shifted4(tmp_path_factory: pytest.TempPathFactory, clean_corpus) -> Path:  # type: ignore[no-untyped-def]
    return write_corpus(tmp_path_factory.mktemp("k4") / "k4.hdf5", label_shift(clean_corpus, 4))


@pytest.mark.parametrize("estimator", ["vote", "correlation", "random", "insample"])
def test_repair_with_a_baseline_estimator_writes_nothing_without_force(
        data: Path, shifted4: Path, tmp_path: Path, estimator: str) -> None:
    for src in (data, shifted4):
        out = tmp_path / f"o_{src.stem}.hdf5"
        err = _refused(check(["repair", src, out, "--estimator", estimator],
                             reads=[src], writes=[out]), code=3)
        assert f"estimator {estimator} is a baseline" in err and "--shift N --force" in err
        assert not out.exists()
    cfg = tmp_path / "cfg.yaml"  # the same when the config file names the baseline
    cfg.write_text(f"audit:\n  estimator: {estimator}\n")
    out = tmp_path / "o_cfg.hdf5"
    _refused(check(["repair", shifted4, out, "--config", cfg], reads=[shifted4, cfg],
                   writes=[out]), code=3)
    forced = check(["repair", shifted4, out, "--estimator", estimator, "--shift", "-4",
                    "--force"], reads=[shifted4], writes=[out])
    assert forced.code == 0 and not forced.broken, forced


def test_convert_repair_with_a_baseline_estimator_writes_nothing(shifted4: Path,
                                                                 tmp_path: Path) -> None:
    out = tmp_path / "o.hdf5"
    err = _refused(check(["convert", shifted4, "-o", out, "--repair", "--estimator", "vote"],
                         reads=[shifted4], writes=[out]), code=3)
    assert "estimator vote is a baseline" in err


@pytest.mark.parametrize("argv", [["repair", "--shift", "100000", "--force"],
                                  ["repair", "--shift", "-100000", "--force"],
                                  ["corrupt", "--shift", "100000"],
                                  ["corrupt", "--shift", "-100000"],
                                  ["corrupt", "--shift", str(10 ** 30)],
                                  ["corrupt", "--shift", "100"]])
def test_a_shift_that_drops_most_demos_is_refused_with_the_count(tmp_path: Path,
                                                                 argv: list[str]) -> None:
    out = tmp_path / "o.hdf5"
    err = _refused(check([argv[0], SAMPLE, out, *argv[1:]], reads=[SAMPLE], writes=[out]))
    assert "drops all 25 demos" in err


def test_a_shift_that_drops_more_than_half_is_refused(data: Path, tmp_path: Path) -> None:
    with h5py.File(data) as f:
        lengths = sorted(int(f[f"data/{k}/actions"].shape[0]) for k in f["data"])
    k = lengths[len(lengths) // 2] + 1  # longer than the median demo
    out = tmp_path / "o.hdf5"
    err = _refused(check(["corrupt", data, out, "--shift", str(k)], reads=[data],
                         writes=[out]))
    dropped = sum(T <= k for T in lengths)
    assert f"drops {dropped} of {len(lengths)} demos" in err and "more than half" in err


@pytest.mark.parametrize("argv", [["--shift", "--"], ["--shift=--"], ["--shift", "1e3"]])
def test_a_malformed_repair_shift_is_one_line(tmp_path: Path, argv: list[str]) -> None:
    out = tmp_path / "o.hdf5"
    _refused(check(["repair", SAMPLE, out, *argv, "--force"], reads=[SAMPLE], writes=[out]))


@contextlib.contextmanager
def _small_filesystem(path: Path) -> Iterator[dict[str, object]]:
    """A 200 KiB tmpfs at ``path``; where mounting is not allowed, a 200 KiB file size limit
    (EFBIG instead of ENOSPC) for the child process."""
    path.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=200k", "tmpfs", str(path)],
                             capture_output=True).returncode == 0
    if mounted:
        try:
            yield {}
        finally:
            subprocess.run(["umount", str(path)], check=True)
        return

    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (200 << 10, 200 << 10))

    yield {"preexec_fn": limit}


@pytest.mark.parametrize("command", ["corrupt", "repair", "convert", "audit --json"])
def test_a_full_disk_is_one_line_and_leaves_no_temporary_file(tmp_path: Path,
                                                              command: str) -> None:
    small = tmp_path / "small"
    with _small_filesystem(small) as how:
        filler = small / "filler.json"  # so that even the small JSON report does not fit
        if command == "audit --json" and not how:
            free = os.statvfs(small)
            filler.write_bytes(b"0" * (free.f_bavail * free.f_frsize - 512))
        out = small / ("o.json" if command == "audit --json" else "o.hdf5")
        argv = {"corrupt": ["corrupt", SAMPLE, out, "--shift", "2"],
                "repair": ["repair", SAMPLE, out, "--shift", "-2", "--force"],
                "convert": ["convert", SAMPLE, "-o", out],
                "audit --json": ["audit", SAMPLE, "--json", out]}[command]
        before = digest(SAMPLE)
        proc = subprocess.run([sys.executable, "-m", "actsync_ros", *map(str, argv)],
                              capture_output=True, text=True, timeout=120, cwd=ROOT,
                              **how)  # type: ignore[call-overload]
        assert proc.returncode == 2, proc.stderr[-2000:]
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr[-2000:]
        assert "could not write" in lines[0] and ("No space left" in lines[0]
                                                  or "File too large" in lines[0])
        assert sorted(p.name for p in small.iterdir()) == (["filler.json"]
                                                           if filler.exists() else [])
        assert digest(SAMPLE) == before


def test_a_fifo_input_is_refused_without_reading_it(tmp_path: Path) -> None:
    fifo = tmp_path / "x.hdf5"
    os.mkfifo(fifo)
    for argv in (["audit", fifo], ["repair", fifo, tmp_path / "o.hdf5"],
                 ["convert", fifo, "-o", tmp_path / "o.hdf5"]):
        proc = run_cli(*map(str, argv), timeout=60)
        assert proc.returncode == 2 and "not a regular file (a FIFO)" in proc.stderr
        assert proc.stderr.count("\n") == 1


@pytest.mark.parametrize("option", ["--config", "--sessions"])
@pytest.mark.parametrize("source", ["/dev/zero", "fifo", "huge", "binary"])
def test_configs_and_session_maps_are_bounded_regular_text(tmp_path: Path, option: str,
                                                           source: str) -> None:
    if source == "fifo":
        path = tmp_path / "c.yaml"
        os.mkfifo(path)
    elif source == "huge":
        path = tmp_path / "c.yaml"
        path.write_text("# " + "x" * (2 << 20) + "\n")
    elif source == "binary":
        path = tmp_path / "c.yaml"
        path.write_bytes(bytes(range(256)) * 8)
    else:
        path = Path(source)
    proc = run_cli("audit", str(SAMPLE), option, str(path), timeout=60)
    assert proc.returncode == 2, proc.stderr[-500:]
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    want = {"/dev/zero": "not a regular file (a device)", "fifo": "not a regular file (a FIFO)",
            "huge": "larger than 1024 KiB", "binary": "not a text file"}[source]
    assert want in proc.stderr


def test_deep_or_exploding_yaml_is_one_line(tmp_path: Path) -> None:
    deep = tmp_path / "deep.yaml"
    deep.write_text("audit: " + "[" * 50_000 + "]" * 50_000 + "\n")
    bomb = tmp_path / "bomb.yaml"  # 9**12 strings once its aliases are expanded
    rows = ["x0: &a0 [x, x, x, x, x, x, x, x, x]"]
    rows += [f"x{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, 12)]
    bomb.write_text("\n".join(rows) + "\n")
    for argv, want in ((["--config", deep], "nested too deeply"),
                       (["--sessions", bomb], "must map an episode id to a session name")):
        err = _refused(check(["audit", SAMPLE, *argv], reads=[SAMPLE, argv[1]]))
        assert want in err


# ------------------------------------------------------------------------ as a new user sees it

def test_monitor_help_describes_the_node_and_its_parameters() -> None:
    proc = run_cli("monitor", "--help")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("usage: actsync monitor")
    for text in ("actsync_monitor", "/diagnostics", "NAME.state_topic", "window_s",
                 "config/monitor.yaml"):
        assert text in proc.stdout


def test_sim_teleop_and_validate_help_read_well() -> None:
    teleop = run_cli("sim-teleop", "--help").stdout
    assert "Drive the scripted robosuite expert" in teleop and "--prefix" in teleop
    validate = run_cli("validate", "--help").stdout
    assert "95%" in validate and "%%" not in validate


def test_the_warn_refusal_says_how_to_write_the_shift_after_review(tmp_path: Path) -> None:
    low = write_corpus(tmp_path / "low.hdf5", label_shift(synthetic_corpus(12, seed=3), 3))
    out = tmp_path / "o.hdf5"
    err = _refused(check(["repair", low, out], reads=[low], writes=[out]), code=3)
    assert "decision warn" in err and "--shift -3 --force" in err


def test_a_forced_repair_records_the_audit_it_overrode(tmp_path: Path) -> None:
    k4 = tmp_path / "k4.hdf5"
    write_relabelled(SAMPLE, k4, 4, {})
    out = tmp_path / "fixed.hdf5"
    ok = check(["repair", k4, out, "--shift", "-4", "--force"], reads=[k4], writes=[out])
    assert ok.code == 0 and not ok.broken, ok
    with h5py.File(out) as f:
        prov = json.loads(f["data"].attrs["actsync_provenance"])
    assert prov["forced"] is True and prov["shift"] == -4
    assert prov["decision"] == "inspect" and prov["audit_shift"] == -4
    assert 0 < prov["confidence"] <= 1


def test_an_interrupt_swallowed_by_a_destructor_still_stops_the_write(tmp_path: Path) -> None:
    """An interrupt landing in an extension's cleanup is printed and ignored by Python; the
    writer must still stop before its rename (seen with h5py)."""
    from actsync_ros.io.atomic import atomic_output
    from actsync_ros.io.interrupt import Interrupted, InterruptGuard

    class Cleanup:
        def __del__(self) -> None:
            os.kill(os.getpid(), signal.SIGINT)  # delivered while __del__ runs: swallowed
            for _ in range(1000):
                pass

    out = tmp_path / "o.txt"
    with InterruptGuard(), pytest.raises(Interrupted) as caught:
        with atomic_output(out) as tmp:
            tmp.write_text("complete\n")
            obj = Cleanup()
            del obj
    assert caught.value.exit_code == 130
    assert list(tmp_path.iterdir()) == []
