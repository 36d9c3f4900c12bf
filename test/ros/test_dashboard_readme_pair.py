"""The README's live commands, as printed, in three processes over DDS: the monitor with
config/monitor.yaml, the simulated teleoperation with a label shift of 2, and the dashboard.
Within a minute of the simulator starting, the monitor warns with the injected shift and the
dashboard shows it."""
from __future__ import annotations

import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from .conftest import Collector, await_condition, stop_process
from .dashboard_proc import BIN, Dashboard

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("robosuite")

ROOT = Path(__file__).resolve().parents[2]
MONITOR = ["actsync", "monitor", "--ros-args", "--params-file", "config/monitor.yaml"]
SIM = ["actsync", "sim-teleop", "--task", "Lift", "--shift", "2"]
WITHIN_S = 60.0


@pytest.fixture()
def collector() -> Iterator[Collector]:
    from rclpy.executors import SingleThreadedExecutor

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("readme_pair_test", context=ctx)
    col = Collector(node)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    spin = threading.Thread(target=ex.spin, daemon=True)
    spin.start()
    yield col
    ex.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    spin.join(5)


def _start(argv: list[str]) -> subprocess.Popen[str]:
    return subprocess.Popen([str(BIN / argv[0]), *argv[1:]], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def _warned(col: Collector) -> Any:
    for level, message, values in col.history("arm"):
        if level == 1 and values["shift_frames"] == "-2" and values["decision"] in (
                "inspect", "repair"):
            return message
    return None


@pytest.mark.slow
def test_readme_monitor_and_sim_teleop_connect_and_warn_within_a_minute(
        collector: Collector) -> None:
    dash = Dashboard()
    monitor = _start(MONITOR)
    sim: subprocess.Popen[str] | None = None
    try:
        assert collector.wait_for(lambda: collector.history("arm"), 30), "monitor is silent"
        first = collector.history("arm")[0]
        assert first[0] == 3 and first[1] == "no messages yet on /arm/eef_pose, /arm/cmd"
        sim = _start(SIM)
        started = time.monotonic()
        collector.wait_for(lambda: _warned(collector), WITHIN_S)
        waited = time.monotonic() - started
        warned = _warned(collector)
        dash.wait_url()
        arm: dict[str, Any] = {}

        def dashboard_warns() -> bool:
            arm.clear()
            arm.update(dash.status()["sessions"].get("arm", {}))
            return arm.get("shift_frames") == -2 and arm.get("level") == "WARN"

        if warned:   # the dashboard shows what the monitor published
            await_condition(dashboard_warns, "the dashboard showing WARN at -2")
    finally:
        sim_rc, sim_out = stop_process(sim) if sim is not None else (0, "")
        mon_rc, mon_out = stop_process(monitor)
        dash_rc, dash_out = dash.stop()
    assert warned, (f"no WARN with shift -2 within {WITHIN_S:.0f} s; last statuses "
                    f"{[h[:2] for h in collector.history('arm')[-5:]]}; monitor log "
                    f"{mon_out[-1500:]}; sim log {sim_out[-1500:]}")
    assert "commands lead the state by 2 frames (100 ms)" in warned
    print(f"WARN with shift -2 after {waited:.1f} s of simulation")
    assert (arm.get("level"), arm.get("shift_frames")) == ("WARN", -2), arm
    for rc, out in ((sim_rc, sim_out), (mon_rc, mon_out), (dash_rc, dash_out)):
        assert rc == 0 and "Traceback" not in out, out[-3000:]
    assert "publishing /arm/joint_states, /arm/eef_pose, /arm/cmd" in sim_out
