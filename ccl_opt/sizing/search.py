"""The global search of the sizing problem: deterministic, its starts solved in parallel.

The peak tension is not monotone in the cable stiffness (the release transient and the
end-of-deployment pulse excite the cables at stiffness-dependent phases), so the problem
has many local optima, and a local solve finds the one of its start's basin. The search:

1. **Sampled stage.** A scrambled Sobol set (seeded: ``search_seed``) over the free
   log-stiffnesses, every free pulley at its upper bound (with the linear law and no
   friction the motion depends on k s^2 only and T0 = max |dF| falls as 1/s, so the
   largest pulley is best for a given k s^2; the local solves free it again). Each point
   is scored on the problem's own transcription: its latch time by secant steps, T0_i =
   max |dF_i| (cubic Hermite peaks) over the tightened slack limit, and the objective,
   multiplied by (max |async| / limit)^2 where the asynchronous limit is broken (a point
   a little past the limit is as promising as one just inside: the optimum sits on it).
2. **Local stage.** The ``search_solves`` best points, at least DISTINCT_DECADES apart in
   every free log-stiffness, are each solved by IPOPT inside a box of BOX_DECADES around
   them (re-centred while the solution sits on the box's edge), so that each solve stays
   in its start's basin.
3. The best solution that meets every constraint is the design; the distinct optima
   found are ``Design.local_optima``.

Both stages run on the run's ``workers`` processes; every point and every solve is a
deterministic function of its start, and the results are gathered in the order of the
starts, so the design is the same bit for bit with any number of workers.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
import pandas as pd

from ccl_opt.array import DEG, Array
from ccl_opt.sizing import local as L
from ccl_opt.sizing.options import SizingOptions
from ccl_opt.sizing.problem import NLP_STEPS_PER_FASTEST_PERIOD as NLP_STEPS, SizingProblem, nominal_scenario

#: half-width of a local solve's box in every free log10 stiffness (decades)
BOX_DECADES = 0.25
#: re-centrings of a box whose solution sits on its edge
BOX_RECENTRES = 4
#: two starts of the local stage differ by at least this much in some log10 stiffness
DISTINCT_DECADES = 0.08
#: node refinements of a search-stage solve (its result is polished only if it is among the best)
SEARCH_NODE_ROUNDS = 3
#: the search-stage solutions polished to convergence (the best distinct ones)
POLISHED = 3
#: IPOPT iterations of a search-stage solve
SEARCH_MAX_ITER = 150
#: a quick solve whose objective rises above this many times its start's is stopped: with
#: bearing friction a higher pretension also slows the panels, and such a solve heads for
#: designs of hundreds of times its start's pretension until its iteration limit (measured
#: with fresh node rounds on the locked wing: 7 of its 12 quick solves rose to 250-1,480x
#: and ended at 79-1,460x, against a 52 N optimum; with warm rounds 7 of 12 meet the cap).
#: Solves that end light rise far too on their way (IPOPT's first steps raise T0; measured
#: with fresh rounds on paper n = 3..6 and the locked wing: up to 83x), so the cap is well
#: above that.
SEARCH_OBJECTIVE_CAP = 200.0
#: points of the sampled stage per free stiffness dimension (at least MIN_POINTS). The
#: sampled stage is cheap (a few ms a point on the ensemble engine) and the NLP's feasible
#: basins in log k are narrow: at n = 4, 577 points (192 per dimension) led to a 15.23 N
#: optimum, 2,048 points to 13.25 N; a Nelder-Mead stage on the transcription's score from
#: the best sampled points and optima found nothing better at n = 3..5 and doubled the time
POINTS_PER_DIM = 683
MIN_POINTS = 1024
#: two local optima are one when their objectives agree to this and their log10 k to DISTINCT_DECADES
SAME_OPTIMUM_RTOL = 1e-4
#: the sampled stage declares the limit infeasible when even its least asynchronous point
#: (the stiffest corner of the bounds, every free pulley at its upper scale, is one of them)
#: exceeds the limit by this factor: no local solve is started
INFEASIBLE_RATIO = 1.5
#: before the sampled stage, its stiffest corner is simulated alone: when even it exceeds the
#: limit by this factor (twice INFEASIBLE_RATIO, room for a softer point whose vibration
#: happens to be smaller: quasi-statically the asynchronous angle falls as 1/(k s^2), Eq. 50),
#: the limit is declared infeasible at once, without the scan (max_async 0.01 deg on the
#: locked wing: corner 0.0986 deg, the least of its 2,734 scanned points, which took 66 s).
#: Measured with the full scan at 0.01 deg on the paper arrays n = 2..6, the locked wing and
#: the unequal panels: the corner was the least asynchronous point of every scan.
EARLY_INFEASIBLE_RATIO = 3.0


def search_dims(prob: SizingProblem) -> list[int]:
    """Entries of z the sampled stage varies: the free (or shared) log-stiffnesses."""
    return sorted({j for j in prob.index["k"] if j is not None})


def sample_box(prob: SizingProblem, opt: SizingOptions) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) of the sampled stage in the free log10 k/k_ref entries: the bounds,
    the upper one capped at twice the paper's Eq. 50 stiffness for the pulleys at their
    upper bound (q = k s^2 is what the motion sees; Eq. 50's k meets the asynchronous
    limit quasi-statically, and stiffer cables only take the tensions toward the rigid
    limit, the paper's rule, far above the optima; the local solves may go stiffer)."""
    dims = search_dims(prob)
    lo, hi = prob.lbz[dims].copy(), prob.ubz[dims].copy()
    sidx = [prob.index["s"][i] for i in range(prob.m)]
    s_hi = np.array([prob.ubz[j] if j is not None else 1.0 for j in sidx])
    cap = math.log10(2.0) - 2.0 * math.log10(float(np.min(s_hi)))  # log10 (2 k_ref / s^2)
    hi = np.minimum(hi, np.maximum(lo + 0.5, cap))
    return lo, hi


