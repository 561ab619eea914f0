"""Running many independent cases: in this process, on a local process pool, or on a
Dask distributed cluster, with the same results in the same order. The one executor of
every layer: the studies' cases, every Monte Carlo of the project (robust sizing's
search, pretension and verification ones included).

:class:`Executor` takes lists of :class:`Task` (a module-level function and its
picklable argument), groups them into chunks of consecutive tasks and runs each chunk in
one worker process. It returns the results in the order of the tasks, whatever the
backend, the number of workers or the chunk size. Every task is a deterministic
function of its argument (Monte Carlo samples are drawn before, in the calling process,
from the seed), so a computation gives the same results on every backend. One executor
keeps its pool (or its Dask client) across calls: robust sizing's many Monte Carlos share
one set of workers.

Backends:

* ``inline`` — one worker, or a single chunk: the tasks run in this process.
* ``process-pool`` — the default: ``concurrent.futures.ProcessPoolExecutor`` with
  ``workers`` processes (default: every core), started by ``forkserver`` (``spawn``
  where there is none), so no worker inherits threads of this process.
* ``dask`` — ``scheduler`` is the address of a Dask distributed scheduler
  (``tcp://HOST:PORT``) or a ``distributed.Client``; each chunk is one Dask task. The
  workers need ccl_opt (the same version), casadi and a C compiler, like this process; a
  worker whose ccl_opt or casadi version differs from this process's is refused with an
  error. Inside a task on a Dask worker, :class:`ClusterMap` submits to the same cluster.

Compiled CasADi Functions are built once per worker process, not once per case: ccl_opt
caches them per process (``functools.lru_cache``) and on disk (the C libraries, shared by
the processes of one machine). A chunk runs inside one process, and a worker process
keeps its caches from chunk to chunk; each chunk reports how many of those Functions it
had to build (``builds``). Tasks of one process are serialized by a lock: CasADi's
buffer-API calls are not thread-safe, so a Dask worker started with several threads runs
its tasks one after another (start workers with ``--nthreads 1`` and one process per
core instead).

Interruption and faults:

* an exception in this process (a signal turned into one, see :mod:`ccl_opt.processes`)
  terminates the pool's worker processes (SIGTERM, then SIGKILL after
  :data:`STOP_TIMEOUT_S`); on Dask the futures are cancelled and a running chunk stops
  before its next case (it checks its task's state on the worker at most every
  :data:`CANCEL_POLL_S`);
* a Dask worker that dies mid-chunk: the scheduler reruns the chunk elsewhere
  (tasks are deterministic, so the results are the same);
* a case that raises is a :class:`TaskFailure` in its place; the other cases complete;
* ``checkpoint``: an object with ``done`` ({index: result}) and ``save(pairs)``: the cases
  in ``done`` are not run again, every finished chunk is saved.

Hooks, so that this core module knows no study: ``progress`` (a factory of the bar a run
advances), ``check`` (called after every case; a study passes its signal check, for a
signal a C library swallowed), ``worker_init`` (the pool workers' initializer).
"""

from __future__ import annotations

import math
import os
import socket
import threading
import time
import traceback
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Iterator, Sequence

from ccl_opt.processes import (POLL_S, finished, main_script_hint, mp_context, raise_deferred, shielded, stop_workers,
                               worker_start)

#: Chunks per worker by default: small enough to balance, large enough to amortize.
CHUNKS_PER_WORKER = 8
#: Smallest default chunk of tasks that a worker runs as one batch (``fn.batch``).
BATCH_CHUNK_MIN = 128
#: Seconds to wait for a Dask scheduler before giving up.
CONNECT_TIMEOUT_S = 10
#: Seconds a terminated pool worker gets before SIGKILL.
STOP_TIMEOUT_S = 2.0
#: Seconds between two checks of a Dask chunk for its cancellation.
CANCEL_POLL_S = 0.5
#: Times Dask reruns a chunk whose worker failed (died, lost, or raised outside a case).
DASK_RETRIES = 3
#: Modules a forkserver imports once for all its workers.
PRELOAD = ("ccl_opt.executor", "ccl_opt.sizing.tolerances")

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


