"""What real exporters write: echoed state, actions made from the next state, v3.0 field names
in a v2.1 template, stale totals in info.json, and one long episode, on real LeRobot files
through the real command line."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from actsync_ros import audit, load
from actsync_ros.io import ReaderError
from actsync_ros.io.lerobot_write import write_lerobot
from test.conftest import run_cli

JOINTS = [f"joint{i}" for i in range(1, 8)]


def _arm(seed: int, n_ep: int, delay: int, length: tuple[int, int] = (260, 340)
         ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Absolute joint targets (a smooth random walk) and a position-controlled arm that moves
    toward the target it received ``delay`` frames ago, with measurement noise."""
    rng = np.random.default_rng(seed)
    S, A = [], []
    for _ in range(n_ep):
        n = int(rng.integers(*length))
        v = np.zeros((n + delay, 7))
        for t in range(1, n + delay):
            v[t] = 0.93 * v[t - 1] + rng.normal(0, 0.004, 7)
        a = np.cumsum(v, axis=0)
        s = np.zeros_like(a)
        s[0] = a[0]
        for t in range(n + delay - 1):
            s[t + 1] = s[t] + 0.3 * (a[max(0, t - delay)] - s[t])
        s += rng.normal(0, 1e-4, s.shape)
        S.append(s[delay:].astype(np.float32))
        A.append(a[delay:].astype(np.float32))
    return S, A


def _write(root: Path, S: list[np.ndarray], A: list[np.ndarray], version: str = "v3.0"
           ) -> Path:
    names = JOINTS[:S[0].shape[1]]
    return write_lerobot(root, S, A, fps=30, version=version, state_names=names,
                         action_names=names)


