"""The monitor as users start it: `actsync monitor`, the console script, and a colcon build
resolved through the ament index the way `ros2 run` does."""
from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from .conftest import Collector, Stream, publish_paced, stop_process
from ..monitor.streams import teleop

rclpy = pytest.importorskip("rclpy")

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
PARAMS = """actsync_monitor:
  ros__parameters:
    sessions: ["arm"]
    arm.state_topic: /p/arm/eef_pose
    arm.state_type: geometry_msgs/msg/PoseStamped
    arm.command_topic: /p/arm/cmd
    arm.command_type: geometry_msgs/msg/TwistStamped
    arm.control_period_s: 0.05
    window_s: 8.0
    audit_period_s: 0.5
    max_shift: 8
    tau: 0.10
"""


@pytest.fixture()
def helper() -> Iterator[tuple[Any, Collector]]:
    from rclpy.executors import SingleThreadedExecutor

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("process_test_helper", context=ctx)
    col = Collector(node)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    spin = threading.Thread(target=ex.spin, daemon=True)
    spin.start()
    yield node, col
    ex.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    spin.join(5)


def test_invalid_parameters_exit_2_with_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(PARAMS.replace("window_s: 8.0", "window_s: -1.0"))
    res = subprocess.run([str(BIN / "actsync"), "monitor", "--ros-args", "--params-file",
                          str(bad)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert res.stderr.strip() == ("actsync monitor: error: invalid parameters: parameter "
                                  "window_s must be > 0, got -1.0")


@pytest.mark.parametrize("after_s", [0.3, 0.6, 1.0, 2.5])
def test_ctrl_c_at_any_moment_stops_quietly(tmp_path: Path, after_s: float) -> None:
    """Ctrl-C while the imports run, while the node is built, or while it spins: no traceback,
    exit 0 (130 when it lands before ROS took over the signal). Earlier than ~0.1 s the signal
    meets the bare interpreter, whose own handling is Python's, not ours."""
    params = tmp_path / "monitor.yaml"
    params.write_text(PARAMS.replace("audit_period_s: 0.5", "audit_period_s: 0.05"))
    proc = subprocess.Popen([str(BIN / "actsync"), "monitor", "--ros-args", "--params-file",
                             str(params)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    time.sleep(after_s)
    rc, out = stop_process(proc)
    assert rc in (0, 130) and "Traceback" not in out, out[-3000:]


def test_actsync_monitor_subprocess_finds_the_shift(tmp_path: Path, helper: Any) -> None:
    node, col = helper
    params = tmp_path / "monitor.yaml"
    params.write_text(PARAMS)
    proc = subprocess.Popen([str(BIN / "actsync"), "monitor", "--ros-args", "--params-file",
                             str(params)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    try:
        assert col.wait_for(lambda: col.history("arm"), 20), "the node published nothing"
        publish_paced(node, [Stream("/p/arm/eef_pose", "geometry_msgs/msg/PoseStamped",
                                    "/p/arm/cmd", "geometry_msgs/msg/TwistStamped",
                                    teleop(11, 12.0, lead=2))], speed=2.0)
        assert col.wait_for(lambda: col.history("arm")[-1][2]["shift_frames"] == "-2", 5)
    finally:
        rc, out = stop_process(proc)
    level, message, values = col.history("arm")[-1]
    assert (level, values["decision"]) == (1, "repair")
    assert "commands lead the state by 2 frames (100 ms)" in message
    assert rc == 0 and "Traceback" not in out, out[-3000:]
    assert "arm: shift -2 confirmed" in out, out[-3000:]   # the confirmation is logged


def test_colcon_build_installs_a_monitor_that_ros2_run_finds(tmp_path: Path,
                                                             helper: Any) -> None:
    node, col = helper
    ws = tmp_path / "ws"
    src = ws / "src" / "actsync_ros"
    src.mkdir(parents=True)
    for name in ("setup.py", "setup.cfg", "package.xml", "resource", "config", "launch",
                 "actsync_ros"):
        os.symlink(ROOT / name, src / name)
    env = dict(os.environ, PATH=f"{BIN}:{os.environ.get('PATH', '')}")
    build = subprocess.run(
        [str(BIN / "colcon"), "--log-base", str(ws / "log"), "build", "--base-paths",
         str(ws / "src"), "--build-base", str(ws / "build"), "--install-base",
         str(ws / "install")], cwd=ws, env=env, capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stdout[-2000:] + build.stderr[-2000:]
    assert (ws / "install" / "setup.bash").is_file()
    # what `ros2 run actsync_ros monitor` does: the package prefix from the ament index
    script = (
        f"source {ws / 'install' / 'setup.bash'} && "
        "prefix=$(python -c \"from ament_index_python.packages import get_package_prefix; "
        "print(get_package_prefix('actsync_ros'))\") && "
        "exec \"$prefix/lib/actsync_ros/monitor\" --ros-args --params-file "
        "\"$prefix/share/actsync_ros/config/monitor.yaml\" -p audit_period_s:=0.5")
    proc = subprocess.Popen(["bash", "-c", script], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        seen = col.wait_for(lambda: col.history("arm"), 30)
    finally:
        rc, out = stop_process(proc)
    assert seen, out[-2000:]
    level, message, values = col.history("arm")[0]
    assert level == 3 and message == "no messages yet on /arm/eef_pose, /arm/cmd"
    assert rc == 0, out[-2000:]
