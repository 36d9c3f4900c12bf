"""A session's state from TF, live (``NAME.state_topic: /tf:BASE->TIP``): ``/tf`` and
``/tf_static`` are subscribed, each message's transforms go into the chain's
:class:`~actsync_ros.io.tfchain.TfStream` (the bag reader's chain search and composition), and
every pose it gives out is buffered as one state sample at its transform's stamp. The session
grids that state onto the command ticks like any other. The chain is composed at most every
``COMPOSE_EVERY_S`` of receive time (a robot's /tf may run at hundreds of messages a second);
each pose keeps the receive time of the message that brought its stamp.
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..io.msgtypes import MSG_TYPES, TF_MESSAGE, names_of, values_of
from ..io.tfchain import TF_FIELDS, TF_STATIC_TOPIC, TF_TOPIC, TfStream
from ..monitor.config import tf_state_spec
from ..monitor.session import SessionMonitor
from .messages import message_class
from .qos import input_qos

__all__ = ["tf_subscriptions", "STATIC_QOS", "COMPOSE_EVERY_S"]

COMPOSE_EVERY_S = 0.05

#: what tf2's static broadcasters offer: reliable, transient local (a late subscriber still
#: receives every static transform)
STATIC_QOS = QoSProfile(depth=100, history=HistoryPolicy.KEEP_LAST,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)


def tf_subscriptions(node: Any, mon: SessionMonitor, depth: int, lock: Any) -> list[Any]:
    """The /tf and /tf_static subscriptions that feed ``mon``'s state from its TF chain;
    ``lock`` is the node's ingestion lock (the batch decoder feeds the same session from its
    own thread)."""
    s = mon.session
    spec = tf_state_spec(s)
    stream = TfStream(spec, f"session {s.name}: state {s.state_topic}")
    cls = message_class(TF_MESSAGE)
    transforms = MSG_TYPES[TF_MESSAGE].fields["transforms"]
    part = TF_FIELDS[spec.field]
    clock = node.get_clock()
    said = [""]     # the last problem or chain logged: each is said once
    arrived: list[tuple[float, float]] = []   # (newest stamp, receive time) per message
    last = [-np.inf]   # receive time of the last composition

    def tell(line: str, warn: bool) -> None:
        if line and line != said[0]:
            said[0] = line
            if warn:    # rclpy fixes the severity per call site: one call per level
                node.get_logger().warning(line)
            else:
                node.get_logger().info(line)

    def feed(static: bool) -> Any:
        def on_message(msg: Any) -> None:
            recv = clock.now().nanoseconds * 1e-9
            values = values_of(msg, transforms)
            if not stream.add_message(names_of(msg, TF_MESSAGE), values, static, recv):
                with lock:
                    mon.ingest("state", None, np.empty(0), recv, time.monotonic())  # counted
                return
            if not static:
                newest = float((values[0::9] + 1e-9 * values[1::9]).max())
                arrived.append((newest if newest > 0 else recv, recv))
            if recv - last[0] < COMPOSE_EVERY_S and stream.chain is not None:
                return
            last[0] = recv
            had_chain = stream.chain is not None
            t, pose = stream.poses()
            if stream.chain is not None and not had_chain:
                tell(f"session {s.name}: TF chain "
                     f"{', '.join(stream.chain.describe(stream.edges.static))}", False)
            tell(stream.problem, True)
            if not len(t):
                del arrived[:-64]   # what is still awaited is at most a few messages old
                return
            stamps, recvs = np.array(arrived).T
            at = np.minimum(np.searchsorted(stamps, t - 1e-6), len(recvs) - 1)
            del arrived[:max(int(at[-1]), 0)]
            wall = time.monotonic()
            with lock:
                for ti, r, row in zip(t, recvs[at], pose[:, part]):
                    mon.ingest("state", float(ti), row, float(r), wall)

        return on_message

    return [node.create_subscription(cls, TF_TOPIC, feed(False), input_qos(s.state_qos, depth)),
            node.create_subscription(cls, TF_STATIC_TOPIC, feed(True), STATIC_QOS)]
