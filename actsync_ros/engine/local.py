"""The local engine: this process, with an optional process pool that reads the inputs."""
from __future__ import annotations

import multiprocessing
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from ..core.corpus import Corpus
from .shards import LoadJob, ShardInfo, call, load_shard

__all__ = ["LocalEngine", "worker_died"]


def worker_died(job: LoadJob) -> ShardInfo:
    return ShardInfo(input=job.input, error=f"{job.input}: the worker reading it died twice "
                                            f"(a crash in a reader, or out of memory)",
                     error_kind="WorkerDied")


class LocalEngine:
    """Shards live in this process; ``workers`` > 1 reads the inputs in a process pool (a
    worker that dies is retried once, alone, then its input is a bad shard)."""

    name = "local"

    def __init__(self, workers: int = 1) -> None:
        self.workers = max(1, int(workers))

    def load(self, jobs: Sequence[LoadJob]) -> list[tuple[ShardInfo, Corpus | None]]:
        if self.workers == 1 or len(jobs) <= 1:
            return [load_shard(j) for j in jobs]
        # fork is quick; a process that already runs Ray's threads forks a clean server first
        ctx = multiprocessing.get_context("forkserver" if "ray" in sys.modules else "fork")
        out: list[tuple[ShardInfo, Corpus | None] | None] = [None] * len(jobs)
        with ProcessPoolExecutor(max_workers=min(self.workers, len(jobs)),
                                 mp_context=ctx) as pool:
            futures = [pool.submit(load_shard, j) for j in jobs]
            for i, f in enumerate(futures):
                try:
                    out[i] = f.result()
                except BrokenProcessPool:
                    out[i] = None
        for i, j in enumerate(jobs):
            if out[i] is None:  # its worker died (or the pool broke under it): once more
                try:
                    with ProcessPoolExecutor(max_workers=1, mp_context=ctx) as pool:
                        out[i] = pool.submit(load_shard, j).result()
                except BrokenProcessPool:
                    out[i] = (worker_died(j), None)
        return [x for x in out if x is not None]

    def run(self, handles: Sequence[Any], views: Sequence[tuple[int, ...] | None],
            fn: Callable[..., Any], args: Sequence[tuple[Any, ...]]) -> list[Any]:
        from threadpoolctl import threadpool_limits

        # the per-shift systems are tiny: BLAS threads only add contention (as core.audit)
        with threadpool_limits(limits=1, user_api="blas"):
            return [call(h, v, fn, a) for h, v, a in zip(handles, views, args)]

    def fetch(self, handles: Sequence[Any]) -> list[Corpus]:
        return list(handles)

    def close(self) -> None:
        pass
