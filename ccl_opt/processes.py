"""Worker processes for the many-case computations of every layer (the pool primitives of
:mod:`ccl_opt.executor`).

:func:`mp_context` is the multiprocessing context they all use: ``forkserver`` where
the platform has it (``spawn`` elsewhere), so no worker inherits the threads of the
calling process (CasADi, BLAS, Dask). :func:`stop_workers` stops a pool so that it
never leaves a worker behind: the pending work is cancelled and the workers are
terminated, then killed after a grace period. :func:`worker_start` (every worker's
initializer) ends a worker whose starting process died without stopping it.

**Signals and the pool's locks.** An exception raised by a signal handler lands at any
bytecode of the main thread. Inside ``concurrent.futures`` (``wait``, ``Future.result``,
``submit``) that can be between taking a future's lock and the ``with`` that releases it:
the lock stays held, the pool's manager thread blocks on it for ever when it cancels or
fails that future, and the interpreter hangs at exit joining that thread (seen in CI: a
study interrupted by SIGINT printed its message and never exited). So the pool loops of
:mod:`ccl_opt.executor` run :func:`shielded`: a
cooperating handler (:mod:`ccl_opt.study.execution.interrupt`) hands its exception to
:func:`defer` instead of raising it, and :func:`finished` raises it between two waits of
at most ``POLL_S``, where no lock is held. And :func:`stop_workers` closes this
process's copy of the result pipe's write end before it terminates the workers, so a
worker killed half-way through writing a result cannot leave the manager thread waiting
for the rest of it (the second way the same hang came about).

**A program read from standard input.** A forkserver or spawn worker starts by running
the calling program's main script again from its file (so that functions defined there
can be unpickled). A script given on standard input (``python - <<EOF``) has no file, and
every worker would die at start, the pool breaking with a bare ``BrokenProcessPool``.
:func:`mp_context` detects that program before any worker starts and raises
:class:`WorkerStartError`, one line with the way out: save the script to a file (its work
under ``if __name__ == "__main__":``, as multiprocessing needs), or use one worker. (Running the work in threads instead would not help: CasADi's calls are
serialized by a lock in each process, so threads would only hide a slower run.)
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import sys
import threading
from contextlib import contextmanager
from typing import Iterable, Iterator, Sequence

#: Seconds a worker gets to exit after terminate() before it is killed.
GRACE_S = 2.0
#: Longest wait of a pool loop between two looks at a deferred exception (s).
POLL_S = 0.05

_deferred: dict[int, list[BaseException]] = {}  # thread id -> exceptions handed over inside shielded()

#: the signals that stop a run (SIGINT, SIGTERM, SIGHUP where the platform has them)
STOP_SIGNALS = tuple(s for s in (getattr(signal, n, None) for n in ("SIGINT", "SIGTERM", "SIGHUP")) if s is not None)
#: exit code of ccl-opt per stop signal: 128 + signal number, as a shell reports a process killed by it
EXIT_CODES = {int(s): 128 + int(s) for s in STOP_SIGNALS}


@contextmanager
def handling_stop_signals(handler) -> Iterator[None]:
    """Inside: ``handler`` for every one of STOP_SIGNALS; the previous handlers restored on
    leaving. Off the main thread (where Python allows no handler) the signals are left alone."""
    old = {}
    try:
        for s in STOP_SIGNALS:
            old[s] = signal.signal(s, handler)
    except ValueError:  # not the main thread
        for s, h in old.items():
            signal.signal(s, h)
        old = {}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


@contextmanager
def shielded() -> Iterator[None]:
    """Inside: a signal handler that calls :func:`defer` does not raise in this thread;
    its exception is raised by :func:`raise_deferred` (called by :func:`finished` between
    waits), or on leaving the block normally. Nested blocks share the outer one."""
    tid = threading.get_ident()
    if tid in _deferred:
        yield
        return
    # Python's own Ctrl-C handler (an API user's session) is made to cooperate too
    swap = threading.current_thread() is threading.main_thread() and \
        signal.getsignal(signal.SIGINT) is signal.default_int_handler
    _deferred[tid] = []
    try:
        if swap:
            signal.signal(signal.SIGINT, _deferring_int_handler)
        yield
    finally:
        if swap:
            signal.signal(signal.SIGINT, signal.default_int_handler)
        pending = _deferred.pop(tid, [])
    if pending:
        raise pending[0]


def _deferring_int_handler(signum, frame):  # noqa: ARG001 - signal handler signature
    if not defer(KeyboardInterrupt()):
        raise KeyboardInterrupt


def defer(exc: BaseException) -> bool:
    """Called by a signal handler: keep ``exc`` for :func:`raise_deferred` and return True
    when the calling (main) thread is inside :func:`shielded`; else False (raise it now)."""
    box = _deferred.get(threading.get_ident())
    if box is None:
        return False
    box.append(exc)
    return True


def raise_deferred() -> None:
    """Raise the exception a handler deferred in this thread's :func:`shielded` block, if any."""
    box = _deferred.get(threading.get_ident())
    if box:
        raise box[0]


