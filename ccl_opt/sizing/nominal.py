"""Nominal sizing: the sizing problem on the nominal hardware (one scenario), solved by the
global search (the default) or by one local solve, verified by re-simulation, rounded to
manufacturable values if asked, and reported as a :class:`ccl_opt.sizing.design.Design`.

A design never comes back as sized while it fails its own verification: a failed
verification tightens the rows of the violated family by the missed margin and re-solves
(``verify_rounds`` times at most); a design that still fails is reported failed, with
what failed, where, when and what to try (``Design.failure``).
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import replace

import numpy as np
import pandas as pd

from ccl_opt.array import DEG, Array
from ccl_opt.sizing import local as L
from ccl_opt.sizing.design import Design
from ccl_opt.sizing.latchup import latchup_rounds
from ccl_opt.sizing.options import SizingOptions
from ccl_opt.sizing.problem import SizingProblem, nominal_scenario
from ccl_opt.sizing.search import global_search, search_dims, score
from ccl_opt.sizing.start import references, start_design, z_of_design
from ccl_opt.sizing.verify import deployment_outcomes, explain, verify

#: tightening of a failed verification's margin per round (the missed margin times this)
TIGHTEN_FACTOR = 2.0
#: bytes the transcription holds per state, direction and node (float64)
_BYTES = 8


class SizingRefused(ValueError):
    """A sizing refused before it starts (it would not fit in memory, or no start can meet
    its limits): the message names the limit and the way out."""


def physical_memory_bytes() -> float:
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return 8e9


def memory_estimate(prob: SizingProblem, w: np.ndarray, scenarios: int = 1) -> tuple[int, float]:
    """(steps, bytes) of the problem's grid at w: the states and their sensitivities at
    every node of every scenario, and the peak rows' Jacobian (a node in 4 is a row)."""
    h = prob.step_target(w, 0)
    T = float(np.sum(w[prob.tau_index[0]])) * prob.ref[2]
    N = int(math.ceil(T / h))
    d = prob.structures[0].d
    per = prob.nx * (1 + d) * _BYTES + prob.nw * _BYTES / 4
    return N, float(N * per * scenarios * 3)  # states, sensitivities and their copies


def check_memory(prob: SizingProblem, w: np.ndarray, opt: SizingOptions, scenarios: int = 1) -> dict:
    """Refuse (SizingRefused) a problem whose grid would not fit in ``max_memory_bytes``
    (default half of the machine's memory), before anything is built."""
    N, need = memory_estimate(prob, w, scenarios)
    limit = opt.max_memory_bytes or 0.5 * physical_memory_bytes()
    if need > limit:
        raise SizingRefused(
            f"size_ccl: the sizing problem needs a grid of {N:,} steps ({need / 1e9:.2f} GB for {scenarios} "
            f"scenario(s)), over the memory limit of {limit / 1e9:.2f} GB (max_memory_bytes); the grid follows the "
            f"stiffest cable the limit max_async_deg = {opt.max_async_deg:g} deg needs: raise max_async_deg, lower "
            "stiffness_bounds_N_per_m's upper bound, or raise max_memory_bytes")
    return {"grid_steps_estimate": N, "memory_estimate_bytes": need}


def local_start(prob: SizingProblem, z: np.ndarray) -> np.ndarray:
    """w for a local solve from the design z: its lock plan and phase durations from its
    own motion, T0 from its peak tensions (the start need not meet the sync limit)."""
    w, f, ratio = score(prob, z)
    return w