def _start_z(prob: SizingProblem, z0: np.ndarray) -> np.ndarray:
    """z0 with every free pulley scale at its upper bound."""
    z = z0.copy()
    for j in {j for j in prob.index["s"] if j is not None}:
        z[j] = prob.ubz[j]
    return z


#: the sampled stage's grid: steps per period of the fastest mode (coarser than the NLP's:
#: it ranks starts, the local solves decide)
SCAN_STEPS_PER_PERIOD = 20.0
#: the sampled stage rolls out to this multiple of the reference deployment time (longer if
#: hinge 1 has not latched by then)
SCAN_OVERSHOOT = 1.4


def scan_score(prob: SizingProblem, z: np.ndarray):
    """:func:`score` of the sampled stage for an array without locks, in one rollout: the
    deployment run past its reference time on a coarse grid, the latch located by the
    cubic Hermite of theta_1 between nodes, the peaks taken up to it. Returns (w with the
    latch time and T0 set, objective or inf, async ratio)."""
    from ccl_opt.simulation.hermite import hermite_crossing

    if prob.lock_hinges or prob.opt.n_steps is not None:
        return score(prob, z)
    shrink, lim = prob.limits()
    w = np.r_[z, np.full(prob.nw - prob.nz, 1.0)]
    h = prob.step_target(w, 0) * NLP_STEPS / SCAN_STEPS_PER_PERIOD
    tau = SCAN_OVERSHOOT * prob.ref[2]
    for _ in range(4):
        w = L.set_plan(prob, w, 0, (0,), [tau], h)
        ev = prob.evaluate(w, 0, rates=True)
        th1 = ev["theta"][0] / prob.scenarios[0].p0[prob.lay.slices["theta_stow"]][0]
        cross = np.nonzero(th1 <= 0.0)[0]
        if cross.size:
            break
        tau *= 2.0
    else:
        return w, math.inf, math.inf
    c = int(cross[0])
    t = ev["t"]
    if c == 0:
        return w, math.inf, math.inf
    t_latch = hermite_crossing(t[c - 1], t[c], ev["Y"][2 * prob.m, c - 1], ev["Y"][2 * prob.m, c],
                               ev["dY"][2 * prob.m, c - 1], ev["dY"][2 * prob.m, c])
    # the peaks of every step up to the latch (the last step's whole interpolant: a bound)
    sub = {k: (v[:, : c + 1] if isinstance(v, np.ndarray) and v.ndim == 2 else v) for k, v in ev.items()}
    sub["t"] = t[: c + 1]
    rows = np.arange(2 * prob.m)
    vp, _ = prob.step_peaks(sub, 0, rows, np.ones(rows.size))
    vm, _ = prob.step_peaks(sub, 0, rows, -np.ones(rows.size))
    top = np.maximum(np.max(vp, axis=1), np.max(vm, axis=1))
    asy, dF = top[: prob.m], top[prob.m:]
    w = L.set_plan(prob, w, 0, (0,), [t_latch], prob.step_target(w, 0))
    if not np.all(np.isfinite(top)):
        return w, math.inf, math.inf
    return with_peak_pretension(prob, w, dF, lim, asy)


