"""The README's live commands, as printed, in three processes over DDS: the monitor with
config/monitor.yaml, the simulated teleoperation with a label shift of 2, and the dashboard.
Within a minute of simulated teleoperation, the monitor warns with the injected shift (its
first WARN already shows it) and the dashboard shows it.

A minute of simulation is measured on the commands' header stamps, which the simulator sets
from its control ticks: on a loaded machine it runs slower than real time, and the test waits
as long as that takes (the wall-clock timeout is only there to end a hung run)."""
from __future__ import annotations

import subprocess
import threading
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
#: wall-clock seconds after which a run that has not simulated WITHIN_S seconds is hung
HUNG_S = 600.0


class CommandClock:
    """The header stamps of the simulator's commands as the test receives them: how many
    seconds of teleoperation have been published so far."""

    def __init__(self, node: Any) -> None:
        from geometry_msgs.msg import TwistStamped

        self.lock = threading.Lock()
        self.first: float | None = None
        self.last: float | None = None
        node.create_subscription(TwistStamped, "/arm/cmd", self._on, 100)

    def _on(self, msg: Any) -> None:
        t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        with self.lock:
            self.first = t if self.first is None else self.first
            self.last = t

    def simulated_s(self) -> float:
        with self.lock:
            return 0.0 if self.first is None or self.last is None else self.last - self.first


@pytest.fixture()
def listener() -> Iterator[tuple[Collector, CommandClock]]:
    from rclpy.executors import SingleThreadedExecutor

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("readme_pair_test", context=ctx)
    col = Collector(node)
    clock = CommandClock(node)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    spin = threading.Thread(target=ex.spin, daemon=True)
    spin.start()
    yield col, clock
    ex.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    spin.join(5)


def _start(argv: list[str]) -> subprocess.Popen[str]:
    return subprocess.Popen([str(BIN / argv[0]), *argv[1:]], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def _first_warn(col: Collector) -> tuple[str, str, str] | None:
    """(shift_frames, decision, message) of the monitor's first WARN, if any."""
    for level, message, values in col.history("arm"):
        if level == 1:
            return values["shift_frames"], values["decision"], message
    return None


@pytest.mark.slow
def test_readme_monitor_and_sim_teleop_connect_and_warn_within_a_minute(
        listener: tuple[Collector, CommandClock]) -> None:
    collector, clock = listener
    dash = Dashboard()
    monitor = _start(MONITOR)
    sim: subprocess.Popen[str] | None = None
    warned: tuple[str, str, str] | None = None
    at_s = 0.0
    try:
        await_condition(lambda: collector.history("arm"), "a status of the monitor", 120)
        first = collector.history("arm")[0]
        assert first[0] == 3 and first[1] == "no messages yet on /arm/eef_pose, /arm/cmd"
        sim = _start(SIM)
        # the first WARN, or a minute of simulation without one (the simulated time when the
        # WARN arrived is at least the time of the data it was audited on)
        await_condition(lambda: _first_warn(collector) or clock.simulated_s() > WITHIN_S,
                        f"a WARN or {WITHIN_S:.0f} s of simulated teleoperation", HUNG_S)
        warned, at_s = _first_warn(collector), clock.simulated_s()
        dash.wait_url()
        arm: dict[str, Any] = {}

        def dashboard_warns() -> bool:
            arm.clear()
            arm.update(dash.status()["sessions"].get("arm", {}))
            return arm.get("shift_frames") == -2 and arm.get("level") == "WARN"

        if warned and warned[0] == "-2":   # the dashboard shows what the monitor published
            await_condition(dashboard_warns, "the dashboard showing WARN at -2", 120)
    finally:
        sim_rc, sim_out = stop_process(sim) if sim is not None else (0, "")
        mon_rc, mon_out = stop_process(monitor)
        dash_rc, dash_out = dash.stop()
    assert warned and at_s <= WITHIN_S, (
        f"no WARN within {WITHIN_S:.0f} s of simulation (at {at_s:.1f} s); last statuses "
        f"{[h[:2] for h in collector.history('arm')[-5:]]}; monitor log {mon_out[-1500:]}; "
        f"sim log {sim_out[-1500:]}")
    shift, decision, message = warned
    assert shift == "-2" and decision in ("inspect", "repair"), message
    assert "commands lead the state by 2 frames (100 ms)" in message
    print(f"WARN with shift -2 after {at_s:.1f} s of simulation")
    assert (arm.get("level"), arm.get("shift_frames")) == ("WARN", -2), arm
    for rc, out in ((sim_rc, sim_out), (mon_rc, mon_out), (dash_rc, dash_out)):
        assert rc == 0 and "Traceback" not in out, out[-3000:]
    assert "publishing /arm/joint_states, /arm/eef_pose, /arm/cmd" in sim_out
