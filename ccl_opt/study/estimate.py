"""The run time of a size study before it runs (``ccl-opt validate``), from the project's
own measured runs.

The costs (``estimate_costs.json``, written by ``benchmarks/estimate_calibration.py``
from the committed results, 2 cores) are per number of CCLs m: the nominal global sizing
of a paper array, what robust sizing adds before its verification, and one verification
sample. An array with hinge locks multiplies each by the locked wing's measured factor
(nominal sizing, robust stages, one sample: results/size_locked_wing and
results/robust_locked_wing against the paper array with as many CCLs); the verification
scales with its sample count (which the failure target sets);
the whole with 2 / workers. Between the measured m the costs are interpolated in log-log,
outside extrapolated with the end slope. Machines vary 1.5-2.5x from day to day, so the
estimate is a range: half to twice the central value.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

COSTS_FILE = Path(__file__).with_name("estimate_costs.json")
#: the printed range around the central estimate (a factor each way)
SPREAD = 2.0


def _costs() -> dict:
    return json.loads(COSTS_FILE.read_text(encoding="utf-8"))


def _at(table: dict, m: int) -> float:
    """table {m: seconds} at m: log-log interpolation, end slopes outside."""
    xs = sorted(int(k) for k in table)
    ys = [math.log(float(table[str(x)])) for x in xs]
    lx = [math.log(x) for x in xs]
    t = math.log(max(m, 1))
    if t <= lx[0]:
        i = 0
    elif t >= lx[-1]:
        i = len(xs) - 2
    else:
        i = max(j for j in range(len(xs) - 1) if lx[j] <= t)
    slope = (ys[i + 1] - ys[i]) / (lx[i + 1] - lx[i])
    return math.exp(ys[i] + slope * (t - lx[i]))


def size_estimate(array, *, robust: bool, verification_samples: int | None, workers: int,
                  resizes: int = 1) -> dict:
    """Estimated wall time (s) of sizing ``array`` (an :class:`ccl_opt.array.Array`):
    {"low_s", "mid_s", "high_s", "parts": {stage: s}}. ``resizes``: how many robust
    designs the study sizes (1 + its tolerance prices)."""
    c = _costs()
    m = array.n - 1
    locks = any(h.latch_lock for h in array.hinges)
    f_lock, f_rob, f_mc = ((float(c["locks_factor"]), float(c["robust_locks_factor"]), float(c["mc_locks_factor"]))
                           if locks else (1.0, 1.0, 1.0))
    scale = float(c["workers"]) / max(1, int(workers))
    parts = {"nominal sizing": _at(c["nominal_s"], m) * f_lock * scale}
    if robust:
        parts["robust stages"] = _at(c["robust_core_s"], m) * f_rob * scale * resizes
        parts["verification Monte Carlo"] = (_at(c["mc_sample_s"], m) * f_mc * int(verification_samples or 0) * scale
                                             * resizes)
    mid = sum(parts.values())
    return {"low_s": mid / SPREAD, "mid_s": mid, "high_s": mid * SPREAD, "parts": parts, "locks": locks}


def _duration(s: float) -> str:
    return f"{s:.0f} s" if s < 90 else f"{s / 60:.0f} min" if s < 5400 else f"{s / 3600:.1f} h"


def study_estimate(study) -> dict:
    """:func:`size_estimate` of a size study: its array, its verification sample count (the
    default one for its failure target), its workers, and one robust design plus one per
    tolerance price (the listed items, or TOP_ITEMS and the pulley bound with ``true``)."""
    from ccl_opt.sizing.decisions import TOP_ITEMS
    from ccl_opt.sizing.options import DEFAULT_VERIFICATION_FAILURES
    from ccl_opt.sizing.tolerances import samples_for_failures

    arr, _ = study.array.build()
    robust = study.tolerances is not None
    v, prices = None, 0
    if robust:
        v = study.verification_samples or samples_for_failures(study.max_failure_probability,
                                                               DEFAULT_VERIFICATION_FAILURES)
        tp = study.tolerance_prices
        prices = 0 if not tp else (len(tp) if isinstance(tp, (list, tuple)) else TOP_ITEMS + 1)
    return size_estimate(arr, robust=robust, verification_samples=v, workers=study.worker_count(),
                         resizes=1 + prices)


def describe(study) -> str | None:
    """One line for ``ccl-opt validate``: the estimate of a size study, or None for
    another kind."""
    if study.kind != "size":
        return None
    robust = study.tolerances is not None
    w = study.worker_count()
    e = study_estimate(study)
    what = ", ".join(f"{k} {_duration(s)}" for k, s in e["parts"].items())
    extra = "; the worst-case search is not in it" if robust and study.worst_case else ""
    return (f"estimated run time {_duration(e['low_s'])} to {_duration(e['high_s'])} on {w} worker(s) ({what}; "
            f"{'with hinge locks, ' if e['locks'] else ''}from the project's measured runs{extra})")