def expected_versions() -> dict:
    """The versions a worker must run: this process's ccl_opt and casadi."""
    import casadi

    from ccl_opt._version import __version__

    return {"ccl_opt": __version__, "casadi": casadi.__version__}


def cache_builds() -> int:
    """Compiled Functions built so far in this process (lru_cache misses of the
    per-process caches that hold them)."""
    from ccl_opt import integrator, model
    from ccl_opt.simulation import kernels

    total = 0
    for f in (model.build_model, integrator.step_function, integrator.chunked_stepper, kernels.output_functions):
        info = getattr(f, "cache_info", None)
        if info is not None:
            total += info().misses
    return total


def run_chunk(items: Sequence[tuple[int, Task]], expect: dict | None = None, check: Callable | None = None) -> dict:
    """Run consecutive tasks in this process (a worker); never raises for a task.
    ``expect``: the versions this process must run (a Dask worker); ``check``: called
    after every case (it may raise to stop the chunk)."""
    check = check or (lambda: None)
    with _LOCK:
        if expect is not None:
            have = expected_versions()
            if have != expect:
                raise ExecutionError(
                    f"worker {socket.gethostname()} pid {os.getpid()} runs "
                    + ", ".join(f"{k} {have[k]}" for k in have)
                    + "; this process runs " + ", ".join(f"{k} {expect[k]}" for k in expect)
                    + " (results would not be comparable; install the same versions on the workers)")
        b0 = cache_builds()
        t0 = time.perf_counter()
        out = []
        cancelled = _dask_cancel_check() if expect is not None else None
        last = time.perf_counter()
        batched = _run_batched(items, check)
        for idx, task in items:
            if cancelled is not None and time.perf_counter() - last >= CANCEL_POLL_S:
                last = time.perf_counter()
                if cancelled():
                    break  # the client is gone or cancelled us: nobody reads the rest
            if batched.get(idx) is not None:
                out.append((idx, batched[idx]))
                continue
            try:
                out.append((idx, task.fn(task.arg)))
                check()  # a signal swallowed by a C library during the case (CasADi)
            except Exception as exc:  # a case that fails is a result, not a crash
                check()  # ... unless a signal arrived in this process meanwhile
                out.append((idx, TaskFailure(idx, type(exc).__name__, str(exc), traceback.format_exc())))
        return {"results": out, "pid": os.getpid(), "host": socket.gethostname(),
                "builds": cache_builds() - b0, "busy_s": time.perf_counter() - t0}


def _run_batched(items: Sequence[tuple[int, Task]], check: Callable) -> dict:
    """{index: result} of the tasks of a chunk whose function has a ``batch`` attribute
    (``fn.batch(list of args)`` -> a result or None per arg): consecutive tasks of one such
    function are handed to it together. A None, or a batch that raises, leaves the task to
    the one-by-one loop of :func:`run_chunk` (so a case that fails is a TaskFailure in its
    place, as ever). Results are those of ``fn`` on each arg (the batch's contract), so
    they do not depend on how the tasks are chunked."""
    out: dict = {}
    i = 0
    while i < len(items):
        fn = items[i][1].fn
        j = i + 1
        while j < len(items) and items[j][1].fn is fn:
            j += 1
        batch = getattr(fn, "batch", None)
        if batch is not None and j - i > 1:
            group = items[i:j]
            try:
                res = batch([t.arg for _, t in group])
                check()
            except Exception:  # noqa: BLE001 - the cases are run one by one instead
                check()
                res = [None] * len(group)
            out.update({idx: r for (idx, _), r in zip(group, res) if r is not None})
        i = j
    return out


def _dask_cancel_check():
    """On a Dask worker: a function telling whether this chunk's task was cancelled
    (released by the scheduler); None elsewhere."""
    try:
        from distributed import get_worker
        from distributed.worker import thread_state

        w = get_worker()
        key = getattr(thread_state, "key", None)
    except (ImportError, ValueError, AttributeError):
        return None
    if key is None:
        return None

    def cancelled() -> bool:
        try:
            ts = w.state.tasks.get(key)
        except AttributeError:  # another distributed version: never cancel
            return False
        return ts is None or ts.state in ("cancelled", "released", "forgotten")

    return cancelled


