"""Benchmark: the CCL sizing NLP (issue 4, Performance) against a scipy SLSQP baseline.

Case: the paper's array ``paper_array(n)``, n = 3 and n = 6, asynchronous-angle limit
2.5 deg, every other option at its default (k, T0 and pulley scale free per CCL).

1. **ccl_opt** ``size_ccl(paper_array(n), 2.5)`` (the library call a user makes), each
   call in a fresh Python process:
   * *cold*: ``CCL_OPT_CACHE`` points to a new, empty temporary folder, so every C
     library (the NLP trajectory and its Jacobian, the verification's step chunk, the
     ideal-curve and output functions) is generated and compiled inside the timed call;
     this is the time *with compilation included*;
   * *warm*: a second fresh process on the same, now filled, cache folder (C code is
     still generated and hashed, not compiled).
   Wall time is that of the ``size_ccl`` call (import of ccl_opt reported apart).
   Recorded: IPOPT status and iterations, build/solve split, time per iteration,
   objective, ``design.success`` and the verification margins. Targets (compilation
   included, i.e. the cold call): n = 3 < 10 s, n = 6 < 60 s.
   After the timed call the warm child also reproduces, through the library's own
   functions (``ccl_opt.sizing.nlp._refs/_Problem/_warm_start/_scan_start``, the first
   grid of ``size_nominal``), the start that ``size_ccl``'s start scan picked, and times
   that scan (warm cache); the baseline starts there.

2. **Baseline** (the "fair peer"), in this process: ``scipy.optimize.minimize(method="SLSQP")``
   with scipy's own forward-difference gradients, on the same problem:
   * decision variables per CCL, scaled as ccl_opt scales them: log10(k/k_ref),
     T0/T_ref, pulley scale s; the final time is not a variable: each evaluation
     simulates to the latch (terminal event theta_1 = 0);
   * bounds k in [1e3, 1e7] N/m, T0 in [0, 1e5] N, s in [0.5, 2];
   * objective sum(T0)/T_ref/m + w * sum(log10(k/k_ref))/m with w = ``stiffness_weight``
     (1e-3), exactly the objective of ``size_ccl`` (``_Problem.solver_for``);
   * constraints as max-over-time (non-smooth) functions, tightened by the same
     ``discretization_margin`` (0.5 %): 1 - max_t |async_i| / (2.5 deg/1.005) >= 0 and
     (T0_i/1.005 - max_t |dF_i|)/T_ref >= 0;
   * start: **the same start as size_ccl's IPOPT**, i.e. the point its start scan picked
     (see 1.). The headline ratios do *not* charge the scan's time to SLSQP (a bias in
     SLSQP's favour); the ratios with the scan's time charged are reported beside them;
   * model: ``solve_ivp`` DOP853, rtol 1e-8, atol 1e-11, dense output, right-hand side
     ``build_model(n).rhs`` **compiled to C** (``ccl_opt.compile.compiled``) and called
     through CasADi's buffer API (as ``bench_simulation``'s scipy peer); its cold compile
     (fresh process, empty cache: ``build_model`` + C code generation + compilation) is
     measured and added to SLSQP's time for the *cold* ratio;
     max |async_i| and max |dF_i| are taken over the step nodes plus a uniform grid at
     ``simulate``'s default step (1/60 of the fastest linearized period, <= 2 ms), i.e.
     twice as fine as the NLP's grid (1/30 of the period); the ``accuracy`` block checks
     both against a fine rk6 reference at ccl_opt's optimum;
   * FD step eps = 1e-4 in the scaled variables, chosen a priori as about the square
     root of the evaluator's relative accuracy (rtol 1e-8); ftol 1e-5. SLSQP stops when
     the objective change *and the sum of the constraint violations* are below ftol.
     ftol 1e-5 was chosen after ftol 1e-8 (the earlier setting) and 1e-6 stalled at n = 3
     from the scan's start: SLSQP came within 4e-6 of the optimum in 6 iterations, then
     its L1-merit line search rejected every step to the nearly feasible neighbour and
     it repeated the same iterate (sum of violations 4.07e-6 > ftol) until maxiter. The
     violation ftol 1e-5 lets through is 500 times below the 0.5 % discretization margin
     both methods add; the stall is kept as the secondary run ``scan_start_ftol_1e-6``
     (30 s budget). The full mode also
     runs SLSQP with scipy's default eps (1.5e-8) for n = 3 (``slsqp_default_eps``) and
     compares forward-difference Jacobians for several steps at the start
     (``fd_probe``), so the choice can be judged;
   * a wall-time budget (20 min for n = 3, 10 min for n = 6): the evaluator stops the run
     when it is spent and the last completed iterate is reported, flagged.
   Its design is verified by ``ccl_opt.sizing.nlp.verify`` (re-simulation margins).
   Secondary SLSQP runs (``slsqp_variants``, n = 3 in the full mode), labelled and not
   used for the ratios: from the paper's design (``paper_design``) with the compiled
   rhs, and the old configuration (paper's design, rhs on CasADi's VM).

3. **Ratios and comparison**: SLSQP time / ccl_opt time, *warm* (SLSQP's rhs already
   compiled / ccl_opt's cache filled) and *cold* (SLSQP + its rhs's cold compile against
   ccl_opt's cold call), objectives, per-CCL designs side by side, and the straight
   segment between the two designs (objective and worst constraint on the scipy
   evaluator) to tell whether they lie in one feasible basin. Target (issue 11): warm
   ratio >= 3 for n = 3 and n = 6, and cold ratio > 1. When SLSQP stops on its budget,
   its time is a lower bound and so is the ratio.

Both designs are also verified by the same ``verify(array, 2.5, None)`` at
``simulate``'s default step (apples to apples); ``design.success`` is ccl_opt's own
verification at half the NLP step.

Outputs: ``results/benchmarks/sizing.json`` (everything) and ``sizing.csv`` (one row per
n and method), written atomically; ``--quick`` (n = 2, 5 s SLSQP budget) writes nothing
unless ``--out`` is given.

Run from the repository root with ccl_opt importable, e.g.::

    PYTHONPATH=. python benchmarks/bench_sizing.py [--quick] [--out DIR] [--n 3 6]
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from ccl_opt.study.output.folders import write_text_atomic as _atomic_write
from ccl_opt.study.output.provenance import environment, json_default, loadavg

import numpy as np

import ccl_opt
from ccl_opt.array import DEG, Array, paper_array
from ccl_opt.compile import compiled, is_compiled
from ccl_opt.model import build_model
from ccl_opt.simulation import default_step, simulate
from ccl_opt.sizing.nlp import SizingOptions, paper_design, verify

MAX_ASYNC_DEG = 2.5
TARGET_S = {3: 10.0, 6: 60.0}
#: issue 11: size_ccl at least this many times faster than the fair SLSQP peer, warm
TARGET_WARM_RATIO = 3.0
#: ... and faster (ratio > 1) cold, compile time included on both sides
TARGET_COLD_RATIO = 1.0
DEFAULT_OUT = Path(__file__).resolve().parents[1] / "results" / "benchmarks"
CHILD_MARK = "@@BENCH_SIZING_JSON@@"


@dataclass(frozen=True)
class Config:
    mode: str
    ns: tuple[int, ...]
    slsqp_budget_s: dict
    fd_probe: bool
    segment_points: int
    ref_step_divisor: int
    default_eps_ns: tuple[int, ...] = ()
    variant_ns: tuple[int, ...] = ()  # secondary SLSQP runs (paper start; old VM configuration)
    child_timeout_s: float = 1800.0
    slsqp: dict = field(default_factory=lambda: dict(eps=1e-4, ftol=1e-5, maxiter=500))
    rtol: float = 1e-8
    atol: float = 1e-11
    rhs: str = "compiled"  # "compiled" (C, buffer API) or "vm" (CasADi's VM)
    start: str = "scan"  # "scan" (size_ccl's start-scan point) or "paper" (paper_design)


FULL = Config("full", (3, 6), {3: 1200.0, 6: 600.0, "other": 600.0}, True, 11, 10, default_eps_ns=(3,),
              variant_ns=(3,))
QUICK = Config("quick", (2,), {"other": 5.0}, False, 5, 4, variant_ns=(2,))
#: secondary SLSQP runs: (config changes, wall budget in s or None for the case's budget)
VARIANTS = {"paper_start_compiled_rhs": (dict(start="paper", rhs="compiled"), None),
            "scan_start_ftol_1e-6": (dict(start="scan", rhs="compiled", slsqp={"ftol": 1e-6}), 30.0),
            "paper_start_vm_rhs_ftol_1e-8 (old configuration)": (dict(start="paper", rhs="vm", slsqp={"ftol": 1e-8}),
                                                                 None)}


# -- ccl_opt in a fresh process -----------------------------------------------------------------------
def scan_start(array: Array, max_async_deg: float) -> dict:
    """The start size_ccl's IPOPT starts from on its first grid, reproduced through the
    library's own functions (the first lines of ``size_nominal``), and the scan's time."""
    from ccl_opt.sizing import nlp

    t0 = time.perf_counter()
    opt = nlp.SizingOptions(max_async_deg=max_async_deg)
    opt.check(array)
    refs, _, ws = nlp._refs(array, opt)
    ws_arr = array.with_ccls(stiffness_N_per_m=ws.k_N_per_m.values)
    N = opt.n_steps or nlp._required_steps(ws_arr, refs["Tf"])
    prob = nlp._Problem(array, opt, N, dict(refs))
    z = nlp._warm_start(prob, ws, opt)
    t1 = time.perf_counter()
    z, f = nlp._scan_start(prob, z, opt.start_scan)
    t2 = time.perf_counter()
    arr = nlp._sized_array(prob, z)
    return {"problem_s": t1 - t0, "scan_s": t2 - t1, "objective": f, "N": N, "start_scan_points": opt.start_scan,
            "table": [dict(ccl=i + 1, k_N_per_m=c.stiffness_N_per_m, T0_N=c.pretension_N, radius_a_m=c.radius_a_m,
                           radius_b_m=c.radius_b_m) for i, c in enumerate(arr.ccls)]}


def child_main(n: int, max_async_deg: float, with_scan: bool = False) -> int:
    """Run size_ccl once and print its figures as JSON (the body of the child process);
    with ``with_scan``, then (untimed by the size_ccl figure) its start scan's point."""
    t0 = time.perf_counter()
    from ccl_opt.sizing import size_ccl  # noqa: F401  (import timed)

    t1 = time.perf_counter()
    d = size_ccl(paper_array(n), max_async_deg)
    t2 = time.perf_counter()
    out = {
        "import_s": t1 - t0,
        "wall_s": t2 - t1,
        "status": d.status,
        "success": bool(d.success),
        "stats": d.stats,
        "table": d.table.to_dict(orient="records"),
        "verification": d.verification.to_dict(orient="records"),
        "active": d.active.to_dict(orient="records"),
        "cache_dir": os.environ.get("CCL_OPT_CACHE"),
    }
    if with_scan:
        out["scan_start"] = scan_start(paper_array(n), max_async_deg)
    print(CHILD_MARK + json.dumps(out, default=json_default))
    return 0


