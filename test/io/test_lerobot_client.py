"""A repaired LeRobot dataset loads in LeRobot's own client.

``LeRobotDataset`` (lerobot 0.4.x) is used when it imports here. On this machine it cannot:
lerobot imports torchvision, and the only torchvision wheel for torch 2.13 is built against
the CUDA torch (its ``_C.so`` needs ``libtorch_cuda.so``), while the project pins the CPU torch.
Then the dataset is loaded the way LeRobot 0.4 loads it, with the ``datasets`` library:
``Dataset.from_parquet`` over ``data/*/*.parquet`` with the ``datasets.Features`` that
LeRobot derives from ``meta/info.json`` (``get_hf_features_from_features``), the episodes
from ``meta/episodes/*/*.parquet`` and the tasks from ``meta/tasks.parquet``; and the layout
is checked against ``info.json`` as LeRobot's ``__getitem__`` relies on it.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from actsync_ros import load
from actsync_ros.io.lerobot_write import write_lerobot
from test.conftest import run_cli
from test.builders import target_episodes

datasets = pytest.importorskip("datasets")


def _lerobot_dataset():  # type: ignore[no-untyped-def]
    try:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset
    except (ImportError, RuntimeError):  # torchvision without its compiled ops fails so
        return None
    return LeRobotDataset


def _hf_features(features: dict) -> object:  # type: ignore[type-arg]
    """LeRobot 0.4's get_hf_features_from_features, for the feature kinds written here."""
    out = {}
    for key, ft in features.items():
        if ft["dtype"] in ("video", "image"):
            continue
        shape = tuple(ft["shape"])
        if shape == (1,):
            out[key] = datasets.Value(dtype=ft["dtype"])
        else:
            out[key] = datasets.Sequence(length=shape[0],
                                         feature=datasets.Value(dtype=ft["dtype"]))
    return datasets.Features(out)


@pytest.fixture(scope="module")
def repaired(tmp_path_factory: pytest.TempPathFactory) -> Path:
    S, A = target_episodes(12, (40, 60))
    root = tmp_path_factory.mktemp("client")
    src = write_lerobot(root / "shifted", S, A, fps=20, version="v3.0",
                        state_names=["a", "b", "c"], action_names=["a", "b", "c"])
    out = root / "repaired"
    proc = run_cli("repair", str(src), str(out), "--shift", "-2", "--force")
    assert proc.returncode == 0, proc.stderr
    return out


def test_the_real_client_loads_the_repaired_dataset(repaired: Path, tmp_path: Path) -> None:
    info = json.loads((repaired / "meta" / "info.json").read_text())
    ours = load(repaired)
    LeRobotDataset = _lerobot_dataset()
    if LeRobotDataset is not None:  # pragma: no cover - not installable on this machine
        ds = LeRobotDataset("local/repaired", root=repaired)
        assert len(ds) == info["total_frames"] and ds.num_episodes == info["total_episodes"]
        np.testing.assert_allclose(ds[0]["action"].numpy(), ours.episodes[0].actions[0],
                                   rtol=1e-6)
        return
    import pandas as pd

    features = _hf_features(info["features"])
    paths = [str(p) for p in sorted((repaired / "data").glob("*/*.parquet"))]
    hf = datasets.Dataset.from_parquet(paths, features=features, cache_dir=str(tmp_path))
    assert len(hf) == info["total_frames"]
    assert hf.features == features
    episodes = datasets.Dataset.from_parquet(
        [str(p) for p in sorted((repaired / "meta" / "episodes").glob("*/*.parquet"))],
        cache_dir=str(tmp_path))
    assert len(episodes) == info["total_episodes"]
    tasks = pd.read_parquet(repaired / "meta" / "tasks.parquet")
    assert len(tasks) == info["total_tasks"]
    hf = hf.with_format("numpy")
    index = hf["index"]
    assert np.array_equal(index, np.arange(len(hf)))  # __getitem__(idx) is row idx
    for e, ep in enumerate(episodes):
        lo, hi = ep["dataset_from_index"], ep["dataset_to_index"]
        rows = hf[lo:hi]
        assert (rows["episode_index"] == ep["episode_index"]).all()
        assert np.array_equal(rows["frame_index"], np.arange(hi - lo))
        assert hi - lo == ep["length"]
        dt = np.diff(rows["timestamp"])  # LeRobot's timestamp sync: one frame apart
        assert np.allclose(dt, 1 / info["fps"], atol=1e-4)
        np.testing.assert_allclose(rows["action"], ours.episodes[e].actions, rtol=1e-6)