def _chunks(indices: Sequence[int], size: int) -> list[list[int]]:
    idx = list(indices)
    return [idx[s:s + size] for s in range(0, len(idx), size)]


def _default_size(tasks, todo: int, workers: int) -> int:
    """About CHUNKS_PER_WORKER chunks per worker; at least BATCH_CHUNK_MIN tasks per chunk
    when every task can be batched (fewer, larger chunks: the ensemble engine's blocks fill)."""
    size = max(1, math.ceil(todo / (workers * CHUNKS_PER_WORKER)))
    if tasks and all(getattr(t.fn, "batch", None) is not None for t in tasks):
        size = max(size, min(BATCH_CHUNK_MIN, math.ceil(todo / workers)))
    return size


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


def _finished(rep: dict, reports: list, bar, save) -> None:
    """Book a finished chunk: keep it, checkpoint it, advance the bar."""
    reports.append(rep)
    if save is not None:
        save(rep["results"])
    bar.update(len(rep["results"]))


def _stop_pool(ex: ProcessPoolExecutor) -> None:
    """Stop a pool now (:func:`ccl_opt.processes.stop_workers`, SIGKILL after STOP_TIMEOUT_S)."""
    stop_workers(ex, STOP_TIMEOUT_S)


class _NoBar:
    def update(self, k: int) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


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


def _is_killed_worker(exc: BaseException) -> bool:
    try:
        from distributed.scheduler import KilledWorker
    except ImportError:  # pragma: no cover
        return False
    return isinstance(exc, KilledWorker)