def with_peak_pretension(prob: SizingProblem, w: np.ndarray, dF: np.ndarray, lim: float, asy: np.ndarray):
    """(w with T0_i = max |dF_i| over the tightened slack limit, its objective, the async
    ratio max |async| / lim): the sampled stage's score of a simulated design."""
    shrink, _ = prob.limits()
    ratio = float(np.max(asy) / lim)
    T0 = dF / shrink / prob.scenarios[0].cT
    for i, j in enumerate(prob.index["T0"]):
        if j is not None:
            v = max(T0[i], prob.opt.min_pretension_N) / prob.ref[1]
            w[j] = max(v, w[j]) if prob.opt.pretension == "shared" and i else v
    w[: prob.nz] = np.clip(w[: prob.nz], prob.lbz, prob.ubz)
    return w, prob.objective(w), ratio


def score(prob: SizingProblem, z: np.ndarray, w_tau: float = 1.0):
    """(w, objective or inf, async ratio) of a design z: its latch time by secant steps
    (the lock plan too, for an array with locks), T0 from its peak tensions over the
    tightened slack limit."""
    shrink, lim = prob.limits()
    w = np.r_[z, np.full(prob.nw - prob.nz, w_tau)]
    try:
        w = L.plan_scenario(prob, w, 0)
        pk = prob.peaks(w, 0)
    except (ValueError, FloatingPointError, RuntimeError):
        return w, math.inf, math.inf
    if not (np.all(np.isfinite(pk["async"])) and np.all(np.abs(pk["events"]) < 1e-8)):
        return w, math.inf, math.inf
    return with_peak_pretension(prob, w, pk["dF"], lim, pk["async"])


_PROBLEMS: dict = {}


def worker_problem(key):
    """This process's problem of a (array, options, refs) key (built once per key)."""
    import hashlib
    import pickle

    h = hashlib.sha1(pickle.dumps(key)).hexdigest()
    prob = _PROBLEMS.get(h)
    if prob is None:
        if len(_PROBLEMS) > 4:
            _PROBLEMS.clear()
        array, opt, refs = key[0], key[1], dict(key[2])
        prob = _PROBLEMS[h] = SizingProblem(array, opt, refs, [nominal_scenario(array)])
    return prob


def problem_key(array: Array, opt: SizingOptions, refs: dict):
    return (array, replace(opt, progress=None, start=None), tuple(sorted(refs.items())))


#: accuracy of the sampled stage's simulations (it ranks starts; the local solves decide)
SCAN_RTOL = 1e-3


def scan_rows(arrays: list) -> list:
    """The sampled stages' simulations: simulate's row of every array (linear law, to
    SCAN_RTOL) by the ensemble engine (:func:`ccl_opt.simulation.ensemble.simulate_rows`),
    an array it hands back by :func:`ccl_opt.simulation.simulate`; None where both fail."""
    from ccl_opt.simulation import simulate
    from ccl_opt.simulation.ensemble import simulate_rows

    try:
        rows = simulate_rows(arrays, cable_law="linear", rtol=SCAN_RTOL)
    except (ValueError, FloatingPointError, RuntimeError):
        rows = [None] * len(arrays)
    out = []
    for arr, row in zip(arrays, rows):
        if row is None:
            try:
                row = simulate(arr, cable_law="linear", rtol=SCAN_RTOL).row()
            except (ValueError, FloatingPointError, RuntimeError):
                row = None
        out.append(row)
    return out