def size_nominal(array: Array, opt: SizingOptions) -> Design:
    """The nominal sizing of the module docstring. Never raises on a failed solve."""
    opt.check(array)
    t_start = time.perf_counter()
    refs, ws = references(array, opt)
    prob = SizingProblem(array, opt, refs, [nominal_scenario(array)])
    k, T0, s = start_design(array, opt, ws)
    z0 = z_of_design(prob.index, prob.names, prob.lbz, prob.ubz, prob.ref, array, opt, k, T0, s)
    stats = L.new_stats()
    stats["search"] = opt.search
    w_probe = np.r_[z0, np.ones(prob.nw - prob.nz)]
    stats.update(check_memory(prob, w_probe, opt))
    optima = None
    _progress(opt, stage="start", detail="paper's warm start (Eqs. 45, 50)")
    if opt.search == "global" and search_dims(prob) and opt.start is None:
        best, optima, prob, scored = global_search(array, opt, refs, z0, stats)
        if best is None:
            return _refused_design(array, opt, prob, ws, stats, scored, t_start)
        sol = L.Solved(best["w"], best["status"], best["res"], best["layout"])
    else:
        w = local_start(prob, z0)
        d0 = prob.design(w)
        stats["start"] = [{"ccl": i + 1, "k_N_per_m": float(d0["k"][i]), "T0_N": float(d0["T0"][i]),
                           "pulley_scale": float(d0["s"][i])} for i in range(prob.m)]
        _progress(opt, stage="local", detail="one local solve")
        sol = L.solve_local(prob, w, stats)
    if sol.ok and opt.allowable_load_N is not None and opt.latchup_rounds > 0 and all(
            h.has_latch for h in array.hinges):
        sol = latchup_rounds(prob, sol, stats, lambda p, w_, st: L.solve_local(p, w_, st))
    design = _verified(prob, sol, opt, ws, stats, t_start)
    design.local_optima = optima
    return design


def _progress(opt: SizingOptions, **info) -> None:
    if opt.progress is not None:
        opt.progress({"kind": "stage", **info})


def _verified(prob: SizingProblem, sol: L.Solved, opt: SizingOptions, ws: pd.DataFrame, stats: dict,
              t_start: float) -> Design:
    """Verify, tighten and re-solve while the verification fails, round to manufacturable
    values, and assemble the Design."""
    verification = pd.DataFrame(columns=["ccl", "constraint", "value", "limit", "margin", "ok", "t_s"])
    dep, history, ok, failure = None, None, False, None
    stats["verify_rounds"] = 0
    base_margin = opt.discretization_margin
    # a solve whose node refinement ran out of rounds is verified too: the re-simulation,
    # not the node rows, decides whether the design holds
    verifiable = lambda s_: s_.ok or s_.status == L.NODES_NOT_CONVERGED  # noqa: E731
    for rnd in range(opt.verify_rounds + 1):
        if not verifiable(sol) or not opt.verify:
            break
        sized = _manufactured(prob, sol.w, opt)
        try:
            verification, dep = verify(sized, opt.max_async_deg, opt.allowable_load_N, dt_s=nlp_step(prob, sol.w) / 2,
                                       motorization=opt.motorization)
            ok = bool(verification["ok"].all()) and dep.latched
        except (FloatingPointError, ValueError, RuntimeError) as exc:
            stats["verification_error"] = str(exc)
            ok = False
            break
        if ok or rnd == opt.verify_rounds:
            break
        # tighten by the missed margin (relative), and solve again from the design
        bad = verification[~verification.ok]
        miss = float(np.max(-bad.margin / np.maximum(bad.limit.abs(), 1e-12)))
        new_margin = (1.0 + prob.opt.discretization_margin) * (1.0 + TIGHTEN_FACTOR * max(miss, 1e-4)) - 1.0
        stats["verify_rounds"] += 1
        stats.setdefault("verify_tightening", []).append(
            {"round": rnd + 1, "missed_relative_margin": miss, "discretization_margin": new_margin})
        prob.opt = replace(prob.opt, discretization_margin=min(new_margin, 0.49))
        sol = L.solve_local(prob, sol.w, stats)
    if opt.verify and dep is not None and not ok:
        failure = explain(verification, dep, _what_to_try(prob, verification))
    solved = sol.ok or (sol.status == L.NODES_NOT_CONVERGED and ok)
    sized = _manufactured(prob, sol.w, opt) if solved else prob.sized_array(sol.w)
    if dep is not None:
        stats.update(deployment_outcomes(dep))
        history = dep.history
    prob.opt = replace(prob.opt, discretization_margin=base_margin) if prob.opt.discretization_margin != base_margin \
        else prob.opt
    if not solved:
        failure = failure or (f"IPOPT: {sol.status}; the most violated constraints are in Design.active. "
                              + _what_to_try(prob, None))
    return make_design(prob, sol, sized, opt, ws, verification, history, stats, t_start,
                   success=solved and (ok or not opt.verify), failure=failure)


