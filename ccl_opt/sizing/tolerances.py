"""The one tolerance model of ccl_opt: manufacturing spreads of the hardware, their seeded
samples, their application to an array, and Monte Carlo of a design under them.

Used by the ``montecarlo`` study kind (:mod:`ccl_opt.runners` delegates to this module)
and by robust sizing (:mod:`ccl_opt.sizing.robust`). Sizing layer: imports only core modules.

Sampling (:func:`sample_factors`): every body's mass and inertia, every hinge spring (rate
and residual torque together), every CCL's stiffness and pretension get their own factor
1 + tol * z. z is standard normal truncated at +-truncate_sigma (inverse CDF of a uniform)
or uniform in [-1, 1]. The uniforms come from ``numpy.random.default_rng(seed)`` as one
(samples x factors) array, row by row, factors in the order of :func:`factor_names`
(every factor is drawn even when its tolerance is 0), so sample i is the same for any
number of samples > i and any tolerances.

Pretension loss (:func:`perturb`): the installed pretension of sample j is
T0_i * f_T0_i * (1 - pretension_loss), e.g. creep or relaxation after installation.

Confidence bounds. :func:`clopper_pearson` is the exact two-sided interval (the study
reports it at 95 %). Acceptance of a design against a failure probability p_max uses the
exact *one-sided* upper bound at 95 % (:func:`cp_upper`, equal to the upper end of the
two-sided 90 % interval): a design with k failures in n samples is shown to have
P(failure) <= p_max at 95 % confidence if cp_upper(k, n) <= p_max. With zero failures
that needs n >= ln(0.05) / ln(1 - p_max) samples (:func:`samples_needed`: 1109 at
p_max = 0.27 %, the 3-sigma two-sided normal tail).
"""

from __future__ import annotations

import math
from contextlib import ExitStack
import time
from dataclasses import dataclass, field, replace
from typing import Callable, Iterable, Literal

import numpy as np
import pandas as pd

from ccl_opt.array import Array

#: field names of the tolerances, in draw order of their factors
FIELDS = ("mass", "inertia", "spring", "cable_stiffness", "pretension")


@dataclass(frozen=True)
class Tolerances:
    """Relative tolerances, one independent factor per item (body, hinge, CCL). With
    ``distribution="normal"`` a tolerance is one standard deviation (truncated at
    ``truncate_sigma``); with ``"uniform"`` the half-width. 0 holds the item at nominal.
    Validated on construction (ValueError naming the field, its value and the range)."""

    mass: float = 0.0
    inertia: float = 0.0
    spring: float = 0.0
    cable_stiffness: float = 0.0
    pretension: float = 0.0
    distribution: Literal["normal", "uniform"] = "normal"
    truncate_sigma: float = 3.0

    def __post_init__(self) -> None:
        if self.distribution not in ("normal", "uniform"):
            raise ValueError(f"tolerances.distribution = {self.distribution!r}: expected 'normal' or 'uniform'")
        ts = self.truncate_sigma
        if not (isinstance(ts, (int, float)) and math.isfinite(ts) and 0 < ts <= 10):
            raise ValueError(f"tolerances.truncate_sigma = {ts!r}: expected 0 < value <= 10")
        reach = self.reach
        for name in FIELDS:
            tol = getattr(self, name)
            if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol >= 0):
                raise ValueError(f"tolerances.{name} = {tol!r}: expected a finite fraction >= 0")
            if tol * reach >= 1.0:
                raise ValueError(f"tolerances.{name} = {tol!r}: expected tolerance * {reach:g} < 1 ({self.distribution} "
                                 f"factors reach 1 -+ {reach:g} x tolerance, and a factor must stay > 0)")

    @property
    def reach(self) -> float:
        """Largest |z| of a factor 1 + tol z."""
        return float(self.truncate_sigma) if self.distribution == "normal" else 1.0

    def factor_cdf(self, field_name: str, q) -> np.ndarray:
        """P(factor <= q) for the factor 1 + tol z of ``field_name`` (z standard normal
        truncated at +-truncate_sigma, or uniform on [-1, 1]), as the samples are drawn
        (:func:`sample_factors`). A zero tolerance is a step at 1."""
        from scipy.special import ndtr

        tol = getattr(self, field_name)
        q = np.asarray(q, dtype=float)
        if tol == 0:
            return (q >= 1.0).astype(float)
        z = (q - 1.0) / tol
        if self.distribution == "normal":
            c = self.truncate_sigma
            lo, hi = ndtr(-c), ndtr(c)
            return np.clip((ndtr(np.clip(z, -c, c)) - lo) / (hi - lo), 0.0, 1.0)
        return np.clip((z + 1.0) / 2.0, 0.0, 1.0)

    def vector(self, n: int) -> np.ndarray:
        """Tolerance of every factor, in the order of :func:`factor_names`."""
        m = n - 1
        return np.array([self.mass] * n + [self.inertia] * n + [self.spring] * n
                        + [self.cable_stiffness] * m + [self.pretension] * m, dtype=float)


