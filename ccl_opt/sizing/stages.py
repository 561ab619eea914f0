"""Progress of a sizing's stages for ``SizingOptions.progress``: the stage, its detail,
what is done of what total and the time left, as ``{"kind": "stage", ...}`` events.

:class:`StageReporter` is also the ``progress`` factory of an
:class:`ccl_opt.executor.Executor`: the Monte Carlos of the current stage report their
finished tasks (a task: a batch of samples) through it (at most one event every
``EVERY_S`` seconds, and the last)."""

from __future__ import annotations

import time
from typing import Callable

#: least seconds between two events of one running stage
EVERY_S = 2.0


class StageReporter:
    def __init__(self, progress: Callable | None):
        self.progress = progress
        self.name, self.detail = "", ""

    @property
    def enabled(self) -> bool:
        return self.progress is not None

    def stage(self, name: str, detail: str = "", **info) -> None:
        """Announce a stage (and make it the one the executor's bars report to)."""
        self.name, self.detail = name, detail
        if self.progress is not None:
            self.progress({"kind": "stage", "stage": name, "detail": detail, **info})

    def __call__(self, total: int, desc: str = "", progress=None, initial: int = 0) -> "_Bar":
        return _Bar(self, int(total), int(initial))


class _Bar:
    """The executor's bar of one Monte Carlo: tasks done of total, time left."""

    def __init__(self, rep: StageReporter, total: int, initial: int):
        self.rep, self.total, self.done, self.start = rep, total, initial, initial
        self.t0 = self.last = time.perf_counter()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def update(self, k: int) -> None:
        self.done += int(k)
        now = time.perf_counter()
        if self.rep.progress is None or (now - self.last < EVERY_S and self.done < self.total):
            return
        self.last = now
        rate = (self.done - self.start) / max(now - self.t0, 1e-9)
        eta = (self.total - self.done) / rate if rate > 0 else float("nan")
        self.rep.progress({"kind": "stage", "stage": self.rep.name, "detail": self.rep.detail, "done": self.done,
                           "total": self.total, "unit": "tasks", "eta_s": eta})
