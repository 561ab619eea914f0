"""Worst-case sizing: every limit holds at every point of the tolerance box, the way a
stack-up analysis is signed off.

The box. With the tolerances' factors 1 + tol z bounded (normal truncated at
``truncate_sigma``, or uniform), each factor lies in [1 - reach tol, 1 + reach tol]
(:attr:`Tolerances.reach`). A worst-case design must meet, for every point of the box,
max|dF_i| <= installed T0_i f_T0,i (1 - loss) (no slack), max|async_i| <= limit and
the latch of hinge 1 (the rows of Eqs. 21-29 of the paper, on that hardware).

The method (:func:`size_worst_case`): scenario refinement with adversarial scenarios,
on the one sizing problem of :mod:`ccl_opt.sizing.problem`.

1. Start from the robust design's stiffnesses and pulleys (:mod:`ccl_opt.sizing.robust`,
   at the same failure target) or, without one, the nominal optimum.
2. Each round, the **adversarial search** (:func:`adversarial_search`) maximizes each
   constraint's ratio (max|dF_i| / installed T0_i, max|async_i| / limit; 2 (n - 1) of
   them) over the box at the current design:
   - starts: the box's 2 x (factors) axis extremes, the worst of ADV_SAMPLES uniform
     samples of the box, and each constraint's linearized worst vertex (the sign of its
     finite-difference gradient from the axis extremes);
   - from each constraint's best start, ADV_ITERATIONS Frank-Wolfe steps: a forward
     finite-difference gradient of the constraint in every factor (one simulated batch
     on the ensemble engine), the box vertex that maximizes its linearization, and the
     best of a few points on the segment towards it;
   - every point it finds whose ratio exceeds 1 / (1 + search_margin) becomes a scenario
     of the problem (the most violating per constraint), and the problem is solved again.
3. The rounds stop when the search finds no violation: the design's ``best_violation``
   (the largest ratio the search reached, < 1) is reported with the number of points it
   simulated.
4. **Independent check**: WC_CHECK_SAMPLES fresh samples uniform in the box (seed
   ``verification_seed``) plus the 2 x (factors) axis extremes, simulated by
   the verification's engine (tension-only law): their failures are counted (a
   worst-case design has none).

A search can only show that it found no violation, not that none exists: the check's
samples are the independent evidence, and ``best_violation`` says how close the search
came.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from ccl_opt.array import Array
from ccl_opt.sizing import local as L
from ccl_opt.sizing.design import Design
from ccl_opt.sizing.options import RobustOptions, SizingOptions
from ccl_opt.sizing.stages import StageReporter
from ccl_opt.sizing.tolerances import Tolerances, evaluate_ensemble, factor_names

#: uniform samples of the box among the adversarial search's starts
ADV_SAMPLES = 512
#: Frank-Wolfe steps of the adversarial search per constraint
ADV_ITERATIONS = 4
#: forward finite-difference step of the search's gradient, as a share of a factor's half-width
ADV_FD_SHARE = 0.05
#: points tried on the segment towards the linearized worst vertex
ADV_SEGMENT = (1.0, 0.5, 0.25, 0.1)
#: fresh uniform samples of the box in the independent check
WC_CHECK_SAMPLES = 20000
#: rounds of scenario refinement at most
WC_MAX_ROUNDS = 20


@dataclass
class WorstCase:
    """A worst-case design's evidence: the rounds, the adversarial search's best
    violation at the final design (< 1: none found) and the independent check."""

    rounds: int
    n_scenarios: int
    history: pd.DataFrame
    best_violation: float
    best_violation_constraint: str
    search_points: int
    search: str
    check_samples: int
    check_seed: int
    check_failures: int
    check_axis_failures: int
    check_max_score: float
    holds: bool
    scenarios: pd.DataFrame | None
    box: pd.DataFrame
    timing: dict
    #: the probabilistic design the rounds started from: its sum T0, acceptance and the
    #: one-sided 95 % upper bound of its P(any failure) (None: another start)
    start_sum_T0_N: float | None = None
    start_accepted: bool | None = None
    start_p_any_upper95: float | None = None
    start_max_failure_probability: float | None = None


def box(tol: Tolerances, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) factor of every Monte Carlo factor (order of :func:`factor_names`)."""
    half = tol.reach * tol.vector(n)
    return 1.0 - half, 1.0 + half


def _ratios(rows: list[dict], m: int, limit_deg: float) -> np.ndarray:
    """(points, 2 m) constraint ratios of simulated rows: max|dF_i| / installed T0_i, then
    max|async_i| / limit; inf for a row that did not latch or failed."""
    out = np.full((len(rows), 2 * m), math.inf)
    for a, row in enumerate(rows):
        if not row.get("latched", False) or row.get("error"):
            continue
        for i in range(m):
            T0 = row[f"T0_installed_ccl{i + 1}_N"]
            out[a, i] = row[f"max_abs_dF_ccl{i + 1}_N"] / T0 if T0 > 0 else math.inf
            out[a, m + i] = row[f"max_abs_async_ccl{i + 1}_deg"] / limit_deg
    return out