def nlp_step(prob: SizingProblem, w: np.ndarray) -> float:
    taus = w[prob.tau_index[0]] * prob.ref[2]
    return float(min(t / N for t, N in zip(taus, prob.scenarios[0].steps)))


def _what_to_try(prob: SizingProblem, verification) -> str:
    tips = []
    at_bound = []
    w_names = prob.names
    if verification is not None and len(verification):
        fams = set(verification[~verification.ok].constraint)
        if any("async" in f for f in fams):
            tips.append("a stiffer cable range (stiffness_bounds_N_per_m) or larger pulleys (pulley_scale_bounds, "
                        "max_radius_m) lower the asynchronous angle")
        if any("dF" in f for f in fams):
            tips.append("a larger discretization_margin covers the tension peaks between the NLP's nodes")
        if any("allowable" in f for f in fams):
            tips.append("a higher allowable_load_N or softer cables lower the load")
    if not tips:
        tips.append("widen the bounds (stiffness_bounds_N_per_m, pulley_scale_bounds) or relax max_async_deg")
    del at_bound, w_names
    return "Try: " + "; ".join(tips) + "."


def _manufactured(prob: SizingProblem, w: np.ndarray, opt: SizingOptions) -> Array:
    """The sized array rounded to manufacturable values (radii to ``radius_step_m``,
    stiffness to ``stiffness_step_N_per_m`` or the nearest catalogue value, both upward so
    that the asynchronous angle does not grow), the pretension raised to what the rounded
    design's re-simulated tension change needs; unrounded when no step is given."""
    arr = prob.sized_array(w)
    if opt.radius_step_m is None and opt.stiffness_step_N_per_m is None and opt.stiffness_catalogue_N_per_m is None:
        return arr
    from ccl_opt.simulation import simulate

    ra = np.array([c.radius_a_m for c in arr.ccls])
    rb = np.array([c.radius_b_m for c in arr.ccls])
    k = np.array([c.stiffness_N_per_m for c in arr.ccls])
    if opt.radius_step_m is not None:
        # the smaller pulley of each CCL rounded up to the step, the other from the fixed
        # ratio of the kinematic condition (2:1 and 1:1 keep both on the step); a pulley
        # pushed over the fitting radius by the rounding is rounded down instead
        step = opt.radius_step_m
        ratio = ra / rb
        small = np.minimum(ra, rb)
        up = np.ceil(small / step - 1e-9) * step
        big_up = up * np.maximum(ratio, 1 / ratio)
        # the largest radius the bounds allow: the pulley-scale bound and the fitting radius
        base_small = np.minimum(np.array([c.radius_a_m for c in prob.array.ccls]),
                                np.array([c.radius_b_m for c in prob.array.ccls]))
        cap = base_small * opt.pulley_scale_bounds[1] * (1 + 1e-12)
        over = up > cap
        if opt.max_radius_m is not None:
            over |= big_up > opt.max_radius_m * (1 + 1e-12)
        up = np.where(over, np.floor(small / step + 1e-9) * step, up)
        ra, rb = np.where(ra <= rb, up, up * ratio), np.where(ra <= rb, up / ratio, up)
    if opt.stiffness_catalogue_N_per_m is not None:
        cat = np.sort(np.asarray(opt.stiffness_catalogue_N_per_m, dtype=float))
        k = np.array([cat[min(int(np.searchsorted(cat, v - 1e-9 * v)), len(cat) - 1)] for v in k])
    elif opt.stiffness_step_N_per_m is not None:
        k = np.ceil(k / opt.stiffness_step_N_per_m - 1e-9) * opt.stiffness_step_N_per_m
    arr = arr.with_ccls(radius_a_m=ra, radius_b_m=rb, stiffness_N_per_m=k)
    d = simulate(arr.with_ccls(pretension_N=1e6), cable_law="linear")
    need = np.array([d.row()[f"max_abs_dF_ccl{i + 1}_N"] for i in range(arr.n - 1)]) * (1 + opt.discretization_margin)
    T0 = np.maximum(np.array([c.pretension_N for c in arr.ccls]), np.maximum(need, opt.min_pretension_N))
    return arr.with_ccls(pretension_N=T0)


