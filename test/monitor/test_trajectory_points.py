"""Trajectory points live: each point at the stamp plus its time_from_start, and a newer
trajectory replacing the rest of an older one, as the bag reader does."""
from __future__ import annotations

import numpy as np

from actsync_ros.io.bags_write import BagWriter
from actsync_ros.monitor.messages import PointQueue, has_points, rows_extractor

TRAJ = "trajectory_msgs/msg/JointTrajectory"


def test_points_of_a_newer_trajectory_replace_the_rest_of_the_older_one(tmp_path):
    rows = rows_extractor(TRAJ, "", "command")
    assert has_points(TRAJ) and not has_points("geometry_msgs/msg/TwistStamped")
    with BagWriter(tmp_path / "unused", "mcap") as w:   # rosbags' message classes
        first = w.trajectory(10_000_000_000, ["a", "b"],
                             [(0.1 * i, [float(i), -float(i)]) for i in range(4)])
        second = w.trajectory(10_250_000_000, ["a", "b"], [(0.0, [9.0, 9.0])])
    got = rows(first)
    assert [round(off, 9) for off, _ in got] == [0.0, 0.1, 0.2, 0.3]
    assert np.array_equal(got[2][1], [2.0, -2.0])
    q = PointQueue()
    assert q.push(10.0, [(10.0 + off, x) for off, x in got]) == []
    final = q.push(10.25, [(10.25 + off, x) for off, x in rows(second)])
    # the first trajectory's points at 10.0, 10.1 and 10.2 stand; 10.3 is replaced
    assert [round(t, 6) for t, _ in final] == [10.0, 10.1, 10.2]