def factor_names(n: int) -> list[str]:
    """Monte Carlo factors in draw order."""
    m = n - 1
    return ([f"f_mass_body{i + 1}" for i in range(n)] + [f"f_inertia_body{i + 1}" for i in range(n)]
            + [f"f_spring_hinge{i + 1}" for i in range(n)] + [f"f_k_ccl{i + 1}" for i in range(m)]
            + [f"f_T0_ccl{i + 1}" for i in range(m)])


def sample_factors(tol: Tolerances, n: int, samples: int, seed: int) -> pd.DataFrame:
    """(samples x factors) multiplicative factors, see the module docstring."""
    from scipy.special import ndtr, ndtri

    if not isinstance(tol, Tolerances):
        raise ValueError(f"sample_factors: field 'tol' = {tol!r}; expected a Tolerances")
    if not (isinstance(samples, (int, np.integer)) and samples >= 0):
        raise ValueError(f"sample_factors: field 'samples' = {samples!r}; expected an integer >= 0")
    names = factor_names(n)
    u = np.random.default_rng(seed).random((samples, len(names)))
    if tol.distribution == "normal":
        c = tol.truncate_sigma
        lo, hi = ndtr(-c), ndtr(c)
        z = ndtri(lo + u * (hi - lo))
    else:
        z = 2.0 * u - 1.0
    return pd.DataFrame(1.0 + tol.vector(n) * z, columns=names)


def check_pretension_loss(loss: float, where: str = "size_ccl") -> float:
    if not (isinstance(loss, (int, float)) and math.isfinite(loss) and 0 <= loss < 1):
        raise ValueError(f"{where}: field 'pretension_loss' = {loss!r}; expected 0 <= value < 1")
    return float(loss)


def perturb(array: Array, f: dict, pretension_loss: float = 0.0) -> Array:
    """``array`` with one sample's factors ``f`` (a row of :func:`sample_factors`)
    applied; the installed pretension is T0 * f_T0 * (1 - pretension_loss)."""
    check_pretension_loss(pretension_loss, "perturb")
    n = array.n
    keep = 1.0 - pretension_loss
    bodies = tuple(replace(b, mass_kg=b.mass_kg * f[f"f_mass_body{i + 1}"], inertia_kgm2=b.inertia_kgm2 * f[f"f_inertia_body{i + 1}"])
                   for i, b in enumerate(array.bodies))
    hinges = tuple(replace(h, stiffness_Nm_per_rad=h.stiffness_Nm_per_rad * f[f"f_spring_hinge{i + 1}"],
                           residual_torque_Nm=h.residual_torque_Nm * f[f"f_spring_hinge{i + 1}"])
                   for i, h in enumerate(array.hinges))
    if pretension_loss == 0.0:  # bit for bit the study's historical arithmetic
        ccls = tuple(replace(c, stiffness_N_per_m=c.stiffness_N_per_m * f[f"f_k_ccl{i + 1}"],
                             pretension_N=c.pretension_N * f[f"f_T0_ccl{i + 1}"]) for i, c in enumerate(array.ccls))
    else:
        ccls = tuple(replace(c, stiffness_N_per_m=c.stiffness_N_per_m * f[f"f_k_ccl{i + 1}"],
                             pretension_N=c.pretension_N * f[f"f_T0_ccl{i + 1}"] * keep) for i, c in enumerate(array.ccls))
    assert len(bodies) == n
    return replace(array, bodies=bodies, hinges=hinges, ccls=ccls)  # every other field kept (friction width ...)


def clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Exact two-sided confidence interval of a binomial proportion k/n."""
    from scipy.stats import beta

    a = 1.0 - level
    lo = 0.0 if k == 0 else float(beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1 - a / 2, k + 1, n - k))
    return lo, hi


def cp_upper(k: int, n: int, level: float = 0.95) -> float:
    """Exact one-sided upper confidence bound of a binomial proportion k/n at ``level``."""
    from scipy.stats import beta

    if n <= 0:
        return 1.0
    return 1.0 if k >= n else float(beta.ppf(level, k + 1, n - k))


def _check_probability(p: float, field_name: str, where: str) -> float:
    if not (isinstance(p, (int, float)) and math.isfinite(p) and 0 < p < 1):
        raise ValueError(f"{where}: field '{field_name}' = {p!r}; expected 0 < value < 1")
    return float(p)


def samples_needed(p_max: float, level: float = 0.95) -> int:
    """Smallest sample count whose zero-failure one-sided upper Clopper-Pearson bound at
    ``level`` is <= p_max: 1 - (1 - level)^(1/n) <= p_max."""
    _check_probability(p_max, "max_failure_probability", "samples_needed")
    _check_probability(level, "level", "samples_needed")
    n = max(1, int(math.ceil(math.log(1.0 - level) / math.log1p(-p_max))))
    while cp_upper(0, n, level) > p_max:  # guard the rounding of the closed form
        n += 1
    while n > 1 and cp_upper(0, n - 1, level) <= p_max:
        n -= 1
    return n


def samples_for_failures(p_max: float, failures: int, level: float = 0.95) -> int:
    """Smallest sample count n whose one-sided upper Clopper-Pearson bound at ``level``
    with ``failures`` failures is still <= p_max (``failures = 0``: :func:`samples_needed`).
    A verification with this many samples accepts a design with up to ``failures``
    failures, so a design whose true failure probability is well below p_max passes with
    high probability instead of needing zero failures."""
    n = samples_needed(p_max, level)
    if failures <= 0:
        return n
    lo, hi = n, max(2 * n, int(4 * (failures + 3) / p_max))
    while cp_upper(failures, hi, level) > p_max:
        hi *= 2
    while lo < hi:  # cp_upper(k, n) decreases in n
        mid = (lo + hi) // 2
        if cp_upper(failures, mid, level) <= p_max:
            hi = mid
        else:
            lo = mid + 1
    return lo


def allowed_failures(p_max: float, n: int, level: float = 0.95) -> int:
    """Largest failure count k with cp_upper(k, n) <= p_max (-1 if even 0 is too many)."""
    k = -1
    while cp_upper(k + 1, n, level) <= p_max:
        k += 1
    return k


# -- Monte Carlo of a design -----------------------------------------------------------
#: samples per saved chunk of a checkpointed Monte Carlo (``monte_carlo(store=...)``)
STORE_CHUNK = 256

#: samples per task of the ensemble engine (a pool spreads the tasks over its workers)
ENSEMBLE_TASK = 64


def _row_of(arr: Array, max_async_deg: float, latched: bool, t_deploy: float, dF, asy) -> dict:
    """A Monte Carlo row (the columns of :func:`evaluate_sample`)."""
    row: dict = {"latched": bool(latched), "t_deploy_s": float(t_deploy)}
    for i, c in enumerate(arr.ccls):
        j = i + 1
        row[f"max_abs_dF_ccl{j}_N"] = float(dF[i])
        row[f"T0_installed_ccl{j}_N"] = c.pretension_N
        row[f"max_abs_async_ccl{j}_deg"] = float(asy[i])
        row[f"slack_ccl{j}"] = bool(dF[i] > c.pretension_N)
        row[f"async_ccl{j}"] = bool(asy[i] > max_async_deg)
    row["error"] = ""
    return row


def _with_flags(row: dict, m: int) -> dict:
    """``row`` with its summary flags: slack, async (any CCL) and any_failure."""
    row["slack"] = any(row[f"slack_ccl{j}"] for j in range(1, m + 1))
    row["async"] = any(row[f"async_ccl{j}"] for j in range(1, m + 1))
    row["any_failure"] = bool(row["slack"] or row["async"] or not row["latched"] or row["error"] != "")
    return row


def evaluate_ensemble(arg: tuple) -> list[dict]:
    """Many samples of one design at once, ``arg = (array, list of factor dicts,
    pretension_loss, max_async_deg, cable_law)``, by the ensemble engine
    (:func:`ccl_opt.simulation.ensemble.simulate_rows`: simulate's step rule per sample,
    its rows to rounding). A sample the engine hands back (a strand going slack under the
    tension-only law, a latch stop or lock reached before hinge 1 latches, a non-finite
    state, no latch) is run by :func:`evaluate_sample` instead, so every row is
    simulate's. Column ``engine``: ``ensemble`` or ``simulate``."""
    from ccl_opt.simulation.ensemble import simulate_rows

    array, factors, loss, max_async_deg, cable_law = arg
    arrs = [perturb(array, f, loss) for f in factors]
    try:
        rows_e = simulate_rows(arrs, cable_law=cable_law)
    except (FloatingPointError, ValueError):
        rows_e = [None] * len(arrs)
    rows = []
    m = array.n - 1
    for arr, f, s in zip(arrs, factors, rows_e):
        if s is None:
            row = evaluate_sample((array, f, loss, max_async_deg, None, cable_law))
            row["engine"] = "simulate"
        else:
            row = _with_flags(_row_of(arr, max_async_deg, s["latched"], s["t_deploy_s"],
                                      [s[f"max_abs_dF_ccl{i + 1}_N"] for i in range(m)],
                                      [s[f"max_abs_async_ccl{i + 1}_deg"] for i in range(m)]), m)
            row["engine"] = "ensemble"
        rows.append(row)
    return rows