def _refused_design(array, opt, prob, ws, stats, scored, t_start) -> Design:
    """The Design of a search none of whose starts could be scored (every start failed to
    latch or to evaluate): failed, with what was seen."""
    finite = [r for r in scored if math.isfinite(r[2])]
    if finite:
        i = int(np.argmin([r[2] for r in finite]))
        ratio = finite[i][2]
        where = (f"over its {len(scored)} starts" if len(scored) > 1 else
                 "at the stiffest corner of the bounds (every free pulley at its largest)")
        msg = (f"no start of the global search meets max_async_deg = {opt.max_async_deg:g} deg: the least "
               f"asynchronous angle {where} is {ratio * opt.max_async_deg:.4g} deg; raise "
               "max_async_deg, or widen stiffness_bounds_N_per_m and pulley_scale_bounds")
    else:
        msg = "no start of the global search latches: check the springs and the stowed angles"
    w = np.r_[prob.lbz, prob.lbw[prob.nz:]]
    if finite:  # the least asynchronous start, on its simulated plan: its violations are the report
        try:
            z, plan = finite[i][0][: prob.nz], tuple(finite[i][3])
            h = prob.step_target(np.r_[z, np.ones(len(plan))], 0)
            w = L.set_plan(prob, z, 0, plan, list(finite[i][4]), h)
        except (ValueError, FloatingPointError, RuntimeError):
            pass
    sol = L.Solved(w, "Infeasible_Problem_Detected", None, None)
    return make_design(prob, sol, prob.sized_array(sol.w), opt, ws, pd.DataFrame(), None, stats, t_start, False, msg)


def make_design(prob, sol, sized, opt, ws, verification, history, stats, t_start, success, failure) -> Design:
    stats.update(N=int(sum(prob.scenarios[0].steps)), N_phases=tuple(int(x) for x in prob.scenarios[0].steps),
                 plan=tuple(int(h) + 1 for h in prob.scenarios[0].plan),
                 status=sol.status, wall_s=time.perf_counter() - t_start,
                 s_per_iteration=stats["solve_s"] / max(stats["iterations"], 1), dt_nlp_s=nlp_step(prob, sol.w),
                 objective=float(prob.objective(sol.w)))
    active = L.active_table(prob, sol) if sol.ok else L.violation_table(prob, sol.w)
    try:
        pk = prob.peaks(sol.w, 0)
    except (ValueError, FloatingPointError, RuntimeError):
        pk = {"async": np.full(prob.m, np.nan), "dF": np.full(prob.m, np.nan)}
    rows = []
    base = prob.array
    for i, c in enumerate(sized.ccls):
        binds = active[active.ccl == i + 1]["constraint"].tolist() if sol.ok and len(active) else []
        rows.append(dict(ccl=i + 1, k_N_per_m=c.stiffness_N_per_m, T0_N=c.pretension_N, radius_a_m=c.radius_a_m,
                         radius_b_m=c.radius_b_m, pulley_scale=c.radius_a_m / base.ccls[i].radius_a_m,
                         max_abs_dF_N=float(pk["dF"][i]), max_abs_async_deg=float(pk["async"][i]) / DEG,
                         binding="; ".join(sorted(set(binds))) if binds else ("none" if sol.ok else "unsolved")))
    mult = {"lam_g": sol.res["lam_g"] if sol.res is not None else None,
            "lam_x": sol.res["lam_x"] if sol.res is not None else None, "names_x": list(prob.names)}
    return Design(pd.DataFrame(rows), sol.status, bool(success), verification, history, active, stats, sized, ws, mult,
                  failure=failure)