def run_child(n: int, cache: str, timeout: float, with_scan: bool = False) -> dict:
    root = Path(ccl_opt.__file__).resolve().parents[1]
    env = dict(os.environ, CCL_OPT_CACHE=cache,
               PYTHONPATH=str(root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env.pop("CCL_OPT_NO_COMPILE", None)
    t0 = time.perf_counter()
    try:
        p = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", str(n), str(MAX_ASYNC_DEG)]
                           + (["--scan"] if with_scan else []),
                           env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout:g} s", "process_wall_s": time.perf_counter() - t0}
    wall = time.perf_counter() - t0
    line = next((ln for ln in p.stdout.splitlines() if ln.startswith(CHILD_MARK)), None)
    if p.returncode != 0 or line is None:
        return {"error": f"exit {p.returncode}: {p.stderr[-800:]}", "process_wall_s": wall}
    r = json.loads(line[len(CHILD_MARK):])
    r["process_wall_s"] = wall
    r["cache_files"] = sorted(f.name for f in Path(cache).glob("*.so"))
    return r


def rhs_cold_compile_s(n: int, timeout: float = 600.0) -> dict:
    """The SLSQP peer's compile cost: build_model(n) and compiled(rhs) in a fresh process
    with an empty compile cache."""
    root = Path(ccl_opt.__file__).resolve().parents[1]
    code = ("import time; t0 = time.perf_counter(); from ccl_opt.model import build_model; "
            "from ccl_opt.compile import compiled, is_compiled; t1 = time.perf_counter(); "
            f"m = build_model({n}); t2 = time.perf_counter(); f = compiled(m.rhs); t3 = time.perf_counter(); "
            "print(t1 - t0, t2 - t1, t3 - t2, is_compiled(f))")
    with tempfile.TemporaryDirectory(prefix="ccl_opt_cache_") as cache:
        env = dict(os.environ, CCL_OPT_CACHE=cache,
                   PYTHONPATH=str(root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        env.pop("CCL_OPT_NO_COMPILE", None)
        try:
            p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=timeout)
            imp, build, comp, ok = p.stdout.split()
        except (subprocess.SubprocessError, ValueError, OSError) as exc:
            return {"seconds": None, "error": str(exc)[:300]}
    return {"seconds": float(build) + float(comp), "build_model_s": float(build), "compile_s": float(comp),
            "import_s": float(imp), "compiled": ok == "True",
            "note": "fresh process, empty cache: build_model(n) + C generation and compilation of its rhs"}


# -- the scipy baseline ------------------------------------------------------------------------------------
class BudgetExceeded(RuntimeError):
    pass


class ScipyProblem:
    """The sizing problem of ``size_ccl`` with its defaults, on a scipy-simulated model.

    x = [log10(k_i/k_ref) (m), T0_i/T_ref (m), s_i (m)], as ccl_opt's scaled variables."""

    def __init__(self, array: Array, cfg: Config, max_async_deg: float = MAX_ASYNC_DEG,
                 x0: np.ndarray | None = None):
        from scipy.integrate import solve_ivp

        self.solve_ivp = solve_ivp
        self.array, self.cfg = array, cfg
        n = array.n
        self.n, self.m = n, n - 1
        m = self.m
        self.opt = opt = SizingOptions(max_async_deg=max_async_deg)
        ws = paper_design(array, max_async_deg)
        self.ws = ws
        # the references of ccl_opt.sizing.nlp._refs
        self.k_ref = float(np.clip(ws.k_N_per_m.iloc[0], *opt.stiffness_bounds_N_per_m))
        self.T_ref = float(max(np.max(ws.T0_N.values), 1e-3))
        self.shrink = 1.0 / (1.0 + opt.discretization_margin)
        self.lim = max_async_deg * DEG * self.shrink
        self.w = opt.stiffness_weight
        klo, khi = opt.stiffness_bounds_N_per_m
        Tlo, Thi = opt.pretension_bounds_N
        slo, shi = opt.pulley_scale_bounds
        self.lb = np.r_[np.full(m, math.log10(klo / self.k_ref)), np.full(m, Tlo / self.T_ref), np.full(m, slo)]
        self.ub = np.r_[np.full(m, math.log10(khi / self.k_ref)), np.full(m, Thi / self.T_ref), np.full(m, shi)]
        self.x_paper = np.clip(np.r_[np.log10(ws.k_N_per_m.values / self.k_ref), ws.T0_N.values / self.T_ref,
                                     np.ones(m)], self.lb, self.ub)
        self.x0 = self.x_paper if x0 is None else np.clip(np.asarray(x0, dtype=float), self.lb, self.ub)
        self.ra0 = np.array([c.radius_a_m for c in array.ccls])
        self.rb0 = np.array([c.radius_b_m for c in array.ccls])
        self.rho = -self.ra0 / self.rb0  # fixed by the stowed angles, independent of s
        t0 = time.perf_counter()
        self.model = build_model(n)
        self.rhs = self.model.rhs  # SX Function (CasADi's VM)
        self.rhs_compiled = False
        if cfg.rhs == "compiled":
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
        elif cfg.rhs != "vm":
            raise ValueError(f"rhs {cfg.rhs!r}")
        self.setup_s = time.perf_counter() - t0  # in process (the compile cache may be warm)
        self.t_max = 200.0
        self._memo: dict[bytes, tuple] = {}
        self.n_sim = 0
        self.sim_s = 0.0
        self.n_rhs = 0
        self.n_not_latched = 0
        self.deadline = math.inf

    # -- design <-> x ------------------------------------------------------------------------
    def design(self, x: np.ndarray) -> Array:
        m = self.m
        k = self.k_ref * 10 ** x[:m]
        T0 = self.T_ref * x[m:2 * m]
        s = x[2 * m:]
        return self.array.with_ccls(stiffness_N_per_m=k, pretension_N=np.maximum(T0, 0.0),
                                    radius_a_m=s * self.ra0, radius_b_m=s * self.rb0)

    def x_of(self, arr: Array) -> np.ndarray:
        k = np.array([c.stiffness_N_per_m for c in arr.ccls])
        T0 = np.array([c.pretension_N for c in arr.ccls])
        s = np.array([c.radius_a_m for c in arr.ccls]) / self.ra0
        return np.r_[np.log10(k / self.k_ref), T0 / self.T_ref, s]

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
        if self.cfg.rhs == "compiled":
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
        sol = self.solve_ivp(f, (0.0, self.t_max), y0, method="DOP853", rtol=self.cfg.rtol, atol=self.cfg.atol,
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


def run_slsqp(prob: ScipyProblem, budget_s: float, log=print) -> dict:
    from scipy.optimize import minimize

    cfg = prob.cfg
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
        h = hist[-1]
        log(f"    SLSQP it {h['iteration']:3d}  f {h['objective']:.6f}  min g {h['min_constraint']:+.2e}  "
            f"sims {h['simulations']:4d}  {h['elapsed_s']:7.1f} s")

    res = None
    stopped = False
    try:
        res = minimize(prob.objective, prob.x0, method="SLSQP", bounds=list(zip(prob.lb, prob.ub)),
                       constraints=[{"type": "ineq", "fun": prob.constraints}], callback=cb,
                       options=dict(cfg.slsqp))
    except BudgetExceeded:
        stopped = True
    wall = time.perf_counter() - t0
    prob.deadline = math.inf
    x = np.array(res.x, dtype=float) if res is not None else last["x"]
    nit = int(res.nit) if res is not None else len(hist)
    out = {
        "wall_s": wall,
        "budget_s": budget_s,
        "stopped_by_budget": stopped,
        "converged": bool(res is not None and res.success),
        "status": (int(res.status) if res is not None else None),
        "message": (str(res.message) if res is not None else f"stopped by the {budget_s:g} s budget; last completed iterate"),
        "iterations": nit,
        "s_per_iteration": wall / max(nit, 1),
        "scipy_nfev": (int(res.nfev) if res is not None else None),
        "scipy_njev": (int(res.njev) if res is not None else None),
        "simulations": prob.n_sim - n_sim0,
        "simulation_s": prob.sim_s - sim_s0,
        "rhs_calls": prob.n_rhs - n_rhs0,
        "history": hist,
        "x": x,
    }
    out["us_per_rhs_call"] = 1e6 * out["simulation_s"] / max(out["rhs_calls"], 1)
    out["s_per_simulation"] = out["simulation_s"] / max(out["simulations"], 1)
    return out


def fd_probe(prob: ScipyProblem, x: np.ndarray) -> dict:
    """Constraint Jacobians at x by forward differences with several steps and by central
    differences at 1e-4 and 1e-3; max |J_a - J_b| / max |J| for pairs of them."""
    g0 = prob.constraints(x)

    def jac(h, central=False):
        J = np.zeros((g0.size, x.size))
        for j in range(x.size):
            e = np.zeros(x.size)
            e[j] = h
            if central:
                J[:, j] = (prob.constraints(x + e) - prob.constraints(x - e)) / (2 * h)
            else:
                J[:, j] = (prob.constraints(x + e) - g0) / h
        return J

    Js = {"forward 1.5e-8": jac(1.4901161193847656e-08), "forward 1e-6": jac(1e-6), "forward 1e-4": jac(1e-4),
          "central 1e-4": jac(1e-4, central=True), "central 1e-3": jac(1e-3, central=True)}
    scale = max(float(np.max(np.abs(Js["central 1e-4"]))), 1e-300)
    names = list(Js)
    pairs = [{"a": a, "b": b, "max_abs_dev_over_max_abs_J": float(np.max(np.abs(Js[a] - Js[b])) / scale)}
             for k, a in enumerate(names) for b in names[k + 1:]]
    return {"x": "the SLSQP start", "pairs": pairs}


# -- helpers -------------------------------------------------------------------------------------------------
def ccl_array(base: Array, table: list[dict]) -> Array:
    return base.with_ccls(stiffness_N_per_m=[r["k_N_per_m"] for r in table],
                          pretension_N=[r["T0_N"] for r in table],
                          radius_a_m=[r["radius_a_m"] for r in table],
                          radius_b_m=[r["radius_b_m"] for r in table])


def design_rows(arr: Array, base: Array) -> list[dict]:
    return [dict(ccl=i + 1, k_N_per_m=c.stiffness_N_per_m, T0_N=c.pretension_N, radius_a_m=c.radius_a_m,
                 radius_b_m=c.radius_b_m, pulley_scale=c.radius_a_m / b.radius_a_m)
            for i, (c, b) in enumerate(zip(arr.ccls, base.ccls))]


def verification(arr: Array) -> dict:
    """verify() at simulate's default step: rows, all ok, latched, min margins."""
    try:
        v, dep = verify(arr, MAX_ASYNC_DEG, None)
    except (FloatingPointError, ValueError) as exc:
        return {"ok": False, "error": str(exc)}
    a = v[v.constraint.str.startswith("max |async|")]
    s = v[v.constraint.str.startswith("max |dF|")]
    return {"ok": bool(v["ok"].all()) and bool(dep.latched), "latched": bool(dep.latched), "dt_s": dep.dt_s,
            "min_margin_async_deg": float(a.margin.min()), "min_margin_slack_N": float(s.margin.min()),
            "rows": v.to_dict(orient="records")}


def accuracy(prob: ScipyProblem, arr: Array, nlp_table: list[dict], divisor: int) -> dict:
    """max |dF_i| and max |async_i| at ccl_opt's optimum: NLP grid (size_ccl's table) and
    the scipy evaluator against an rk6 reference at default_step/divisor."""
    dt = default_step(arr) / divisor
    t0 = time.perf_counter()
    ref = simulate(arr, dt_s=dt, scheme="rk6").row()
    ref_s = time.perf_counter() - t0
    m = arr.n - 1
    rdF = np.array([ref[f"max_abs_dF_ccl{i + 1}_N"] for i in range(m)])
    ras = np.array([ref[f"max_abs_async_ccl{i + 1}_deg"] for i in range(m)])
    nlp_dF = np.array([r["max_abs_dF_N"] for r in nlp_table])
    nlp_as = np.array([r["max_abs_async_deg"] for r in nlp_table])
    sp = prob.simulate(prob.x_of(arr))
    return {
        "reference": f"ccl_opt simulate rk6, dt {dt:.3g} s (default_step/{divisor}), node maxima; {ref_s:.1f} s",
        "ref_max_abs_dF_N": rdF, "ref_max_abs_async_deg": ras,
        "nlp_grid_rel_err_dF": np.abs(nlp_dF / rdF - 1), "nlp_grid_rel_err_async": np.abs(nlp_as / ras - 1),
        "scipy_rel_err_dF": np.abs(sp["max_dF_N"] / rdF - 1),
        "scipy_rel_err_async": np.abs(sp["max_async_rad"] / DEG / ras - 1),
        "scipy_steps": sp["steps"], "scipy_grid_points": sp["grid"], "scipy_rhs_calls": sp["rhs_calls"],
    }


def segment(prob: ScipyProblem, xa: np.ndarray, xb: np.ndarray, points: int) -> list[dict]:
    rows = []
    for lam in np.linspace(0.0, 1.0, points):
        x = (1 - lam) * xa + lam * xb
        c = prob.constraints(x)
        rows.append({"lambda": float(lam), "objective": prob.objective(x), "sum_T0_N": float(prob.T_ref * np.sum(x[prob.m:2 * prob.m])),
                     "min_constraint": float(np.min(c))})
    return rows


# -- one case -----------------------------------------------------------------------------------------------
def _slsqp_settings(prob: ScipyProblem, cfg: Config, start: str) -> dict:
    return {"method": "SLSQP", "gradients": "scipy forward differences ('2-point')", **cfg.slsqp,
            "integrator": "solve_ivp DOP853", "rtol": cfg.rtol, "atol": cfg.atol,
            "rhs": ("build_model(n).rhs compiled to C (ccl_opt.compile.compiled), CasADi buffer API"
                    if cfg.rhs == "compiled" else "build_model(n).rhs on CasADi's VM (one call per rhs evaluation)"),
            "rhs_kind": cfg.rhs, "rhs_is_compiled": prob.rhs_compiled, "rhs_setup_in_process_s": prob.setup_s,
            "max over": "DOP853 step nodes + dense output on a uniform grid at default_step (<= 2 ms)",
            "x": "[log10(k/k_ref), T0/T_ref, s] per CCL", "k_ref_N_per_m": prob.k_ref, "T_ref_N": prob.T_ref,
            "start": start}


def _slsqp_case(prob: ScipyProblem, cfg: Config, base: Array, budget: float, start: str, log) -> tuple[dict, np.ndarray]:
    t0 = time.perf_counter()
    g_ws = prob.constraints(prob.x0)
    ws_eval_s = time.perf_counter() - t0
    sl = run_slsqp(prob, budget, log=log)
    xs = sl.pop("x")
    sl_arr = prob.design(xs)
    g = prob.constraints(xs)
    sl.update({
        "settings": _slsqp_settings(prob, cfg, start),
        "start_min_constraint": float(np.min(g_ws)), "start_objective": prob.objective(prob.x0),
        "start_eval_s": ws_eval_s, "x0": prob.x0,
        "objective": prob.objective(xs), "sum_T0_N": float(prob.T_ref * np.sum(xs[prob.m:2 * prob.m])),
        "min_constraint": float(np.min(g)), "feasible_on_own_model": bool(np.min(g) >= -1e-6),
        "table": design_rows(sl_arr, base), "verify_default_step": verification(sl_arr),
        "not_latched_evaluations": prob.n_not_latched,
    })
    return sl, xs


def _ratio(num, den):
    return num / den if (num is not None and den) else None


def run_case(n: int, cfg: Config, log=print) -> dict:
    from dataclasses import replace

    base = paper_array(n)
    target = TARGET_S.get(n)
    case = {"n": n, "array": f"paper_array({n})", "max_async_deg": MAX_ASYNC_DEG, "target_s": target,
            "loadavg_start": loadavg()}
    # 1. ccl_opt, cold then warm, each in a fresh process; the warm child also reproduces the start scan
    log(f"n = {n}: ccl_opt size_ccl, cold (empty cache) ...")
    with tempfile.TemporaryDirectory(prefix="ccl_opt_cache_") as cache:
        cold = run_child(n, cache, cfg.child_timeout_s)
        log(f"  cold: {cold.get('wall_s', float('nan')):.2f} s" + (f"  ERROR {cold['error']}" if "error" in cold else ""))
        log(f"n = {n}: ccl_opt size_ccl, warm (cache present, fresh process), then its start scan ...")
        warm = run_child(n, cache, cfg.child_timeout_s, with_scan=cfg.start == "scan")
        log(f"  warm: {warm.get('wall_s', float('nan')):.2f} s" + (f"  ERROR {warm['error']}" if "error" in warm else ""))
    case["loadavg_after_ccl_opt"] = loadavg()
    cc = {"cold": {k: v for k, v in cold.items() if k not in ("table", "verification", "active", "scan_start")},
          "warm": {k: v for k, v in warm.items() if k not in ("table", "verification", "active", "scan_start")}}
    good = cold if "error" not in cold else warm
    scan = warm.get("scan_start")
    ccl_arr = None
    if "error" not in good:
        st = good["stats"]
        ccl_arr = ccl_array(base, good["table"])
        cc.update({
            "status": good["status"], "success": good["success"], "iterations": st["iterations"],
            "s_per_iteration_solve": st["s_per_iteration"],
            "s_per_iteration_wall_cold": cold.get("wall_s", math.nan) / max(st["iterations"], 1),
            "build_s_cold": cold.get("stats", {}).get("build_s"), "solve_s_cold": cold.get("stats", {}).get("solve_s"),
            "build_s_warm": warm.get("stats", {}).get("build_s"), "solve_s_warm": warm.get("stats", {}).get("solve_s"),
            "N": st["N"], "subset_sizes": st["subset_sizes"], "node_refinements": st["node_refinements"],
            "grid_refinements": st["grid_refinements"], "start_objective": st.get("start_objective"),
            "objective_ipopt": st["objective"],
            "sum_T0_N": float(sum(r["T0_N"] for r in good["table"])),
            "table": good["table"], "own_verification": good["verification"], "active": good["active"],
            "same_design_cold_warm": ("error" not in warm and "error" not in cold and all(
                abs(a["T0_N"] - b["T0_N"]) <= 1e-9 * max(1, abs(a["T0_N"])) for a, b in zip(cold["table"], warm["table"]))),
        })
        cc["wall_cold_s"] = cold.get("wall_s")
        cc["wall_warm_s"] = warm.get("wall_s")
        cc["pass_target"] = bool(target is not None and cold.get("wall_s") is not None and cold["wall_s"] < target
                                 and good["status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level"))
        cc["verify_default_step"] = verification(ccl_arr)
    case["ccl_opt"] = cc
    # 2. the fair SLSQP peer: compiled rhs, size_ccl's start
    x_scan = None
    if scan is not None:
        prob0 = ScipyProblem(base, replace(cfg, rhs="vm"))
        x_scan = prob0.x_of(ccl_array(base, scan["table"]))
        scan["same_as_size_ccl_first_grid"] = (None if cc.get("grid_refinements") else bool(
            scan["objective"] is not None and cc.get("start_objective") is not None
            and abs(scan["objective"] - cc["start_objective"]) <= 1e-9 * max(1.0, abs(cc["start_objective"]))))
        scan["x"] = x_scan
    case["start_scan"] = scan
    start = ("size_ccl's start-scan point (first grid), reproduced through the library; scan time not charged"
             if x_scan is not None else "paper_design (Eq. 50 k, T0 = |tau_max|/(2 r_a), s = 1)")
    prob = ScipyProblem(base, cfg, x0=x_scan)
    if ccl_arr is not None:
        cc["objective"] = prob.objective(prob.x_of(ccl_arr))
    log(f"n = {n}: SLSQP's rhs, cold compile (fresh process, empty cache) ...")
    rcc = rhs_cold_compile_s(n) if cfg.rhs == "compiled" else {"seconds": 0.0, "note": "VM: nothing compiled"}
    log(f"  {rcc.get('seconds')} s")
    budget = cfg.slsqp_budget_s.get(n, cfg.slsqp_budget_s["other"])
    log(f"n = {n}: scipy SLSQP (FD gradients, DOP853 on the {cfg.rhs} rhs, start: {cfg.start}), budget {budget:g} s ...")
    sl, xs = _slsqp_case(prob, cfg, base, budget, start, log)
    sl["rhs_cold_compile"] = rcc
    sl["wall_cold_s"] = sl["wall_s"] + (rcc["seconds"] or 0.0)
    case["slsqp"] = sl
    # 3. comparison
    comp = {}
    if ccl_arr is not None:
        xc = prob.x_of(ccl_arr)
        gc = prob.constraints(xc)
        comp["ccl_opt_design_on_scipy_model_min_constraint"] = float(np.min(gc))
        cw = warm.get("wall_s") if "error" not in warm else None
        ck = cold.get("wall_s") if "error" not in cold else None
        comp["time_ratio_slsqp_over_ccl_warm"] = _ratio(sl["wall_s"], cw)
        comp["time_ratio_slsqp_over_ccl_cold"] = _ratio(sl["wall_cold_s"], ck)
        comp["ratio_definitions"] = {
            "warm": "SLSQP wall (rhs compiled beforehand, start given) / size_ccl warm wall (fresh process, cache filled)",
            "cold": "(SLSQP wall + its rhs's cold compile) / size_ccl cold wall (fresh process, empty cache)",
            "with_scan": "as above with the start scan's time (warm, library) added to SLSQP's time"}
        if scan is not None:
            comp["time_ratio_slsqp_plus_scan_over_ccl_warm"] = _ratio(sl["wall_s"] + scan["scan_s"], cw)
            comp["time_ratio_slsqp_plus_scan_over_ccl_cold"] = _ratio(sl["wall_cold_s"] + scan["scan_s"], ck)
        comp["time_ratio_is_lower_bound"] = not sl["converged"]
        wr, cr = comp["time_ratio_slsqp_over_ccl_warm"], comp["time_ratio_slsqp_over_ccl_cold"]
        comp["target_warm_ratio"], comp["target_cold_ratio"] = TARGET_WARM_RATIO, TARGET_COLD_RATIO
        comp["met_warm_target"] = bool(wr is not None and wr >= TARGET_WARM_RATIO)
        comp["met_cold_target"] = bool(cr is not None and cr > TARGET_COLD_RATIO)
        comp["fair_start"] = x_scan is not None
        comp["objective_ratio_slsqp_over_ccl"] = sl["objective"] / cc["objective"]
        comp["sum_T0_ratio_slsqp_over_ccl"] = sl["sum_T0_N"] / cc["sum_T0_N"]
        comp["per_ccl"] = [
            {"ccl": a["ccl"], "k_ccl_opt": a["k_N_per_m"], "k_slsqp": b["k_N_per_m"], "T0_ccl_opt": a["T0_N"],
             "T0_slsqp": b["T0_N"], "s_ccl_opt": a["pulley_scale"], "s_slsqp": b["pulley_scale"]}
            for a, b in zip(good["table"], sl["table"])]
        dx = np.abs(xs - xc)
        comp["max_abs_dx_scaled"] = float(np.max(dx))
        comp["same_design"] = bool(np.max(dx) < 1e-3)
        log(f"n = {n}: segment between the two designs ({cfg.segment_points} points) ...")
        comp["segment"] = segment(prob, xc, xs, cfg.segment_points)
        seg = comp["segment"]
        ends = min(seg[0]["min_constraint"], seg[-1]["min_constraint"])
        interior = min(q["min_constraint"] for q in seg[1:-1]) if len(seg) > 2 else ends
        comp["segment_worst_interior_constraint"] = interior
        # one basin along the segment unless its interior is clearly worse than its ends
        # (the ends may miss the tightened limit by the NLP grid's sampling error, ~1e-3)
        comp["segment_feasible"] = bool(interior >= min(ends, 0.0) - 1e-3)
        log(f"n = {n}: accuracy check at ccl_opt's optimum ...")
        case["accuracy"] = accuracy(prob, ccl_arr, good["table"], cfg.ref_step_divisor)
    case["comparison"] = comp
    # secondary SLSQP runs (labelled, not used for the ratios)
    if n in cfg.variant_ns:
        case["slsqp_variants"] = {}
        for name, (kw, b2) in VARIANTS.items():
            log(f"n = {n}: secondary SLSQP run '{name}' ...")
            kw = dict(kw)
            kw["slsqp"] = {**cfg.slsqp, **kw.get("slsqp", {})}
            c2 = replace(cfg, **kw)
            by_scan = c2.start == "scan" and x_scan is not None
            p2 = ScipyProblem(base, c2, x0=x_scan if by_scan else None)
            b2 = budget if b2 is None else min(b2, budget)
            s2, x2 = _slsqp_case(p2, c2, base, b2, start if by_scan else "paper_design", log)
            s2.pop("history")
            s2["max_abs_dx_vs_headline_run"] = float(np.max(np.abs(x2 - xs)))
            case["slsqp_variants"][name] = s2
    if n in cfg.default_eps_ns:
        log(f"n = {n}: scipy SLSQP with scipy's default FD step (eps 1.5e-8) ...")
        p2 = ScipyProblem(base, replace(cfg, slsqp={**cfg.slsqp, "eps": 1.4901161193847656e-08}), x0=x_scan)
        s2 = run_slsqp(p2, budget, log=log)
        x2 = s2.pop("x")
        s2.pop("history")
        g2 = p2.constraints(x2)
        s2.update({"eps": 1.4901161193847656e-08, "objective": p2.objective(x2),
                   "sum_T0_N": float(p2.T_ref * np.sum(x2[p2.m:2 * p2.m])), "min_constraint": float(np.min(g2)),
                   "max_abs_dx_vs_eps_1e-4": float(np.max(np.abs(x2 - xs))),
                   "verify_default_step": verification(p2.design(x2))})
        case["slsqp_default_eps"] = s2
    if cfg.fd_probe and n == min(cfg.ns):
        log(f"n = {n}: FD probe at the start ...")
        case["fd_probe"] = fd_probe(prob, prob.x0)
    case["loadavg_end"] = loadavg()
    return case


def run(cfg: Config, log=print) -> dict:
    t0 = time.perf_counter()
    out = {"benchmark": "sizing", "mode": cfg.mode, "environment": environment(),
           "config": {"ns": list(cfg.ns), "slsqp_budget_s": {str(k): v for k, v in cfg.slsqp_budget_s.items()},
                      "targets_s": {str(k): v for k, v in TARGET_S.items()}, "slsqp": cfg.slsqp,
                      "rtol": cfg.rtol, "atol": cfg.atol, "rhs": cfg.rhs, "start": cfg.start,
                      "target_warm_ratio": TARGET_WARM_RATIO, "target_cold_ratio": TARGET_COLD_RATIO},
           "cases": []}
    for n in cfg.ns:
        out["cases"].append(run_case(n, cfg, log))
    out["total_wall_s"] = time.perf_counter() - t0
    out["environment"]["loadavg_end"] = loadavg()
    return out


# -- report -----------------------------------------------------------------------------------------------------
def _f(x, fmt, none="-"):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        width = "".join(ch for ch in fmt.split(".")[0] if ch.isdigit())
        return none.rjust(int(width)) if width else none
    return format(x, fmt)


def report(r: dict) -> str:
    env = r["environment"]
    L = [f"CCL sizing benchmark ({r['mode']}): paper_array(n), max async {MAX_ASYNC_DEG} deg, defaults of size_ccl; "
         f"{env['cpu_count']} CPUs, git {str(env['git_revision'])[:10]}{' (dirty)' if env['git_dirty'] else ''}",
         "SLSQP: scipy forward-difference gradients (eps {eps:g}, ftol {ftol:g}), DOP853 rtol {rt:g} on the {rhs} rhs, "
         "start: {st}".format(eps=r["config"]["slsqp"]["eps"], ftol=r["config"]["slsqp"]["ftol"], rt=r["config"]["rtol"],
                              rhs=r["config"].get("rhs", "vm"), st=r["config"].get("start", "paper")),
         "",
         f"{'n':>2} {'method':<16}{'cold s':>9}{'warm s':>8}{'iter':>6}{'s/iter':>8}{'evals':>7}  {'status':<26}"
         f"{'sum T0 N':>10}{'objective':>11}{'verifies':>9}{'target':>8}  result"]
    for c in r["cases"]:
        cc, sl = c["ccl_opt"], c["slsqp"]
        tgt = c["target_s"]
        if "status" in cc:
            res = ("PASS" if cc["pass_target"] else "MISS") if tgt is not None else "(no target)"
            ver = cc["verify_default_step"]["ok"]
            L.append(f"{c['n']:>2} {'ccl_opt (IPOPT)':<16}{_f(cc['wall_cold_s'], '9.2f')}{_f(cc['wall_warm_s'], '8.2f')}"
                     f"{cc['iterations']:>6d}{cc['s_per_iteration_solve']:>8.3f}{'-':>7}  {cc['status']:<26}"
                     f"{cc['sum_T0_N']:>10.4f}{cc['objective']:>11.6f}{('yes' if (cc['success'] and ver) else 'NO'):>9}"
                     f"{_f(tgt, '8.0f')}  {res}")
        else:
            L.append(f"{c['n']:>2} {'ccl_opt (IPOPT)':<16} FAILED: {cc['cold'].get('error')}")
        st = ("converged" if sl["converged"] else ("BUDGET STOP" if sl["stopped_by_budget"] else f"status {sl['status']}"))
        L.append(f"{'':>2} {'scipy SLSQP':<16}{sl['wall_cold_s']:>9.2f}{sl['wall_s']:>8.2f}{sl['iterations']:>6d}"
                 f"{sl['s_per_iteration']:>8.3f}"
                 f"{sl['simulations']:>7d}  {st + ' (cap ' + format(sl['budget_s'], 'g') + ' s)':<26}"
                 f"{sl['sum_T0_N']:>10.4f}{sl['objective']:>11.6f}{('yes' if sl['verify_default_step']['ok'] else 'NO'):>9}"
                 f"{'':>8}")
    L += ["  (ccl_opt: wall = size_ccl call in a fresh process, cold = empty compile cache, compilation included;"
          " s/iter = IPOPT solve time per iteration (exact compiled Jacobians, so no FD evaluations)."
          " SLSQP: warm = its wall time with the rhs compiled beforehand, cold = warm + the rhs's cold compile;"
          " s/iter = wall/iterations; evals = simulations incl. FD;"
          " verifies = ccl_opt.sizing.nlp.verify at simulate's default step, and design.success for ccl_opt)", ""]
    for c in r["cases"]:
        cc, sl, comp = c["ccl_opt"], c["slsqp"], c.get("comparison", {})
        L.append(f"n = {c['n']}:")
        if "status" in cc:
            L.append(f"  ccl_opt: cold {cc['wall_cold_s']:.2f} s (build {cc['build_s_cold']:.2f} s, IPOPT {cc['solve_s_cold']:.2f} s), "
                     f"warm {_f(cc['wall_warm_s'], '.2f')} s (build {_f(cc['build_s_warm'], '.2f')} s, IPOPT {_f(cc['solve_s_warm'], '.2f')} s); "
                     f"process incl. import: cold {cc['cold']['process_wall_s']:.2f} s; N = {cc['N']}, node subsets {cc['subset_sizes']}; "
                     f"{cc['iterations']} iterations, {cc['s_per_iteration_solve'] * 1e3:.1f} ms/iteration (solve), "
                     f"{cc['s_per_iteration_wall_cold'] * 1e3:.0f} ms/iteration (cold wall)")
            v = cc["verify_default_step"]
            own_min = min(row["margin"] for row in cc["own_verification"]) if cc["own_verification"] else None
            L.append(f"  ccl_opt design.success {cc['success']}; own verification min margin {_f(own_min, '.4g')}; "
                     f"verify at default step: ok {v['ok']}, min margin async {_f(v.get('min_margin_async_deg'), '.4f')} deg, "
                     f"slack {_f(v.get('min_margin_slack_N'), '.4f')} N")
            if tgt := c["target_s"]:
                L.append(f"  target: cold wall < {tgt:g} s: {cc['wall_cold_s']:.2f} s -> {'PASS' if cc['pass_target'] else 'MISS'}")
        v = sl["verify_default_step"]
        if c.get("start_scan"):
            sc = c["start_scan"]
            L.append(f"  start (both): size_ccl's start scan ({sc['start_scan_points']} points x pulley options, N = {sc['N']}), "
                     f"reproduced through the library in {sc['scan_s']:.2f} s (warm cache; + {sc['problem_s']:.2f} s problem build), "
                     f"start objective {_f(sc['objective'], '.6f')}; same as size_ccl's: {sc.get('same_as_size_ccl_first_grid')}")
        else:
            L.append("  start: SLSQP from paper_design (no start scan available)")
        rc = sl.get("rhs_cold_compile", {})
        L.append(f"  SLSQP: {sl['wall_s']:.1f} s (cap {sl['budget_s']:g} s{', STOPPED BY THE BUDGET' if sl['stopped_by_budget'] else ''}), "
                 f"+ rhs cold compile {_f(rc.get('seconds'), '.2f')} s = {sl['wall_cold_s']:.1f} s cold; "
                 f"{sl['iterations']} iterations, {sl['s_per_iteration']:.2f} s/iteration, {sl['simulations']} simulations "
                 f"({sl['s_per_simulation']:.3f} s each, {sl['rhs_calls']} {sl['settings']['rhs_kind']} rhs calls, "
                 f"{sl['us_per_rhs_call']:.1f} us per call incl. solve_ivp), scipy nfev {_f(sl['scipy_nfev'], 'd')}, "
                 f"njev {_f(sl['scipy_njev'], 'd')}, status {sl['status']}; message: {sl['message']}")
        L.append(f"  SLSQP design: min constraint on its own model {sl['min_constraint']:+.2e}; verify at default step: ok {v['ok']}, "
                 f"min margin async {_f(v.get('min_margin_async_deg'), '.4f')} deg, slack {_f(v.get('min_margin_slack_N'), '.4f')} N")
        if comp:
            lb = " (lower bound: SLSQP did not converge)" if comp["time_ratio_is_lower_bound"] else ""
            L.append(f"  ratios: SLSQP time / ccl_opt time = {_f(comp['time_ratio_slsqp_over_ccl_warm'], '.2f')}x (warm; target "
                     f">= {comp['target_warm_ratio']:g}: {'MET' if comp['met_warm_target'] else 'NOT MET'}), "
                     f"{_f(comp['time_ratio_slsqp_over_ccl_cold'], '.2f')}x (cold, compile included; target > "
                     f"{comp['target_cold_ratio']:g}: {'MET' if comp['met_cold_target'] else 'NOT MET'}){lb}")
            if "time_ratio_slsqp_plus_scan_over_ccl_warm" in comp:
                L.append(f"  with the start scan's time charged to SLSQP: {comp['time_ratio_slsqp_plus_scan_over_ccl_warm']:.2f}x "
                         f"(warm), {comp['time_ratio_slsqp_plus_scan_over_ccl_cold']:.2f}x (cold)")
            L.append(f"  "
                     f"objective SLSQP/ccl_opt = {comp['objective_ratio_slsqp_over_ccl']:.4f}, "
                     f"sum T0 SLSQP/ccl_opt = {comp['sum_T0_ratio_slsqp_over_ccl']:.4f}")
            L.append(f"  same design: {comp['same_design']} (max |dx| scaled {comp['max_abs_dx_scaled']:.3g}); "
                     f"ccl_opt's design on the scipy model: min constraint {comp['ccl_opt_design_on_scipy_model_min_constraint']:+.2e}")
            L.append(f"  {'ccl':>5}{'k ccl_opt':>12}{'k SLSQP':>12}{'T0 ccl_opt':>12}{'T0 SLSQP':>11}{'s ccl_opt':>11}{'s SLSQP':>9}")
            for p in comp["per_ccl"]:
                L.append(f"  {p['ccl']:>5}{p['k_ccl_opt']:>12.1f}{p['k_slsqp']:>12.1f}{p['T0_ccl_opt']:>12.4f}{p['T0_slsqp']:>11.4f}"
                         f"{p['s_ccl_opt']:>11.4f}{p['s_slsqp']:>9.4f}")
            seg = comp["segment"]
            L.append("  segment ccl_opt -> SLSQP design (scipy model): " + "  ".join(
                f"{q['lambda']:.1f}: f {q['objective']:.5f} g {q['min_constraint']:+.1e}" for q in seg)
                + f"  -> {'one feasible basin along the segment' if comp['segment_feasible'] else 'infeasible in between'}")
        if "accuracy" in c:
            a = c["accuracy"]
            L.append(f"  accuracy at ccl_opt's optimum vs {a['reference']}: NLP grid rel err max |dF| "
                     f"{np.max(a['nlp_grid_rel_err_dF']):.1e}, max |async| {np.max(a['nlp_grid_rel_err_async']):.1e}; "
                     f"scipy evaluator {np.max(a['scipy_rel_err_dF']):.1e}, {np.max(a['scipy_rel_err_async']):.1e} "
                     f"({a['scipy_steps']} DOP853 steps, {a['scipy_grid_points']} grid points)")
        for name, s3 in c.get("slsqp_variants", {}).items():
            L.append(f"  secondary SLSQP '{name}' (not used for the ratios): {s3['wall_s']:.1f} s, {s3['iterations']} "
                     f"iterations, {s3['simulations']} simulations, {s3['us_per_rhs_call']:.1f} us per rhs call, "
                     f"{'converged' if s3['converged'] else s3['message']}; sum T0 {s3['sum_T0_N']:.4f} N, verifies "
                     f"{s3['verify_default_step']['ok']}, max |dx| vs headline run {s3['max_abs_dx_vs_headline_run']:.2g}")
        if "slsqp_default_eps" in c:
            s2 = c["slsqp_default_eps"]
            L.append(f"  SLSQP with scipy's default eps 1.5e-8: {s2['wall_s']:.1f} s, {s2['iterations']} iterations, "
                     f"{s2['simulations']} simulations, {'converged' if s2['converged'] else s2['message']}; sum T0 "
                     f"{s2['sum_T0_N']:.4f} N, objective {s2['objective']:.6f}, verifies {s2['verify_default_step']['ok']}, "
                     f"max |dx| vs eps 1e-4 run {s2['max_abs_dx_vs_eps_1e-4']:.2g}")
        if "fd_probe" in c:
            L.append("  FD probe at the SLSQP start, max |J_a - J_b| / max |J|: " + "; ".join(
                f"{q['a']} vs {q['b']}: {q['max_abs_dev_over_max_abs_J']:.1e}" for q in c["fd_probe"]["pairs"]))
        L.append(f"  load average: start {c['loadavg_start']}, end {c['loadavg_end']}")
        L.append("")
    L.append(f"total {r['total_wall_s']:.1f} s; load average at start {env['loadavg_start']}, at end {env.get('loadavg_end')}")
    return "\n".join(L)


CSV_COLUMNS = ["n", "method", "wall_cold_s", "wall_warm_s", "compile_s", "ratio_warm", "ratio_cold", "target_s",
               "result", "iterations", "s_per_iteration", "evaluations", "status", "converged", "stopped_by_budget",
               "budget_s", "start", "rhs", "sum_T0_N", "objective", "verifies", "min_margin_async_deg",
               "min_margin_slack_N"]
#: compile_s: ccl_opt: cold wall - warm wall (its C libraries' compilation; the warm call still generates
#: and hashes C code); SLSQP: its rhs's cold compile (fresh process, empty cache); 0 for the VM rhs.
#: ratio_*: SLSQP time / ccl_opt time on the SLSQP rows (the headline row only).


def _slsqp_row(n: int, name: str, sl: dict, comp: dict | None) -> dict:
    v = sl["verify_default_step"]
    st = sl["settings"]
    rc = sl.get("rhs_cold_compile", {})
    comp = comp or {}
    return dict(n=n, method=name, wall_cold_s=sl.get("wall_cold_s"), wall_warm_s=sl["wall_s"],
                compile_s=rc.get("seconds", 0.0 if st["rhs_kind"] == "vm" else None),
                ratio_warm=comp.get("time_ratio_slsqp_over_ccl_warm"), ratio_cold=comp.get("time_ratio_slsqp_over_ccl_cold"),
                target_s=None, result="", iterations=sl["iterations"], s_per_iteration=sl["s_per_iteration"],
                evaluations=sl["simulations"], status=sl["message"], converged=sl["converged"],
                stopped_by_budget=sl["stopped_by_budget"], budget_s=sl["budget_s"],
                start=("size_ccl scan" if st["start"].startswith("size_ccl") else "paper_design"), rhs=st["rhs_kind"],
                sum_T0_N=sl["sum_T0_N"], objective=sl["objective"], verifies=v["ok"],
                min_margin_async_deg=v.get("min_margin_async_deg"), min_margin_slack_N=v.get("min_margin_slack_N"))


def csv_rows(r: dict) -> list[dict]:
    rows = []
    for c in r["cases"]:
        cc, sl = c["ccl_opt"], c["slsqp"]
        if "status" in cc:
            v = cc["verify_default_step"]
            rows.append(dict(n=c["n"], method="ccl_opt", wall_cold_s=cc["wall_cold_s"], wall_warm_s=cc["wall_warm_s"],
                             compile_s=(cc["wall_cold_s"] - cc["wall_warm_s"]
                                        if cc["wall_cold_s"] is not None and cc["wall_warm_s"] is not None else None),
                             target_s=c["target_s"],
                             result=("PASS" if cc["pass_target"] else "MISS") if c["target_s"] else "",
                             iterations=cc["iterations"], s_per_iteration=cc["s_per_iteration_solve"],
                             evaluations=None, status=cc["status"],
                             converged=cc["status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level"),
                             stopped_by_budget=False, budget_s=None, start="size_ccl scan", rhs="compiled (NLP)",
                             sum_T0_N=cc["sum_T0_N"], objective=cc["objective"],
                             verifies=bool(cc["success"] and v["ok"]), min_margin_async_deg=v.get("min_margin_async_deg"),
                             min_margin_slack_N=v.get("min_margin_slack_N")))
        rows.append(_slsqp_row(c["n"], "scipy_slsqp", sl, c.get("comparison")))
        for name, s3 in c.get("slsqp_variants", {}).items():
            rows.append(_slsqp_row(c["n"], "scipy_slsqp_secondary:" + name.split(" ")[0], s3, None))
    return rows


def _clean(o):
    """NaN/inf to None (strict JSON)."""
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, np.ndarray):
        return _clean(o.tolist())
    if isinstance(o, (float, np.floating)) and not math.isfinite(float(o)):
        return None
    return o


def write(r: dict, out: Path) -> list[Path]:
    out = Path(out)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, extrasaction="ignore")
    w.writeheader()
    for row in csv_rows(r):
        w.writerow({k: ("" if row.get(k) is None else (f"{row[k]:.12g}" if isinstance(row.get(k), float) else row[k]))
                    for k in CSV_COLUMNS})
    paths = [out / "sizing.json", out / "sizing.csv"]
    _atomic_write(paths[0], json.dumps(_clean(r), indent=2, default=json_default, allow_nan=False) + "\n")
    _atomic_write(paths[1], buf.getvalue())
    return paths


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--child"]:
        return child_main(int(argv[1]), float(argv[2]), "--scan" in argv[3:])
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="smoke mode: n = 2 only, 5 s SLSQP budget, no FD probe; writes nothing unless --out is given")
    ap.add_argument("--out", type=Path, default=None, help=f"results folder (default {DEFAULT_OUT})")
    ap.add_argument("--n", type=int, nargs="+", default=None, help="array sizes (default 3 6)")
    args = ap.parse_args(argv)
    cfg = QUICK if args.quick else FULL
    if args.n:
        from dataclasses import replace
        cfg = replace(cfg, ns=tuple(args.n))
    r = run(cfg)
    print()
    print(report(r))
    out = args.out if args.out is not None else (None if args.quick else DEFAULT_OUT)
    if out is not None:
        for p in write(r, out):
            print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