def evaluate_sample(arg: tuple) -> dict:
    """One sample: ``arg = (array, factors dict, pretension_loss, max_async_deg, dt_s[, cable_law])``.
    Simulated by :func:`ccl_opt.simulation.simulate`; a failed simulation is a row with
    ``error`` set (counted as a failure), never an exception."""
    from ccl_opt.simulation import simulate

    array, f, loss, max_async_deg, dt_s = arg[:5]
    cable_law = arg[5] if len(arg) > 5 else "tension_only"
    m = array.n - 1
    row: dict = {}
    try:
        arr = perturb(array, f, loss)
        dep = simulate(arr, dt_s=dt_s, cable_law=cable_law)
        s = dep.row()
        row = _row_of(arr, max_async_deg, dep.latched, s["t_deploy_s"],
                      [s[f"max_abs_dF_ccl{i + 1}_N"] for i in range(m)],
                      [s[f"max_abs_async_ccl{i + 1}_deg"] for i in range(m)])
    except (FloatingPointError, ValueError) as exc:
        row = {"latched": False, "t_deploy_s": float("nan"), "error": str(exc)}
        for j in range(1, m + 1):
            row.update({f"max_abs_dF_ccl{j}_N": float("nan"), f"T0_installed_ccl{j}_N": float("nan"),
                        f"max_abs_async_ccl{j}_deg": float("nan"), f"slack_ccl{j}": False, f"async_ccl{j}": False})
    return _with_flags(row, m)


@dataclass
class MonteCarloResult:
    """Per-sample rows and failure probabilities of one Monte Carlo of a design.

    ``samples``: per sample its factors, ``max_abs_dF_ccl{i}_N``,
    ``T0_installed_ccl{i}_N``, ``max_abs_async_ccl{i}_deg``, ``slack_ccl{i}``,
    ``async_ccl{i}``, ``t_deploy_s``, ``latched``, ``error``, ``slack``, ``async``,
    ``any_failure``, and ``score`` (the largest of max|dF_i|/T0_installed,i and
    max|async_i|/limit: > 1 fails). ``probabilities``: per event (slack, async,
    any_failure) its count, p, the two-sided 95 % CP interval and the one-sided 95 %
    upper bound ``upper95``."""

    samples: pd.DataFrame
    probabilities: dict
    seed: int
    n_samples: int
    wall_s: float
    by_ccl: pd.DataFrame = field(default_factory=pd.DataFrame)

    @property
    def p_any_upper(self) -> float:
        return self.probabilities["P_any"]["upper95"]


