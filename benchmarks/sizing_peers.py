"""The peers of the CCL sizing NLP, shared by ``bench_sizing.py`` and ``sizing_references.py``.

The problem (that of ``size_ccl(array, max_async_deg)`` with its defaults): per CCL a cable
stiffness k in [1e3, 1e7] N/m, a pretension T0 in [0, 1e5] N and a pulley scale s in
[0.5, 2] (both radii scaled; ``pulley="fixed"``: s = 1); minimize sum T0 subject to
max_t |async_i| <= max_async/(1 + 0.005) and max_t |dF_i| <= T0_i/(1 + 0.005) over the
flexible deployment to the latch (Eq. 21 with Eqs. 26-29; 0.005 is ``size_ccl``'s
``discretization_margin``).

Two peers:

* :class:`ScipyProblem` + :func:`run_slsqp`: the *fair SLSQP*.
  ``scipy.optimize.minimize(method="SLSQP")`` with scipy's forward-difference gradients
  on the problem in ``size_ccl``'s scaled variables x = [log10(k_i/k_ref), T0_i/T_ref,
  s_i] and with its objective sum(T0)/T_ref/m + 1e-3 sum(log10(k/k_ref))/m; every
  evaluation simulates to the latch with ``solve_ivp`` DOP853 (rtol 1e-8, atol 1e-11,
  dense output) on ``build_model(n).rhs`` compiled to C and called through CasADi's
  buffer API. The maxima are taken over the step nodes plus a uniform grid at
  ``simulate``'s default step. FD step eps 1e-4 in the scaled variables (about the square
  root of the evaluator's relative accuracy), ftol 1e-5 (see ``bench_sizing.py``'s
  docstring for why). :func:`slsqp_starts` are the starts of its global (multi-start)
  form, :func:`slsqp_multistart` runs it.
* :func:`blackbox_search`: a plain black-box search on the project's own
  ``simulate(array, cable_law="linear")`` (accuracy-driven step): ``points`` scrambled
  Sobol points (seed 0) over the per-CCL log10 k in [3, 5], every pulley at one scale
  (2 with free pulleys: large pulleys lower the cable force a torque needs; 1 with the
  paper's pulleys), objective sum_i max_t |dF_i| subject to max_t |async_i| <=
  max_async/1.005; Nelder-Mead (scipy, default tolerances, bounds log10 k in [3, 7])
  polishes the ``polish`` best feasible points. Infeasible points (async limit broken or
  no latch) are *rejected* (objective +inf, an extreme barrier): every point Nelder-Mead
  keeps is feasible. The design is T0_i = 1.005 max |dF_i|.

Every design is checked by :func:`verification`: ``ccl_opt.sizing.verify(array,
max_async, None)`` at ``simulate``'s accuracy-driven step.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ccl_opt.array import DEG, Array
from ccl_opt.compile import compiled, is_compiled
from ccl_opt.model import build_model
from ccl_opt.simulation import default_step, simulate
from ccl_opt.sizing import SizingOptions, paper_design, verify

#: size_ccl's discretization_margin: the NLP's limits are tightened by it
MARGIN = 0.005
#: the fair SLSQP's settings (see bench_sizing.py's docstring for the choice)
SLSQP_OPTIONS = dict(eps=1e-4, ftol=1e-5, maxiter=500)
RTOL, ATOL = 1e-8, 1e-11
#: the multi-start SLSQP's starts: one scrambled Sobol set (seed 0) of this dimension, so that
#: every array with up to MAX_CCLS CCLs uses the same 32 points (CCL i: coordinate i for
#: log10 k in START_LOG10_K, coordinate MAX_CCLS + i for s in the pulley-scale bounds)
MAX_CCLS = 5
START_LOG10_K = (3.0, 5.0)
SOBOL_SEED = 0


class BudgetExceeded(RuntimeError):
    pass


class ScipyProblem:
    """The sizing problem of ``size_ccl`` with its defaults, on a scipy-simulated model.

    x = [log10(k_i/k_ref) (m), T0_i/T_ref (m), s_i (m, only with free pulleys)], as
    ccl_opt's scaled variables; k_ref and T_ref are those of ``size_ccl``
    (``paper_design``'s stiffness and largest pretension)."""

    def __init__(self, array: Array, max_async_deg: float = 2.5, pulley: str = "free", rhs: str = "compiled",
                 rtol: float = RTOL, atol: float = ATOL, x0: np.ndarray | None = None):
        from scipy.integrate import solve_ivp

        if pulley not in ("free", "fixed"):
            raise ValueError(f"ScipyProblem: field 'pulley' = {pulley!r}; expected 'free' or 'fixed'")
        if rhs not in ("compiled", "vm"):
            raise ValueError(f"ScipyProblem: field 'rhs' = {rhs!r}; expected 'compiled' or 'vm'")
        self.solve_ivp = solve_ivp
        self.array, self.pulley, self.rhs_kind, self.rtol, self.atol = array, pulley, rhs, rtol, atol
        n = array.n
        self.n, self.m = n, n - 1
        m = self.m
        self.opt = opt = SizingOptions(max_async_deg=max_async_deg)
        ws = paper_design(array, max_async_deg)
        self.ws = ws
        self.k_ref = float(np.clip(ws.k_N_per_m.iloc[0], *opt.stiffness_bounds_N_per_m))
        self.T_ref = float(max(np.max(ws.T0_N.values), 1e-3))
        self.shrink = 1.0 / (1.0 + opt.discretization_margin)
        self.lim = max_async_deg * DEG * self.shrink
        self.w = opt.stiffness_weight
        klo, khi = opt.stiffness_bounds_N_per_m
        Tlo, Thi = opt.pretension_bounds_N
        slo, shi = opt.pulley_scale_bounds
        self.free_s = pulley == "free"
        ms = m if self.free_s else 0
        self.lb = np.r_[np.full(m, math.log10(klo / self.k_ref)), np.full(m, Tlo / self.T_ref), np.full(ms, slo)]
        self.ub = np.r_[np.full(m, math.log10(khi / self.k_ref)), np.full(m, Thi / self.T_ref), np.full(ms, shi)]
        self.x_paper = np.clip(np.r_[np.log10(ws.k_N_per_m.values / self.k_ref), ws.T0_N.values / self.T_ref,
                                     np.ones(ms)], self.lb, self.ub)
        self.x0 = self.x_paper if x0 is None else np.clip(np.asarray(x0, dtype=float), self.lb, self.ub)
        self.ra0 = np.array([c.radius_a_m for c in array.ccls])
        self.rb0 = np.array([c.radius_b_m for c in array.ccls])
        self.rho = -self.ra0 / self.rb0  # fixed by the stowed angles, independent of s
        t0 = time.perf_counter()
        self.model = build_model(n)
        self.rhs = self.model.rhs  # SX Function (CasADi's VM)
        self.rhs_compiled = False
        if rhs == "compiled":
            f = compiled(self.model.rhs)
            self.rhs_compiled = is_compiled(f)
            buf, ev = f.buffer()
            self._xin = np.zeros(2 * n)
            self._pin = np.array(self.model.layout.pack(array), dtype=float).ravel().copy()
            self._out = np.zeros(2 * n)
            buf.set_arg(0, memoryview(self._xin))
            buf.set_arg(1, memoryview(self._pin))
            buf.set_res(0, memoryview(self._out))
            self._buf, self._ev = buf, ev
        self.setup_s = time.perf_counter() - t0  # in process (the compile cache may be warm)
        self.t_max = 200.0
        self._memo: dict[bytes, dict] = {}
        self.n_sim = 0
        self.sim_s = 0.0
        self.n_rhs = 0
        self.n_not_latched = 0
        self.deadline = math.inf

    # -- design <-> x ------------------------------------------------------------------------
    def scales(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x[2 * self.m:], dtype=float) if self.free_s else np.ones(self.m)

    def design(self, x: np.ndarray) -> Array:
        m = self.m
        k = self.k_ref * 10 ** x[:m]
        T0 = self.T_ref * x[m:2 * m]
        s = self.scales(x)
        return self.array.with_ccls(stiffness_N_per_m=k, pretension_N=np.maximum(T0, 0.0),
                                    radius_a_m=s * self.ra0, radius_b_m=s * self.rb0)

    def x_of(self, arr: Array) -> np.ndarray:
        k = np.array([c.stiffness_N_per_m for c in arr.ccls])
        T0 = np.array([c.pretension_N for c in arr.ccls])
        s = np.array([c.radius_a_m for c in arr.ccls]) / self.ra0
        return np.r_[np.log10(k / self.k_ref), T0 / self.T_ref, s if self.free_s else []]

    def x_from(self, k_N_per_m, T0_N, scale) -> np.ndarray:
        """x of a design given per CCL (k, T0, pulley scale; the scale ignored with fixed pulleys)."""
        k, T0, s = (np.broadcast_to(np.asarray(v, dtype=float), (self.m,)) for v in (k_N_per_m, T0_N, scale))
        return np.clip(np.r_[np.log10(k / self.k_ref), T0 / self.T_ref, s if self.free_s else []], self.lb, self.ub)

    def sum_T0_N(self, x: np.ndarray) -> float:
        return float(self.T_ref * np.sum(x[self.m:2 * self.m]))

    # -- evaluation ----------------------------------------------------------------------------
    def simulate(self, x: np.ndarray) -> dict:
        key = np.asarray(x, dtype=float).tobytes()
        hit = self._memo.get(key)
        if hit is not None:
            return hit
        if time.perf_counter() > self.deadline:
            raise BudgetExceeded
        t0 = time.perf_counter()
        n, m = self.n, self.m
        arr = self.design(np.asarray(x, dtype=float))
        p = self.model.layout.pack(arr)
        calls = [0]
        if self.rhs_kind == "compiled":
            xin, out, ev = self._xin, self._out, self._ev
            self._pin[:] = np.asarray(p, dtype=float).ravel()

            def f(t, y):
                calls[0] += 1
                xin[:] = y
                ev()
                return out.copy()
        else:
            rhs = self.rhs

            def f(t, y):
                calls[0] += 1
                return np.asarray(rhs(y, p)).ravel()

        def latch(t, y):
            return y[0]

        latch.terminal = True
        latch.direction = -math.copysign(1.0, arr.stowed_angles_rad[0])
        y0 = np.r_[arr.stowed_angles_rad, np.zeros(n)]
        sol = self.solve_ivp(f, (0.0, self.t_max), y0, method="DOP853", rtol=self.rtol, atol=self.atol,
                             events=latch, dense_output=True)
        latched = sol.status == 1 and len(sol.t_events[0]) > 0
        T = float(sol.t_events[0][0]) if latched else float(sol.t[-1])
        h = default_step(arr)
        tt = np.union1d(sol.t[sol.t <= T], np.linspace(0.0, T, int(math.ceil(T / h)) + 1))
        Y = sol.sol(tt)
        asyn = self.rho[:, None] * Y[:m] - Y[1:n]
        k = np.array([c.stiffness_N_per_m for c in arr.ccls])
        rb = np.array([c.radius_b_m for c in arr.ccls])
        dF = (k * rb)[:, None] * asyn  # no cable damping in this case (Eq. 29)
        out = {"max_async_rad": np.abs(asyn).max(axis=1), "max_dF_N": np.abs(dF).max(axis=1), "latched": latched,
               "t_latch_s": T, "steps": int(sol.t.size - 1), "grid": int(tt.size), "rhs_calls": calls[0]}
        self.n_sim += 1
        self.n_rhs += calls[0]
        self.n_not_latched += int(not latched)
        self.sim_s += time.perf_counter() - t0
        if len(self._memo) > 8:
            self._memo.clear()
        self._memo[key] = out
        return out

    def objective(self, x: np.ndarray) -> float:
        m = self.m
        return float(np.sum(x[m:2 * m]) / m + self.w * np.sum(x[:m]) / m)

    def constraints(self, x: np.ndarray) -> np.ndarray:
        """>= 0 when met: [1 - max|async_i|/lim ; (T0_i/(1+eps) - max|dF_i|)/T_ref]."""
        m = self.m
        s = self.simulate(x)
        return np.r_[1.0 - s["max_async_rad"] / self.lim,
                     (self.shrink * self.T_ref * x[m:2 * m] - s["max_dF_N"]) / self.T_ref]


def run_slsqp(prob: ScipyProblem, budget_s: float, options: dict | None = None, log=print) -> dict:
    """SLSQP from ``prob.x0`` within a wall-time budget (the last completed iterate if it is
    spent, flagged). Returns the run's figures and its final x (key ``x``)."""
    from scipy.optimize import minimize

    options = dict(SLSQP_OPTIONS, **(options or {}))
    hist = []
    last = {"x": prob.x0.copy()}
    t0 = time.perf_counter()
    prob.deadline = t0 + budget_s
    n_sim0, sim_s0, n_rhs0 = prob.n_sim, prob.sim_s, prob.n_rhs

    def cb(xk):
        last["x"] = np.array(xk, dtype=float)
        c = prob.constraints(last["x"])
        hist.append({"iteration": len(hist) + 1, "objective": prob.objective(last["x"]),
                     "min_constraint": float(np.min(c)), "simulations": prob.n_sim - n_sim0,
                     "elapsed_s": time.perf_counter() - t0})
        if log is not None:
            h = hist[-1]
            log(f"    SLSQP it {h['iteration']:3d}  f {h['objective']:.6f}  min g {h['min_constraint']:+.2e}  "
                f"sims {h['simulations']:4d}  {h['elapsed_s']:7.1f} s")

    res = None
    stopped = False
    try:
        res = minimize(prob.objective, prob.x0, method="SLSQP", bounds=list(zip(prob.lb, prob.ub)),
                       constraints=[{"type": "ineq", "fun": prob.constraints}], callback=cb, options=options)
    except BudgetExceeded:
        stopped = True
    wall = time.perf_counter() - t0
    prob.deadline = math.inf
    x = np.array(res.x, dtype=float) if res is not None else last["x"]
    nit = int(res.nit) if res is not None else len(hist)
    out = {
        "wall_s": wall, "budget_s": budget_s, "stopped_by_budget": stopped,
        "converged": bool(res is not None and res.success),
        "status": (int(res.status) if res is not None else None),
        "message": (str(res.message) if res is not None else f"stopped by the {budget_s:g} s budget; last completed iterate"),
        "iterations": nit, "s_per_iteration": wall / max(nit, 1),
        "scipy_nfev": (int(res.nfev) if res is not None else None),
        "scipy_njev": (int(res.njev) if res is not None else None),
        "simulations": prob.n_sim - n_sim0, "simulation_s": prob.sim_s - sim_s0, "rhs_calls": prob.n_rhs - n_rhs0,
        "options": options, "history": hist, "x": x,
    }
    out["us_per_rhs_call"] = 1e6 * out["simulation_s"] / max(out["rhs_calls"], 1)
    out["s_per_simulation"] = out["simulation_s"] / max(out["simulations"], 1)
    return out


# -- JSON -------------------------------------------------------------------------------------------------------
def plain(o):
    """JSON-able copy: DataFrames as records, numpy as Python, NaN/inf as None, other objects
    as their repr."""
    import pandas as pd

    if isinstance(o, pd.DataFrame):
        return plain(o.to_dict(orient="records"))
    if isinstance(o, dict):
        return {str(k): plain(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [plain(v) for v in o]
    if isinstance(o, np.ndarray):
        return plain(o.tolist())
    if isinstance(o, (np.bool_, bool)):
        return bool(o)
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, (np.floating, float)):
        return float(o) if math.isfinite(float(o)) else None
    if o is None or isinstance(o, (int, str)):
        return o
    return repr(o)


# -- designs and their verification ---------------------------------------------------------------------
def design_rows(arr: Array, base: Array) -> list[dict]:
    """Per CCL: k, T0, radii and pulley scale (radius_a over the base array's)."""
    return [dict(ccl=i + 1, k_N_per_m=c.stiffness_N_per_m, T0_N=c.pretension_N, radius_a_m=c.radius_a_m,
                 radius_b_m=c.radius_b_m, pulley_scale=c.radius_a_m / b.radius_a_m)
            for i, (c, b) in enumerate(zip(arr.ccls, base.ccls))]


def array_of(base: Array, rows: list[dict]) -> Array:
    """``base`` with the per-CCL k, T0 and pulley scale of ``rows`` (as :func:`design_rows`)."""
    s = np.array([r["pulley_scale"] for r in rows])
    return base.scaled_pulleys(s).with_ccls(stiffness_N_per_m=[r["k_N_per_m"] for r in rows],
                                            pretension_N=[r["T0_N"] for r in rows])


def verification(arr: Array, max_async_deg: float) -> dict:
    """``verify(arr, max_async_deg, None)`` at simulate's accuracy-driven step: all ok
    (and latched), the step and scheme it used, the smallest margins and every row."""
    try:
        v, dep = verify(arr, max_async_deg, None)
    except (FloatingPointError, ValueError, RuntimeError) as exc:
        return {"ok": False, "error": str(exc)}
    a = v[v.constraint.str.startswith("max |async|")]
    s = v[v.constraint.str.startswith("max |dF|")]
    return {"ok": bool(v["ok"].all()) and bool(dep.latched), "latched": bool(dep.latched),
            "step": "simulate's accuracy-driven step (dt_s=None, rtol 1e-4)", "dt_s": dep.dt_s, "scheme": dep.scheme,
            "est_rel_error": dep.est_rel_error,
            "min_margin_async_deg": float(a.margin.min()), "min_margin_slack_N": float(s.margin.min()),
            "rows": v.to_dict(orient="records")}


# -- the multi-start SLSQP ----------------------------------------------------------------------------------
def sobol_unit(points: int = 32, dim: int = 2 * MAX_CCLS, seed: int = SOBOL_SEED) -> np.ndarray:
    from scipy.stats import qmc

    return qmc.Sobol(dim, scramble=True, seed=seed).random_base2(int(math.ceil(math.log2(points))))[:points]


def slsqp_starts(prob: ScipyProblem, points: int = 32) -> np.ndarray:
    """The multi-start SLSQP's starts (rows of x): the same scrambled Sobol points (seed 0,
    dimension 2 MAX_CCLS) for every array; CCL i takes log10 k from coordinate i over
    START_LOG10_K and, with free pulleys, s from coordinate MAX_CCLS + i over the scale
    bounds; T0_i = 1.005 max |dF_i| of that (k, s) on the peer's own evaluator (one
    simulation per start, charged to the peer), i.e. the slack constraints hold at the start."""
    m = prob.m
    if m > MAX_CCLS:
        raise ValueError(f"slsqp_starts: {m} CCLs; the start set covers at most {MAX_CCLS}")
    u = sobol_unit(points)
    lo, hi = START_LOG10_K
    slo, shi = prob.opt.pulley_scale_bounds
    X = []
    for q in u:
        k = 10 ** (lo + q[:m] * (hi - lo))
        s = slo + q[MAX_CCLS:MAX_CCLS + m] * (shi - slo)
        x = prob.x_from(k, np.zeros(m), s)
        dF = prob.simulate(x)["max_dF_N"]
        x[m:2 * m] = np.clip((1.0 + MARGIN) * dF / prob.T_ref, prob.lb[m:2 * m], prob.ub[m:2 * m])
        X.append(x)
    return np.array(X)


def slsqp_multistart(prob: ScipyProblem, points: int = 32, budget_s: float = 120.0, maxiter: int = 100,
                     log=print, starts: np.ndarray | None = None) -> dict:
    """SLSQP from each of :func:`slsqp_starts` (or from the rows x of ``starts``), each run
    capped at ``maxiter`` iterations and ``budget_s`` (a converging run takes 15-30
    iterations; a run that stalls on the L1 merit's line search repeats its iterate to the
    cap, so the cap bounds the time it wastes; a capped run's last iterate still counts if
    it verifies); the best design that verifies. Every run's figures are kept (``runs``)."""
    t0 = time.perf_counter()
    X0 = slsqp_starts(prob, points) if starts is None else np.asarray(starts, dtype=float)
    points = len(X0)
    starts_s = time.perf_counter() - t0
    runs, best = [], None
    for j, x0 in enumerate(X0):
        prob.x0 = x0
        sl = run_slsqp(prob, budget_s, {"maxiter": maxiter}, log=None)
        x = sl.pop("x")
        sl.pop("history")
        arr = prob.design(x)
        g = prob.constraints(x)
        ver = verification(arr, prob.opt.max_async_deg)
        row = {"start": j, "x0": x0, "x": x, "sum_T0_N": prob.sum_T0_N(x), "objective": prob.objective(x),
               "min_constraint": float(np.min(g)), "verifies": ver["ok"], **{k: sl[k] for k in (
                   "wall_s", "stopped_by_budget", "converged", "message", "iterations", "simulations")}}
        runs.append(row)
        if log is not None:
            log(f"    start {j:2d}: sum T0 {row['sum_T0_N']:9.4f} N  min g {row['min_constraint']:+.1e}  "
                f"verifies {ver['ok']}  {sl['iterations']:3d} it  {sl['wall_s']:6.1f} s  {sl['message'][:40]}")
        if ver["ok"] and (best is None or row["sum_T0_N"] < best[0]["sum_T0_N"]):
            best = (row, arr, ver)
    wall = time.perf_counter() - t0
    out = {"wall_s": wall, "starts_s": starts_s, "points": points, "budget_per_start_s": budget_s,
           "maxiter_per_start": maxiter, "runs": runs,
           "feasible_runs": int(sum(r["verifies"] for r in runs))}
    if best is not None:
        row, arr, ver = best
        out.update(sum_T0_N=row["sum_T0_N"], best_start=row["start"], table=design_rows(arr, prob.array),
                   verification=ver)
    return out


# -- the black-box search ---------------------------------------------------------------------------------------
def blackbox_search(array: Array, max_async_deg: float = 2.5, pulley: str = "free", points: int = 2048,
                    polish: int = 12, seed: int = SOBOL_SEED, box=(3.0, 5.0), bounds=(3.0, 7.0),
                    log=print) -> dict:
    """The Sobol-plus-Nelder-Mead search on ``simulate()`` (see the module docstring)."""
    from scipy.optimize import minimize
    from scipy.stats import qmc

    if pulley not in ("free", "fixed"):
        raise ValueError(f"blackbox_search: field 'pulley' = {pulley!r}; expected 'free' or 'fixed'")
    t0 = time.perf_counter()
    m = array.n - 1
    scale = SizingOptions().pulley_scale_bounds[1] if pulley == "free" else 1.0
    base = array.scaled_pulleys(scale)
    lim_deg = max_async_deg / (1.0 + MARGIN)
    count = {"simulations": 0, "not_latched": 0, "failed": 0}

    def evaluate(lk):
        arr = base.with_ccls(stiffness_N_per_m=10.0 ** np.asarray(lk, dtype=float))
        count["simulations"] += 1
        try:
            dep = simulate(arr, cable_law="linear")
        except (FloatingPointError, ValueError, RuntimeError):
            count["failed"] += 1
            return math.inf, np.full(m, np.nan), np.full(m, np.nan)
        r = dep.row()
        dF = np.array([r[f"max_abs_dF_ccl{i + 1}_N"] for i in range(m)])
        a = np.array([r[f"max_abs_async_ccl{i + 1}_deg"] for i in range(m)])
        latched = bool(dep.latched)
        count["not_latched"] += int(not latched)
        feasible = latched and bool(np.all(np.isfinite(dF))) and float(np.max(a)) <= lim_deg
        return float(np.sum(dF)) if feasible else math.inf, dF, a

    u = qmc.Sobol(m, scramble=True, seed=seed).random_base2(int(math.ceil(math.log2(points))))[:points]
    lo, hi = box
    P = lo + u * (hi - lo)
    F = np.array([evaluate(p)[0] for p in P])
    sample_s = time.perf_counter() - t0
    feas = np.flatnonzero(np.isfinite(F))
    order = feas[np.argsort(F[feas], kind="stable")][:polish]
    if log is not None:
        log(f"    {points} Sobol points in {sample_s:.1f} s: {feas.size} feasible, best {F[order[0]] if order.size else math.nan:.4f} N")
    polished = []
    for j in order:
        res = minimize(lambda lk: evaluate(lk)[0], P[j], method="Nelder-Mead", bounds=[bounds] * m)
        polished.append({"start_log10_k": P[j], "start_sum_dF_N": float(F[j]), "log10_k": np.array(res.x),
                         "sum_dF_N": float(res.fun), "nfev": int(res.nfev), "nit": int(res.nit),
                         "message": str(res.message)})
        if log is not None:
            log(f"    NM from {F[j]:.4f} N -> {res.fun:.4f} N ({res.nfev} evaluations)")
    wall = time.perf_counter() - t0
    out = {"wall_s": wall, "sample_s": sample_s, "points": points, "feasible_points": int(feas.size),
           "polished": polished, "simulations": count["simulations"], "not_latched": count["not_latched"],
           "failed_simulations": count["failed"], "pulley_scale": scale,
           "infeasible_points": "rejected (objective +inf: an extreme barrier)"}
    if polished:
        best = min(polished, key=lambda q: q["sum_dF_N"])
        f, dF, a = evaluate(best["log10_k"])
        arr = base.with_ccls(stiffness_N_per_m=10.0 ** best["log10_k"], pretension_N=(1.0 + MARGIN) * dF)
        out.update(sum_max_dF_N=f, sum_T0_N=float(np.sum((1.0 + MARGIN) * dF)), max_abs_dF_N=dF,
                   max_abs_async_deg=a, table=design_rows(arr, array), verification=verification(arr, max_async_deg))
    return out