def _audit_json(tmp_path: Path, root: Path) -> dict:  # type: ignore[type-arg]
    out = tmp_path / f"{root.name}.json"
    proc = run_cli("audit", str(root), "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    return json.loads(out.read_text())


@pytest.fixture(scope="module")
def arm() -> tuple[list[np.ndarray], list[np.ndarray]]:
    return _arm(7, 30, 2)


def test_state_dims_copying_the_previous_command_are_named_and_left_out(tmp_path, arm):  # type: ignore[no-untyped-def]
    S, A = arm
    echoed = []
    for s, a in zip(S, A):
        s = s.copy()
        s[1:, [5, 6]] = a[:-1, [5, 6]]
        s[0, [5, 6]] = a[0, [5, 6]]
        echoed.append(s)
    r = _audit_json(tmp_path, _write(tmp_path / "echo", echoed, A))
    assert r["echo"] == [{"state_dims": [5, 6], "action_dims": [5, 6], "lag": 1}]
    assert r["confidence"] < 0.99
    assert any(x.startswith("echo: state dims 5, 6 equal the command 1 step(s) earlier")
               for x in r["reasons"])
    # the measured joints still carry the arm's own response, as without the echo
    plain = audit(load(_write(tmp_path / "plain", [s[:, :5] for s in S], [a[:, :5] for a in A])))
    assert r["shift"] == plain.shift and r["action_model"] == plain.action_model


def test_actions_made_from_the_next_state_abstain_as_an_echo(tmp_path, arm):  # type: ignore[no-untyped-def]
    S, _ = arm
    made = [np.vstack([s[1:], s[-1:]]) for s in S]      # a_t = s_(t+1)
    r = _audit_json(tmp_path, _write(tmp_path / "next", S, made))
    assert r["decision"] == "abstain" and r["confidence"] < 1.0
    assert r["echo"] == [{"state_dims": list(range(7)), "action_dims": list(range(7)),
                          "lag": 1}]
    assert "the state is a copy of the command" in r["reasons"][0]
    assert "actions were made from the state after recording" in r["reasons"][0]


def test_a_state_that_tracks_its_targets_is_not_an_echo(tmp_path, arm):  # type: ignore[no-untyped-def]
    S, A = arm
    held = [a.copy() for a in A]
    for h in held:
        h[:, 3] = 0.25                                     # a joint that never moves
    states = [s.copy() for s in S]
    for s in states:
        s[:, 3] = 0.25                                     # ... and rests at its target
    r = _audit_json(tmp_path, _write(tmp_path / "track", states, held))
    assert "echo" not in r


def test_v21_template_with_v3_field_names_is_read_with_a_warning(tmp_path, arm):  # type: ignore[no-untyped-def]
    S, A = arm
    root = _write(tmp_path / "v21", S[:8], A[:8], version="v2.1")
    info = json.loads((root / "meta" / "info.json").read_text())
    info["data_path"] = "data/chunk-{chunk_index:03d}/episode_{episode_index:06d}.parquet"
    (root / "meta" / "info.json").write_text(json.dumps(info))
    r = _audit_json(tmp_path, root)
    assert r["n_episodes"] == 8
    (w,) = r["input_meta"]["warnings"]
    assert "uses {chunk_index} (v3.0 names) in a v2.1 dataset" in w


def test_v21_template_with_file_index_finds_each_episode_file(tmp_path, arm):  # type: ignore[no-untyped-def]
    S, A = arm
    root = _write(tmp_path / "v21f", S[:4], A[:4], version="v2.1")
    for p in sorted((root / "data" / "chunk-000").glob("episode_*.parquet")):
        p.rename(p.with_name(f"file-{int(p.stem.split('_')[1]):03d}.parquet"))
    info = json.loads((root / "meta" / "info.json").read_text())
    info["data_path"] = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    (root / "meta" / "info.json").write_text(json.dumps(info))
    c = load(root)
    assert c.n_episodes == 4
    np.testing.assert_allclose(c.episodes[3].actions, A[3])


def test_stale_totals_in_info_are_a_warning_when_index_and_data_agree(tmp_path, arm):  # type: ignore[no-untyped-def]
    S, A = arm
    root = _write(tmp_path / "cut", S[:6], A[:6])
    info = json.loads((root / "meta" / "info.json").read_text())
    info.update(total_frames=14983, total_episodes=50)
    (root / "meta" / "info.json").write_text(json.dumps(info))
    r = _audit_json(tmp_path, root)
    frames = sum(len(a) for a in A[:6])
    assert r["n_episodes"] == 6 and r["n_samples"] == frames
    warnings = r["input_meta"]["warnings"]
    assert any(f"total_frames says 14983, meta/episodes and the data hold {frames}" in w
               for w in warnings)
    assert any("total_episodes says 50" in w for w in warnings)
    # a repaired copy carries the counts its data have
    proc = run_cli("repair", str(root), str(tmp_path / "fixed"), "--shift", "1", "--force")
    assert proc.returncode == 0, proc.stderr
    fixed = json.loads((tmp_path / "fixed" / "meta" / "info.json").read_text())
    assert (fixed["total_episodes"], fixed["total_frames"]) == (6, frames - 6)
    assert "warnings" not in _audit_json(tmp_path, tmp_path / "fixed")["input_meta"]


def test_data_contradicting_the_episode_index_still_exit_2(tmp_path, arm):  # type: ignore[no-untyped-def]
    S, A = arm
    root = _write(tmp_path / "bad", S[:4], A[:4], version="v2.1")
    rows = [json.loads(x) for x in (root / "meta" / "episodes.jsonl").read_text().splitlines()]
    rows[2]["length"] += 5
    (root / "meta" / "episodes.jsonl").write_text("\n".join(map(json.dumps, rows)) + "\n")
    proc = run_cli("audit", str(root))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert "meta/episodes.jsonl says episode 2 has" in proc.stderr
    with pytest.raises(ReaderError):
        load(root)


def test_one_long_episode_is_cut_into_pseudo_episodes_with_a_warning(tmp_path):  # type: ignore[no-untyped-def]
    S, A = _arm(11, 1, 3, length=(900, 901))
    r = _audit_json(tmp_path, _write(tmp_path / "one", S, A))
    assert r["n_samples"] == 900 and r["n_episodes"] == 10
    (w,) = r["input_meta"]["warnings"]
    assert "1 episode(s), fewer than the demo-level split needs (2): cut into 10" in w
    assert r["decision"] != "abstain" and r["shift"] == -3
    assert r["segments"][0]["episode_ids"] == ["episode_000000[0:90]",
                                               "episode_000000[810:900]"]


def test_a_hands_channel_that_echoes_its_commands_abstains_and_the_arms_still_audit(
        tmp_path, arm):  # type: ignore[no-untyped-def]
    S, A = arm
    names = [f"arm_j{i}" for i in range(5)] + ["hand_index", "hand_thumb"]
    echoed = [np.hstack([s[:, :5], np.vstack([a[:1, 5:], a[:-1, 5:]])]) for s, a in zip(S, A)]
    root = write_lerobot(tmp_path / "hands", echoed, A, fps=30, state_names=names,
                         action_names=names)
    r = _audit_json(tmp_path, root)
    arms, hands = r["channels"]
    assert (arms["name"], hands["name"]) == ("arms", "hands")
    assert r["echo"] == [{"channel": "hands", "state_dims": [5, 6], "action_dims": [5, 6],
                          "lag": 1}]
    assert hands["decision"] == "abstain" and hands["confidence"] == 0.0
    assert hands["reasons"][0].startswith("the state is a copy of the command")
    assert arms["decision"] != "abstain" and arms["shift"] == r["shift"]
