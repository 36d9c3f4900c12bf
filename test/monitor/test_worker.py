"""The audit worker process: same outcomes as in-process, failures are loud, Ctrl-C is the
node's to handle, and the worker never outlives its pipe."""
from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from actsync_ros.monitor.session import run_audit
from actsync_ros.monitor.worker import AuditWorker, WorkerError

from .streams import session_monitor, teleop


def _job(seed: int, lead: int):  # type: ignore[no-untyped-def]
    mon = session_monitor()
    for e in teleop(seed, 10.0, lead=lead):
        mon.ingest(e.role, e.stamp, e.value, 0.0, 0.0)
    job = mon.snapshot()
    assert job is not None
    return job


@pytest.fixture(params=[True, False], ids=["shared_memory", "pickled"])
def worker(request):  # type: ignore[no-untyped-def]
    w = AuditWorker(shared_memory=request.param)
    yield w
    w.close()


def test_the_worker_gives_the_in_process_outcome(worker: AuditWorker) -> None:
    jobs = [_job(0, 2), _job(1, 0), _job(2, -1)]
    got = worker.run(jobs)
    got = worker.run(jobs)                      # the same memory, written again
    want = [run_audit(j) for j in jobs]
    for g, w in zip(got, want):
        assert g.report is not None and w.report is not None
        assert g.report.to_dict() == w.report.to_dict()
        assert (g.n_blocks, g.window_samples, g.extra) == (w.n_blocks, w.window_samples,
                                                           w.extra)
    assert [g.report.shift for g in got if g.report] == [-2, 0, 1]
    assert worker.run([]) == []


def test_a_batch_larger_than_the_shared_memory_grows_it() -> None:
    mon = session_monitor(max_rate_hz=10000.0)
    for e in teleop(0, 10.0, lead=2, state_per_step=400):   # state at 8 kHz
        mon.ingest(e.role, e.stamp, e.value, 0.0, 0.0)
    job = mon.snapshot()
    assert job is not None and job.t_state.nbytes + job.x_state.nbytes > 2_000_000
    w = AuditWorker()
    try:
        small = w.run([_job(1, 0)])
        big = w.run([job] * 5)                   # > 8 MB: the memory grows
        assert [o.report.shift for o in big if o.report] == [-2] * 5
        assert big[0].extra == run_audit(job).extra
        assert small[0].report is not None and small[0].report.shift == 0
    finally:
        w.close()


def test_a_bug_in_an_audit_stops_with_the_cause(worker: AuditWorker) -> None:
    job = _job(0, 2)
    broken = job._replace(x_state=job.x_state[:10])     # rows and stamps disagree
    with pytest.raises(WorkerError, match=r"the audit worker failed: \w+Error"):
        worker.run([broken])
    assert worker.run([job])[0].report is not None      # the worker itself carries on


def test_ctrl_c_reaches_the_node_not_the_worker(worker: AuditWorker) -> None:
    assert worker.pid is not None
    worker.run([_job(0, 2)])              # started and serving
    os.kill(worker.pid, signal.SIGINT)    # what a terminal's Ctrl-C sends the whole group
    time.sleep(0.3)
    assert worker.run([_job(0, 2)])[0].report is not None


def test_a_dead_worker_is_an_error_not_a_hang(worker: AuditWorker) -> None:
    assert worker.pid is not None
    os.kill(worker.pid, signal.SIGKILL)
    time.sleep(0.3)
    with pytest.raises(WorkerError, match=r"the audit worker process ended \(exit code -9\)"):
        worker.run([_job(0, 2)])


def test_the_worker_ends_when_the_node_goes_away() -> None:
    """The node killed outright: the worker sees its socket close and exits by itself."""
    import subprocess
    import sys

    code = ("import time; from actsync_ros.monitor.worker import AuditWorker; "
            "w = AuditWorker(); print(w.pid, flush=True); time.sleep(60)")
    node = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert node.stdout is not None
    pid = int(node.stdout.readline())
    node.kill()
    node.wait()
    for _ in range(100):
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        pytest.fail("the worker outlived its node")


def test_the_worker_ends_when_the_node_closes_it() -> None:
    w = AuditWorker()
    w.run([_job(0, 2)])
    proc = w._proc
    w.close()
    assert proc.returncode == 0
    assert np.isfinite(w.transfer_ms)


def test_a_callers_script_is_not_run_again_in_the_worker(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """No guard in the caller's script (as in many launch helpers), or a script from stdin:
    the worker is a fresh interpreter and never re-runs it."""
    import subprocess
    import sys

    script = tmp_path / "launch.py"
    script.write_text("from actsync_ros.monitor.worker import AuditWorker\n"
                      "print('started', flush=True)\n"
                      "w = AuditWorker(); w.run([]); w.close()\n")
    for args in ([str(script)], ["-"]):
        proc = subprocess.run([sys.executable, *args], capture_output=True, text=True,
                              input=script.read_text(), timeout=120)
        assert proc.returncode == 0, proc.stderr
        assert proc.stdout.splitlines() == ["started"]
