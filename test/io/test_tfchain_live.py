"""TF composed as the transforms arrive (the live node's TfStream) gives the poses a bag's
one-shot composition gives on the same transforms, holds only a few samples per edge, and says
which frames it has seen while the chain is incomplete."""
from __future__ import annotations

import numpy as np
import pytest

from actsync_ros.io.tfchain import TfEdges, TfStream, compose, parse_tf_spec

SPEC = parse_tf_spec("base->tool:pose", "test")


def _quat(angle: np.ndarray, axis: int) -> np.ndarray:
    q = np.zeros((len(angle), 4))
    q[:, axis] = np.sin(angle / 2)
    q[:, 3] = np.cos(angle / 2)
    return q


def _messages(seconds: float = 4.0) -> list[tuple[float, tuple[str, ...], np.ndarray, bool]]:
    """(arrival, frame ids, the table's 9 numbers per transform, static): base->link static;
    link->wrist at 100 Hz; tool->wrist at 40 Hz (walked backwards); odom->base_footprint, a
    frame off the chain, at 100 Hz."""
    out = []

    def tf(t: np.ndarray, xyz: np.ndarray, q: np.ndarray) -> np.ndarray:
        sec = np.floor(t)
        return np.column_stack([sec, np.round((t - sec) * 1e9), xyz, q])

    out.append((0.0, ("base", "link"), tf(np.array([0.0]), np.array([[0.0, 0.0, 0.3]]),
                                          _quat(np.array([0.4]), 2))[0], True))
    t1 = 100.0 + np.arange(0, seconds, 0.01)
    w = tf(t1, np.column_stack([0.2 + 0.1 * np.sin(t1), 0.05 * np.cos(2 * t1), 0 * t1]),
           _quat(0.5 * np.sin(1.3 * t1), 1))
    t2 = 100.0 + 0.003 + np.arange(0, seconds, 0.025)
    tool = tf(t2, np.column_stack([0.1 * np.cos(t2), 0 * t2, -0.12 + 0 * t2]),
              _quat(0.8 * np.cos(0.7 * t2), 0))
    for i, t in enumerate(t1):
        out.append((t + 0.001, ("link", "wrist", "odom", "base_footprint"),
                    np.concatenate([w[i], [w[i][0], w[i][1], t, 0, 0, 0, 0, 0, 1]]), False))
    for i, t in enumerate(t2):
        out.append((t + 0.002, ("tool", "wrist"), tool[i], False))
    out.sort(key=lambda m: m[0])
    return out


def _batch(messages) -> tuple[np.ndarray, np.ndarray]:
    edges = TfEdges()
    for _, names, vals, static in messages:
        rows = vals.reshape(-1, 9)
        for j in range(len(rows)):
            edges.add(names[2 * j], names[2 * j + 1], rows[j:j + 1, 0] + 1e-9 * rows[j:j + 1, 1],
                      rows[j:j + 1, 2:], static)
    return compose(edges, edges.chain(SPEC, "bag"), "bag")


def test_live_poses_are_the_bags_composition() -> None:
    messages = _messages()
    t_bag, pose_bag = _batch(messages)
    live = TfStream(SPEC, "live")
    got_t, got_x, held = [], [], 0
    for arrival, names, vals, static in messages:
        assert live.add_message(names, vals, static, arrival)
        t, x = live.poses()
        got_t.append(t)
        got_x.append(x)
        held = max(held, max(len(live.edges.series(e)[0]) for e in live.edges.edges))
    t_live, pose_live = np.concatenate(got_t), np.concatenate(got_x)
    assert np.all(np.diff(t_live) > 0)
    assert len(t_live) >= 0.9 * len(t_bag)
    # every live time is a time of the bag's composition, with the same pose
    idx = np.searchsorted(t_bag, t_live)
    assert np.allclose(t_bag[idx], t_live, atol=1e-9)
    assert np.allclose(pose_bag[idx], pose_live, atol=1e-9)
    assert len(pose_live) and not np.allclose(pose_live[0], pose_live[-1])
    assert [f"{e.parent}->{e.child}" for e, _ in live.chain.steps] == \
        ["base->link", "link->wrist", "tool->wrist"]
    assert held <= 8     # a few samples per edge, not the whole stream


def test_incomplete_chain_names_the_frames_seen_then_composes() -> None:
    messages = _messages(1.0)
    live = TfStream(SPEC, "session arm: state /tf:base->tool:pose")
    without_tool = [m for m in messages if "tool" not in m[1]]
    for arrival, names, vals, static in without_tool[:50]:
        live.add_message(names, vals, static, arrival)
        t, _ = live.poses()
        assert len(t) == 0
    assert "no frame 'tool'" in live.problem and "frames seen: base, base_footprint, link" \
        in live.problem
    n = 0
    for arrival, names, vals, static in messages:
        live.add_message(names, vals, static, arrival)
        n += len(live.poses()[0])
    assert n > 0 and live.problem == ""


@pytest.mark.parametrize("names, size", [((), 0), (("a", "b"), 8), (("a", "b", "c"), 9)])
def test_malformed_message_is_refused(names, size) -> None:
    live = TfStream(SPEC, "live")
    assert not live.add_message(names, np.zeros(size), False, 1.0)
    assert live.edges.edges == []


def test_zero_stamp_takes_the_receive_time() -> None:
    live = TfStream(SPEC, "live")
    live.add_message(("base", "tool"), np.array([0, 0, 1, 2, 3, 0, 0, 0, 1.0]), False, 7.5)
    t, _ = live.edges.series(live.edges.edges[0])
    assert t.tolist() == [7.5]


def test_a_quaternion_sent_with_its_sign_flipped_gives_the_same_orientation() -> None:
    """q and -q are one rotation; a publisher that alternates them must not make the live
    orientation jump between compositions."""
    spec = parse_tf_spec("base->tool:orientation", "live")
    live = TfStream(spec, "live")
    got = []
    for k in range(40):
        q = _quat(np.array([0.01 * k]), 2)[0] * (-1 if k % 3 == 1 else 1)
        live.add_message(("base", "tool"), np.concatenate([[100 + k, 0, 0, 0, 0], q]), False,
                         100.0 + k)
        got.append(live.poses()[1])
    quat = np.concatenate(got)[:, 3:]
    assert len(quat) > 30
    assert np.all(np.einsum("ij,ij->i", quat[1:], quat[:-1]) > 0.99)
