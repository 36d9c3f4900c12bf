"""Malformed RoboMimic and raw robosuite HDF5: one clear line (exit 2) on the command line and a
`ReaderError` through the Python API, never an h5py or numpy exception (issue 10)."""
from __future__ import annotations

import json
import warnings
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np
import pytest

from actsync_ros import audit, load
from actsync_ros.core.synthetic import synthetic_corpus
from actsync_ros.io import ReaderError, demos_from_corpus, write_demos
from actsync_ros.sim.replay import read_raw_robosuite
from test.fuzz.promise import check
from test.builders import write_raw_robosuite

ENV_ARGS = {"env_name": "Lift", "type": 1, "env_kwargs": {"control_freq": 20}}
EEF = "robot0_eef_pos"


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small valid RoboMimic file: 24 demos, masks train/valid, control_freq 20."""
    path = tmp_path_factory.mktemp("base") / "base.hdf5"
    write_demos(path, demos_from_corpus(synthetic_corpus(24, seed=3)), ENV_ARGS)
    return path


def _copy(base: Path, dst: Path, mutate: Callable[[h5py.File], None]) -> Path:
    dst.write_bytes(base.read_bytes())
    with h5py.File(dst, "a") as f:
        mutate(f)
    return dst


def _replace(f: h5py.File, name: str, data: object, **kw: object) -> None:
    del f[name]
    f.create_dataset(name, data=data, **kw)


def _rows(f: h5py.File, name: str) -> int:
    return int(f[name].shape[0])


def _set_freq(value: object) -> Callable[[h5py.File], None]:
    def mutate(f: h5py.File) -> None:
        f["data"].attrs["env_args"] = json.dumps({"env_name": "Lift",
                                                   "env_kwargs": {"control_freq": value}})
    return mutate


def _env_args_text(text: str) -> Callable[[h5py.File], None]:
    def mutate(f: h5py.File) -> None:
        f["data"].attrs["env_args"] = text
    return mutate


def _obs_width(f: h5py.File) -> None:
    for group in ("obs", "next_obs"):
        name = f"data/demo_2/{group}/{EEF}"
        _replace(f, name, np.zeros((_rows(f, name), 4)))


def _duplicate(f: h5py.File) -> None:
    f.copy(f["data/demo_1"], f["data"], name="demo_01")


def _mask_lists_missing(f: h5py.File) -> None:
    _replace(f, "mask/train", np.array([b"demo_0", b"demo_99"]))


def _nested_mask(f: h5py.File) -> None:
    del f["mask/train"]
    f.create_group("mask/train").create_dataset("x", data=np.array([b"demo_0"]))


CASES: dict[str, tuple[Callable[[h5py.File], None], str]] = {
    "demo is a dataset": (lambda f: (f.__delitem__("data/demo_1"),
                                     f.create_dataset("data/demo_1", data=[1, 2, 3])),
                          "demo_1: is a dataset, expected a group"),
    "actions of strings": (lambda f: _replace(f, "data/demo_0/actions",
                                              np.full((5, 7), b"abc")),
                           "fixed-length strings, expected numbers"),
    "actions of vlen strings": (lambda f: _replace(f, "data/demo_0/actions",
                                                   np.array(["a", "bc"], dtype=object),
                                                   dtype=h5py.string_dtype()),
                                "variable-length strings, expected numbers"),
    "actions of compound dtype": (lambda f: _replace(
        f, "data/demo_0/actions", np.zeros(5, dtype=[("x", "f8"), ("y", "i4")])),
        "compound records, expected numbers"),
    "actions is a group": (lambda f: (f.__delitem__("data/demo_0/actions"),
                                      f.create_group("data/demo_0/actions")),
                           "actions: is a group, expected a dataset"),
    "actions with 0 columns": (lambda f: _replace(f, "data/demo_3/actions",
                                                  np.zeros((_rows(f, "data/demo_3/actions"),
                                                            0))),
                               r"shape \(\d+, 0\)"),
    "obs key is a group": (lambda f: (f.__delitem__(f"data/demo_0/obs/{EEF}"),
                                      f.create_group(f"data/demo_0/obs/{EEF}")),
                           f"obs/{EEF}: is a group, expected a dataset"),
    "obs is a dataset": (lambda f: (f.__delitem__("data/demo_4/obs"),
                                    f.create_dataset("data/demo_4/obs", data=[0.0])),
                         "obs: is a dataset, expected a group"),
    "scalar obs key": (lambda f: _replace(f, f"data/demo_0/obs/{EEF}", 1.5),
                       "is a scalar"),
    "empty next_obs": (lambda f: _replace(f, f"data/demo_0/next_obs/{EEF}", np.zeros((0, 3))),
                       "has 0 rows"),
    "wrong-width next_obs": (lambda f: _replace(
        f, f"data/demo_0/next_obs/{EEF}",
        np.zeros((_rows(f, f"data/demo_0/next_obs/{EEF}"), 5))),
        f"next_obs/{EEF}: has 5 columns but obs/{EEF} has 3"),
    "one demo with a different obs width": (_obs_width, "demos disagree on the width"),
    "dangling soft link": (lambda f: (f.__delitem__("data/demo_1/actions"),
                                      f["data/demo_1"].__setitem__(
                                          "actions", h5py.SoftLink("/nowhere"))),
                           "dangling soft link to /nowhere"),
    "external link": (lambda f: (f.__delitem__("data/demo_1/actions"),
                                 f["data/demo_1"].__setitem__(
                                     "actions", h5py.ExternalLink("gone.h5", "/x"))),
                      "external link to gone.h5"),
    "mask is a dataset": (lambda f: (f.__delitem__("mask"),
                                     f.create_dataset("mask", data=[1, 2])),
                          "mask: is a dataset, expected a group"),
    "mask is a nested group": (_nested_mask, "mask/train: is a group, expected a dataset"),
    "mask lists missing demos": (_mask_lists_missing, "does not hold: demo_99"),
    "duplicate demo numbers": (_duplicate, "demo_01 and demo_1 are the same demo number"),
    "control_freq 0": (_set_freq(0), "control_freq must be a positive"),
    "control_freq negative": (_set_freq(-20), "control_freq must be a positive"),
    "control_freq NaN": (_env_args_text('{"env_kwargs": {"control_freq": NaN}}'),
                         "control_freq must be a positive"),
    "control_freq inf": (_env_args_text('{"env_kwargs": {"control_freq": Infinity}}'),
                         "control_freq must be a positive"),
    "control_freq text": (_set_freq("fast"), "control_freq must be a positive"),
    "control_freq huge integer": (_env_args_text('{"env_kwargs": {"control_freq": 1'
                                                 + "0" * 400 + "}}"),
                                  "control_freq must be a positive"),
    "env_args not JSON": (_env_args_text("{not json"), "env_args is not valid JSON"),
    # a damaged byte in a link name: h5py lists it as bytes, not text
    "member name not UTF-8": (lambda f: f["data"].create_group(b"demo_\xff0"),
                              "a member name is not UTF-8 text"),
    "env_args not an object": (_env_args_text("[1, 2]"), "must be a JSON object"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_malformed_robomimic_is_one_reader_error(case: str, base: Path, tmp_path: Path) -> None:
    mutate, match = CASES[case]
    path = _copy(base, tmp_path / "bad.hdf5", mutate)
    with pytest.raises(ReaderError, match=match):
        load(path)
    out = check(["audit", str(path)], reads=[path])
    assert not out.broken, str(out)
    assert out.code == 2 and match.split(":")[0].split("(")[0].strip("\\") != ""
    assert out.stderr.startswith("actsync: error: "), out.stderr


def test_unmutated_base_reads(base: Path) -> None:
    corpus = load(base)
    assert corpus.n_episodes == 24 and corpus.period_s == pytest.approx(0.05)


def test_absent_control_freq_leaves_the_period_unknown(base: Path, tmp_path: Path) -> None:
    path = _copy(base, tmp_path / "nofreq.hdf5", _env_args_text('{"env_kwargs": {}}'))
    assert load(path).period_s is None


def test_resolving_soft_link_is_followed(base: Path, tmp_path: Path) -> None:
    def mutate(f: h5py.File) -> None:
        f.move("data/demo_1/actions", "data/demo_1/actions_real")
        f["data/demo_1"]["actions"] = h5py.SoftLink("/data/demo_1/actions_real")

    path = _copy(base, tmp_path / "soft.hdf5", mutate)
    assert load(path).n_episodes == 24


def test_huge_actions_give_a_clean_verdict_without_overflow(base: Path, tmp_path: Path
                                                            ) -> None:
    def mutate(f: h5py.File) -> None:
        for name in f["data"]:
            a = f[f"data/{name}/actions"][()]
            _replace(f, f"data/{name}/actions", a * 1e300)

    path = _copy(base, tmp_path / "huge.hdf5", mutate)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a numpy overflow RuntimeWarning fails the test
        huge = audit(load(path))
    plain = audit(load(base))
    # the audit standardises every column, so units (however large) do not change the verdict
    assert (huge.decision, huge.shift) == (plain.decision, plain.shift)
    assert huge.confidence == pytest.approx(plain.confidence, rel=1e-6)
    out = check(["audit", str(path), "--json", "-"], reads=[path])
    assert not out.broken and out.code == 0, str(out)
    assert json.loads(out.stdout)["decision"] == plain.decision


# --- raw robosuite demo.hdf5 ------------------------------------------------------------------

def _raw_replace(name: str, data: object) -> Callable[[h5py.File], None]:
    return lambda f: _replace(f, f"data/demo_1/{name}", data)


RAW_CASES: dict[str, tuple[Callable[[h5py.File], None], str]] = {
    "states missing": (lambda f: f.__delitem__("data/demo_1/states"), "no 'states' dataset"),
    "actions missing": (lambda f: f.__delitem__("data/demo_1/actions"),
                        "no 'actions' dataset"),
    "states of strings": (_raw_replace("states", np.full((40, 32), b"x")),
                          "fixed-length strings, expected numbers"),
    "states is a group": (lambda f: (f.__delitem__("data/demo_1/states"),
                                     f.create_group("data/demo_1/states")),
                          "states: is a group, expected a dataset"),
    "states 1-D": (_raw_replace("states", np.zeros(40)), "1-D"),
    "states too narrow": (_raw_replace("states", np.zeros((40, 5))), "D >= 10"),
    "states empty": (_raw_replace("states", np.zeros((0, 32))), "T >= 1"),
    "states NaN": (_raw_replace("states", np.full((40, 32), np.nan)), "NaN or inf"),
    "actions of compound dtype": (_raw_replace("actions", np.zeros(40, dtype=[("a", "f8")])),
                                  "compound records"),
    "actions rows differ": (_raw_replace("actions", np.zeros((39, 7))), "40 states but"),
    "actions with 0 columns": (_raw_replace("actions", np.zeros((40, 0))), "40 states but"),
    "actions dangling link": (lambda f: (f.__delitem__("data/demo_1/actions"),
                                         f["data/demo_1"].__setitem__(
                                             "actions", h5py.SoftLink("/gone"))),
                              "dangling soft link"),
    "model_file not text": (lambda f: f["data/demo_1"].attrs.__setitem__(
        "model_file", np.arange(3)), "model_file: expected text"),
    "env missing": (lambda f: f["data"].attrs.__delitem__("env"), "no 'env' attribute"),
    "env not text": (lambda f: f["data"].attrs.__setitem__("env", 7), "expected text"),
    "env_info not JSON": (lambda f: f["data"].attrs.__setitem__("env_info", "{oops"),
                          "env_info is not valid JSON"),
    "env_info control_freq 0": (lambda f: f["data"].attrs.__setitem__(
        "env_info", json.dumps({"control_freq": 0})), "control_freq must be a positive"),
    "duplicate demo numbers": (lambda f: f.copy(f["data/demo_1"], f["data"], name="demo_001"),
                               "same demo number"),
}


@pytest.mark.parametrize("case", sorted(RAW_CASES))
def test_malformed_raw_robosuite_is_refused_before_the_simulator(case: str, tmp_path: Path
                                                                 ) -> None:
    mutate, match = RAW_CASES[case]
    path = write_raw_robosuite(tmp_path / "demo.hdf5", mutate=mutate)
    with pytest.raises(ReaderError, match=match):
        read_raw_robosuite(path)
    with pytest.raises(ReaderError):
        load(path)
    out = check(["audit", str(path)], reads=[path])
    assert not out.broken and out.code == 2, str(out)


def test_raw_robosuite_without_model_file_still_reads(tmp_path: Path) -> None:
    # forward kinematics uses robosuite's own Panda, so the stored MJCF is not needed
    path = write_raw_robosuite(tmp_path / "demo.hdf5",
                      mutate=lambda f: f["data/demo_1"].attrs.__delitem__("model_file"))
    corpus = read_raw_robosuite(path, chunk=20)
    assert corpus.n_episodes == 2 and corpus.period_s == pytest.approx(0.05)


def _obs_external(f: h5py.File) -> None:
    del f["data/demo_2/obs"]
    f["data/demo_2/obs"] = h5py.ExternalLink("gone.h5", "/obs")


def _obs_cycle(f: h5py.File) -> None:
    del f["data/demo_2/obs"]
    f["data/demo_2/obs"] = h5py.SoftLink("/data/demo_2")


WRITER_CASES: dict[str, tuple[Callable[[h5py.File], None], str]] = {
    "external link": (_obs_external, "external link to gone.h5"),
    "soft-link cycle": (_obs_cycle, "a cycle"),
    "dangling link outside what the audit reads": (
        lambda f: f["data/demo_2"].__setitem__("extra", h5py.SoftLink("/gone")),
        "dangling soft link"),
    "non-UTF-8 attribute": (lambda f: f["data/demo_1"].attrs.__setitem__("session", b"\xff"),
                            "not UTF-8 text"),
}


@pytest.mark.parametrize("case", sorted(WRITER_CASES))
@pytest.mark.parametrize("command", [["corrupt", "--shift", "2"],
                                     ["repair", "--shift", "1", "--force"]])
def test_writers_refuse_a_file_they_cannot_copy(case: str, command: list[str], base: Path,
                                                tmp_path: Path) -> None:
    mutate, match = WRITER_CASES[case]
    path = _copy(base, tmp_path / "bad.hdf5", mutate)
    dst = tmp_path / "out.hdf5"
    out = check([command[0], str(path), str(dst), *command[1:]], reads=[path], writes=[dst])
    assert not out.broken and out.code == 2, str(out)
    assert not dst.exists()
    if command[0] == "corrupt":  # repair audits first, and the reader may refuse it sooner
        assert match in out.stderr, out.stderr
