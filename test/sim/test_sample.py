"""The bundled sample: a small generated Lift dataset that audits clean."""
from __future__ import annotations

import json
from pathlib import Path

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


def test_recompressing_keeps_every_value_and_attribute(tmp_path: Path) -> None:
    import numpy as np

    from actsync_ros.core.synthetic import synthetic_corpus
    from actsync_ros.sim.generate import _recompress
    from test.conftest import write_corpus

    path = write_corpus(tmp_path / "d.hdf5", synthetic_corpus(4, seed=2))
    with h5py.File(path, "r") as f:
        before = {}
        f.visititems(lambda n, o: before.__setitem__(n, (o[()] if isinstance(o, h5py.Dataset)
                                                         else None, dict(o.attrs))))
        top = dict(f.attrs)
    _recompress(path, "gzip")
    with h5py.File(path, "r") as f:
        assert dict(f.attrs) == top
        after = {}
        f.visititems(lambda n, o: after.__setitem__(n, (o[()] if isinstance(o, h5py.Dataset)
                                                        else None, dict(o.attrs))))
        assert f["data/demo_0/actions"].compression == "gzip"
    assert sorted(after) == sorted(before)
    for name, (values, attrs) in before.items():
        assert {k: str(v) for k, v in after[name][1].items()} == \
            {k: str(v) for k, v in attrs.items()}
        if values is not None:
            np.testing.assert_array_equal(after[name][0], values)
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
