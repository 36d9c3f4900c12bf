"""The node under the clock and publishers of a real robot stack, over real DDS.

One node with ``use_sim_time`` and a ``/clock`` publisher in this process:
- "simclock": messages without a header (Float64MultiArray), so the node stamps them with its
  clock, the simulated one. Messages before the first ``/clock`` cannot be placed and are
  counted and dropped; the simulation restarting (``/clock`` jumping back 8 s) resets the
  window instead of corrupting it; the status stamps are simulated time.
- "restart": header-stamped streams whose publishers are destroyed and created again half way,
  with no pause in the stamps: the data after the restart is a new episode, counted.
- "quiet": published for a while, then silent: STALE, while the others stay live.
Streams are published at twice real time; audits every 0.5 s, window 8 s, STALE after 3 s of
silence ("quiet" is silent for the last 4.5 s).
"""
from __future__ import annotations

import json
import time
from typing import Any

import pytest

from ..monitor.streams import teleop
from .conftest import (Collector, await_condition, await_subscribers, running_monitor, settle,
                       to_message)

rclpy = pytest.importorskip("rclpy")

POSE, TWIST, ARRAY = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TwistStamped",
                      "std_msgs/msg/Float64MultiArray")
SPEED = 2.0
SECONDS = 18.0
SIM0 = 500.0          # simulated time at stream time 0
JUMP_AT, JUMP_BY = 10.0, 8.0
RESTART_AT = 8.0
QUIET_AFTER = 9.0
OK, WARN, ERROR, STALE = 0, 1, 2, 3
SESSIONS = {"simclock": (ARRAY, ARRAY), "restart": (POSE, TWIST), "quiet": (POSE, TWIST)}


def _clock_msg(t: float) -> Any:
    from rosgraph_msgs.msg import Clock

    msg = Clock()
    msg.clock.sec = int(t)
    msg.clock.nanosec = int(round((t - int(t)) * 1e9)) % 1_000_000_000
    return msg


@pytest.fixture(scope="module")
def run() -> Collector:
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile
    from rosgraph_msgs.msg import Clock

    from actsync_ros.ros.messages import message_class

    params = [Parameter("use_sim_time", value=True), Parameter("sessions", value=list(SESSIONS)),
              Parameter("window_s", value=8.0), Parameter("audit_period_s", value=0.5),
              Parameter("stale_after_s", value=3.0), Parameter("max_shift", value=8)]
    for name, (st, cmd) in SESSIONS.items():
        params += [Parameter(f"{name}.state_topic", value=f"/r/{name}/state"),
                   Parameter(f"{name}.state_type", value=st),
                   Parameter(f"{name}.command_topic", value=f"/r/{name}/cmd"),
                   Parameter(f"{name}.command_type", value=cmd),
                   Parameter(f"{name}.control_period_s", value=0.05)]
    with running_monitor(params, "robustness_publisher") as r:
        helper, collector = r.helper, r.collector
        qos = QoSProfile(depth=200)
        clock = helper.create_publisher(Clock, "/clock", qos)

        def pubs(name: str) -> dict[str, Any]:
            st, cmd = SESSIONS[name]
            return {"state": helper.create_publisher(message_class(st), f"/r/{name}/state", qos),
                    "command": helper.create_publisher(message_class(cmd), f"/r/{name}/cmd", qos)}

        out = {name: pubs(name) for name in SESSIONS}
        streams = {"simclock": teleop(11, SECONDS, lead=2), "restart": teleop(12, SECONDS, lead=2),
                   "quiet": teleop(13, SECONDS, lead=1)}
        merged = sorted(((e.stamp, i, name, e) for name, ev in streams.items()
                         for i, e in enumerate(ev)), key=lambda m: (m[0], m[1]))
        await_subscribers([clock] + [p for d in out.values() for p in d.values()])
        (simclock,) = (m for m in r.monitor.monitors if m.session.name == "simclock")
        for e in streams["simclock"][:6]:   # before any /clock: the node has no time yet
            out["simclock"][e.role].publish(to_message(ARRAY, None, e.value))
        await_condition(lambda: sum(c.no_clock for c in simclock.counts.values()) == 6,
                        "the node never received the 6 messages sent before /clock")
        published = 6
        start = time.monotonic()
        restarted = False
        for at, _, name, e in merged:
            delay = start + at / SPEED - time.monotonic()
            if delay > 0.002:
                time.sleep(delay)
            if name == "restart" and at >= RESTART_AT and not restarted:
                restarted = True         # the driver process restarts: new publishers
                for p in out["restart"].values():
                    helper.destroy_publisher(p)
                out["restart"] = pubs("restart")
                await_subscribers(out["restart"])   # nothing published before discovery
            if name == "quiet" and at >= QUIET_AFTER:
                continue
            published += 1
            if name == "simclock":
                sim = SIM0 + at - (JUMP_BY if at >= JUMP_AT else 0.0)
                clock.publish(_clock_msg(sim))
                out[name][e.role].publish(to_message(ARRAY, None, e.value))
            else:
                st, cmd = SESSIONS[name]
                out[name][e.role].publish(to_message(st if e.role == "state" else cmd,
                                                     1000.0 + e.stamp, e.value))
        settle(r, published)
    return collector


