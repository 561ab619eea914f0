"""Global search of the nominal sizing NLP: a multi-start over the per-CCL stiffnesses.

Multi-start (``size_ccl(..., multistart=K)``)
--------------------------------------------
The peak tension is not monotone in the stiffness, so the nominal NLP has many local
optima (see :mod:`ccl_opt.sizing`). The built-in start scan varies one common
log-stiffness; :func:`multistart` draws a scrambled Sobol set (seeded) over the
per-CCL log-stiffnesses (and the free pulley scales), scores each point cheaply (one
latch-time secant on the compiled trajectory, T0_i = max|dF_i|, penalized by (async ratio)^2 where an async
angle breaks the limit), and solves the ``multistart_solves`` best (plus the start-scan
point) by IPOPT with node refinement (optionally on a ``multistart_map``).
``Design.local_optima`` lists every distinct local optimum found.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
import pandas as pd

from ccl_opt.array import DEG
from ccl_opt.sizing import nlp as S


def _start_score(prob: S._Problem, z: np.ndarray):
    """(z with T_f by latch and T0 = max|dF| (tightened), objective or inf, async ratio)."""
    opt = prob.opt
    shrink = 1.0 / (1.0 + opt.discretization_margin)
    lim = opt.max_async_deg * DEG * shrink
    z = S._latch_time(prob, z)
    ev = prob.evaluate_all(z)
    if not (np.all(np.isfinite(ev["async"])) and abs(ev["latch"]) < 1e-9):
        return z, np.inf, np.inf
    ratio = float(np.max(np.abs(ev["async"])) / lim)
    T0 = np.max(np.abs(ev["dF"]), axis=1) / shrink
    for i, j in enumerate(prob.index["T0"]):
        if j is not None:
            z[j] = max(T0[i] / prob.ref[1], z[j]) if opt.pretension == "shared" and i else T0[i] / prob.ref[1]
    z = np.clip(z, prob.lbz, prob.ubz)
    return z, float(S.prob_objective(prob, z)), ratio


def _solve_start(arg):
    """Worker: rebuild the problem and solve from one start (for a multistart_map)."""
    array, opt, N, refs, z = arg
    prob = S._Problem(array, opt, N, dict(refs))
    stats = {"solve_s": 0.0, "iterations": 0, "node_refinements": 0, "subset_sizes": [], "evaluations": {}}
    _, zz, status, _, _, _ = S._solve_with_refinement(prob, z, stats)
    return zz, status, stats


def multistart(prob: S._Problem, z0: np.ndarray, stats: dict, z_scan: np.ndarray | None = None):
    """Space-filling multi-start (see the module docstring). Returns (solve tuple of the
    best optimum as from sizing._solve_with_refinement, DataFrame of distinct local optima)."""
    from scipy.stats import qmc

    opt = prob.opt
    t0 = time.perf_counter()
    kidx = sorted({j for j in prob.index["k"] if j is not None})
    sidx = sorted({j for j in prob.index["s"] if j is not None})
    dims = kidx + sidx
    cands = []  # (key, z, score info, origin)
    if z_scan is not None:
        cands.append((z_scan, "start scan"))
    cands.append((z0.copy(), "warm start"))
    if dims:
        npts = int(opt.multistart)
        u = qmc.Sobol(len(dims), scramble=True, seed=opt.multistart_seed).random_base2(max(0, math.ceil(math.log2(npts))))
        for q in u[:npts]:
            z = z0.copy()
            z[dims] = prob.lbz[dims] + q * (prob.ubz[dims] - prob.lbz[dims])
            cands.append((z, "sobol"))
    scored = []
    for z, origin in cands:
        zz, f, ratio = _start_score(prob, z)
        # penalized score: a start a little beyond the async limit is as promising as one just
        # inside it (the optimum sits on the limit), so it is ranked by its objective times
        # (async ratio)^2 instead of being put behind every feasible start
        pen = f * max(1.0, ratio) ** 2 if np.isfinite(f) and np.isfinite(ratio) else np.inf
        scored.append((0 if np.isfinite(pen) else 1, pen, origin, zz))
    scored.sort(key=lambda t: (t[0], t[1]))
    K = max(1, int(opt.multistart_solves))
    chosen = scored[:K]
    if z_scan is not None and not any(c[2] == "start scan" for c in chosen):
        chosen.append(next(c for c in scored if c[2] == "start scan"))
    stats["multistart_scoring_s"] = time.perf_counter() - t0
    stats["multistart_points"] = len(cands)
    results = []
    if opt.multistart_map is not None:
        o2 = replace(opt, multistart_map=None)
        outs = list(opt.multistart_map(_solve_start, [(prob.array, o2, prob.N, prob.refs, c[3]) for c in chosen]))
        for c, (zz, status, st) in zip(chosen, outs):
            stats["iterations"] += st["iterations"]
            stats["solve_s"] += st["solve_s"]
            results.append((c, zz, status, None))
    else:
        for c in chosen:
            sol = S._solve_with_refinement(prob, c[3].copy(), stats)
            results.append((c, sol[1], sol[2], sol))
    rows = []
    for c, zz, status, sol in results:
        v = prob.full_violations(zz)
        feas = bool(np.all(v <= 1e-6))
        kk, TT, ra, _, _ = (np.array(x).ravel() for x in prob.params_fun(zz, prob.p0, prob.ref))
        rows.append(dict(objective=float(S.prob_objective(prob, zz)), sum_T0_N=float(np.sum(TT)),
                         status=status, feasible=feas, start=c[2], start_score=c[1],
                         k_N_per_m=tuple(float(x) for x in kk),
                         pulley_scale=tuple(float(x) for x in ra / np.array([cc.radius_a_m for cc in prob.array.ccls])),
                         T0_N=tuple(float(x) for x in TT), _z=zz, _sol=sol))
    df = pd.DataFrame(rows)
    ok = df[(df.status.isin(S.SUCCESS)) & df.feasible]
    pick = (ok if len(ok) else df).objective.idxmin()
    best = df.loc[pick]
    sol = best["_sol"]
    if sol is None:  # solved on the map: polish on this process to get the multipliers
        sol = S._solve_with_refinement(prob, best["_z"].copy(), stats)
    # distinct optima: same objective (rel 1e-4) and log-k within 0.01 decade
    distinct = []
    for _, r_ in df.sort_values("objective").iterrows():
        lk = np.log10(r_.k_N_per_m)
        if not any(abs(r_.objective - d.objective) <= 1e-4 * max(1e-12, abs(d.objective))
                   and np.all(np.abs(lk - np.log10(d.k_N_per_m)) < 0.01) for d in distinct):
            distinct.append(r_)
    local = pd.DataFrame(distinct).drop(columns=["_z", "_sol"]).reset_index(drop=True)
    stats["multistart_s"] = time.perf_counter() - t0
    return sol, local


def multistart_hook(options: dict, prob: S._Problem, z: np.ndarray, stats: dict):
    """The ``first_solve`` of :func:`ccl_opt.sizing.nlp.size_nominal` for ``multistart > 0``:
    the multi-start from the start-scan point z."""
    return multistart(prob, z, stats, z_scan=z)
