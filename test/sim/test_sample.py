"""The bundled sample: a small generated Lift dataset that audits clean."""
from __future__ import annotations

import json

import h5py

from actsync_ros import audit, load
from actsync_ros.data import sample_path


def test_bundled_sample_is_small_low_dim_lift() -> None:
    path = sample_path()
    assert path.stat().st_size < 5 * 2 ** 20
    with h5py.File(path, "r") as f:
        assert json.loads(f["data"].attrs["env_args"])["env_name"] == "Lift"
        g = f["data/demo_0"]
        assert g["actions"].compression == "gzip"
        assert not any(k.endswith("image") for k in g["obs"])


def test_bundled_sample_audits_clean_with_shift_zero() -> None:
    report = audit(load(sample_path()))
    assert report.shift == 0
    assert report.decision == "clean", report.reasons