def probability(k: int, n: int, level: float = 0.95) -> dict:
    """The one statistics of an event seen k times in n samples: ``count``, ``samples``,
    ``p`` = k / n, the exact two-sided Clopper-Pearson interval ``ci95`` at ``level`` and
    the exact one-sided upper bound ``upper95`` at ``level`` (NaN for n = 0)."""
    lo, hi = clopper_pearson(k, n, level) if n else (math.nan, math.nan)
    return {"count": int(k), "samples": int(n), "p": k / n if n else math.nan, "ci95": (lo, hi),
            "upper95": cp_upper(k, n, level)}


#: the percentiles of :func:`quantiles`
PERCENTILES = (1, 5, 50, 95, 99)


def quantiles(x, percentiles=PERCENTILES) -> dict | None:
    """``count``, ``mean``, ``std`` (ddof 1), ``min``, ``p{q}`` per percentile, ``max`` of the
    finite values of x (None if there are none)."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if not x.size:
        return None
    d = {"count": int(x.size), "mean": float(x.mean()), "std": float(x.std(ddof=1)) if x.size > 1 else 0.0,
         "min": float(x.min())}
    for q in percentiles:
        d[f"p{q}"] = float(np.percentile(x, q))
    d["max"] = float(x.max())
    return d


@dataclass(frozen=True)
class MonteCarloPlan:
    """What a Monte Carlo of a design computes: the sample factors (drawn in this process
    from the seed, so every backend gives the same rows), and the tasks: ``ENSEMBLE_TASK``
    consecutive samples per task of the ensemble engine, or one per task of simulate."""

    array: Array
    factors: pd.DataFrame
    engine: str
    tasks: list
    samples_of: list  # per task, the sample indices it computes

    @property
    def samples(self) -> int:
        return len(self.factors)


def plan_monte_carlo(array: Array, tol: Tolerances, samples: int, seed: int, max_async_deg: float,
                     pretension_loss: float = 0.0, dt_s: float | None = None, cable_law: str = "tension_only",
                     engine: str | None = None) -> MonteCarloPlan:
    """The plan of :func:`monte_carlo` (its arguments)."""
    from ccl_opt.executor import Task

    if not isinstance(tol, Tolerances):
        raise ValueError(f"monte_carlo: field 'tol' = {tol!r}; expected a Tolerances")
    check_pretension_loss(pretension_loss, "monte_carlo")
    if engine is None:
        engine = "ensemble" if dt_s is None else "simulate"
    if engine not in ("ensemble", "simulate"):
        raise ValueError(f"monte_carlo: field 'engine' = {engine!r}; expected 'ensemble' or 'simulate'")
    if engine == "ensemble" and dt_s is not None:
        raise ValueError(f"monte_carlo: field 'dt_s' = {dt_s!r} with engine 'ensemble'; the ensemble engine chooses its "
                         "step for accuracy (expected dt_s = None, or engine = 'simulate')")
    factors = sample_factors(tol, array.n, samples, seed)
    records = factors.to_dict("records")
    if engine == "ensemble":
        groups = [list(range(b, min(b + ENSEMBLE_TASK, samples))) for b in range(0, samples, ENSEMBLE_TASK)]
        tasks = [Task(evaluate_ensemble, (array, [records[j] for j in g], pretension_loss, max_async_deg, cable_law))
                 for g in groups]
    else:
        groups = [[j] for j in range(samples)]
        tasks = [Task(evaluate_simulate, (array, records[j], pretension_loss, max_async_deg, dt_s, cable_law))
                 for j in range(samples)]
    return MonteCarloPlan(array, factors, engine, tasks, groups)


def evaluate_simulate(arg: tuple) -> list[dict]:
    """:func:`evaluate_sample` of one sample as a task's list of rows (``engine`` column set)."""
    row = evaluate_sample(arg)
    row["engine"] = "simulate"
    return [row]