def _score_many(arg) -> list:
    """Worker: scores of a chunk of starts (z rows), each simulated by the simulation
    engine (:func:`ccl_opt.simulation.ensemble.simulate_rows`, the verification's engine;
    an array it hands back, e.g. one whose locks engage before hinge 1 latches, by
    :func:`ccl_opt.simulation.simulate`) to the latch of hinge 1, with the linear law:
    T0_i = max |dF_i| over the tightened slack limit, the async ratio, and the event
    times (the lock plan) the local solve starts from."""
    key, Z = arg
    prob = worker_problem(key)
    arrays = [prob.sized_array(np.r_[z, np.ones(prob.nw - prob.nz)]) for z in Z]
    _, lim = prob.limits()
    return [_scored(prob, z, row, lim) for z, row in zip(Z, scan_rows(arrays))]


def _scored(prob: SizingProblem, z: np.ndarray, row: dict | None, lim: float):
    """(w, objective or inf, async ratio, plan, phase durations) of one simulated start."""
    m = prob.m
    if row is None or not row.get("latched", False):
        return (np.r_[z, 1.0], math.inf, math.inf, [0], [prob.ref[2]])
    dF = np.array([row[f"max_abs_dF_ccl{i + 1}_N"] for i in range(m)])
    asy = np.array([row[f"max_abs_async_ccl{i + 1}_deg"] for i in range(m)]) * DEG
    t1 = float(row.get("t_latch_hinge1_s", row["t_deploy_s"]))
    ev = sorted((float(row[f"t_latch_hinge{h + 1}_s"]), h) for h in prob.lock_hinges
                if h != 0 and np.isfinite(row.get(f"t_latch_hinge{h + 1}_s", np.nan))
                and row[f"t_latch_hinge{h + 1}_s"] < t1)
    plan = [h for _, h in ev] + [0]
    times = [t for t, _ in ev] + [t1]
    taus = list(np.diff(np.r_[0.0, times]))
    w = np.r_[z, np.ones(prob.nw - prob.nz)]
    w, f, ratio = with_peak_pretension(prob, w, dF, lim, asy)
    return (w, f, ratio, plan, taus)


def _solve_one(arg) -> dict:
    """Worker: one boxed local solve from a start (w, plan, steps); ``polish``: to
    convergence (grid and lock plan checked, the box re-centred), else the search stage's
    quick solve (the grid fine enough for the box's stiffest corner, SEARCH_NODE_ROUNDS
    node refinements, no re-centring)."""
    key, w, plan, steps, polish = arg
    prob = worker_problem(key)
    stats = L.new_stats()
    t0 = time.perf_counter()
    w = np.asarray(w, dtype=float)
    if polish:
        prob.set_scenarios([replace(prob.scenarios[0], plan=tuple(plan), steps=tuple(steps))])
        sol = boxed_solve(prob, w, stats)
    else:
        # a sampled start: its plan and phase durations (s) from the simulation, the grid fine
        # enough for the box's stiffest corner, each duration solved on it
        dims = search_dims(prob)
        wc = w.copy()
        wc[dims] = np.minimum(prob.ubz[dims], w[dims] + BOX_DECADES)
        h = prob.step_target(np.r_[wc[: prob.nz], np.ones(len(plan))], 0) if prob.scenarios else None
        w = L.set_plan(prob, w[: prob.nz], 0, tuple(plan), list(steps), h)
        for k in range(len(plan)):
            w = L.solve_phase_duration(prob, w, 0, k)
        stats["objective_start"] = float(prob.objective(w))
        sol = boxed_solve(prob, w, stats, recentres=0, grid=False, node_rounds=SEARCH_NODE_ROUNDS,
                          ipopt={"max_iter": SEARCH_MAX_ITER},
                          objective_cap=SEARCH_OBJECTIVE_CAP * stats["objective_start"]
                          if stats["objective_start"] > 0 else None)
    return {"w": sol.w, "status": sol.status, "stats": stats, "plan": list(prob.scenarios[0].plan),
            "steps": list(prob.scenarios[0].steps), "wall_s": time.perf_counter() - t0, "res": sol.res,
            "layout": sol.layout}


