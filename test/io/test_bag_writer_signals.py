"""A bag writer stopped part way (SIGKILL, Ctrl-C) and `record-sim` killed while recording: the
target is absent afterwards, never half a bag; what SIGKILL leaves is a hidden `.NAME.*.tmp`
that no later run reads, and the next run writes the target whole beside it."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from actsync_ros.io.bags import bag_topics, read_bag
from actsync_ros.io.bags_write import CONTAINERS, BagWriter
from actsync_ros.io.errors import ReaderError, WriterError
from test.conftest import ROOT, run_cli

POSE, TWIST = "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TwistStamped"

#: a child that writes a bag, says "writing" once messages are in, then keeps writing until
#: it is stopped (by a signal, or after a long while)
CHILD = textwrap.dedent("""
    import sys
    from actsync_ros.io.bags_write import BagWriter
    with BagWriter(sys.argv[1], sys.argv[2]) as w:
        w.add_topic("/arm/eef_pose", "geometry_msgs/msg/PoseStamped")
        for i in range(10 ** 7):
            ns = 10 ** 9 + i * 50_000_000
            w.write("/arm/eef_pose", ns, w.message("geometry_msgs/msg/PoseStamped", ns,
                                                   [i, 0.0, 0.0]))
            if i == 200:
                print("writing", flush=True)
""")


def _name(container: str) -> str:
    return "b.bag" if container == "ros1" else "b.mcap" if container == "bare-mcap" else "b"


def _stopped(out: Path, container: str, signum: int) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(out), container], cwd=ROOT,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "writing"   # the bag is part written now
    proc.send_signal(signum)
    out_text, err = proc.communicate(timeout=120)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out_text, err)


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def _write(out: Path, container: str, n: int = 60) -> None:
    with BagWriter(out, container) as w:
        w.add_topic("/arm/eef_pose", POSE)
        w.add_topic("/arm/cmd", TWIST)
        for i in range(n):
            ns = 10 ** 9 + i * 50_000_000
            w.write("/arm/eef_pose", ns, w.message(POSE, ns, [0.01 * i, 0.0, 0.0]))
            w.write("/arm/cmd", ns, w.message(TWIST, ns, np.full(6, 0.1)))


@pytest.mark.parametrize("container", list(CONTAINERS))
def test_a_killed_bag_writer_leaves_no_bag_and_the_next_one_writes_it_whole(
        tmp_path: Path, container: str) -> None:
    out = tmp_path / _name(container)
    res = _stopped(out, container, signal.SIGKILL)
    assert res.returncode == -signal.SIGKILL, res.stderr[-2000:]
    assert not os.path.lexists(out)
    stale = _leftovers(tmp_path)
    assert stale and all(n.startswith(f".{out.name}.") and n.endswith(".tmp")
                         for n in stale), stale
    with pytest.raises(ReaderError):
        read_bag(out)
    _write(out, container)   # not confused by what the killed writer left
    assert bag_topics(out) == {"/arm/eef_pose": (POSE, 60), "/arm/cmd": (TWIST, 60)}
    assert sorted(set(_leftovers(tmp_path)) - {out.name}) == stale   # theirs, left alone


@pytest.mark.parametrize("container", ["mcap", "ros1"])
def test_an_interrupted_bag_writer_removes_its_temporary_bag(tmp_path: Path,
                                                             container: str) -> None:
    out = tmp_path / _name(container)
    res = _stopped(out, container, signal.SIGINT)
    assert res.returncode != 0 and "KeyboardInterrupt" in res.stderr
    assert _leftovers(tmp_path) == []


def test_a_bag_writer_refuses_an_existing_target_with_the_common_message(
        tmp_path: Path) -> None:
    out = tmp_path / "b"
    _write(out, "mcap")
    before = {p.name: p.stat().st_size for p in out.iterdir()}
    with pytest.raises(WriterError, match=r"output .*b already exists; add --overwrite"):
        _write(out, "mcap", 5)
    assert {p.name: p.stat().st_size for p in out.iterdir()} == before
    assert _leftovers(tmp_path) == ["b"]


def test_record_sim_killed_while_recording_leaves_no_bag(tmp_path: Path) -> None:
    out = tmp_path / "rec"
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    proc = subprocess.Popen([sys.executable, "-m", "actsync_ros", "record-sim", "--demos", "50",
                             "-o", str(out)], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    # the first progress line comes once the bag is open and the recording has begun
    first = proc.stderr.readline()
    assert first.startswith("actsync record-sim: recording"), first
    while not any(p.name.endswith(".tmp") for p in tmp_path.iterdir()):
        assert proc.poll() is None
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=120)
    assert proc.returncode == -signal.SIGKILL
    assert not os.path.lexists(out)
    stale = _leftovers(tmp_path)
    assert stale and all(n.startswith(".") and n.endswith(".tmp") for n in stale), stale
    bad = run_cli("audit", str(out))
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    again = run_cli("record-sim", "--demos", "1", "-o", str(out), "--quiet", timeout=300)
    assert again.returncode == 0, again.stderr[-2000:]
    assert read_bag(out).meta["bags"][0]["n_episodes"] >= 1
    assert sorted(set(_leftovers(tmp_path)) - {out.name}) == stale