class Executor:
    """Runs lists of tasks (module docstring) on one backend, keeping its local pool or
    Dask client across calls; use it as a context manager (the pool is stopped on the way
    out, its workers terminated if an exception, an interrupt included, leaves the block).

    Args:
        scheduler: a Dask scheduler address (``tcp://HOST:PORT``), a
            ``distributed.Client``, or None for the local pool.
        workers: local pool size (default: every core); ignored with a scheduler.
        chunk_size: tasks per chunk (default: about CHUNKS_PER_WORKER chunks per worker).
        force_pool: use a process pool even for one worker (benchmarks).
        progress: ``progress(total, desc, initial)`` -> a context manager with
            ``update(k)`` (a bar); default none.
        check: called after every case (may raise to stop); pickled by reference.
        worker_init: the pool workers' initializer (module-level function).
        preload: modules a forkserver imports once for the pool's workers.
    """

    def __init__(self, scheduler: Any = None, workers: int | None = None, chunk_size: int | None = None, *,
                 force_pool: bool = False, progress: Callable | None = None, check: Callable | None = None,
                 worker_init: Callable | None = None, preload: Sequence[str] = PRELOAD):
        if workers is not None and not (isinstance(workers, int) and workers >= 1):
            raise ValueError(f"Executor: field 'workers' = {workers!r}; expected None or an integer >= 1")
        self.scheduler, self.chunk_size, self.force_pool = scheduler, chunk_size, force_pool
        self.workers = default_workers() if workers is None else int(workers)
        self.progress, self.check, self.worker_init, self.preload = progress, check, worker_init, tuple(preload)
        self._pool: ProcessPoolExecutor | None = None
        self._dask = None  # (client, own)

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, et, ev, tb) -> bool:
        self.close(error=et is not None)
        return False

    def close(self, error: bool = False) -> None:
        """Stop the pool (terminate its workers if ``error``, else let them finish) and
        close a Dask client this executor opened."""
        pool, self._pool = self._pool, None
        if pool is not None:
            if error:
                _stop_pool(pool)
            else:
                with shielded():  # joins the manager thread: a signal is raised after it
                    pool.shutdown(wait=True)
        dk, self._dask = self._dask, None
        if dk is not None and dk[1]:
            dk[0].close()

    # -- running --------------------------------------------------------------------------
    def run(self, tasks: Sequence[Task], *, desc: str = "cases", checkpoint: Any = None,
            chunk_size: int | None = None, progress: bool | None = None) -> tuple[list, dict]:
        """Run ``tasks`` and return (results in task order, execution info). A task that
        raises gives a :class:`TaskFailure` in its place. Raises :class:`ExecutionError`
        when the backend itself fails. ``checkpoint``: None, or an object with ``done``
        ({index: result} of the tasks finished earlier: not run again) and ``save(pairs)``
        (called with the (index, result) pairs of every finished chunk). ``progress``:
        handed to the bar factory (None: its default)."""
        tasks = list(tasks)
        n = len(tasks)
        t0 = time.perf_counter()
        info: dict = {"tasks": n}
        done = dict(getattr(checkpoint, "done", None) or {}) if checkpoint is not None else {}
        done = {i: r for i, r in done.items() if 0 <= i < n}
        todo = [i for i in range(n) if i not in done]
        save = getattr(checkpoint, "save", None)
        if done:
            info["from_checkpoint"] = len(done)
        if not todo:
            return _collect(n, [{"results": list(done.items())}]), dict(info, backend="checkpoint", wall_s=0.0,
                                                                        processes=[])
        size = chunk_size or self.chunk_size
        bar = (self.progress(n, desc, progress, len(done)) if self.progress is not None else _NoBar())
        if self.scheduler is not None:
            reports, ex = self._run_dask(tasks, todo, size, bar, save)
        else:
            size = size or _default_size(tasks, len(todo), self.workers)
            chunks = _chunks(todo, size)
            if (self.workers == 1 or len(chunks) == 1) and not self.force_pool:
                reports, ex = self._run_inline(tasks, chunks, bar, save)
            else:
                reports, ex = self._run_pool(tasks, chunks, bar, save)
            ex["chunk_size"] = size
        info.update(ex)
        info["processes"] = _summarize(reports)
        info["wall_s"] = time.perf_counter() - t0
        return _collect(n, reports + [{"results": list(done.items())}]), info

    def map(self, fn: Callable, items: Iterable) -> list:
        """``[fn(x) for x in items]`` on this executor (``fn`` module-level), results in
        order; a case that raises raises here (as ``RuntimeError`` with its traceback)."""
        res, _ = self.run([Task(fn, x) for x in items], desc=getattr(fn, "__name__", "cases"))
        for r in res:
            if isinstance(r, TaskFailure):
                raise RuntimeError(f"{r.line()}\n{r.traceback}")
        return res

    def _run_inline(self, tasks, chunks, bar, save):
        reports: list = []
        with bar:
            for ch in chunks:
                _finished(run_chunk([(i, tasks[i]) for i in ch], None, self.check), reports, bar, save)
        return reports, {"backend": "inline", "workers": 1, "chunks": len(chunks)}

    def _ensure_pool(self, workers: int) -> ProcessPoolExecutor:
        if self._pool is None:
            with shielded():
                self._pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp_context(self.preload),
                                                 initializer=worker_start, initargs=(os.getpid(), self.worker_init))
        return self._pool

    def _run_pool(self, tasks, chunks, bar, save):
        from concurrent.futures.process import BrokenProcessPool

        reports: list = []
        ex = self._ensure_pool(self.workers)
        try:
            # shielded: a signal is raised between two waits, never inside the pool's locks
            with bar, shielded():
                pending = [ex.submit(run_chunk, [(i, tasks[i]) for i in ch], None, self.check) for ch in chunks]
                for f in finished(pending):
                    _finished(f.result(), reports, bar, save)
        except BrokenProcessPool as exc:
            self._pool = None
            _stop_pool(ex)
            raise ExecutionError(f"a worker process of the local pool died ({exc}); rerun with --workers 1 to see "
                                 f"the case that kills it{main_script_hint()}") from None
        except BaseException:
            self._pool = None
            _stop_pool(ex)
            raise
        return reports, {"backend": "process-pool", "workers": min(self.workers, len(chunks)),
                         "chunks": len(chunks), "start_method": ex._mp_context.get_start_method()}

    def _run_dask(self, tasks, todo, chunk_size, bar, save):
        from distributed import as_completed

        if self._dask is None:
            self._dask = _client(self.scheduler)
        client = self._dask[0]
        futs: list = []
        try:
            winfo = client.scheduler_info().get("workers", {})
            nthreads = sum(int(w.get("nthreads", 1)) for w in winfo.values()) or 1
            size = chunk_size or _default_size(tasks, len(todo), nthreads)
            chunks = _chunks(todo, size)
            expect = expected_versions()
            # retries: a chunk whose worker died (or lost its connection) is run again elsewhere
            futs = [client.submit(run_chunk, [(i, tasks[i]) for i in ch], expect, self.check, pure=False,
                                  retries=DASK_RETRIES) for ch in chunks]
            reports: list = []
            ac = as_completed(futs, loop=client.loop)
            # shielded, as the local pool: a signal is raised between two polls, not inside a lock
            with bar, shielded():
                while not ac.is_empty():
                    for f in ac.next_batch(block=False):
                        _finished(f.result(), reports, bar, save)
                    raise_deferred()
                    if not ac.has_ready():
                        time.sleep(POLL_S)
            addr = getattr(client.scheduler, "address", None) or str(self.scheduler)
            return reports, {"backend": "dask", "scheduler": addr, "workers": len(winfo), "threads": nthreads,
                             "chunks": len(chunks), "chunk_size": size}
        except BaseException as exc:
            if futs:
                try:
                    client.cancel(futs)
                except Exception:  # noqa: BLE001 - the scheduler may be gone; nothing more to do
                    pass
            if _is_killed_worker(exc):
                raise ExecutionError(f"Dask gave up on a chunk whose workers died {DASK_RETRIES + 1} times ({exc}); "
                                     "a case may kill its worker: rerun with --workers 1 to see which") from None
            raise