def finished(futures: Iterable) -> Iterator:
    """Yield ``futures`` as they finish (any order), waiting at most ``POLL_S`` at a time
    and calling :func:`raise_deferred` between waits; use it inside :func:`shielded`."""
    from concurrent.futures import FIRST_COMPLETED, wait

    pending = set(futures)
    while pending:
        done, pending = wait(pending, timeout=POLL_S, return_when=FIRST_COMPLETED)
        raise_deferred()
        yield from done


class WorkerStartError(RuntimeError):
    """Worker processes cannot start from this program (the message says why, and the way out)."""


def _main_script() -> str | None:
    """The path of the main script a worker process runs again (``python script.py``, or
    '<stdin>'); None for a program run with ``-m``, ``-c`` or interactively."""
    main = sys.modules.get("__main__")
    if main is None or getattr(main, "__spec__", None) is not None:
        return None
    return getattr(main, "__file__", None)


def check_main_importable() -> None:
    """Raise :class:`WorkerStartError` when a worker process could not run this
    program's main script again: it names a file that does not exist, as a script read
    from standard input does (``<stdin>``). A program run with ``-m``, ``-c`` or
    interactively is fine (its workers import the module by name, or nothing)."""
    path = _main_script()
    if path is None:
        return
    full = path if os.path.isabs(path) else os.path.join(mp.process.ORIGINAL_DIR or os.getcwd(), path)
    if not os.path.isfile(full):
        raise WorkerStartError(
            f"worker processes cannot start: each one runs this program's main script again, and {path!r} is no file "
            "(a script read from standard input, e.g. 'python - <<EOF'); save the script to a file, its work under "
            "'if __name__ == \"__main__\":', and run 'python script.py', or use one worker (workers=1)")


def main_script_hint() -> str:
    """The way out of a worker that died while it started, for a program run as a script
    (``python script.py``): each worker runs that script again, so a script whose calls
    into ccl_opt are not under ``if __name__ == "__main__":`` starts a pool inside every
    worker, which multiprocessing stops. "" for a program run with ``-m``, ``-c`` or
    interactively (its workers do not run it again)."""
    path = _main_script()
    if path is None:
        return ""
    return (f"; if {os.path.basename(path)!r} calls ccl_opt at its top level, put that under "
            "'if __name__ == \"__main__\":' (each worker process runs the script again)")


#: Seconds between two looks of a worker at the process that started its pool.
WATCH_S = 0.5


def _watch_parent(pid: int) -> None:  # pragma: no cover - runs in the worker
    import time

    while True:
        time.sleep(WATCH_S)
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            os._exit(1)
        except PermissionError:  # pid reused by another user's process: ours is gone
            os._exit(1)


def worker_start(parent_pid: int, init=None) -> None:
    """The initializer of every pool worker: a daemon thread ends the worker (and with the
    last one the forkserver) when the process that started the pool is gone, which a plain
    script killed by SIGTERM or SIGKILL leaves without stopping its pool; then ``init``."""
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True, name="ccl-opt-parent-watch").start()
    if init is not None:
        init()


def mp_context(preload: Sequence[str] = ()):
    """The start context: forkserver (with ``preload`` modules imported once in the
    server) where available, else spawn. Raises :class:`WorkerStartError` for a program
    whose workers could not start (:func:`check_main_importable`)."""
    check_main_importable()
    methods = mp.get_all_start_methods()
    ctx = mp.get_context("forkserver" if "forkserver" in methods else "spawn")
    if ctx.get_start_method() == "forkserver" and preload:
        ctx.set_forkserver_preload(list(preload))
    return ctx


def stop_workers(executor, grace_s: float = GRACE_S) -> None:
    """Cancel what is pending and stop every worker process of a ProcessPoolExecutor:
    terminate, then kill those still alive after ``grace_s``, and wait for them."""
    import time

    procs = list((getattr(executor, "_processes", None) or {}).values())
    results = getattr(executor, "_result_queue", None)  # shutdown() drops it
    executor.shutdown(wait=False, cancel_futures=True)
    # A worker terminated while it writes a result leaves half a message in the result
    # pipe; the manager thread then waits for the rest, and the interpreter for that thread
    # at exit. This process holds a copy of the pipe's write end (it never writes there):
    # closed, the pipe ends with the workers, and the manager's read fails instead (EOF).
    writer = getattr(results, "_writer", None)
    if writer is not None:
        try:
            writer.close()
        except OSError:
            pass
    for p in procs:
        try:
            p.terminate()
        except (OSError, ValueError, AttributeError):
            pass
    deadline = time.monotonic() + grace_s
    for p in procs:
        try:
            p.join(max(0.0, deadline - time.monotonic()))
            if p.is_alive():
                p.kill()
                p.join(1.0)
        except (OSError, ValueError, AssertionError, AttributeError):
            pass
