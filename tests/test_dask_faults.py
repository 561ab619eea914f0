"""Faults on a Dask cluster, on a LocalCluster on 127.0.0.1 (2 worker processes
under nannies, 1 thread each):

* a worker process killed (SIGKILL) in the middle of a Monte Carlo study: the scheduler
  reruns its chunk elsewhere and the study's summary.csv is byte-identical to the
  inline run's (the cases are deterministic);
* a case that raises on a worker: that case is a TaskFailure (its row says why), the
  others complete;
* an interrupt of the client: its chunks stop on the workers within a second or so
  (they check their task's state between cases), not after the whole chunk.
"""

import os
import signal
import threading
import time

import pytest

distributed = pytest.importorskip("distributed")

from ccl_opt import executor  # noqa: E402
from ccl_opt.study.execution import interrupt  # noqa: E402
from ccl_opt.study.execution.parallel import Task, TaskFailure, run_tasks  # noqa: E402
from ccl_opt.study.execution.run import execute  # noqa: E402
from ccl_opt.study.schema.loader import load_study  # noqa: E402
from tests.survive_helpers import ROOT, mc_study  # noqa: E402


@pytest.fixture(scope="module")
def client():
    old = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = str(ROOT) + (os.pathsep + old if old else "")  # the workers import this tree
    cl = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None, silence_logs=50)
    c = distributed.Client(cl)
    try:
        yield c
    finally:
        c.close()
        cl.close()
        if old is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = old


def flaky(i):
    if i == 3:
        raise ValueError(f"case {i} is bad")
    return i + 100


def nap(s):
    time.sleep(s)
    return os.getpid()


@pytest.mark.slow  # fault injection on a cluster (9 s)
def test_a_worker_killed_mid_study_changes_no_row(client, tmp_path):
    # long enough (several seconds on 2 workers) that the kill lands mid-study
    p = mc_study(tmp_path, samples=1200, name="mck", chunk_size=20)
    inline = execute(load_study(p), tmp_path / "inline", workers=1).path
    pids = client.run(os.getpid)  # {worker address: pid}
    killed = []

    def killer():
        t0 = time.monotonic()
        while time.monotonic() - t0 < 60:
            busy = {w: ts for w, ts in client.processing().items() if ts}
            if busy and time.monotonic() - t0 > 0.5:
                w = sorted(busy)[0]
                os.kill(pids[w], signal.SIGKILL)
                killed.append((w, pids[w], list(busy[w])))
                return
            time.sleep(0.05)

    th = threading.Thread(target=killer, daemon=True)
    th.start()
    out = execute(load_study(p), tmp_path / "dask", scheduler=client).path
    th.join(5)
    assert killed, "no worker was busy to be killed"
    assert (out / "summary.csv").read_bytes() == (inline / "summary.csv").read_bytes()
    assert pids[killed[0][0]] not in client.run(os.getpid).values()  # that process is really gone


def test_a_case_that_raises_on_a_worker_fails_alone(client):
    res, info = run_tasks([Task(flaky, i) for i in range(8)], scheduler=client, chunk_size=3)
    assert info["backend"] == "dask"
    assert [r for i, r in enumerate(res) if i != 3] == [i + 100 for i in range(8) if i != 3]
    assert isinstance(res[3], TaskFailure) and res[3].line() == "case 3: ValueError: case 3 is bad"


def test_an_interrupted_client_stops_its_chunks_on_the_workers(client):
    def ring(signum, frame):
        interrupt._received = signum
        raise interrupt.Interrupted(signal.SIGINT)

    old = signal.signal(signal.SIGALRM, ring)
    signal.setitimer(signal.ITIMER_REAL, 2.0)
    try:
        with pytest.raises(KeyboardInterrupt):
            run_tasks([Task(nap, 0.1) for _ in range(400)], scheduler=client, chunk_size=200)  # 20 s per chunk
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
        interrupt.reset()
    t0 = time.monotonic()
    # both workers are free again (each had a 20 s chunk): two quick tasks finish at once
    futs = [client.submit(nap, 0.0, pure=False, workers=[w]) for w in client.scheduler_info()["workers"]]
    distributed.wait(futs, timeout=10)
    took = time.monotonic() - t0
    assert all(f.status == "finished" for f in futs)
    assert took < executor.CANCEL_POLL_S + 2.0, f"chunks kept running {took:.1f} s after the interrupt"