def run_tasks(tasks: Sequence[Task], *, scheduler: Any = None, workers: int | None = None,
              chunk_size: int | None = None, desc: str = "cases", force_pool: bool = False, checkpoint: Any = None,
              progress: Callable | None = None, check: Callable | None = None, worker_init: Callable | None = None,
              preload: Sequence[str] = PRELOAD) -> tuple[list, dict]:
    """One :meth:`Executor.run` on a fresh executor (see :class:`Executor` for the arguments)."""
    with Executor(scheduler, workers, chunk_size, force_pool=force_pool, progress=progress, check=check,
                  worker_init=worker_init, preload=preload) as ex:
        return ex.run(tasks, desc=desc, checkpoint=checkpoint)


@contextmanager
def process_map(workers: int, preload: Sequence[str] = PRELOAD) -> Iterator[Callable[[Callable, Iterable], list]]:
    """``with process_map(2) as pmap: rows = pmap(fn, items)``: :meth:`Executor.map` on a
    local pool of ``workers`` processes that never outlives the block."""
    with Executor(workers=workers, force_pool=True, preload=preload) as ex:
        yield ex.map


@dataclass(frozen=True)
class ClusterMap:
    """A picklable ``map(fn, items)`` onto a Dask cluster: :meth:`Executor.map` there. Inside
    a task on a worker of that cluster it submits through ``distributed.worker_client`` (the
    task's thread leaves the worker's pool while it waits, so its own cases can run on that
    worker too, and the per-process lock of :func:`run_chunk` is handed over meanwhile)."""

    scheduler: str

    def __call__(self, fn: Callable, items: Iterable) -> list:
        items = list(items)
        try:
            from distributed import get_worker, worker_client

            get_worker()
        except (ImportError, ValueError):
            inside = False
        else:
            inside = True
        if not inside:
            return _cluster_executor(self.scheduler).map(fn, items)
        held = _LOCK.locked()
        if held:
            _LOCK.release()
        try:
            with worker_client() as client, Executor(client) as ex:
                return ex.map(fn, items)
        finally:
            if held:
                _LOCK.acquire()


_CLUSTERS: dict = {}


def _cluster_executor(scheduler: str) -> Executor:
    """One executor per scheduler address in a process (its client kept open)."""
    ex = _CLUSTERS.get(scheduler)
    if ex is None:
        ex = _CLUSTERS[scheduler] = Executor(scheduler)
    return ex


def cluster_map(scheduler: Any) -> ClusterMap | None:
    """A :class:`ClusterMap` onto a scheduler (an address or a ``distributed.Client``);
    None for None."""
    if scheduler is None:
        return None
    if not isinstance(scheduler, str):
        scheduler = scheduler.scheduler.address
    return ClusterMap(scheduler)

