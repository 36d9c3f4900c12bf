"""QoS chosen on purpose: best-effort sensor-data QoS for high-rate state and reliable for
commands (both configurable per session), reliable for everything the monitor publishes."""
from __future__ import annotations

from rclpy.qos import (HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data)

__all__ = ["input_qos", "OUTPUT_QOS"]

# the ROS default profile: reliable, volatile, keep last 10; any standard subscriber matches
OUTPUT_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                        history=HistoryPolicy.KEEP_LAST)


def input_qos(kind: str, depth: int) -> QoSProfile:
    """``sensor_data``: best effort (matches reliable and best-effort publishers alike);
    ``reliable``: the default profile. ``depth`` absorbs bursts while the audit runs."""
    if kind == "sensor_data":
        return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                          reliability=qos_profile_sensor_data.reliability,
                          durability=qos_profile_sensor_data.durability)
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      history=HistoryPolicy.KEEP_LAST)