def boxed_solve(prob: SizingProblem, w: np.ndarray, stats: dict, decades: float = BOX_DECADES,
                recentres: int = BOX_RECENTRES, grid: bool = True, node_rounds: int = L.MAX_NODE_ROUNDS,
                ipopt: dict | None = None, objective_cap: float | None = None) -> L.Solved:
    """A local solve inside a box of ``decades`` around w's free log-stiffnesses (the other
    design entries within their bounds), re-centred (at most ``recentres`` times) while the
    solution sits on an edge of the box that is not a bound of the problem; stopped where
    its objective exceeds ``objective_cap`` (:func:`ccl_opt.sizing.local.solve_local`)."""
    dims = search_dims(prob)
    sol = None
    for _ in range(recentres + 1):
        lo, hi = prob.lbz.copy(), prob.ubz.copy()
        lo[dims] = np.maximum(prob.lbz[dims], w[dims] - decades)
        hi[dims] = np.minimum(prob.ubz[dims], w[dims] + decades)
        sol = L.solve_local(prob, w, stats, box=(lo, hi), grid=grid, node_rounds=node_rounds, ipopt=ipopt,
                            objective_cap=objective_cap)
        if not sol.ok:
            return sol
        w = sol.w
        z = w[dims]
        edge = ((np.abs(z - lo[dims]) < 1e-6) & (lo[dims] > prob.lbz[dims])) | (
            (np.abs(z - hi[dims]) < 1e-6) & (hi[dims] < prob.ubz[dims]))
        if not edge.any():
            return sol
        stats["box_recentres"] = stats.get("box_recentres", 0) + 1
    return sol


def _batched(mp, fn, items: list, workers: int, opt: SizingOptions, stage: str, detail: str,
             units=lambda item: 1) -> list:
    """``mp(fn, items)`` in batches of a few per worker, with a progress event (stage,
    done, total, estimated time left; counted in ``units`` of an item) after each batch;
    the results in the items' order."""
    out: list = []
    size = max(1, 4 * workers)
    total = sum(units(it) for it in items)
    done = 0
    t0 = time.perf_counter()
    for a in range(0, len(items), size):
        part = items[a:a + size]
        out += list(mp(fn, part))
        done += sum(units(it) for it in part)
        if opt.progress is not None:
            el = time.perf_counter() - t0
            opt.progress({"kind": "stage", "stage": stage, "detail": detail, "done": done, "total": total,
                          "eta_s": el / max(done, 1) * (total - done)})
    return out


def _map(workers: int):
    """A map over ``workers`` processes (a context manager), or the builtin one."""
    from contextlib import nullcontext

    if workers <= 1:
        return nullcontext(lambda fn, it: [fn(a) for a in it])
    from ccl_opt.executor import process_map

    return process_map(workers, ["ccl_opt.sizing.search"])