class _SampleStore:
    """A Monte Carlo's sample checkpoint (``done``: sample -> row, ``save(pairs)``) seen as
    the executor's task checkpoint: a task is done when all its samples are."""

    def __init__(self, store, plan: MonteCarloPlan):
        self.store, self.plan = store, plan
        rows = dict(store.done)
        self.done = {t: [rows[j] for j in g] for t, g in enumerate(plan.samples_of) if all(j in rows for j in g)}

    def save(self, pairs) -> None:
        self.store.save([(j, row) for t, rows in pairs if isinstance(rows, list)
                         for j, row in zip(self.plan.samples_of[t], rows)])


def run_monte_carlo(plan: MonteCarloPlan, executor=None, map: Callable | None = None, workers: int = 1,
                    store=None) -> list[dict]:
    """The rows of a plan, in sample order: on ``executor`` (an :class:`ccl_opt.executor.Executor`,
    its checkpoint the ``store``), else by ``map(fn, tasks)`` (e.g. ``executor.map``), else
    on a local pool of ``workers`` processes for this call, else inline. ``store``: the
    checkpoint of :func:`monte_carlo`."""
    from ccl_opt.executor import Executor, TaskFailure

    done = dict(store.done) if store is not None else {}
    if executor is not None:
        res, _ = executor.run(plan.tasks, desc="Monte Carlo samples",
                              checkpoint=_SampleStore(store, plan) if store is not None else None)
        bad = [r for r in res if isinstance(r, TaskFailure)]
        if bad:
            raise RuntimeError(f"monte_carlo: {bad[0].line()}\n{bad[0].traceback}")
        for g, rows in zip(plan.samples_of, res):
            done.update(zip(g, rows))
        return [done[j] for j in range(plan.samples)]
    todo = [t for t, g in enumerate(plan.samples_of) if not all(j in done for j in g)]
    with ExitStack() as stack:
        run = map
        if run is None and workers > 1 and len(todo) > 1:
            run = stack.enter_context(Executor(workers=workers, force_pool=True)).map
        if run is None:
            run = lambda fn, items: [fn(a) for a in items]  # noqa: E731
        per = max(1, STORE_CHUNK // max(1, len(plan.samples_of[0]) if plan.samples_of else 1))
        step = per if store is not None else max(len(todo), 1)
        for a in range(0, len(todo), step):
            ts = todo[a: a + step]
            fn = plan.tasks[ts[0]].fn
            new = [(j, row) for t, rows in zip(ts, run(fn, [plan.tasks[t].arg for t in ts]))
                   for j, row in zip(plan.samples_of[t], rows)]
            done.update(new)
            if store is not None:
                store.save(new)
    return [done[j] for j in range(plan.samples)]


def monte_carlo_result(plan: MonteCarloPlan, rows: list[dict], seed: int, max_async_deg: float,
                       wall_s: float) -> MonteCarloResult:
    """The statistics of a Monte Carlo's rows: the samples table (factors, rows, score) and
    the probabilities of slack, async and any failure (:func:`probability`)."""
    samples = plan.samples
    res = pd.DataFrame(rows)
    m = plan.array.n - 1
    ratio = np.max(np.stack([res[f"max_abs_dF_ccl{i + 1}_N"] / res[f"T0_installed_ccl{i + 1}_N"].where(
        res[f"T0_installed_ccl{i + 1}_N"] > 0, 1e-300) for i in range(m)]), axis=0)
    asy = np.max(np.stack([res[f"max_abs_async_ccl{i + 1}_deg"] for i in range(m)]), axis=0) / max_async_deg
    score = np.maximum(ratio, asy)
    res["score"] = np.where(np.isfinite(score) & (res["error"] == ""), score, np.inf)
    df = pd.concat([pd.DataFrame({"sample": np.arange(1, samples + 1)}), plan.factors, res], axis=1)
    probs = {"P_slack": probability(int(df["slack"].sum()), samples),
             "P_async": probability(int(df["async"].sum()), samples),
             "P_any": probability(int(df["any_failure"].sum()), samples)}
    by = pd.DataFrame([{"ccl": i + 1, "slack": int(df[f"slack_ccl{i + 1}"].sum()),
                        "async": int(df[f"async_ccl{i + 1}"].sum())} for i in range(m)])
    return MonteCarloResult(df, probs, int(seed), int(samples), wall_s, by)


def monte_carlo(array: Array, tol: Tolerances, samples: int, seed: int, max_async_deg: float,
                pretension_loss: float = 0.0, dt_s: float | None = None,
                map: Callable[[Callable, Iterable], Iterable] | None = None,
                workers: int = 1, cable_law: str = "tension_only", store=None,
                engine: str | None = None, executor=None) -> MonteCarloResult:
    """Monte Carlo of the design ``array`` (its k, T0 and pulleys fixed) under ``tol``:
    ``samples`` draws of :func:`sample_factors` with ``seed``, each deployed by
    :func:`ccl_opt.simulation.simulate` (its default step unless ``dt_s``) with
    ``cable_law``. A sample is slack at its first |dF_i| > installed T0_i under either
    law, and identical under both until then, so the failure flags (any failure) do not
    depend on the law; after a strand goes slack only ``tension_only`` is physical.

    Plan, run, statistics: :func:`plan_monte_carlo`, :func:`run_monte_carlo`,
    :func:`monte_carlo_result`.

    ``engine``: ``"ensemble"`` (the default without ``dt_s``): the samples go in tasks of
    ENSEMBLE_TASK to :func:`evaluate_ensemble` (the ensemble engine, simulate's rows to
    rounding; a sample it hands back is run by simulate). ``"simulate"`` (the default
    with an explicit ``dt_s``): one :func:`simulate` per sample.

    Where the tasks run: ``executor`` (a :class:`ccl_opt.executor.Executor`: its local pool
    or Dask cluster, kept across calls); else ``map(fn, iterable)`` (e.g. ``executor.map``);
    else ``workers`` > 1 starts a local process pool for this call; else inline. The rows
    are the same on every backend.

    ``store``: an optional checkpoint of this Monte Carlo, any object with ``done`` (a
    mapping sample index -> row of an earlier, interrupted run) and ``save(pairs)``
    (records finished (index, row) pairs). Only the missing samples are computed, each
    chunk saved when done; the rows are the same either way."""
    t0 = time.perf_counter()
    plan = plan_monte_carlo(array, tol, samples, seed, max_async_deg, pretension_loss, dt_s, cable_law, engine)
    rows = run_monte_carlo(plan, executor, map, workers, store)
    return monte_carlo_result(plan, rows, seed, max_async_deg, time.perf_counter() - t0)


def compare_on_samples(designs: dict, tol: Tolerances, samples: int, seed: int, max_async_deg: float,
                       pretension_loss: float = 0.0, map=None, workers: int = 1,
                       cable_law: str = "linear", executor=None) -> pd.DataFrame:
    """The failure probabilities of several designs (name -> Array) on the *same* Monte
    Carlo samples (same seed, same factors): one row per design with ``sum_T0_N`` and,
    per event (slack, async, any), the count, p, the two-sided 95 % CP interval and the
    one-sided 95 % upper bound. The price of robustness is read off it.

    Only the probabilities are kept. P(slack) and P(any failure) do not depend on the
    cable law (a sample is identical under both laws until its first slack, see
    :func:`monte_carlo`), so the default is the linear law, which the ensemble engine
    decides without re-running the slack samples (most samples of a nominal design go
    slack); P(async) then counts, for a sample that went slack first, the linear law's
    async (pass ``cable_law="tension_only"`` for the tension-only law's)."""
    rows = []
    for name, arr in designs.items():
        mc = monte_carlo(arr, tol, samples, seed, max_async_deg, pretension_loss, map=map, workers=workers,
                         cable_law=cable_law, executor=executor)
        rows.append(probability_row(name, arr, mc.probabilities, samples, seed))
    return pd.DataFrame(rows)


def probability_row(name: str, arr: Array, probabilities: dict, samples: int, seed: int) -> dict:
    """One row of :func:`compare_on_samples` from a Monte Carlo's ``probabilities``."""
    row = {"design": name, "sum_T0_N": float(sum(c.pretension_N for c in arr.ccls)), "samples": samples, "seed": seed}
    for ev, pr in probabilities.items():
        key = ev.replace("P_", "")
        row[f"{key}_count"] = pr["count"]
        row[f"p_{key}"] = pr["p"]
        row[f"p_{key}_ci95_low"], row[f"p_{key}_ci95_high"] = pr["ci95"]
        row[f"p_{key}_upper95"] = pr["upper95"]
    return row
