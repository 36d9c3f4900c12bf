"""A Ctrl-C that lands inside rclpy (spin building its wait set, a publish) is a clean stop."""
from __future__ import annotations

import pytest

rclpy = pytest.importorskip("rclpy")

from actsync_ros.ros.shutdown import stopped_by_shutdown  # noqa: E402


def test_rcl_errors_after_shutdown_count_as_a_stop_and_others_do_not() -> None:
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("shutdown_race_probe", context=ctx)
    pub = node.create_publisher(String, "/actsync_test/shutdown_race", 10)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    try:
        live = RuntimeError("a real failure while ROS is up")
        assert not stopped_by_shutdown(live, ctx)
        rclpy.shutdown(context=ctx)
        errors = []
        for act in (lambda: pub.publish(String(data="late")),
                    lambda: executor.spin_once(timeout_sec=0.1)):
            with pytest.raises(RuntimeError) as info:
                act()
            errors.append(info.value)
        assert all(stopped_by_shutdown(e, ctx) for e in errors)
        assert not stopped_by_shutdown(ValueError("not an rcl error"), ctx)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
