"""The live node on JointState streams over real DDS: a 9-joint state (the arm in another
order, the fingers last) and 7-joint absolute targets stamped 2 control periods late. With no
action-model parameter, the node matches the joints by name from the messages' ``name``
lists, chooses the target model and finds the latency; its report lists the match."""
from __future__ import annotations

import json
import time

import pytest

from actsync_ros.io.msgtypes import build_message
from test.joint_streams import ARM, FINGERS, JOINT_STATE, PERIOD, joint_streams

from .conftest import await_subscribers, running_monitor

rclpy = pytest.importorskip("rclpy")

SPEED = 4.0
LATENCY = 2


def test_the_node_matches_joints_by_name_and_picks_the_target_model():
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from actsync_ros.ros.messages import ros_class

    params = [Parameter("sessions", value=["arm"]), Parameter("window_s", value=120.0),
              Parameter("audit_period_s", value=0.5), Parameter("max_shift", value=10),
              Parameter("arm.state_topic", value="/nj/joint_states"),
              Parameter("arm.state_type", value=JOINT_STATE),
              Parameter("arm.state_qos", value="reliable"),
              Parameter("arm.command_topic", value="/nj/joint_targets"),
              Parameter("arm.command_type", value=JOINT_STATE),
              Parameter("arm.control_period_s", value=PERIOD)]
    msgs = joint_streams(31, LATENCY, n_ep=6, sub=4, pause=0.5)
    with running_monitor(params, "joint_publisher") as r:
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        pubs = {"state": r.helper.create_publisher(ros_class(JOINT_STATE), "/nj/joint_states",
                                                   qos),
                "command": r.helper.create_publisher(ros_class(JOINT_STATE),
                                                     "/nj/joint_targets", qos)}
        await_subscribers(pubs)
        start, t0 = time.monotonic(), msgs[0].stamp
        for m in msgs:
            delay = start + (m.stamp - t0) / SPEED - time.monotonic()
            if delay > 0.002:
                time.sleep(delay)
            ns = int(round((1000.0 + m.stamp) * 1e9))
            pubs[m.role].publish(build_message(ros_class, JOINT_STATE, ns, m.value,
                                               names=m.names, as_list=True))
        n_cmd = sum(m.role == "command" for m in msgs)

        def complete() -> dict | None:  # type: ignore[type-arg]
            # the audit of the window that holds every message published
            with r.collector.lock:
                texts = list(r.collector.reports)
            for text in reversed(texts):
                rep = json.loads(text)
                if rep.get("details", {}).get("command_samples") == n_cmd:
                    return rep  # type: ignore[no-any-return]
            return None

        assert r.collector.wait_for(lambda: complete() is not None, 60.0), \
            [json.loads(t).get("details") for t in r.collector.reports[-2:]]
        report = complete()
    assert report is not None
    assert report["input_meta"]["joints"] == {"matched": list(ARM),
                                              "state_only": list(FINGERS),
                                              "command_only": []}
    assert report["action_model"] == "target", report.get("action_model_reason")
    assert report["shift"] == LATENCY and report["confidence"] >= 0.05
