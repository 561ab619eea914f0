"""The studies' cases on the one executor of the project (:mod:`ccl_opt.executor`: in this
process, on a local process pool, or on a Dask distributed cluster, with the same results
in the same order), with what a study adds: its progress bar
(:mod:`ccl_opt.study.execution.progress`), its signal check after every case and the pool
workers' initializer (:mod:`ccl_opt.study.execution.interrupt`: workers ignore SIGINT and
die with their parent).

:func:`run_tasks` runs one list of tasks; :func:`study_executor` gives the executor a
study hands to the sizing layer (robust sizing's Monte Carlos run there).
"""

from __future__ import annotations

from typing import Any, Sequence

from ccl_opt.executor import (BATCH_CHUNK_MIN, CANCEL_POLL_S, CHUNKS_PER_WORKER, CONNECT_TIMEOUT_S,  # noqa: F401
                              DASK_RETRIES, STOP_TIMEOUT_S, ExecutionError, Executor, Task, TaskFailure,
                              cache_builds, default_workers, expected_versions)
from ccl_opt.study.execution import interrupt
from ccl_opt.study.execution.progress import CaseProgress

#: modules a forkserver imports once for the study's pool workers
PRELOAD = ("ccl_opt.executor", "ccl_opt.study.execution.cases", "ccl_opt.study.execution.interrupt",
           "ccl_opt.sizing.tolerances")


def study_executor(scheduler: Any = None, workers: int | None = None, chunk_size: int | None = None,
                   force_pool: bool = False) -> Executor:
    """The executor of a study: the study's progress bar, signal check and pool workers."""
    return Executor(scheduler, workers, chunk_size, force_pool=force_pool, progress=CaseProgress,
                    check=interrupt.check, worker_init=interrupt.worker_init, preload=PRELOAD)


def run_tasks(tasks: Sequence[Task], *, scheduler: Any = None, workers: int | None = None,
              chunk_size: int | None = None, desc: str = "cases", progress: bool | None = None,
              force_pool: bool = False, checkpoint: Any = None) -> tuple[list, dict]:
    """Run ``tasks`` and return (results in task order, execution info), see
    :meth:`ccl_opt.executor.Executor.run`. ``progress``: show a bar (None: only on a
    terminal; see :mod:`ccl_opt.study.execution.progress`); ``checkpoint``: e.g. a
    :class:`ccl_opt.study.execution.checkpoint.Stage`."""
    with study_executor(scheduler, workers, chunk_size, force_pool) as ex:
        return ex.run(tasks, desc=desc, checkpoint=checkpoint, progress=progress)