class _Evaluator:
    """Simulates factor matrices of one design in batches over a map (counting points)."""

    def __init__(self, sized: Array, loss: float, limit_deg: float, mapper, law: str = "linear", chunk: int = 64):
        self.sized, self.loss, self.limit, self.map, self.law, self.chunk = sized, loss, limit_deg, mapper, law, chunk
        self.names = factor_names(sized.n)
        self.points = 0

    def __call__(self, F: np.ndarray) -> np.ndarray:
        F = np.atleast_2d(F)
        facts = [dict(zip(self.names, map(float, f))) for f in F]
        args = [(self.sized, facts[a:a + self.chunk], self.loss, self.limit, self.law)
                for a in range(0, len(facts), self.chunk)]
        rows = [r for part in self.map(evaluate_ensemble, args) for r in part]
        self.points += len(F)
        return _ratios(rows, self.sized.n - 1, self.limit)


def _axis_extremes(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The 2 x (factors with a width) points at one end of one factor, the others at 1."""
    pts = []
    for j in np.nonzero(hi > lo)[0]:
        for v in (lo[j], hi[j]):
            p = np.ones(len(lo))
            p[j] = v
            pts.append(p)
    return np.array(pts).reshape(-1, len(lo))


def adversarial_search(ev: _Evaluator, lo: np.ndarray, hi: np.ndarray, seed: int) -> dict:
    """Each constraint's largest ratio over the box (module docstring, step 2):
    ``worst`` (2 m,) ratios, ``points`` (2 m, factors) where they were reached, and the
    same of the ascents' starts (``start_worst``, ``start_points``)."""
    free = np.nonzero(hi > lo)[0]
    nc = 2 * (ev.sized.n - 1)
    P = [_axis_extremes(lo, hi)]
    rng = np.random.default_rng(seed)
    P.append(lo + rng.random((ADV_SAMPLES, len(lo))) * (hi - lo))
    P = np.vstack(P)
    R = ev(P)
    # each constraint's linearized worst vertex, from the axis extremes' central differences
    ax = R[: 2 * len(free)]
    verts = []
    for c in range(nc):
        g = np.zeros(len(lo))
        for q, j in enumerate(free):
            g[j] = ax[2 * q + 1, c] - ax[2 * q, c] if np.all(np.isfinite(ax[2 * q: 2 * q + 2, c])) else 0.0
        verts.append(np.where(g > 0, hi, np.where(g < 0, lo, 1.0)))
    V = np.array(verts)
    RV = ev(V)
    P, R = np.vstack([P, V]), np.vstack([R, RV])
    worst = np.full(nc, -math.inf)
    at = np.ones((nc, len(lo)))
    for c in range(nc):
        finite = np.where(np.isfinite(R[:, c]), R[:, c], np.finfo(float).max)
        i = int(np.argmax(finite))
        worst[c], at[c] = R[i, c], P[i]
    start_worst, start_at = worst.copy(), at.copy()
    # Frank-Wolfe ascent per constraint, with forward finite-difference gradients
    for c in range(nc):
        x, fx = at[c].copy(), worst[c]
        if not math.isfinite(fx):
            continue
        for _ in range(ADV_ITERATIONS):
            h = ADV_FD_SHARE * (hi - lo) / 2
            steps = []
            for j in free:
                p = x.copy()
                p[j] = x[j] + h[j] if x[j] + h[j] <= hi[j] else x[j] - h[j]
                steps.append(p)
            Rg = ev(np.array(steps))[:, c]
            g = np.zeros(len(lo))
            for q, j in enumerate(free):
                if math.isfinite(Rg[q]):
                    g[j] = (Rg[q] - fx) / (steps[q][j] - x[j])
            v = np.where(g > 0, hi, np.where(g < 0, lo, x))
            seg = np.array([x + t * (v - x) for t in ADV_SEGMENT])
            Rs = ev(seg)[:, c]
            k = int(np.argmax(np.where(np.isfinite(Rs), Rs, -math.inf)))
            if not (math.isfinite(Rs[k]) and Rs[k] > fx * (1 + 1e-9)):
                break
            x, fx = seg[k], float(Rs[k])
        worst[c], at[c] = fx, x
    return {"worst": worst, "points": at, "start_worst": start_worst, "start_points": start_at}


def _constraint_name(c: int, m: int) -> str:
    return f"slack CCL-{c + 1}" if c < m else f"async CCL-{c - m + 1}"


def worst_case_check(sized: Array, tol: Tolerances, loss: float, limit_deg: float, seed: int, mapper,
                     samples: int = WC_CHECK_SAMPLES) -> dict:
    """The independent check (module docstring, step 4): failures among ``samples`` fresh
    uniform points of the box and its axis extremes, on the tension-only law."""
    lo, hi = box(tol, sized.n)
    ev = _Evaluator(sized, loss, limit_deg, mapper, law="tension_only")
    rng = np.random.default_rng(seed)
    U = lo + rng.random((samples, len(lo))) * (hi - lo)
    R = ev(U)
    A = ev(_axis_extremes(lo, hi))
    return {"samples": samples, "failures": int(np.sum(np.max(R, axis=1) > 1.0)),
            "axis_failures": int(np.sum(np.max(A, axis=1) > 1.0)),
            "max_score": float(np.max(np.r_[np.max(R, axis=1), np.max(A, axis=1)]))}


def size_worst_case(array: Array, opt: SizingOptions, ropt: RobustOptions, start: Design | None = None) -> Design:
    """The worst-case design of the module docstring; ``start``: the design whose
    stiffnesses and pulleys the rounds start from (default: the robust design at
    ``ropt``'s target, sized here). Never raises on a failed solve: the Design carries the
    status and ``worst_case.holds``."""
    from ccl_opt.executor import Executor
    from ccl_opt.sizing.nominal import make_design, nlp_step
    from ccl_opt.sizing.problem import SizingProblem, nominal_scenario
    from ccl_opt.sizing.robust import (FEASIBLE_START, add_scenarios, grid_for_all, lift_pretension, lift_stiffness,
                                       scenario_of, size_robust)
    from ccl_opt.sizing.search import BOX_DECADES, feasible, search_dims
    from ccl_opt.sizing.start import references, z_of_design
    from ccl_opt.sizing.verify import verify

    t_start = time.perf_counter()
    tol, loss = ropt.tolerances, float(ropt.pretension_loss)
    if start is None:
        start = size_robust(array, opt, replace(ropt, tolerance_prices=False, worst_case=False))
    timing = {"start_s": time.perf_counter() - t_start, "search_s": 0.0, "solve_s": 0.0, "check_s": 0.0}
    refs, ws = references(array, opt)
    prob = SizingProblem(array, opt, refs, [nominal_scenario(array)], margin=ropt.search_margin)
    tb = start.table
    z = z_of_design(prob.index, prob.names, prob.lbz, prob.ubz, prob.ref, array, opt, tb.k_N_per_m.to_numpy(),
                    tb.T0_N.to_numpy(), tb.pulley_scale.to_numpy())
    w = grid_for_all(prob, L.plan_scenario(prob, np.r_[z, 1.0], 0))
    m = array.n - 1
    kdims = search_dims(prob)
    lo, hi = box(tol, array.n)
    names = factor_names(array.n)
    thr = 1.0 / (1.0 + ropt.search_margin)
    stats = L.new_stats()
    history, scen, status, sol = [], [], "Start", None
    best_w = None
    points = 0
    rep = StageReporter(opt.progress)
    with Executor(workers=opt.workers, force_pool=opt.workers > 1, progress=rep if rep.enabled else None) as ex:
        mapper = ropt.map or ex.map
        for rnd in range(WC_MAX_ROUNDS + 1):
            t0 = time.perf_counter()
            rep.stage(f"worst case: round {rnd} of at most {WC_MAX_ROUNDS}",
                      f"adversarial search over the tolerance box ({len(scen)} scenarios so far)")
            ev = _Evaluator(prob.sized_array(w), loss, opt.max_async_deg, mapper)
            found = adversarial_search(ev, lo, hi, seed=ropt.scenario_seed + rnd)
            points += ev.points
            timing["search_s"] += time.perf_counter() - t0
            worst = found["worst"]
            c_max = int(np.argmax(np.where(np.isfinite(worst), worst, np.finfo(float).max)))
            dz = prob.design(w)
            history.append({"round": rnd, "sum_T0_N": float(np.sum(dz["T0"])), "status": status,
                            "k_N_per_m": tuple(float(x) for x in dz["k"]), "pulley_scale": tuple(float(x) for x in dz["s"]),
                            "n_scenarios": len(scen), "best_violation": float(worst[c_max]),
                            "constraint": _constraint_name(c_max, m), "search_points": ev.points})
            new = [c for c in range(2 * m) if not (worst[c] <= thr)]
            if not new or rnd == WC_MAX_ROUNDS:
                break
            if rnd > 0 and status not in L.SUCCESS and status != FEASIBLE_START:
                break
            facts = []
            for c in new:  # the ascent's end, and its start when that violates too
                for pt, val in ((found["points"][c], worst[c]), (found["start_points"][c], found["start_worst"][c])):
                    f = dict(zip(names, map(float, pt)))
                    if val > thr and f not in facts:
                        facts.append(f)
                        scen.append({"round": rnd + 1, "constraint": _constraint_name(c, m), "ratio": float(val), **f})
            z_prev = w[: prob.nz].copy()
            w = add_scenarios(prob, w, [scenario_of(prob, f, loss) for f in facts])
            w = lift_stiffness(prob, w)
            w = grid_for_all(prob, w)
            w = lift_pretension(prob, w)
            w_start = w.copy()
            # inside a box of BOX_DECADES around the last design (reaching the lifted stiffnesses)
            lo_z, hi_z = prob.lbz.copy(), prob.ubz.copy()
            lo_z[kdims] = np.maximum(prob.lbz[kdims], z_prev[kdims] - BOX_DECADES)
            hi_z[kdims] = np.minimum(prob.ubz[kdims], np.maximum(z_prev[kdims], w[kdims]) + BOX_DECADES)
            t1 = time.perf_counter()
            rep.stage(f"worst case: round {rnd} of at most {WC_MAX_ROUNDS}",
                      f"IPOPT on the nominal hardware and {len(scen)} scenarios")
            sol = L.solve_local(prob, w, stats, box=(lo_z, hi_z))
            timing["solve_s"] += time.perf_counter() - t1
            status, w = sol.status, sol.w
            if status not in L.SUCCESS and feasible(prob, w_start):  # the lifted start meets every scenario
                w, status, sol = w_start, FEASIBLE_START, L.Solved(w_start, FEASIBLE_START, None, None)
            if status in L.SUCCESS or status == FEASIBLE_START:
                best_w = w.copy()
            elif best_w is not None:  # a failed solve: the last solved design is the result
                w = best_w.copy()
        sized = prob.sized_array(w)
        t0 = time.perf_counter()
        rep.stage("worst case: independent check", f"{WC_CHECK_SAMPLES} uniform samples of the box and its axis extremes")
        chk = worst_case_check(sized, tol, loss, opt.max_async_deg, ropt.verification_seed, mapper)
        timing["check_s"] = time.perf_counter() - t0
    last = history[-1]
    holds = bool(last["best_violation"] <= 1.0 and chk["failures"] == 0 and chk["axis_failures"] == 0)
    timing["wall_s"] = time.perf_counter() - t_start
    wc = WorstCase(
        rounds=len(history) - 1, n_scenarios=len(scen), history=pd.DataFrame(history),
        best_violation=float(last["best_violation"]), best_violation_constraint=last["constraint"],
        search_points=points,
        search=(f"per round: {2 * int(np.sum(hi > lo))} axis extremes, {ADV_SAMPLES} uniform box samples, each "
                f"constraint's linearized worst vertex, then {ADV_ITERATIONS} Frank-Wolfe steps per constraint on "
                f"forward finite-difference gradients (step {ADV_FD_SHARE:g} of a half-width)"),
        check_samples=chk["samples"], check_seed=int(ropt.verification_seed), check_failures=chk["failures"],
        check_axis_failures=chk["axis_failures"], check_max_score=chk["max_score"], holds=holds,
        scenarios=pd.DataFrame(scen) if scen else None,
        box=pd.DataFrame({"factor": names, "lower": lo, "upper": hi}), timing=timing,
        start_sum_T0_N=float(start.table.T0_N.sum()),
        start_accepted=None if start.robustness is None else bool(start.robustness.accepted),
        start_p_any_upper95=None if start.robustness is None else float(start.robustness.P_any["upper95"]),
        start_max_failure_probability=None if start.robustness is None else float(
            start.robustness.max_failure_probability))
    verification = pd.DataFrame(columns=["ccl", "constraint", "value", "limit", "margin", "ok", "t_s"])
    history_df, ok = None, False
    if opt.verify:
        verification, dep = verify(sized, opt.max_async_deg, opt.allowable_load_N, dt_s=nlp_step(prob, w) / 2,
                                   motorization=opt.motorization)
        history_df = dep.history
        ok = bool(verification["ok"].all()) and dep.latched
    stats["n_scenarios"] = len(scen)
    if sol is None:
        sol = L.Solved(w, "Start_Holds", None, None)
        status = "Start_Holds"
    d = make_design(prob, replace(sol, w=w, status=status), sized, opt, ws, verification, history_df, stats,
                    t_start, success=holds and (ok or not opt.verify) and (status in L.SUCCESS or
                                                                             status in ("Start_Holds", FEASIBLE_START)),
                    failure=None if holds else (
                        f"the worst-case design does not hold: the adversarial search's best violation is "
                        f"{last['best_violation']:.4f} ({last['constraint']}), the check found "
                        f"{chk['failures']} failing samples and {chk['axis_failures']} failing axis extremes"))
    d.worst_case = wc
    return d