def global_search(array: Array, opt: SizingOptions, refs: dict, z0: np.ndarray, stats: dict, mapper=None):
    """The search of the module docstring. Returns (the best local solve's dict with ``w``,
    ``status`` ..., the table of distinct local optima, the problem)."""
    from scipy.stats import qmc

    t0 = time.perf_counter()
    prob = SizingProblem(array, opt, refs, [nominal_scenario(array)])
    dims = search_dims(prob)
    key = problem_key(array, opt, refs)
    base = _start_z(prob, z0)
    npts = opt.search_points or max(MIN_POINTS, POINTS_PER_DIM * max(1, len(dims)))
    starts = [base]
    if dims:
        lo, hi = sample_box(prob, opt)
        u = qmc.Sobol(len(dims), scramble=True, seed=opt.search_seed).random_base2(int(math.ceil(math.log2(npts))))
        for q in u[:npts]:
            z = base.copy()
            z[dims] = lo + q * (hi - lo)
            starts.append(z)
        z = base.copy()  # the stiffest corner: the least asynchronous design the bounds allow
        z[dims] = prob.ubz[dims]
        starts.append(z)
    Z = np.array(starts)
    if dims:  # the stiffest corner first: a limit it misses by far is refused in seconds
        corner = _score_many((key, Z[-1:]))
        r = corner[0][2]
        if math.isfinite(r) and r > EARLY_INFEASIBLE_RATIO:
            stats["search_points"] = 1
            stats["search_s"] = time.perf_counter() - t0
            stats["search_infeasible_ratio"] = r
            return None, _optima_table(prob, []), prob, corner
    workers = max(1, int(opt.workers))
    chunks = [(key, Z[a:a + 16]) for a in range(0, len(Z), 16)]
    own = mapper is None
    ctx = _map(workers) if own else None
    mp = ctx.__enter__() if own else mapper
    try:
        scored = [r for part in _batched(mp, _score_many, chunks, workers, opt, "global search: sampled stage",
                                         "points simulated", units=lambda c: len(c[1])) for r in part]
        stats["search_points"] = len(Z)
        stats["search_scan_s"] = time.perf_counter() - t0
        # penalized ranking; ties broken by the start's index (deterministic)
        ranked = []
        for i, (w, f, r, plan, steps) in enumerate(scored):
            pen = f * max(1.0, r) ** 2 if math.isfinite(f) and math.isfinite(r) else math.inf
            ranked.append((0 if math.isfinite(pen) else 1, pen, i))
        ranked.sort()
        least = min((x[2] for x in scored if math.isfinite(x[2])), default=math.inf)
        if math.isfinite(least) and least > INFEASIBLE_RATIO:  # the limit cannot be met: say so now
            stats["search_s"] = time.perf_counter() - t0
            stats["search_infeasible_ratio"] = least
            return None, _optima_table(prob, []), prob, scored
        K = opt.search_solves or (4 + 2 * max(1, len(dims)))
        chosen = []
        for _, pen, i in ranked:
            if not math.isfinite(pen):
                break
            zi = scored[i][0][dims]
            if all(np.max(np.abs(zi - scored[c][0][dims])) >= DISTINCT_DECADES for c in chosen) or not dims:
                chosen.append(i)
            if len(chosen) >= K:
                break
        if not chosen:
            stats["search_s"] = time.perf_counter() - t0
            return None, _optima_table(prob, []), prob, scored
        t1 = time.perf_counter()
        jobs = [(key, scored[i][0], scored[i][3], scored[i][4], False) for i in chosen]
        quick = _batched(mp, _solve_one, jobs, workers, opt, "global search: local solves",
                         f"{len(jobs)} starts in boxes of +-{BOX_DECADES:g} decades")
        for r, i in zip(quick, chosen):
            r["start"] = i
        stats["search_local_s"] = time.perf_counter() - t1
        # the best distinct quick solutions (by objective, then start), polished to convergence
        t2 = time.perf_counter()
        # (a quick solve whose node refinement ran out of its SEARCH_NODE_ROUNDS is unfinished,
        # not failed: the polish goes on from it)
        order = sorted(quick, key=lambda r: (0 if r["status"] in L.SUCCESS else 1, _quick_objective(prob, r),
                                             r["start"]))
        pick = []
        for r in order:
            if r["status"] not in L.SUCCESS + (L.NODES_NOT_CONVERGED,):
                continue
            if all(np.max(np.abs(r["w"][dims] - q["w"][dims])) >= DISTINCT_DECADES for q in pick) or not dims:
                pick.append(r)
            if len(pick) >= POLISHED:
                break
        polished = _batched(mp, _solve_one, [(key, r["w"], r["plan"], r["steps"], True) for r in pick], workers, opt,
                            "global search: polish", f"the best {len(pick)} distinct optima")
        for r, q in zip(polished, pick):
            r["start"] = q["start"]
        results = polished + [r for r in quick if not any(r is q for q in pick)]
        stats["search_polish_s"] = time.perf_counter() - t2
    finally:
        if own:
            ctx.__exit__(None, None, None)
    score_of = {x[2]: x[1] for x in ranked}
    for r in results:
        r["start_score"] = score_of[r["start"]]
        stats["iterations"] += r["stats"]["iterations"]
        stats["solve_s"] += r["stats"]["solve_s"]
    for r in results:  # every optimum checked on this process's problem
        prob.set_scenarios([replace(prob.scenarios[0], plan=tuple(r["plan"]), steps=tuple(r["steps"]))])
        r["objective"] = prob.objective(r["w"])
        r["feasible"] = bool(r["status"] in L.SUCCESS and feasible(prob, r["w"]))
        r["sum_T0_N"] = float(np.sum(prob.design(r["w"])["T0"]))
    table = _optima_table(prob, results)
    ok = [r for r in results if r["feasible"]]
    pool = ok if ok else results
    best = min(pool, key=lambda r: (r["objective"], r["start"]))
    prob.set_scenarios([replace(prob.scenarios[0], plan=tuple(best["plan"]), steps=tuple(best["steps"]))])
    stats["search_s"] = time.perf_counter() - t0
    stats["search_solves"] = len(results)
    stats["search_capped"] = sum(int(r["stats"].get("objective_capped", 0)) for r in results)
    return best, table, prob, scored


