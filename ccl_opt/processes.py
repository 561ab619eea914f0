"""Worker processes for the many-case computations of every layer (a Monte Carlo of a
design in :mod:`ccl_opt.sizing`, the cases of a study in :mod:`ccl_opt.study`).

:func:`mp_context` is the multiprocessing context they all use: ``forkserver`` where
the platform has it (``spawn`` elsewhere), so no worker inherits the threads of the
calling process (CasADi, BLAS, Dask). :func:`process_map` is a process-pool ``map``
that never leaves a worker behind: on any exit from its ``with`` block, an exception or
an interrupt (KeyboardInterrupt, or SystemExit from a signal handler) included, the
pending work is cancelled and the workers are terminated, then killed after a grace
period.
"""

from __future__ import annotations

import multiprocessing as mp
from contextlib import contextmanager
from typing import Callable, Iterable, Iterator, Sequence

#: Seconds a worker gets to exit after terminate() before it is killed.
GRACE_S = 2.0


def mp_context(preload: Sequence[str] = ()):
    """The start context: forkserver (with ``preload`` modules imported once in the
    server) where available, else spawn."""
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
    executor.shutdown(wait=False, cancel_futures=True)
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


@contextmanager
def process_map(workers: int, preload: Sequence[str] = ()) -> Iterator[Callable[[Callable, Iterable], list]]:
    """``with process_map(2) as pmap: rows = pmap(fn, items)``: ``fn`` (a module-level
    function) over ``items`` on ``workers`` processes, results in order; the items are
    sent in chunks of about a quarter of an even share."""
    from concurrent.futures import ProcessPoolExecutor

    ex = ProcessPoolExecutor(max_workers=workers, mp_context=mp_context(preload))

    def pmap(fn: Callable, items: Iterable) -> list:
        items = list(items)
        return list(ex.map(fn, items, chunksize=max(1, len(items) // (4 * workers))))

    try:
        yield pmap
    except BaseException:
        stop_workers(ex)
        raise
    else:
        ex.shutdown(wait=True)
