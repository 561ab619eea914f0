"""Signals during a study: SIGINT, SIGTERM and SIGHUP all interrupt it the same way.

Inside :func:`raise_on_signals` each of the three signals raises :class:`Interrupted`
(a ``KeyboardInterrupt``) in the main thread, so the code on the way out runs its
``finally`` blocks: the pool's worker processes are terminated
(:mod:`ccl_opt.study.execution.parallel`), Dask tasks cancelled, the temporary results
folder removed and the checkpoint kept (:mod:`ccl_opt.study.execution.checkpoint`).
Inside a pool loop (:func:`ccl_opt.processes.shielded`) the exception is not raised by
the handler but between two waits of the loop, where the pool's locks are free (raised
anywhere, it could leave one held, and the interpreter hang at exit). A second signal
during that clean-up is ignored (it takes at most a few seconds), so a double Ctrl-C
cannot leave workers behind.

Exit codes of ``ccl-opt`` (:data:`EXIT_CODES`): 128 + the signal number, as a shell
reports a process killed by it: 130 (SIGINT), 143 (SIGTERM), 129 (SIGHUP).

Worker processes of the local pool ignore SIGINT (a Ctrl-C on a terminal reaches the
whole process group; the parent stops them) and die with their parent (Linux
``PR_SET_PDEATHSIG``), so even a ``kill -9`` of ccl-opt does not leave them computing.
"""

from __future__ import annotations

import signal
from contextlib import contextmanager
from typing import Iterator

from ccl_opt.processes import EXIT_CODES, STOP_SIGNALS, defer, handling_stop_signals  # noqa: F401  (EXIT_CODES)

SIGNALS = STOP_SIGNALS

_received: int | None = None


class Interrupted(KeyboardInterrupt):
    """A study interrupted by a signal (``signum``)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name


def received() -> int | None:
    """The first signal received inside :func:`raise_on_signals`, or None."""
    return _received


def reset() -> None:
    global _received
    _received = None


def _handler(signum, frame):  # noqa: ARG001 - signal handler signature
    global _received
    if _received is not None:
        return  # already unwinding: let the clean-up finish
    _received = int(signum)
    exc = Interrupted(signum)
    if defer(exc):  # inside a pool loop: raised there between two waits (see ccl_opt.processes)
        return
    raise exc


@contextmanager
def raise_on_signals() -> Iterator[None]:
    """Turn SIGINT, SIGTERM and SIGHUP into :class:`Interrupted` (main thread only)."""
    reset()
    with handling_stop_signals(_handler):
        yield


def check() -> None:
    """Raise :class:`Interrupted` if a signal arrived (for code that swallowed it)."""
    if _received is not None:
        raise Interrupted(_received)


def worker_init() -> None:
    """Initializer of a pool worker process: ignore SIGINT (the parent decides), die
    with the parent (Linux), SIGTERM/SIGHUP at their defaults (terminate)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for name in ("SIGTERM", "SIGHUP"):
        s = getattr(signal, name, None)
        if s is not None:
            signal.signal(s, signal.SIG_DFL)
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        pass