def _details(run: Collector, name: str) -> dict[str, Any]:
    reports = [json.loads(r) for r in run.reports if f'"session": "{name}"' in r]
    assert reports, f"no report for {name}"
    return reports[-1]


def test_use_sim_time_stamps_headerless_messages_with_the_clock(run: Collector) -> None:
    level, message, values = run.history("simclock")[-1]
    assert (level, values["shift_frames"]) == (WARN, "-2"), message
    rep = _details(run, "simclock")
    assert SIM0 <= rep["stamp"] <= SIM0 + SECONDS        # status stamps: simulated time
    d = rep["details"]
    assert d["state_stamp_source"] == d["command_stamp_source"] == "receive"


def test_messages_before_the_first_clock_are_counted_and_dropped(run: Collector) -> None:
    d = _details(run, "simclock")["details"]
    assert d["state_no_clock"] + d["command_no_clock"] == 6
    assert int(run.history("simclock")[-1][2]["state_dropped"]) >= 3


def test_the_simulation_restarting_resets_the_window(run: Collector) -> None:
    assert run.history("simclock")[-1][2]["resets"] == "1"
    d = _details(run, "simclock")["details"]
    # nothing lost: every command published (reliable) arrived, and each one is accounted for
    # (two messages the node's clock gave the same time are out of order; how many depends on
    # how late /clock arrives on a loaded machine, so that count is not a promise)
    published = sum(e.role == "command" for e in teleop(11, SECONDS, lead=2)[:6]) + round(
        SECONDS / 0.05)
    assert d["command_received"] == published
    assert d["command_received"] == (d["command_accepted"] + d["command_out_of_order"]
                                     + d["command_no_clock"])
    # the data after the jump was taken, not dropped as late (which would freeze the window
    # at the jump): the last window reaches over most of the stream after it
    assert d["window_span_s"] >= 0.5 * (SECONDS - JUMP_AT)


def test_a_restarted_publisher_starts_a_new_episode(run: Collector) -> None:
    level, message, values = run.history("restart")[-1]
    assert (level, values["shift_frames"], values["resets"]) == (WARN, "-2", "0"), message
    d = _details(run, "restart")["details"]
    assert d["state_restarts"] == 1 and d["command_restarts"] == 1
    assert d["episode_breaks"] >= 1
    assert _details(run, "quiet")["details"]["episode_breaks"] == 0


def test_silence_gives_stale_while_the_others_stay_live(run: Collector) -> None:
    hist = run.history("quiet")
    assert any(h[0] == WARN for h in hist)
    level, message, _ = hist[-1]
    assert level == STALE and message.startswith("no messages on /r/quiet/state, /r/quiet/cmd")
    assert run.history("restart")[-1][0] != STALE
