"""The live node and the bag reader make the same episodes from the same messages.

Everything published to the node over real DDS (80 Hz poses, 20 Hz twists, a 2 s pause in the
middle) is also written, message for message with the same header stamps, into a ROS 2 bag.
The node's last audit, over a window that holds the whole stream, must equal the audit of the
bag read with the node's gridding settings: same blocks, samples, shift, and scores.
"""
from __future__ import annotations

import dataclasses
import json
import time
from typing import Any

import numpy as np
import pytest

from actsync_ros.core import audit
from actsync_ros.io.bags import read_bag
from actsync_ros.io.bags_write import BagWriter
from actsync_ros.io.msgtypes import build_message
from actsync_ros.monitor.config import LIVE_AUDIT

from ..monitor.streams import PERIOD, teleop
from .conftest import await_subscribers, running_monitor, settle

rclpy = pytest.importorskip("rclpy")

POSE, TWIST = "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TwistStamped"
SPEED = 4.0
T0 = 1000.0


def _events() -> list[Any]:
    first = teleop(21, 14.0, lead=2, state_per_step=4)
    second = teleop(22, 14.0, lead=2, state_per_step=4, t0=16.0)  # after a 2 s pause
    return first + second


@pytest.fixture(scope="module")
def published(tmp_path_factory) -> tuple[dict[str, Any], Any]:
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from actsync_ros.ros.messages import ros_class

    bag_path = tmp_path_factory.mktemp("nodebag") / "published"
    params = [Parameter("sessions", value=["arm"]), Parameter("window_s", value=120.0),
              Parameter("audit_period_s", value=0.5), Parameter("max_shift", value=8),
              Parameter("min_blocks", value=2), Parameter("arm.state_topic", value="/nb/state"),
              Parameter("arm.state_type", value=POSE), Parameter("arm.state_qos",
                                                                value="reliable"),
              Parameter("arm.command_topic", value="/nb/cmd"),
              Parameter("arm.command_type", value=TWIST),
              Parameter("arm.control_period_s", value=PERIOD)]
    with running_monitor(params, "bag_publisher") as r:
        helper, collector = r.helper, r.collector
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        pubs = {"state": helper.create_publisher(ros_class(POSE), "/nb/state", qos),
                "command": helper.create_publisher(ros_class(TWIST), "/nb/cmd", qos)}
        topics = {"state": ("/nb/state", POSE), "command": ("/nb/cmd", TWIST)}
        with BagWriter(bag_path, "mcap") as bag:
            for topic, typ in topics.values():
                bag.add_topic(topic, typ)
            await_subscribers(pubs)
            start = time.monotonic()
            events = _events()
            for e in events:
                delay = start + e.stamp / SPEED - time.monotonic()
                if delay > 0.002:
                    time.sleep(delay)
                topic, typ = topics[e.role]
                ns = int(round((T0 + e.stamp) * 1e9))
                # one builder for both: the rclpy message and the bag's rosbags message
                pubs[e.role].publish(build_message(ros_class, typ, ns, e.value, as_list=True))
                bag.write(topic, ns, bag.message(typ, ns, e.value))
        settle(r, len(events))  # audits of the complete window
    reports = [json.loads(text) for text in collector.reports]
    assert reports, "the node published no report"
    return reports[-1], bag_path


def test_the_node_and_the_bag_reader_make_the_same_episodes(published):
    node, bag_path = published
    assert node["n_episodes"] >= 4, node
    block = int(node["details"]["block_steps"])
    # the node's gridding: silences over 3 periods split, every run cut in blocks, the
    # remainder joining the last block, runs shorter than 3 x max_shift dropped
    cfg = {"gap_s": 3 * PERIOD, "fixed_blocks": True, "block_s": 1e-3, "min_s": 1e-3,
           "block_steps": block, "min_steps": min(block, 3 * node["max_shift"])}
    corpus = read_bag(bag_path, state_topic="/nb/state", action_topic="/nb/cmd", config=cfg)
    # the node's audit settings: the live defaults with this node's search range
    live = dataclasses.replace(LIVE_AUDIT, max_shift=node["max_shift"])
    bag = audit(corpus, config=live).to_dict()
    assert (bag["n_episodes"], bag["n_samples"]) == (node["n_episodes"], node["n_samples"])
    assert bag["shift"] == node["shift"] == -2
    assert bag["decision"] == node["decision"]
    mine = np.array([s["score"] for s in bag["scores"]])
    theirs = np.array([s["score"] for s in node["scores"]])
    np.testing.assert_allclose(mine, theirs, rtol=1e-6)
