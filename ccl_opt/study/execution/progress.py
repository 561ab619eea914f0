"""What a running study tells its user on stderr, by verbosity:

* ``quiet`` (``--quiet``): nothing but errors;
* ``normal``: on a terminal, a tqdm line: the cases of a many-case study (done/total,
  cases/s, ETA) or the IPOPT iterations of a ``size`` study (iteration, objective,
  constraint violation, refinement round). Off a terminal the many-case bars are silent
  and a ``size`` study writes one log line every :data:`LOG_EVERY_S` seconds;
* ``verbose`` (``--verbose``): as normal, plus one log line per finished chunk and per
  IPOPT iteration.

The sizing layer knows none of this: :func:`iteration_reporter` returns the plain
callable that :func:`ccl_opt.sizing.size_ccl` takes as ``progress``.
"""

from __future__ import annotations

import sys
import time
from typing import Any, Callable

QUIET, NORMAL, VERBOSE = -1, 0, 1
#: seconds between two iteration log lines of a ``size`` study off a terminal (normal verbosity)
LOG_EVERY_S = 10.0

_level = NORMAL


def set_verbosity(level: int) -> None:
    global _level
    _level = int(level)


def verbosity() -> int:
    return _level


def log(msg: str) -> None:
    """One line on stderr (not in quiet mode)."""
    if _level > QUIET:
        print(f"ccl-opt: {msg}", file=sys.stderr, flush=True)


def _on_terminal() -> bool:
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False


def _eta(seconds: float) -> str:
    if seconds != seconds or seconds == float("inf"):
        return "?"
    s = int(round(seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


class CaseProgress:
    """Progress of many cases: a tqdm bar (cases/s, ETA) and/or per-chunk log lines.

    ``progress``: None (a bar on a terminal), False (none), True (a bar anyway).
    ``initial``: cases already done (loaded from a checkpoint)."""

    def __init__(self, total: int, desc: str, progress: bool | None = None, initial: int = 0):
        self.total, self.desc, self.done, self.initial = total, desc, initial, initial
        self.chunks = 0
        self.t0 = time.perf_counter()
        show = _level > QUIET and progress is not False and (progress is True or _on_terminal())
        self.bar = None
        if show:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=total, initial=initial, desc=desc, unit=" cases", dynamic_ncols=True, leave=False,
                            file=sys.stderr, bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} "
                            "[{elapsed}<{remaining}, {rate_fmt}]")
        self.lines = _level >= VERBOSE and progress is not False
        if self.lines and initial:
            log(f"{desc}: {initial} of {total} cases from the checkpoint")

    def update(self, k: int) -> None:
        self.done += k
        self.chunks += 1
        if self.bar is not None:
            self.bar.update(k)
        if self.lines:
            el = time.perf_counter() - self.t0
            rate = (self.done - self.initial) / el if el > 0 else float("nan")
            eta = (self.total - self.done) / rate if rate and rate == rate else float("nan")
            log(f"{self.desc}: chunk {self.chunks} done, {self.done}/{self.total} cases, {rate:.3g} cases/s, "
                f"ETA {_eta(eta)}")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


class IterationProgress:
    """The ``progress`` callable of :func:`ccl_opt.sizing.size_ccl`: receives a dict
    (``iteration``, ``objective``, ``inf_pr`` the largest constraint violation, ``round``
    the refinement round, ``grid``/``nodes`` its parts, ``N``) per IPOPT iteration."""

    def __init__(self, desc: str, progress: bool | None = None):
        self.desc = desc
        self.bar = None
        self.count = 0
        self.last_log = time.perf_counter()
        self.enabled = _level > QUIET and progress is not False
        if self.enabled and (progress is True or _on_terminal()):
            from tqdm.auto import tqdm

            self.bar = tqdm(desc=desc, unit=" it", dynamic_ncols=True, leave=False, file=sys.stderr,
                            bar_format="{desc}: {n_fmt} IPOPT iterations [{elapsed}, {rate_fmt}] {postfix}")

    def __call__(self, info: dict[str, Any]) -> None:
        if not self.enabled:
            return
        if info.get("kind") == "stage":  # a stage of the sizing: its name, progress and time left
            text = stage_text(info)
            if self.bar is not None:
                self.bar.set_postfix_str(text, refresh=True)
            log(f"{self.desc}: {text}")
            self.last_log = time.perf_counter()
            return
        self.count += 1
        text = (f"IPOPT round {info.get('round', 0)} (N = {info.get('N', '?')}), iteration {info.get('iteration', '?')}, "
                f"objective {info.get('objective', float('nan')):.6g}, constraint violation "
                f"{info.get('inf_pr', float('nan')):.3g}")
        if self.bar is not None:
            self.bar.set_postfix_str(text, refresh=False)
            self.bar.update(1)
        now = time.perf_counter()
        if _level >= VERBOSE or (self.bar is None and now - self.last_log >= LOG_EVERY_S):
            self.last_log = now
            log(f"{self.desc}: {text}")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def stage_text(info: dict) -> str:
    """One line of a sizing stage: 'stage: detail, done of total, about T left'."""
    parts = [str(info.get("stage", "?"))]
    if info.get("detail"):
        parts[0] += f": {info['detail']}"
    if info.get("total"):
        parts.append(f"{info.get('done', 0)} of {info['total']}" + (f" {info['unit']}" if info.get("unit") else ""))
    eta = info.get("eta_s")
    if eta is not None and eta == eta:
        parts.append(f"about {format_duration(eta)} left")
    return ", ".join(parts)


def format_duration(s: float) -> str:
    s = max(0.0, float(s))
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.1f} h"


def ignore(info: dict) -> None:
    """A ``progress`` that shows nothing. Passed to every NLP solve of a study anyway:
    with a Python callback per IPOPT iteration a signal is raised within microseconds
    (without one CasADi swallows it inside IPOPT, which then returns a failed status
    after a warning). Module level, so it pickles to pool workers."""


def iteration_reporter(desc: str, progress: bool | None = None) -> Callable[[dict], None]:
    """An :class:`IterationProgress`, or :func:`ignore` when nothing would be shown."""
    p = IterationProgress(desc, progress)
    return p if p.enabled else ignore