def _quick_objective(prob: SizingProblem, r: dict) -> float:
    return prob.objective(r["w"])


#: scaled violation up to which an optimum counts as meeting its rows. The peak windows of
#: the transcription hold the cubic Hermite peaks only at their sample points, so a converged
#: solve leaves up to about 1e-6 between them (measured on the locked wing: 1.0e-6, on both
#: sides of a 1e-6 tolerance for two optima: the lighter, 52.36 N, was discarded for 150.58 N).
#: 1e-5 is ten times that, and far inside the discretization margin (5e-3 by default) that the
#: re-simulated verification then checks. 1e-4 was too loose: optima further outside their
#: rows were picked (paper n = 3: 7.5898 N instead of 7.5883 N on a finer grid and on the
#: smooth law, and a rounded design that failed its verification).
FEASIBLE_TOL = 1e-5


def feasible(prob: SizingProblem, w: np.ndarray, tol: float = FEASIBLE_TOL) -> bool:
    """Every scenario of the problem meets its events and peak rows at w (within tol)."""
    for j in range(len(prob.scenarios)):
        ev = prob.evaluate(w, j, rates=True)
        if np.max(np.abs(ev["events"])) > 1e-6:
            return False
        if any(v[4] > tol for v in prob.peak_violations(w, j, ev)):
            return False
    return True


def _optima_table(prob: SizingProblem, results: list) -> pd.DataFrame:
    """The distinct local optima (objective within SAME_OPTIMUM_RTOL and log10 k within
    DISTINCT_DECADES of a better one are the same), best first."""
    cols = ["objective", "sum_T0_N", "status", "feasible", "start", "start_score", "k_N_per_m", "pulley_scale", "T0_N"]
    rows = []
    dims = search_dims(prob)
    # feasible optima first, so that a quick solve's infeasible near-copy of a polished
    # optimum is the duplicate dropped, never the polished one
    for r in sorted(results, key=lambda r: (not r["feasible"], r["objective"], r["start"])):
        d = prob.design(r["w"])
        lk = r["w"][dims]
        dup = any(abs(r["objective"] - o["objective"]) <= SAME_OPTIMUM_RTOL * max(1e-12, abs(o["objective"]))
                  and np.all(np.abs(lk - o["_lk"]) < DISTINCT_DECADES) for o in rows)
        if dup:
            continue
        rows.append(dict(objective=r["objective"], sum_T0_N=r["sum_T0_N"], status=r["status"], feasible=r["feasible"],
                         start=r["start"], start_score=r["start_score"], k_N_per_m=tuple(float(x) for x in d["k"]),
                         pulley_scale=tuple(float(x) for x in d["s"]), T0_N=tuple(float(x) for x in d["T0"]), _lk=lk))
    rows.sort(key=lambda o: (o["objective"], o["start"]))
    df = pd.DataFrame(rows, columns=cols + ["_lk"])
    return df.drop(columns=["_lk"]).reset_index(drop=True)
