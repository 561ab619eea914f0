"""Running many independent cases: in this process, on a local process pool, or on a
Dask distributed cluster, with the same results in the same order.

:func:`run_tasks` takes a list of :class:`Task` (a module-level function and its
picklable argument), groups them into chunks of consecutive tasks and runs each chunk in
one worker process. It returns the results in the order of the tasks, whatever the
backend, the number of workers or the chunk size. Every task is a deterministic
function of its argument (Monte Carlo samples are drawn before, in the calling process,
from the study's seed), so a study gives the same rows on every backend.

Backends:

* ``inline`` — one worker, or a single chunk: the tasks run in this process.
* ``process-pool`` — the default: ``concurrent.futures.ProcessPoolExecutor`` with
  ``workers`` processes (default: every core), started by ``forkserver`` (``spawn``
  where there is none), so no worker inherits threads of this process.
* ``dask`` — ``scheduler`` is the address of a Dask distributed scheduler
  (``tcp://HOST:PORT``); each chunk is one Dask task. The workers need ccl_opt (the
  same version), casadi and a C compiler, like this process; a worker whose ccl_opt or
  casadi version differs from this process's is refused with an error.

Compiled CasADi Functions are built once per worker process, not once per case: ccl_opt
caches them per process (``functools.lru_cache`` on the model, the integrator's chunked
stepper and the simulation's output Functions) and on disk (``~/.cache/ccl_opt``, the C
libraries, shared by the processes of one machine). A chunk runs inside one process, and
a worker process keeps its caches from chunk to chunk. Each chunk reports how many of
those Functions it had to build (``builds``), so meta.json shows that the building
happened once per process. Tasks of one process are serialized by a lock: CasADi's
buffer-API calls are not thread-safe, so a Dask worker started with several threads
runs its tasks one after another (start workers with ``--nthreads 1`` and one process
per core instead).
"""

from __future__ import annotations

import math
import os
import socket
import threading
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

from ccl_opt.processes import mp_context

#: Chunks per worker by default: small enough to balance, large enough to amortize.
CHUNKS_PER_WORKER = 8
#: Seconds to wait for a Dask scheduler before giving up.
CONNECT_TIMEOUT_S = 10

_LOCK = threading.Lock()


class ExecutionError(RuntimeError):
    """The cases could not be run where asked (no scheduler there, a worker with another
    ccl_opt version, a worker process that died). One line, naming the cause."""


@dataclass(frozen=True)
class Task:
    """One case: ``fn(arg)``; ``fn`` a module-level function, ``arg`` picklable."""

    fn: Callable[[Any], Any]
    arg: Any


@dataclass(frozen=True)
class TaskFailure:
    """A task that raised: its index, the exception's type and message, the traceback."""

    index: int
    error: str
    message: str
    traceback: str = field(repr=False, default="")

    def line(self) -> str:
        first = (self.message.splitlines() or [""])[0]
        return f"case {self.index}: {self.error}: {first}"


