"""`actsync sim-teleop`: the scripted robosuite expert published live (same as `sim_teleop`)."""
from __future__ import annotations

import argparse

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    from ..ros.sim_teleop import add_arguments

    p = sub.add_parser(
        "sim-teleop", help="publish a scripted robosuite teleop session live "
        "(joint states, end-effector pose, commands) with an optional label shift or command "
        "latency",
        description="Drive the scripted robosuite expert (Panda, OSC_POSE delta control, 20 Hz) "
                    "and publish it live on ROS 2 as a teleoperated robot would, under --prefix "
                    "(default /arm): joint_states (JointState) and eef_pose (PoseStamped) as "
                    "state, cmd (TwistStamped) and gripper_cmd (Float64MultiArray) as "
                    "commands, with an optional label shift (--shift K "
                    "publishes a_(t+K) with the state of step t) or command latency "
                    "(--latency-ms). Run `actsync monitor` beside it to see the shift found "
                    "live. Same as `ros2 run actsync_ros sim_teleop`.")
    add_arguments(p)
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from ..ros.sim_teleop import run

    return run(args)
