"""The four matched conditions: same timesteps, the right labels, shared seeds."""
from __future__ import annotations

import numpy as np
import pytest

from actsync_ros.learn.bc import BCDataset
from actsync_ros.learn.errors import LearnError
from actsync_ros.learn.validate import (MAIN_CONDITIONS, ValidateConfig, build_conditions,
                                        env_seeds)


def _dataset(lengths: tuple[int, ...] = (30, 41, 25)) -> BCDataset:
    # obs row t of episode e is (e, t); action row t is (e, t): labels are easy to read back
    obs = tuple(np.stack([np.full(T, e), np.arange(T)], axis=1).astype(float)
                for e, T in enumerate(lengths))
    acts = tuple(o.copy() for o in obs)
    return BCDataset("mem", "0" * 64, {"env_name": "Lift"}, ("a", "b"), obs, acts,
                     tuple(f"demo_{i}" for i in range(len(lengths))))


@pytest.mark.parametrize("k", [4, -3])
def test_all_conditions_train_on_the_same_timesteps(k: int) -> None:
    ds = _dataset()
    c = build_conditions(ds, k, -k)
    m = abs(k)
    want = np.concatenate([o[m:len(o) - m] for o in ds.obs])
    for name in MAIN_CONDITIONS:
        np.testing.assert_array_equal(c[name].x, want)
    assert len(want) == sum(T - 2 * m for T in (30, 41, 25))
    # corrupted labels come from t + k; the repairs restore a_t
    np.testing.assert_array_equal(c["corrupt"].y[:, 1], want[:, 1] + k)
    for name in ("clean", "actsync", "oracle"):
        np.testing.assert_array_equal(c[name].y, want)


def test_an_exact_audit_estimate_makes_actsync_oracle_and_clean_identical() -> None:
    c = build_conditions(_dataset(), 4, -4)
    assert c["clean"].digest == c["oracle"].digest == c["actsync"].digest
    assert c["corrupt"].digest != c["clean"].digest


def test_an_off_by_one_estimate_keeps_the_common_steps_and_its_own_labels() -> None:
    ds = _dataset()
    c = build_conditions(ds, 4, -3)  # labels a_{t+1}; common steps shrink to keep that valid
    assert all(c[n].x.shape == c["clean"].x.shape for n in MAIN_CONDITIONS)
    np.testing.assert_array_equal(c["actsync"].y[:, 1], c["actsync"].x[:, 1] + 1)
    np.testing.assert_array_equal(c["clean"].x, c["actsync"].x)


def test_an_abstained_audit_leaves_the_actsync_condition_corrupted() -> None:
    c = build_conditions(_dataset(), 4, None)
    assert c["actsync"].digest == c["corrupt"].digest
    assert c["actsync"].chain == (4,)


def test_optional_conditions() -> None:
    c = build_conditions(_dataset(), 4, -4, (*MAIN_CONDITIONS, "wrong_sign", "corrupt_2x"))
    ws = c["wrong_sign"]
    np.testing.assert_array_equal(ws.y[:, 1], ws.x[:, 1] + 8)  # repairing +K doubles the shift
    assert ws.x.shape[0] == c["clean"].x.shape[0] - 3 * 4
    assert c["corrupt_2x"].digest == c["corrupt"].digest and c["corrupt_2x"].steps_factor == 2


def test_episodes_too_short_for_the_shift_are_dropped_from_every_condition() -> None:
    c = build_conditions(_dataset((30, 8, 25)), 4, -4)
    assert c["clean"].x.shape[0] == (30 - 8) + (25 - 8)
    with pytest.raises(LearnError, match="nothing is left to train on"):
        build_conditions(_dataset((8, 6)), 4, -4)


def test_env_seeds_are_shared_by_conditions_and_distinct_across_seeds() -> None:
    assert env_seeds(2, 3) == [20000, 20001, 20002]
    assert not set(env_seeds(0, 100)) & set(env_seeds(1, 100))


@pytest.mark.parametrize("kw,msg", [({"shift": 0}, "non-zero"),
                                    ({"shift": 4, "rollouts": 0}, "--rollouts"),
                                    ({"shift": 4, "seeds": ()}, "at least one seed"),
                                    ({"shift": 4, "optional": ("nope",)}, "unknown optional"),
                                    ({"shift": 12}, "search range")])
def test_bad_configuration_is_refused(kw: dict, msg: str) -> None:  # type: ignore[type-arg]
    with pytest.raises(LearnError, match=msg):
        ValidateConfig(**kw)