def default_workers() -> int:
    """Cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _expected_versions() -> dict:
    import casadi

    from ccl_opt._version import __version__

    return {"ccl_opt": __version__, "casadi": casadi.__version__}


def _cache_builds() -> int:
    """Compiled Functions built so far in this process (lru_cache misses of the
    per-process caches that hold them)."""
    from ccl_opt import integrator
    from ccl_opt import model
    from ccl_opt import simulation

    total = 0
    for f in (model.build_model, integrator.step_function, integrator.chunked_stepper, simulation._output_functions):
        info = getattr(f, "cache_info", None)
        if info is not None:
            total += info().misses
    return total


def _run_chunk(items: Sequence[tuple[int, Task]], expect: dict | None = None) -> dict:
    """Run consecutive tasks in this process (a worker); never raises for a task."""
    with _LOCK:
        if expect is not None:
            have = _expected_versions()
            if have != expect:
                raise ExecutionError(
                    f"worker {socket.gethostname()} pid {os.getpid()} runs "
                    + ", ".join(f"{k} {have[k]}" for k in have)
                    + "; this process runs " + ", ".join(f"{k} {expect[k]}" for k in expect)
                    + " (results would not be comparable; install the same versions on the workers)")
        b0 = _cache_builds()
        t0 = time.perf_counter()
        out = []
        for idx, task in items:
            try:
                out.append((idx, task.fn(task.arg)))
            except Exception as exc:  # a case that fails is a result, not a crash
                out.append((idx, TaskFailure(idx, type(exc).__name__, str(exc), traceback.format_exc())))
        return {"results": out, "pid": os.getpid(), "host": socket.gethostname(),
                "builds": _cache_builds() - b0, "busy_s": time.perf_counter() - t0}


def _chunks(n: int, size: int) -> list[range]:
    return [range(s, min(n, s + size)) for s in range(0, n, size)]


def _progress(total: int, desc: str, progress: bool | None):
    from tqdm.auto import tqdm

    # disable=None: tqdm switches itself off when stderr is not a terminal
    return tqdm(total=total, desc=desc, unit="case", disable=None if progress is None else not progress,
                dynamic_ncols=True, leave=False)


def _mp_context():
    return mp_context(["ccl_opt.study.execution.parallel", "ccl_opt.study.execution.cases"])


def run_tasks(
    tasks: Sequence[Task],
    *,
    scheduler: Any = None,
    workers: int | None = None,
    chunk_size: int | None = None,
    desc: str = "cases",
    progress: bool | None = None,
    force_pool: bool = False,
) -> tuple[list, dict]:
    """Run ``tasks`` and return (results in task order, execution info).

    Args:
        scheduler: a Dask scheduler address (``tcp://HOST:PORT``), a
            ``distributed.Client``, or None for the local pool.
        workers: local pool size (default: every core); ignored with a scheduler.
        chunk_size: tasks per chunk (default: about CHUNKS_PER_WORKER chunks per worker).
        progress: show a tqdm bar (None: only on a terminal).
        force_pool: use a process pool even for one worker (benchmarks).

    A task that raises gives a :class:`TaskFailure` in its place. Raises
    :class:`ExecutionError` when the backend itself fails.
    """
    tasks = list(tasks)
    n = len(tasks)
    t0 = time.perf_counter()
    info: dict = {"tasks": n}
    if n == 0:
        return [], dict(info, backend="inline", wall_s=0.0, processes=[])
    if scheduler is not None:
        results, ex = _run_dask(tasks, scheduler, chunk_size, desc, progress)
    else:
        w = default_workers() if workers is None else int(workers)
        size = chunk_size or max(1, math.ceil(n / (w * CHUNKS_PER_WORKER)))
        chunks = _chunks(n, size)
        if (w == 1 or len(chunks) == 1) and not force_pool:
            results, ex = _run_inline(tasks, chunks, desc, progress)
        else:
            results, ex = _run_pool(tasks, chunks, min(w, len(chunks)), desc, progress)
        ex["chunk_size"] = size
    info.update(ex)
    info["wall_s"] = time.perf_counter() - t0
    return results, info


def _summarize(reports: list[dict]) -> list[dict]:
    per: dict = {}
    for r in reports:
        key = (r["host"], r["pid"])
        d = per.setdefault(key, {"host": r["host"], "pid": r["pid"], "chunks": 0, "cases": 0, "builds": 0, "busy_s": 0.0})
        d["chunks"] += 1
        d["cases"] += len(r["results"])
        d["builds"] += r["builds"]
        d["busy_s"] += r["busy_s"]
    return sorted(per.values(), key=lambda d: (d["host"], d["pid"]))


def _collect(n: int, reports: list[dict]) -> list:
    results: list = [None] * n
    for r in reports:
        for idx, res in r["results"]:
            results[idx] = res
    return results


def _run_inline(tasks, chunks, desc, progress):
    reports = []
    with _progress(len(tasks), desc, progress) as bar:
        for ch in chunks:
            rep = _run_chunk([(i, tasks[i]) for i in ch])
            reports.append(rep)
            bar.update(len(ch))
    return _collect(len(tasks), reports), {"backend": "inline", "workers": 1, "chunks": len(chunks),
                                           "processes": _summarize(reports)}


def _run_pool(tasks, chunks, workers, desc, progress):
    from concurrent.futures.process import BrokenProcessPool

    reports = []
    ex = ProcessPoolExecutor(max_workers=workers, mp_context=_mp_context())
    try:
        with _progress(len(tasks), desc, progress) as bar:
            pending = {ex.submit(_run_chunk, [(i, tasks[i]) for i in ch]) for ch in chunks}
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in done:
                    rep = f.result()
                    reports.append(rep)
                    bar.update(len(rep["results"]))
    except BrokenProcessPool as exc:
        raise ExecutionError(f"a worker process of the local pool died ({exc}); rerun with --workers 1 to see "
                             "the case that kills it") from None
    except BaseException:
        ex.shutdown(wait=False, cancel_futures=True)
        raise
    ex.shutdown(wait=True)
    return _collect(len(tasks), reports), {"backend": "process-pool", "workers": workers, "chunks": len(chunks),
                                           "start_method": ex._mp_context.get_start_method(),
                                           "processes": _summarize(reports)}


def _client(scheduler):
    try:
        from distributed import Client
    except ImportError:  # pragma: no cover - dask[distributed] is a dependency
        raise ExecutionError("--scheduler needs dask[distributed]: pip install 'dask[distributed]'") from None
    if isinstance(scheduler, Client):
        return scheduler, False
    try:
        return Client(scheduler, timeout=CONNECT_TIMEOUT_S, set_as_default=False), True
    except (OSError, TimeoutError, ValueError) as exc:
        first = (str(exc).splitlines() or [""])[0]
        raise ExecutionError(f"scheduler = {scheduler!r}: cannot connect within {CONNECT_TIMEOUT_S} s ({first}); "
                             "expected the address of a running Dask scheduler, e.g. tcp://10.0.0.5:8786") from None


def _run_dask(tasks, scheduler, chunk_size, desc, progress):
    from distributed import as_completed

    client, own = _client(scheduler)
    try:
        winfo = client.scheduler_info().get("workers", {})
        nthreads = sum(int(w.get("nthreads", 1)) for w in winfo.values()) or 1
        size = chunk_size or max(1, math.ceil(len(tasks) / (nthreads * CHUNKS_PER_WORKER)))
        chunks = _chunks(len(tasks), size)
        expect = _expected_versions()
        futs = [client.submit(_run_chunk, [(i, tasks[i]) for i in ch], expect, pure=False) for ch in chunks]
        reports = []
        try:
            with _progress(len(tasks), desc, progress) as bar:
                for f in as_completed(futs, loop=client.loop):
                    rep = f.result()
                    reports.append(rep)
                    bar.update(len(rep["results"]))
        except ExecutionError:
            client.cancel(futs)
            raise
        except BaseException:
            client.cancel(futs)
            raise
        addr = getattr(client.scheduler, "address", None) or str(scheduler)
        return _collect(len(tasks), reports), {"backend": "dask", "scheduler": addr, "workers": len(winfo),
                                               "threads": nthreads, "chunks": len(chunks), "chunk_size": size,
                                               "processes": _summarize(reports)}
    finally:
        if own:
            client.close()
