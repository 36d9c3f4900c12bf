"""The Ray engine: one task per input reads it into a shard that stays in the object store of
the node that read it; every statistics pass is a task on that shard, and only the small
results come back. The only module that imports ``ray``."""
from __future__ import annotations

import logging
import os
from collections.abc import Callable, Sequence
from typing import Any

from ..core.errors import ConfigError
from .local import worker_died
from .shards import LoadJob, ShardInfo, ShardLost, call, load_shard

__all__ = ["RayEngine"]


def _check_reachable(address: str) -> None:
    """A cluster address that nothing answers on fails at once (Ray itself would retry for
    minutes): HOST:PORT of the head's GCS, as `ray start --head` prints it."""
    import socket

    if address in ("auto", "local") or address.startswith("ray://"):
        return
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise ConfigError(f"--ray-address expects HOST:PORT (as `ray start --head` prints "
                          f"it), got {address!r}")
    try:
        with socket.create_connection((host, int(port)), timeout=3.0):
            pass
    except OSError as err:
        raise ConfigError(f"--ray-address {address}: nothing answers there "
                          f"({err.strerror or err}); start the head with `ray start --head "
                          f"--port {port}` or check the address") from err


class RayEngine:
    name = "ray"

    def __init__(self, workers: int = 1, address: str | None = None) -> None:
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        try:
            import ray
        except ImportError as err:
            raise ConfigError(f"--engine ray needs the ray extra ({err}): pip install "
                              f"'actsync_ros[ray]'") from err
        self._ray: Any = ray
        if address:
            _check_reachable(address)
        self._owned = False
        if not ray.is_initialized():
            kw: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                  "logging_level": logging.ERROR}
            try:
                if address:
                    ray.init(address=address, **kw)
                else:
                    ray.init(num_cpus=max(1, int(workers)), **kw)
            except (ConnectionError, RuntimeError, ValueError) as err:
                where = f"the Ray cluster at {address}" if address else "a local Ray runtime"
                raise ConfigError(f"could not start or reach {where}: "
                                  f"{(str(err).splitlines() or [type(err).__name__])[0]}"
                                  ) from err
            self._owned = True
        cpus = self._ray.cluster_resources().get("CPU", workers)
        self.workers = int(workers) if not address else int(cpus)
        self._load: Any = self._ray.remote(num_returns=2, max_retries=1)(load_shard)
        self._call: Any = self._ray.remote(max_retries=1)(call)
        self._lost = (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError,
                      ray.exceptions.ObjectLostError, ray.exceptions.OutOfMemoryError)

    def load(self, jobs: Sequence[LoadJob]) -> list[tuple[ShardInfo, Any]]:
        pairs = [self._load.remote(j) for j in jobs]
        out: list[tuple[ShardInfo, Any]] = []
        for j, (info_ref, shard_ref) in zip(jobs, pairs):
            try:
                info = self._ray.get(info_ref)
            except self._lost:
                out.append((worker_died(j), None))
                continue
            out.append((info, shard_ref if info.error is None else None))
        return out

    def run(self, handles: Sequence[Any], views: Sequence[tuple[int, ...] | None],
            fn: Callable[..., Any], args: Sequence[tuple[Any, ...]]) -> list[Any]:
        refs = [self._call.remote(h, v, fn, a) for h, v, a in zip(handles, views, args)]
        out = []
        for i, r in enumerate(refs):
            try:
                out.append(self._ray.get(r))
            except self._lost as err:
                raise ShardLost(i) from err
        return out

    def fetch(self, handles: Sequence[Any]) -> list[Any]:
        return list(self._ray.get(list(handles)))

    def close(self) -> None:
        if self._owned:
            self._ray.shutdown()
            self._owned = False
