"""``sim_teleop``: the scripted robosuite expert in real time, published as a teleop session.

Publishes, per control step (20 Hz): ``<prefix>/joint_states`` (sensor_msgs/JointState, arm
joint positions), ``<prefix>/eef_pose`` (geometry_msgs/PoseStamped, end-effector position and
orientation) and ``<prefix>/cmd`` (geometry_msgs/TwistStamped, the OSC delta-pose command;
the gripper command goes to ``<prefix>/gripper_cmd`` as std_msgs/Float64MultiArray). The
prefix defaults to ``/arm``, the session that ``config/monitor.yaml`` monitors, so
``actsync monitor --ros-args --params-file config/monitor.yaml`` watches it as it is. A label
shift ``--shift K`` publishes a_{t+K} with the state of step t (the labels lead by K steps:
the monitor should say shift -K); ``--latency-ms L`` stamps every command L ms late (the
labels lag). Episodes are separated by a one-second pause, which splits the monitor's window.

    sim_teleop --task Lift --shift 2            # also: actsync sim-teleop ...
    ros2 run actsync_ros sim_teleop --shift 2 --ros-args -r __ns:=/robot1
"""
from __future__ import annotations

import argparse
import signal
import sys
import time
from collections import deque
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from ..sim.tasks import TASKS

__all__ = ["main", "add_arguments", "run", "shifted_steps"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--task", default="Lift", choices=tuple(TASKS),
                   help="robosuite task (default Lift)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first episode")
    p.add_argument("--episodes", type=int, default=0, help="episodes to run (0 = forever)")
    p.add_argument("--max-steps", type=int, default=400, help="steps per episode at most")
    p.add_argument("--shift", type=int, default=0,
                   help="label shift K: publish a_{t+K} with the state of step t")
    p.add_argument("--latency-ms", type=float, default=0.0,
                   help="stamp commands this many ms after the step they act on")
    p.add_argument("--rate", type=float, default=1.0, help="real-time factor (1 = real time)")
    p.add_argument("--prefix", default="/arm",
                   help="topic prefix (default /arm: the topics config/monitor.yaml listens to)")


def shifted_steps(steps: Iterator[dict[str, Any]], shift: int
                  ) -> Iterator[tuple[dict[str, Any], np.ndarray]]:
    """(step t, label a_{t+shift}) pairs; steps whose label would fall outside the episode
    are trimmed, as ``actsync corrupt --shift`` does."""
    if shift >= 0:
        ahead: deque[dict[str, Any]] = deque()
        for s in steps:
            ahead.append(s)
            if len(ahead) > shift:
                yield ahead.popleft(), np.asarray(ahead[-1]["action"] if shift else s["action"])
        return
    past: deque[np.ndarray] = deque(maxlen=-shift)
    for s in steps:
        if len(past) == -shift:
            yield s, past[0]
        past.append(np.asarray(s["action"]))


def run(args: argparse.Namespace, ros_args: Sequence[str] = ()) -> int:
    """Publish until the episodes are done or Ctrl-C."""
    import rclpy

    from ..io.msgtypes import build_message
    from ..sim.env import CONTROL_FREQ, make_env
    from .messages import ros_class
    from ..sim.generate import iter_expert_episode
    from .shutdown import stop_quietly

    if args.rate <= 0:
        print("sim_teleop: error: --rate must be > 0", file=sys.stderr)
        return 2
    # Ctrl-C and SIGTERM go to rclpy alone, which ends the loop below (exit 0): a Python-level
    # handler chained after it would raise inside the simulator's numba code, and a caller's
    # interrupt guard would make a clean stop an interrupted run.
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    rclpy.init(args=["sim_teleop", *ros_args])
    node: Any = None
    env: Any = None
    try:
        with stop_quietly():  # Ctrl-C may land anywhere, even while the env is built
            node = rclpy.create_node("actsync_sim_teleop")
            pre = args.prefix.rstrip("/")
            kinds = {"joint_states": "sensor_msgs/msg/JointState",
                     "eef_pose": "geometry_msgs/msg/PoseStamped",
                     "cmd": "geometry_msgs/msg/TwistStamped",
                     "gripper_cmd": "std_msgs/msg/Float64MultiArray"}
            pubs = {k: node.create_publisher(ros_class(t), f"{pre}/{k}", 10)
                    for k, t in kinds.items()}

            def publish(key: str, t: float, values: Any, **kw: Any) -> None:
                # the one builder the bag writer uses too (io.msgtypes)
                pubs[key].publish(build_message(ros_class, kinds[key], int(round(t * 1e9)),
                                                values, as_list=True, **kw))
            period = 1.0 / CONTROL_FREQ
            log = node.get_logger()
            log.info(f"{args.task}: publishing {pre}/joint_states, {pre}/eef_pose, {pre}/cmd "
                     f"at {CONTROL_FREQ / 1:g} Hz x{args.rate:g}; label shift {args.shift:+d}, "
                     f"command latency {args.latency_ms:g} ms")
            env = make_env(args.task, seed=args.seed)
            episode = 0
            wall0 = time.monotonic()
            ros0 = node.get_clock().now().nanoseconds * 1e-9
            n = 0
            while rclpy.ok() and (args.episodes <= 0 or episode < args.episodes):
                steps = iter_expert_episode(args.task, args.seed + episode,
                                            max_steps=args.max_steps, env=env)
                success = False
                for step, label in shifted_steps(iter(steps), args.shift):
                    delay = wall0 + n * period / args.rate - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                    # Stamp with the control tick, as a robot's controller does: the simulator's
                    # own compute time (which varies with machine load) must not become jitter.
                    now = ros0 + n * period / args.rate
                    n += 1
                    obs = step["obs"]
                    q = obs["robot0_joint_pos"]
                    publish("joint_states", now, q,
                            names=[f"robot0_joint{i + 1}" for i in range(len(q))], frame_id="")
                    publish("eef_pose", now, np.r_[obs["robot0_eef_pos"], obs["robot0_eef_quat"]],
                            frame_id="world")
                    publish("cmd", now + args.latency_ms / 1000.0, label[:6], frame_id="")
                    publish("gripper_cmd", now, label[6:])
                    success = success or bool(step["success"])
                episode += 1
                log.info(f"episode {episode} (seed {args.seed + episode - 1}) done, "
                         f"{'success' if success else 'no success'}")
                n += int(round(1.0 / period))  # a one-second pause between episodes
    finally:
        if env is not None:
            env.close()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Console script ``sim_teleop`` (ROS arguments after ``--ros-args`` pass through)."""
    from .shutdown import split_ros_args

    ours, ros = split_ros_args(argv)
    p = argparse.ArgumentParser(prog="sim_teleop", description=__doc__.splitlines()[0])
    add_arguments(p)
    args = p.parse_args(ours)
    from ..core import CoreError

    try:
        return run(args, ros)
    except CoreError as err:
        print(f"sim_teleop: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
