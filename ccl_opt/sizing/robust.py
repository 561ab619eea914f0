"""Robust CCL sizing by scenario refinement.

Robust sizing (``size_ccl(..., tolerances=Tolerances(...))``)
-------------------------------------------------------------
The nominal NLP (:mod:`ccl_opt.sizing`) puts every constraint exactly at its limit on the
nominal hardware, so almost every manufactured unit fails: the paper's n = 4 array at the
``montecarlo_paper_n4`` tolerances goes slack in ~94 % of samples. Robust sizing asks for
the least total pretension whose probability of any failure (a slack strand,
|dF_i| > installed T0_i, or |async_i| above the limit, or no latch) is <= p_max
(default 0.27 %, the two-sided 3-sigma tail), at 95 % confidence.

Why scenarios. The failure probability is not a smooth function of the design, and a
chance-constrained NLP over the flexible deployment (Eq. 21 with Eqs. 26-29) has no
closed form; worst-case bounds over the tolerance box (every factor at +-3 sigma at once)
are far too conservative (the paper's rule, Eqs. 45/49-50 with T0 = ideal max|dF|, already
needs 110.5 N for n = 4 and still fails 13 % of samples). The scenario approach keeps the
NLP exact and small: the design variables (k_i, T0_i, pulley scale s_i) are shared by
the nominal array and a set of hardware scenarios j (samples of the tolerance model);
each scenario has its own deployment (own masses, inertias, springs, cable stiffness
k_i f_k,ij) and its own latch time T_f,j (theta_1(T_f,j) = 0, Eq. 21 integrated by
RK4); its sync constraint is |async_ij(t)| <= limit and its slack constraint uses its
installed pretension, |dF_ij(t)| <= T0_i f_T0,ij (1 - pretension_loss). The scenario
set grows by refinement, the same idea as the node-subset refinement of the nominal
NLP: after each solve, a Monte Carlo of the design (fresh samples every round: seed
``scenario_seed`` + 1,000,003 x round, simulated by
:func:`ccl_opt.simulation.simulate`) finds the samples that fail, and the worst of
them (per CCL and family the most violating, then the largest score) join the scenario
set; a sample counts as failing in this search when its score (largest of
max|dF_i|/T0_installed and max|async|/limit) exceeds 1/(1 + search_margin), so the
design keeps a small margin beyond the search sample's extremes. The loop stops when the
search MC meets its target: a one-sided 95 % Clopper-Pearson bound <= p_search over the
samples it counts as failing. With the pretension stage below (the default), the
pretensions of the final design come from that stage's own, larger Monte Carlo, so the
search counts only the failures no pretension can cure (|async| within the search margin
of the limit, no latch, an error: :func:`_search_failing`) against p_search =
(1 - PRETENSION_STAGE_SHARE) p_max, the share of the target left when the pretension
stage takes PRETENSION_STAGE_SHARE of it for slack; ``scenario_samples`` defaults to
the samples that can show p_search with zero failures (1,478 at 0.27 %). The slack
scenarios still enter the scenario NLP, where they trade stiffness against pretension.
Without a pretension stage every margin-flagged failure counts, against p_max.

Acceptance is independent of the search: one more Monte Carlo with ``verification_seed``
(never used during the solve) and at least :func:`ccl_opt.sizing.tolerances.samples_needed`
(p_max) samples (1109 at 0.27 %); the design is accepted (``Design.success``) only if
the one-sided 95 % upper Clopper-Pearson bound of P(any failure) there is <= p_max.

Implementation. The nominal NLP's compiled trajectory ``traj(z, p0, ref)`` takes the
array's parameter vector p0 as an input, so every scenario reuses one compiled
Function: the scenario's p0 carries its perturbed masses, inertias and springs, and its
stiffness factor enters through z: the trajectory is built for the structure "k, T0, s
free per CCL" (the nominal one when every variable is free) and scenario j evaluates it
at z_j = A_j w + b_j, an affine map of the robust decision vector w = (nominal z,
T_f,1..T_f,S): log10 k_ij = log10 k_i + log10 f_k,ij (for a fixed or EA-derived k, the
constant part moves to b_j), s_i as designed, and T_f from the scenario's own entry.
The scenarios' rollouts are one CasADi ``map`` of that Function over the scenarios,
run in ``workers`` threads (each IPOPT iteration evaluates every scenario's deployment
and its Jacobian; measured by ``benchmarks/bench_robust.py``). No change to the nominal
NLP's code path was needed. The path constraints are imposed at
node subsets per scenario (every ~N/50-th node and the local peaks), refined until no
node of any scenario is violated. The grid N is checked against the stiffest scenario.

A robust problem without a feasible design inside the bounds never raises: the Design
carries IPOPT's status, the last (best) design, its verification Monte Carlo and the
constraint family failing most often, by CCL (``robustness["failing_by_ccl"]``).
"""

from __future__ import annotations

import math
import time
from contextlib import ExitStack

import casadi as ca
import numpy as np
import pandas as pd

from ccl_opt.sizing import nlp as S
from ccl_opt.array import DEG, Array
from ccl_opt.model import build_model
from ccl_opt.executor import process_map
from ccl_opt.sizing.tolerances import (Tolerances, allowed_failures, check_pretension_loss, cp_upper, factor_names,
                                      monte_carlo, perturb, samples_for_failures,
                         samples_needed)

#: keyword arguments of size_ccl that belong to robust sizing
ROBUST_KEYS = ("tolerances", "pretension_loss", "max_failure_probability", "verification_samples",
               "verification_seed", "scenario_seed", "scenario_samples", "pretension_samples", "pretension_seed", "checkpoint", "scenarios_per_round", "max_rounds",
               "search_margin", "workers", "map")
DEFAULT_VERIFICATION_SEED = 20250101
DEFAULT_SCENARIO_SEED = 1
DEFAULT_PRETENSION_SEED = 2
#: samples of the pretension stage's Monte Carlo (see the module docstring)
DEFAULT_PRETENSION_SAMPLES = 4000
#: the pretension stage keeps the estimated probability of a slack strand at most this
#: share of max_failure_probability
PRETENSION_STAGE_SHARE = 0.25
#: failures the default verification allows while still showing the target: at 0.27 %
#: that is 6,279 samples, and a design whose true failure probability is a quarter of the
#: target (what the pretension stage aims at) passes with probability 0.996 (binomial);
#: with zero failures allowed (1,109 samples) it would pass with probability 0.47
DEFAULT_VERIFICATION_FAILURES = 10
#: relative margin of the pretension stage over the largest covered tension change (the
#: simulator's own accuracy is 1e-4)
PRETENSION_STAGE_MARGIN = 1e-3


def _ipopt_options(opt) -> dict:
    # the nominal NLP's settings (sizing._Problem.solver_for)
    d = {"hessian_approximation": "limited-memory", "tol": 1e-8, "acceptable_tol": 1e-6, "max_iter": 300,
         "print_level": 0, "sb": "yes", "nlp_scaling_method": "none", "obj_scaling_factor": 1000.0,
         "limited_memory_max_history": 30}
    d["max_iter"] = 500  # each round starts from a feasible point (_lift_stiffness); fail fast otherwise
    d.update(opt.ipopt)
    return d


# =========================================================================================
# the scenario NLP
# =========================================================================================
class _Robust:
    """Nominal problem ``prob`` plus scenarios (factor dicts); scenario 0 is the nominal
    hardware (all factors 1). Decision vector w = (z of prob, T_f of scenarios 1..S-1)."""

    def __init__(self, prob: S._Problem, scenarios: list[dict], loss: float, margin: float = 0.0, threads: int = 1):
        self.prob, self.loss, self.margin, self.threads = prob, loss, margin, max(1, int(threads))
        n, m, N = prob.n, prob.m, prob.N
        self.n, self.m, self.N = n, m, N
        self.nz = len(prob.names)
        ones = {c: 1.0 for c in factor_names(n)}
        self.scen = [ones] + list(scenarios)
        self.S = len(self.scen)
        self.nw = self.nz + self.S - 1
        key = (tuple(range(m)), tuple(range(m, 2 * m)), tuple(range(2 * m, 3 * m)), 3 * m)
        self.nze = 3 * m + 1
        _, self.traj = S._trajectory_functions(n, N, self.nze, key, False, prob.friction, prob.cable_law,
                                                prob.damped)
        lay = build_model(n).layout
        opt = prob.opt
        ref = prob.ref
        lengths = np.array([b.length_m for b in prob.array.bodies[:m]])
        kc0 = np.array([c.stiffness_N_per_m for c in prob.array.ccls])
        self.A, self.b, self.p0, self.cT, self.fT = [], [], [], [], []
        for j, f in enumerate(self.scen):
            A = np.zeros((self.nze, self.nw))
            b = np.zeros(self.nze)
            fk = np.array([f[f"f_k_ccl{i + 1}"] for i in range(m)])
            for i in range(m):
                jk, js = prob.index["k"][i], prob.index["s"][i]
                if opt.derive_k_from_EA:  # k_i = EA / l_i
                    A[i, jk] = 1.0
                    b[i] = math.log10(ref[3] / (lengths[i] * ref[0])) + math.log10(fk[i])
                elif jk is None:
                    b[i] = math.log10(kc0[i] * fk[i] / ref[0])
                else:
                    A[i, jk] = 1.0
                    b[i] = math.log10(fk[i])
                # the scenario's installed pretension T0_i f_T0 (1 - loss): it enters the
                # deployment through the bearing friction of an array with friction
                jT = prob.index["T0"][i]
                cTi = f[f"f_T0_ccl{i + 1}"] * (1.0 - loss)
                if jT is None:
                    b[m + i] = prob.array.ccls[i].pretension_N * cTi / ref[1]
                else:
                    A[m + i, jT] = cTi
                if js is None:
                    b[2 * m + i] = 1.0
                else:
                    A[2 * m + i, js] = 1.0
            A[3 * m, prob.index["Tf"] if j == 0 else self.nz + j - 1] = 1.0
            self.A.append(A)
            self.b.append(b)
            self.p0.append(lay.pack(perturb(prob.array, f)))
            fT = np.array([f[f"f_T0_ccl{i + 1}"] for i in range(m)])
            self.fT.append(fT)
            self.cT.append(fT * (1.0 - loss))  # installed pretension factor
        # every scenario's rollout in one mapped call (CasADi map; threads > 1: the
        # scenarios run in parallel threads of this process)
        par = "thread" if self.threads > 1 and self.S > 1 else "serial"
        self.traj_all = (self.traj.map(self.S, par, min(self.threads, self.S)) if par == "thread"
                         else self.traj.map(self.S, "serial"))
        self.P0 = np.column_stack(self.p0)
        self.Bz = np.column_stack(self.b)

    # -- numeric ------------------------------------------------------------------------
    def z_of(self, w: np.ndarray) -> np.ndarray:
        return w[: self.nz]

    def T0(self, w: np.ndarray) -> np.ndarray:
        p = self.prob
        return np.array(p.params_fun(self.z_of(w), p.p0, p.ref)[1]).ravel()

    def _unpack(self, Y: np.ndarray) -> dict:
        N, m = self.N, self.m
        return {"latch": Y[0], "async": Y[1 : 1 + m * N].reshape(m, N), "dF": Y[1 + m * N :].reshape(m, N)}

    def evaluate_all(self, w: np.ndarray) -> list[dict]:
        """Every scenario's rollout at w, in one mapped call."""
        Z = np.column_stack([A @ w for A in self.A]) + self.Bz
        Y = np.array(self.traj_all(Z, self.P0, self.prob.ref))
        return [self._unpack(Y[:, j]) for j in range(self.S)]

    def evaluate(self, w: np.ndarray, j: int) -> dict:
        return self._unpack(np.array(self.traj(self.A[j] @ w + self.b[j], self.p0[j], self.prob.ref)).ravel())

    def _limits(self):
        # the scenario constraints hold with the search margin on top of the grid's margin,
        # so that a scenario never counts as failing in the next search Monte Carlo
        opt = self.prob.opt
        shrink = 1.0 / ((1.0 + opt.discretization_margin) * (1.0 + self.margin))
        return shrink, opt.max_async_deg * DEG * shrink

    def violations(self, w: np.ndarray, j: int, ev: dict | None = None) -> dict:
        opt = self.prob.opt
        shrink, lim = self._limits()
        ev = ev or self.evaluate(w, j)
        T0 = self.T0(w)
        out = {"sync": np.abs(ev["async"]) / lim - 1.0,
               "slack": (np.abs(ev["dF"]) - shrink * (T0 * self.cT[j])[:, None]) / self.prob.ref[1]}
        if opt.allowable_load_N is not None:
            out["load"] = ((T0 * self.fT[j])[:, None] + np.abs(ev["dF"])) / (opt.allowable_load_N * shrink) - 1.0
        return out

    def feasible(self, w: np.ndarray, tol: float = 1e-7) -> bool:
        for j, ev in enumerate(self.evaluate_all(w)):
            if abs(ev["latch"]) > 1e-6 or np.max(np.maximum.reduce(list(self.violations(w, j, ev).values()))) > tol:
                return False
        return True

    def peak_nodes(self, ev: dict) -> np.ndarray:
        a = np.abs(ev["async"])
        nodes = [np.array([self.N])]
        for row in a:
            left = np.r_[-np.inf, row[:-1]]
            right = np.r_[row[1:], -np.inf]
            nodes.append(np.nonzero((row >= left) & (row >= right))[0] + 1)
        return np.unique(np.concatenate(nodes))

    def latch_time(self, w: np.ndarray, j: int, iters: int = 30) -> np.ndarray:
        """w with scenario j's T_f set so that theta_1(T_f) = 0 (secant steps)."""
        col = int(np.nonzero(self.A[j][3 * self.m])[0][0])
        lo, hi = self.bounds()
        w = w.copy()
        f0 = self.evaluate(w, j)["latch"]
        w1 = w.copy()
        w1[col] *= 1.01
        f1 = self.evaluate(w1, j)["latch"]
        for _ in range(iters):
            if not (np.isfinite(f0) and np.isfinite(f1)) or f1 == f0:
                break
            nxt = w1[col] - f1 * (w1[col] - w[col]) / (f1 - f0)
            w, f0 = w1, f1
            w1 = w.copy()
            w1[col] = float(np.clip(nxt, lo[col], hi[col]))
            f1 = self.evaluate(w1, j)["latch"]
            if abs(f1) < 1e-12:
                break
        return w1

    def bounds(self):
        p = self.prob
        jt = p.index["Tf"]
        extra = self.S - 1
        return np.r_[p.lbz, np.full(extra, p.lbz[jt])], np.r_[p.ubz, np.full(extra, p.ubz[jt])]

    # -- symbolic -----------------------------------------------------------------------
    def rows(self, nodes: np.ndarray) -> dict:
        return self.prob.rows(nodes)

    def constraints(self, w, subsets: list[np.ndarray]):
        """(g, lbg, ubg, layout) of the scenario NLP at node subsets (one per scenario):
        per scenario [latch; sync; slack+; slack-; (load+; load-)], then motorization."""
        p, opt, m = self.prob, self.prob.opt, self.m
        shrink, lim = self._limits()
        ref = ca.DM(p.ref)
        kk, TT, _, _, _ = p.params_fun(w[: self.nz], ca.DM(p.p0), ref)
        Tref = float(p.ref[1])
        g, lbg, ubg, lay = [], [], [], []
        pos = 0
        # the path rows as functions of w and of the scenarios' selected outputs Ysel_j (latch,
        # sync rows, dF rows of Y_j = traj(A_j w + b_j)); their Jacobian is assembled by hand
        # (see _path_function), not by CasADi's AD of the mapped rollouts
        ysyms, sel = [], []
        for j in range(self.S):
            nodes = subsets[j]
            nS = len(nodes)
            r = self.rows(nodes)
            idx = np.r_[0, r["sync"], r["dF"]]
            ys = ca.MX.sym(f"Y{j}", idx.size)
            ysyms.append(ys)
            sel.append(idx)
            asyn, dF = ys[1 : 1 + m * nS], ys[1 + m * nS :]
            Tinst = ca.vec(ca.repmat((TT * ca.DM(self.cT[j])).T, nS, 1))
            Tload = ca.vec(ca.repmat((TT * ca.DM(self.fT[j])).T, nS, 1))
            gj, lj, uj, fams = S.path_constraints(ys[0], asyn, dF, Tinst, Tload, lim, shrink, Tref,
                                                  opt.allowable_load_N, m * nS)
            lay.append({"scenario": j, "start": pos, "S": np.asarray(nodes), "families": fams, "block": m * nS})
            pos += 1 + len(fams) * m * nS
            g += gj
            lbg += lj
            ubg += uj
        g = [self._path_function(w, ca.vertcat(*g), ysyms, sel)(w)]
        if opt.motorization is not None:
            A_, b_, tau_min = opt.motorization.rows(p.array)
            scale = np.maximum(opt.motorization.spring_factor * tau_min, 1e-12)
            g.append((ca.mtimes(ca.DM(A_), TT) + b_ - opt.motorization.spring_factor * tau_min) / scale)
            lbg.append(np.full(self.n, -np.inf))
            ubg.append(np.zeros(self.n))
        f = ca.sum1(TT) / Tref / m
        if opt.stiffness != "fixed" and opt.stiffness_weight > 0:
            f = f + opt.stiffness_weight * ca.sum1(ca.log10(kk / ref[0])) / m
        return ca.vertcat(*g), np.concatenate(lbg), np.concatenate(ubg), lay, f

    def _path_function(self, w: ca.MX, gexpr: ca.MX, ysyms: list, sel: list) -> ca.Function:
        """``G(w)``: the path rows ``gexpr(w, Ysel_0..Ysel_S-1)`` at Ysel_j = Y_j[sel_j],
        Y_j = traj(z_j), z_j = A_j w + b_j, with a hand-assembled Jacobian
        dG/dw = dgexpr/dw + sum_j dgexpr/dYsel_j J_j[sel_j, :] A_j (J_j the trajectory's
        compiled Jacobian in z, :func:`ccl_opt.sizing.nlp._trajectory_functions`). CasADi's
        AD of the mapped rollouts formed every scenario's full Jacobian times the seeds
        (n = 6, 10 scenarios: 650 ms a Jacobian against 10 x 38 ms for the trajectories').
        CasADi calls the option ``custom_jacobian`` experimental: the values equal its AD's
        bit for bit here, and tests/test_robust.py checks them against central differences."""
        if not w.is_symbolic():
            raise ValueError("_Robust.constraints: w must be a plain MX symbol of the decision vector")
        # G's own input (called on the caller's w, a call node: CasADi then uses jac_robust_g)
        wi = ca.MX.sym("w", self.nw)
        gexpr = ca.substitute([gexpr], [w], [wi])[0]
        w = wi
        ref = ca.DM(self.prob.ref)
        Z = ca.horzcat(*[ca.mtimes(ca.DM(self.A[j]), w) for j in range(self.S)]) + ca.DM(self.Bz)
        Yall = self.traj_all(Z, ca.DM(self.P0), ref)
        Ysel = [Yall[sel[j], j] for j in range(self.S)]
        val = ca.substitute([gexpr], ysyms, Ysel)[0]
        jtraj = self.traj.jacobian()
        # every scenario's trajectory Jacobian in one mapped call (threads as the rollouts)
        jmap = (jtraj.map(self.S, "thread", min(self.threads, self.S)) if self.threads > 1 and self.S > 1
                else jtraj.map(self.S, "serial"))
        Jall = jmap(Z, ca.DM(self.P0), ca.repmat(ref, 1, self.S), Yall)[0]  # (ny, nze * S)
        J = ca.jacobian(gexpr, w)
        for j in range(self.S):
            Jz = Jall[:, j * self.nze : (j + 1) * self.nze]
            J = J + ca.mtimes(ca.jacobian(gexpr, ysyms[j]), ca.mtimes(Jz[sel[j], :], ca.DM(self.A[j])))
        J = ca.substitute([J], ysyms, Ysel)[0]
        out = ca.MX.sym("out_g", ca.Sparsity(gexpr.numel(), 1))
        jac = ca.Function("jac_robust_g", [w, out], [J], ["w", "out_g"], ["jac_g_w"])
        return ca.Function("robust_g", [w], [val], ["w"], ["g"], {"custom_jacobian": jac, "jac_penalty": 0})

    def solve(self, w: np.ndarray, stats: dict, tol: float = 1e-7, max_node_rounds: int = 6):
        """Solve with node refinement per scenario; returns (w, status, res, layout)."""
        subsets = []
        for j, ev in enumerate(self.evaluate_all(w)):
            stride = max(1, self.N // 50)
            subsets.append(np.unique(np.r_[np.arange(stride, self.N + 1, stride), self.peak_nodes(ev)]))
        lo, hi = self.bounds()
        status, res, lay = "not solved", None, None
        for _ in range(max_node_rounds):
            wsym = ca.MX.sym("w", self.nw)
            g, lbg, ubg, lay, f = self.constraints(wsym, subsets)
            solver = ca.nlpsol("ccl_robust", "ipopt", {"x": wsym, "f": f, "g": g},
                               {"ipopt": _ipopt_options(self.prob.opt), "print_time": False})
            t0 = time.perf_counter()
            res = solver(x0=np.clip(w, lo, hi), lbx=lo, ubx=hi, lbg=lbg, ubg=ubg)
            stats["solve_s"] += time.perf_counter() - t0
            st = solver.stats()
            stats["iterations"] += int(st.get("iter_count", 0))
            status = st.get("return_status", "unknown")
            w = np.array(res["x"]).ravel()
            if status not in S.SUCCESS:
                # a last iterate meeting every scenario at every node is a valid (if not
                # proven optimal) robust design: keep refining from it
                if status == "Maximum_Iterations_Exceeded" and self.feasible(w, tol):
                    stats.setdefault("feasible_unconverged", 0)
                    stats["feasible_unconverged"] += 1
                    status = "Solved_To_Acceptable_Level"
                else:
                    break
            added = 0
            for j, ev in enumerate(self.evaluate_all(w)):
                v = np.maximum.reduce(list(self.violations(w, j, ev).values()))
                bad = np.unique(np.nonzero(v > tol)[1] + 1)
                if bad.size:
                    subsets[j] = np.unique(np.r_[subsets[j], bad, self.peak_nodes(ev)])
                    added += bad.size
            if not added:
                break
            stats["node_refinements"] += 1
        stats["constraints"] = int(sum(1 + len(L["families"]) * L["block"] for L in lay)) if lay else 0
        return w, status, res, lay

    def active(self, res, lay, tol=1e-6) -> pd.DataFrame:
        """Active path constraints per scenario, family and CCL (largest multiplier)."""
        if res is None:
            return pd.DataFrame(columns=["constraint", "ccl", "scenario", "multiplier", "n_active_nodes"])
        lam = np.array(res["lam_g"]).ravel()
        rows = []
        labels = S._LABELS
        for L in lay:
            nS = len(L["S"])
            for fidx, fam in enumerate(L["families"]):
                for c in range(self.m):
                    a = L["start"] + 1 + fidx * L["block"] + c * nS
                    ll = lam[a : a + nS]
                    if np.max(np.abs(ll)) > tol:
                        rows.append(dict(constraint=labels[fam], ccl=c + 1, scenario=L["scenario"],
                                         multiplier=float(ll[int(np.argmax(np.abs(ll)))]),
                                         n_active_nodes=int(np.sum(np.abs(ll) > tol))))
        lamx = np.array(res["lam_x"]).ravel()
        lo, hi = self.bounds()
        ww = np.array(res["x"]).ravel()
        for j, nm in enumerate(self.prob.names):
            at_lo = abs(ww[j] - lo[j]) <= tol * max(1, abs(lo[j]))
            at_hi = abs(ww[j] - hi[j]) <= tol * max(1, abs(hi[j]))
            if at_lo or at_hi:
                ccl = int(nm.rsplit("CCL-", 1)[1]) if "CCL-" in nm else None
                rows.append(dict(constraint=f"bound {'lower' if at_lo else 'upper'}: {nm}", ccl=ccl, scenario=None,
                                 multiplier=float(lamx[j]), n_active_nodes=None))
        return pd.DataFrame(rows, columns=["constraint", "ccl", "scenario", "multiplier", "n_active_nodes"])


def _z_from_design(prob: S._Problem, design) -> np.ndarray:
    """The nominal problem's z of a sized Design (k, T0, s from its table; T_f by latch)."""
    z = np.zeros(len(prob.names))
    t = design.table
    m = prob.m
    for i in range(m):
        jk, jT, js = prob.index["k"][i], prob.index["T0"][i], prob.index["s"][i]
        if jk is not None:
            k = float(t.k_N_per_m.iloc[i])
            if prob.opt.derive_k_from_EA:
                z[jk] = math.log10(k * prob.array.bodies[i].length_m / prob.ref[3])
            else:
                z[jk] = math.log10(k / prob.ref[0])
        if jT is not None:
            z[jT] = max(z[jT], float(t.T0_N.iloc[i]) / prob.ref[1])
        if js is not None:
            z[js] = float(t.pulley_scale.iloc[i])
    z[prob.index["Tf"]] = 1.0
    z = np.clip(z, prob.lbz, prob.ubz)
    return S._latch_time(prob, z)


#: a grid refined for the stiffest scenario gets this much headroom, so that the
#: scenarios of later rounds rarely force another rebuild and re-solve
GRID_HEADROOM = 1.25
#: status of a round whose IPOPT solve failed but whose lifted start is feasible for every
#: scenario: that start is kept as the round's design (see size_robust)
FEASIBLE_START = "Feasible_Start_Kept"
ROUND_OK = (*S.SUCCESS, FEASIBLE_START)
#: common stiffness factors tried by _lift_stiffness, in order
LIFT_FACTORS = (1.0, 1.15, 1.3, 1.5, 1.75, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 13.0, 16.0, 20.0)


def _lift_stiffness(rob: _Robust, w: np.ndarray) -> np.ndarray:
    """A start that meets every scenario's async limit, for IPOPT: the free and shared
    log-stiffnesses raised by the smallest common factor of LIFT_FACTORS with which the
    largest |async| over all scenarios (each at its own latch time) is within the
    tightened limit (a stiffer cable stretches less, Eq. 29; not monotonically for soft
    cables, whose async is a vibration: the paper's n = 5 array needed more than 4x at
    its first round, hence factors up to 20). Unchanged if none does or if
    the stiffness is fixed. New scenarios drawn from the tails of the tolerances otherwise
    start IPOPT far outside its feasible set, where it may not return (measured: the
    paper's n = 4 array stalled at the iteration limit in the first round)."""
    p = rob.prob
    kidx = sorted({j for j in p.index["k"] if j is not None})
    if not kidx:
        return w
    _, lim = rob._limits()
    lo, hi = rob.bounds()
    for c in LIFT_FACTORS:
        wc = w.copy()
        wc[kidx] = np.minimum(w[kidx] + math.log10(c), hi[kidx])
        worst = 0.0
        for j in range(rob.S):
            wc = rob.latch_time(wc, j)
            worst = max(worst, float(np.max(np.abs(rob.evaluate(wc, j)["async"]))) / lim)
            if worst > 1.0:
                break
        if worst <= 1.0:
            return wc
    return w


def _lift_pretension(rob: _Robust, w: np.ndarray) -> np.ndarray:
    """Raise free/shared T0 entries so that every scenario's slack holds at w."""
    p = rob.prob
    shrink, _ = rob._limits()
    need = np.zeros(rob.m)
    for j, ev in enumerate(rob.evaluate_all(w)):
        need = np.maximum(need, np.max(np.abs(ev["dF"]), axis=1) / (shrink * rob.cT[j]))
    w = w.copy()
    for i, jT in enumerate(p.index["T0"]):
        if jT is not None:
            w[jT] = max(w[jT], need[i] / p.ref[1] * 1.0001)
    return w


def _select(mc, thr: float, m: int, max_async_deg: float, per_round: int, taken: set) -> list[int]:
    """Indices (rows of mc.samples) of new scenarios: per CCL and family the most
    violating sample, then the largest scores, among the samples with score > thr."""
    df = mc.samples
    fail = df.index[(df["score"] > thr) & (df["error"] == "")]
    out: list[int] = []
    if not len(fail):
        return out
    cand = df.loc[fail]
    for i in range(m):
        for col in (cand[f"max_abs_dF_ccl{i + 1}_N"] / cand[f"T0_installed_ccl{i + 1}_N"],
                    cand[f"max_abs_async_ccl{i + 1}_deg"] / max_async_deg):
            col = col[col > thr]
            for idx in col.sort_values(ascending=False).index:
                if idx not in taken and idx not in out:
                    out.append(int(idx))
                    break
    for idx in cand["score"].sort_values(ascending=False).index:
        if len(out) >= per_round:
            break
        if idx not in taken and idx not in out:
            out.append(int(idx))
    return out[: max(per_round, 1)]


def _search_failing(df: pd.DataFrame, thr: float, m: int, max_async_deg: float, pre_stage: bool) -> np.ndarray:
    """The samples a search Monte Carlo counts as failing: score > thr (any constraint
    within the search margin); with a pretension stage to follow, only the failures that
    no pretension cures (|async| within the margin of the limit, no latch, an error),
    since that stage sets T0 from its own, larger Monte Carlo."""
    if not pre_stage:
        return (df["score"] > thr).to_numpy()
    asy = np.max(np.stack([df[f"max_abs_async_ccl{i + 1}_deg"].to_numpy() for i in range(m)]), axis=0)
    with np.errstate(invalid="ignore"):
        bad = ~(asy / max_async_deg <= thr)
    return bad | ~df["latched"].to_numpy().astype(bool) | (df["error"].to_numpy() != "")


#: round r's search Monte Carlo uses the seed scenario_seed + SEARCH_SEED_STRIDE r
SEARCH_SEED_STRIDE = 1_000_003


def search_seed(scenario_seed: int, rnd: int) -> int:
    """The seed of round ``rnd``'s search Monte Carlo (fresh samples every round)."""
    return int(scenario_seed) + SEARCH_SEED_STRIDE * int(rnd)


def _check_robust(kw: dict, opt) -> dict:
    tol = kw.get("tolerances")
    if not isinstance(tol, Tolerances):
        raise ValueError(f"size_ccl: field 'tolerances' = {tol!r}; expected a ccl_opt.sizing.tolerances.Tolerances or None")
    out = dict(kw)
    out["pretension_loss"] = check_pretension_loss(kw.get("pretension_loss", 0.0))
    p = kw.get("max_failure_probability", 0.0027)
    if not (isinstance(p, (int, float)) and math.isfinite(p) and 0 < p < 1):
        raise ValueError(f"size_ccl: field 'max_failure_probability' = {p!r}; expected 0 < value < 1")
    out["max_failure_probability"] = float(p)
    need = samples_needed(p)
    vs = kw.get("verification_samples")
    if vs is None:
        vs = samples_for_failures(p, DEFAULT_VERIFICATION_FAILURES)
    if not (isinstance(vs, (int, np.integer)) and vs >= need):
        raise ValueError(f"size_ccl: field 'verification_samples' = {vs!r}; expected an integer >= {need} (with fewer, "
                         f"even zero failures cannot show P(failure) <= {p:g} at 95 % confidence)")
    out["verification_samples"] = int(vs)
    ps = kw.get("pretension_samples", DEFAULT_PRETENSION_SAMPLES)
    if not (isinstance(ps, (int, np.integer)) and ps >= 0):
        raise ValueError(f"size_ccl: field 'pretension_samples' = {ps!r}; expected an integer >= 0 (0: no pretension stage)")
    out["pretension_samples"] = int(ps)
    # with a pretension stage the search judges only the failures T0 cannot cure (see the module docstring)
    out["pre_stage"] = bool(ps) and opt.pretension != "fixed"
    out["search_target"] = (1.0 - PRETENSION_STAGE_SHARE) * p if out["pre_stage"] else p
    ss = kw.get("scenario_samples")
    ss = samples_needed(out["search_target"]) if ss is None else ss
    if not (isinstance(ss, (int, np.integer)) and ss >= 1):
        raise ValueError(f"size_ccl: field 'scenario_samples' = {ss!r}; expected an integer >= 1")
    out["scenario_samples"] = int(ss)
    vseed = kw.get("verification_seed", DEFAULT_VERIFICATION_SEED)
    sseed = kw.get("scenario_seed", DEFAULT_SCENARIO_SEED)
    pseed = kw.get("pretension_seed", DEFAULT_PRETENSION_SEED)
    mr_ = kw.get("max_rounds", 12)
    used = {search_seed(sseed, k) for k in range(int(mr_) + 1 if isinstance(mr_, int) else 13)}
    if vseed in used or vseed == pseed:
        raise ValueError(f"size_ccl: field 'verification_seed' = {vseed!r} is one of the seeds used during the solve "
                         f"(pretension_seed {pseed}, search seeds scenario_seed + {SEARCH_SEED_STRIDE} x round); "
                         "expected a seed never used during the solve")
    if pseed in used:
        raise ValueError(f"size_ccl: field 'pretension_seed' = {pseed!r} is one of the search seeds (scenario_seed + "
                         f"{SEARCH_SEED_STRIDE} x round); expected another seed")
    out["verification_seed"], out["scenario_seed"], out["pretension_seed"] = vseed, sseed, pseed
    sm = kw.get("search_margin", 0.05)
    if not (isinstance(sm, (int, float)) and 0 <= sm < 0.5):
        raise ValueError(f"size_ccl: field 'search_margin' = {sm!r}; expected 0 <= value < 0.5")
    out["search_margin"] = float(sm)
    mr = kw.get("max_rounds", 12)
    if not (isinstance(mr, int) and mr >= 1):
        raise ValueError(f"size_ccl: field 'max_rounds' = {mr!r}; expected an integer >= 1")
    out["max_rounds"] = mr
    pr = kw.get("scenarios_per_round")
    if pr is not None and not (isinstance(pr, int) and pr >= 1):
        raise ValueError(f"size_ccl: field 'scenarios_per_round' = {pr!r}; expected None (2 per CCL) or an integer >= 1")
    out["scenarios_per_round"] = pr
    w = kw.get("workers", 1)
    if not (isinstance(w, int) and w >= 1):
        raise ValueError(f"size_ccl: field 'workers' = {w!r}; expected an integer >= 1")
    out["workers"] = w
    out["map"] = kw.get("map")
    ck = kw.get("checkpoint")
    if ck is not None and not callable(ck):
        raise ValueError(f"size_ccl: field 'checkpoint' = {ck!r}; expected None or a callable name -> store "
                         "(see ccl_opt.sizing.tolerances.monte_carlo)")
    out["checkpoint"] = ck
    return out


def _store(r: dict, purpose: str, array: Array, seed: int, samples: int, loss: float, law: str):
    """The checkpoint store of one Monte Carlo of robust sizing (None without a checkpoint):
    named by what it computes, so a resumed run that reaches the same design reuses it."""
    if r["checkpoint"] is None:
        return None
    import hashlib

    p = build_model(array.n).layout.pack(array)
    key = hashlib.sha1(repr((p.tobytes(), seed, samples, loss, law, r["tolerances"])).encode()).hexdigest()[:16]
    return r["checkpoint"](f"robustmc_{purpose}_{key}")


def size_robust(array: Array, max_async_deg: float, options: dict, robust: dict, nominal_fn=S.size_nominal):
    """Robust sizing (see the module docstring); called by :func:`ccl_opt.sizing.size_ccl`
    when ``tolerances`` is given. ``options``: SizingOptions fields; ``robust``: the
    ROBUST_KEYS given."""
    t_start = time.perf_counter()
    opt = S.SizingOptions(max_async_deg=max_async_deg, **options)
    opt.check(array)
    r = _check_robust(robust, opt)
    tol, loss, pmax = r["tolerances"], r["pretension_loss"], r["max_failure_probability"]
    m = array.n - 1
    per_round = r["scenarios_per_round"] or 2 * m
    timing = {"nominal_s": 0.0, "solve_s": 0.0, "scenario_mc_s": 0.0, "pretension_mc_s": 0.0, "final_mc_s": 0.0,
              "build_s": 0.0}
    stack = ExitStack()  # the local pool, stopped on any exit (an interrupt included)
    mapper = r["map"]
    if mapper is None and r["workers"] > 1:
        mapper = stack.enter_context(process_map(r["workers"], ["ccl_opt.sizing.tolerances"]))
    with stack:
        # 1. the nominal optimum (today's size_ccl) starts the refinement
        t0 = time.perf_counter()
        nominal = nominal_fn(array, max_async_deg, **options)
        timing["nominal_s"] = time.perf_counter() - t0
        refs, _, ws = S._refs(array, opt)
        N = nominal.stats["N"]
        tb = time.perf_counter()
        prob = S._Problem(array, opt, N, dict(refs))
        timing["build_s"] += time.perf_counter() - tb
        z = _z_from_design(prob, nominal)
        scen_factors: list[dict] = []  # the scenarios' factors, drawn from the rounds' search samples
        w = z.copy()
        rounds, history = 0, []
        status, res, lay, rob = nominal.status, None, None, None
        stats = {"solve_s": 0.0, "iterations": 0, "node_refinements": 0, "grid_refinements": 0, "N_history": [N]}
        thr = 1.0 / (1.0 + r["search_margin"])
        pre_stage, p_search = r["pre_stage"], r["search_target"]
        solved_any = False
        best = None  # (w, rob, res, lay, status) of the last successful solve
        for rnd in range(r["max_rounds"] + 1):
            # search Monte Carlo of the current design
            sized = _sized(prob, w)
            t0 = time.perf_counter()
            # search and pretension Monte Carlos on the linear law: identical while taut, and what a
            # sample lacks in T0 is read off its taut-strand tension change (max|dF|/T0_installed)
            seed = search_seed(r["scenario_seed"], rnd)  # fresh samples every round: the design is never
            # judged only on the samples its scenarios were drawn from
            mc = monte_carlo(sized, tol, r["scenario_samples"], seed, max_async_deg, loss, map=mapper,
                             cable_law="linear",
                             store=_store(r, "search", sized, seed, r["scenario_samples"], loss, "linear"))
            timing["scenario_mc_s"] += time.perf_counter() - t0
            k_all = int((mc.samples["score"] > thr).sum())
            k_fail = int(_search_failing(mc.samples, thr, m, max_async_deg, pre_stage).sum())
            history.append(dict(round=rnd, sum_T0_N=float(np.sum([c.pretension_N for c in sized.ccls])),
                                status=status, n_scenarios=len(scen_factors), search_failures=k_all,
                                search_failures_unmargined=int(mc.samples["any_failure"].sum()),
                                search_failures_counted=k_fail,
                                search_upper95=cp_upper(k_fail, r["scenario_samples"]), search_target=p_search))
            if cp_upper(k_fail, r["scenario_samples"]) <= p_search or rnd == r["max_rounds"]:
                break
            if rnd > 0 and status not in ROUND_OK:
                break
            new = _select(mc, thr, m, max_async_deg, per_round, set())
            if not new:
                break
            scen_factors += [mc.samples[factor_names(array.n)].iloc[i].to_dict() for i in new]
            rounds += 1
            # the scenario NLP, from the current design (new scenarios' T_f by latch)
            scen = list(scen_factors)
            w_old = w
            tb = time.perf_counter()
            rob = _Robust(prob, scen, loss, r["search_margin"], r["workers"])
            timing["build_s"] += time.perf_counter() - tb
            w = np.r_[w_old[: rob.nz], np.full(rob.S - 1, w_old[prob.index["Tf"]])]
            if w_old.size > rob.nz:
                w[rob.nz : rob.nz + w_old.size - rob.nz] = w_old[rob.nz :]
            for j in range(1 + (w_old.size - rob.nz), rob.S):
                w = rob.latch_time(w, j)
            w = _lift_stiffness(rob, w)
            w = _lift_pretension(rob, w)
            w_start = w.copy()
            w, status, res, lay = rob.solve(w, stats)
            if status not in S.SUCCESS and rob.feasible(w_start, tol=1e-6):
                # IPOPT did not return: keep the lifted start, feasible for every scenario (not an
                # optimum of the round, but a valid robust design; the pretension stage then sets T0)
                w, status, res, lay = w_start, FEASIBLE_START, None, None
            # grid check against the stiffest scenario
            while status in ROUND_OK:
                need = 0
                for j in range(rob.S):
                    arr_j = perturb(_sized(prob, w), rob.scen[j])
                    Tf_j = float(rob.A[j][3 * m] @ w) * prob.ref[2]
                    need = max(need, S._required_steps(arr_j, Tf_j))
                if need <= prob.N:
                    break
                Nn = int(math.ceil(need * GRID_HEADROOM))
                stats["grid_refinements"] += 1
                stats["N_history"].append(Nn)
                tb = time.perf_counter()
                prob = S._Problem(array, opt, Nn, dict(refs))
                rob = _Robust(prob, scen, loss, r["search_margin"], r["workers"])
                timing["build_s"] += time.perf_counter() - tb
                w, status, res, lay = rob.solve(w, stats)
            history[-1]["solve_status"] = status
            if status in ROUND_OK:
                solved_any = True
                best = (w.copy(), rob, res, lay, status)
            elif best is not None:  # keep the last robust-feasible design
                w, rob, res, lay, _ = best
                w = w.copy()
        timing["solve_s"] = stats["solve_s"]
        # 2. the pretension stage: T0 from a larger Monte Carlo of the final k and pulleys
        pre_info = None
        if pre_stage and (solved_any or rounds == 0):
            t0 = time.perf_counter()
            pmc = monte_carlo(_sized(prob, w), tol, r["pretension_samples"], r["pretension_seed"], max_async_deg,
                              loss, map=mapper, cable_law="linear",
                              store=_store(r, "pretension", _sized(prob, w), r["pretension_seed"], r["pretension_samples"],
                                           loss, "linear"))
            T0_new, pre_info = pretension_from_samples(_sized(prob, w), pmc.samples, tol, loss,
                                                       PRETENSION_STAGE_SHARE * pmax)
            w = _with_pretension(prob, w, T0_new, opt.pretension)
            timing["pretension_mc_s"] = time.perf_counter() - t0
        # 3. independent verification Monte Carlo
        sized = _sized(prob, w)
        t0 = time.perf_counter()
        ver = monte_carlo(sized, tol, r["verification_samples"], r["verification_seed"], max_async_deg, loss,
                          map=mapper, store=_store(r, "verification", sized, r["verification_seed"],
                                                   r["verification_samples"], loss, "tension_only"))
        timing["final_mc_s"] = time.perf_counter() - t0
    wall = time.perf_counter() - t_start
    timing["wall_s"] = wall
    parts = ("nominal", "solve", "scenario_mc", "pretension_mc", "final_mc")
    timing["other_s"] = wall - sum(timing[f"{k}_s"] for k in parts)
    timing["shares"] = {k: timing[f"{k}_s"] / wall for k in (*parts, "other")}
    accepted = ver.p_any_upper <= pmax
    by = ver.by_ccl.copy()
    worst = None
    if len(by) and (by[["slack", "async"]].to_numpy().sum() > 0):
        flat = [(int(row[fam]), fam, int(row.ccl)) for _, row in by.iterrows() for fam in ("slack", "async")]
        cnt, fam, ccl = max(flat)
        worst = f"{fam}, CCL-{ccl} ({cnt} of {ver.n_samples} samples)"
    final_status = status if rounds else nominal.status
    robustness = {
        **{k: dict(v) for k, v in ver.probabilities.items()},
        "samples": ver.n_samples, "seed": ver.seed, "accepted": bool(accepted),
        "max_failure_probability": pmax, "pretension_loss": loss, "tolerances": tol,
        "scenario_seed": r["scenario_seed"], "scenario_samples": r["scenario_samples"],
        "search_margin": r["search_margin"], "search_target": r["search_target"],
        "n_scenarios": len(scen_factors), "rounds": rounds,
        "pretension_stage": pre_info, "allowed_failures": allowed_failures(pmax, ver.n_samples),
        "round_history": pd.DataFrame(history), "failing_by_ccl": by, "most_frequent_failure": worst,
        "scenarios": pd.DataFrame(scen_factors) if scen_factors else None,
        "verification_mc": ver.samples, "timing": timing, "ipopt_status": final_status,
        "nominal_sum_T0_N": float(nominal.table.T0_N.sum()), "nominal_array": nominal.array,
    }
    design = _robust_design(array, opt, prob, rob, w, res, lay, final_status, nominal, stats, ws, wall)
    design.robustness = robustness
    design.success = bool(design.success and accepted and (solved_any or rounds == 0))
    return design


def pretension_from_samples(sized: Array, samples: pd.DataFrame, tol: Tolerances, loss: float,
                            target: float) -> tuple[np.ndarray, dict]:
    """The least pretensions whose estimated probability of a slack strand is at most
    ``target`` (split evenly over the CCLs), from one Monte Carlo of ``sized``.

    ``samples`` come from a Monte Carlo on the linear cable law, whose dynamics do not
    depend on T0 at all (and equal the tension-only law's while both strands are taut).
    The tension change dF does not depend on T0 while both strands are taut (Eq. 29: T0
    enters neither the model's right-hand side nor its tension change; with bearing
    friction, mu r_bearing (T+ + T-) = 2 mu r_bearing T0 does enter, weakly, and the stage
    is then an estimate that the verification Monte Carlo of the final T0 judges), and the
    pretension factor f_T0 of a sample is drawn independently of its other factors. So for
    CCL i, with D_ij = max|dF_ij| of sample j, a strand goes slack iff
    T0_i f_T0,ij (1 - loss) < D_ij, and

        P(slack_i | T0_i) = E_j[ F(D_ij / (T0_i (1 - loss))) ],

    F the known CDF of the factor (:meth:`Tolerances.factor_cdf`): a conditional Monte
    Carlo estimate, exact in f_T0 and sampled only in the other factors, which has far
    less variance in the tail than counting slack samples. T0_i solves
    P(slack_i | T0_i) = target / m by bisection (P decreases in T0), times
    (1 + PRETENSION_STAGE_MARGIN) for the simulator's own accuracy. Samples that fail for
    another reason (async limit, no latch, an error) are left out of D: they fail at any
    T0 and are reported by the verification. Without a pretension tolerance F is a step
    and T0_i = max_j D_ij / (1 - loss)."""
    m = sized.n - 1
    T0_old = np.array([c.pretension_N for c in sized.ccls])
    other = (samples["async"].to_numpy().astype(bool) | ~samples["latched"].to_numpy().astype(bool)
             | (samples["error"].to_numpy() != ""))
    share = target / m
    T0_new, est = np.zeros(m), []
    for i in range(m):
        D = samples[f"max_abs_dF_ccl{i + 1}_N"].to_numpy()[~other]
        D = D[np.isfinite(D)]
        if D.size == 0:
            T0_new[i], p_i = T0_old[i], float("nan")
        elif tol.pretension == 0:
            T0_new[i] = float(np.max(D)) / (1.0 - loss)
            p_i = 0.0
        else:
            def prob(T0):
                return float(np.mean(tol.factor_cdf("pretension", D / (T0 * (1.0 - loss)))))

            lo, hi = 1e-9, float(np.max(D)) / ((1.0 - loss) * (1.0 - tol.reach * tol.pretension)) * (1 + 1e-9)
            for _ in range(200):  # bisection: prob(hi) = 0 <= share < prob(lo)
                mid = 0.5 * (lo + hi)
                if prob(mid) > share:
                    lo = mid
                else:
                    hi = mid
                if hi - lo <= 1e-12 * hi:
                    break
            T0_new[i], p_i = hi, prob(hi)
        est.append(p_i)
    T0_new *= 1.0 + PRETENSION_STAGE_MARGIN
    info = {"samples": int(len(samples)), "target_P_slack": float(target), "per_ccl_target": float(share),
            "failing_otherwise": int(other.sum()), "estimated_P_slack_per_ccl": est,
            "T0_before_N": T0_old.tolist(), "T0_after_N": T0_new.tolist(), "margin": PRETENSION_STAGE_MARGIN}
    return T0_new, info


def _with_pretension(prob: S._Problem, w: np.ndarray, T0: np.ndarray, mode: str) -> np.ndarray:
    """w with the design's pretensions set to T0 (N); a shared pretension takes the largest."""
    w = w.copy()
    idx = prob.index["T0"]
    Tref = prob.ref[1]
    if mode == "shared":
        w[idx[0]] = float(np.max(T0)) / Tref
    else:
        for i, j in enumerate(idx):
            w[j] = float(T0[i]) / Tref
    return w


def _sized(prob: S._Problem, w: np.ndarray) -> Array:
    return S._sized_array(prob, w[: len(prob.names)])


def _robust_design(array, opt, prob, rob, w, res, lay, status, nominal, stats, ws, wall):
    z = w[: len(prob.names)]
    sized = _sized(prob, w)
    ev = prob.evaluate_all(z)
    solved = status in ROUND_OK
    if rob is None:  # the nominal design already met the target on the search MC
        active, n_scen = nominal.active, 0
    else:
        active = (rob.active(res, lay) if solved and res is not None
                  else pd.DataFrame(columns=["constraint", "ccl", "scenario", "multiplier"]))
        n_scen = rob.S - 1
    rows = []
    for i, c in enumerate(sized.ccls):
        binds = active[active.ccl == i + 1] if len(active) else active
        b = sorted({f"{a.constraint}" + ("" if getattr(a, "scenario", None) is None
                                          or (isinstance(a.scenario, float) and math.isnan(a.scenario))
                                          else (" (nominal)" if int(a.scenario) == 0 else " (scenario)"))
                    for a in binds.itertuples()})
        rows.append(dict(ccl=i + 1, k_N_per_m=c.stiffness_N_per_m, T0_N=c.pretension_N, radius_a_m=c.radius_a_m,
                         radius_b_m=c.radius_b_m, pulley_scale=c.radius_a_m / array.ccls[i].radius_a_m,
                         max_abs_dF_N=float(np.max(np.abs(ev["dF"][i]))),
                         max_abs_async_deg=float(np.max(np.abs(ev["async"][i])) / DEG),
                         binding="; ".join(b) if b else ("none" if solved else "unsolved")))
    table = pd.DataFrame(rows)
    dt = float(prob.params_fun(z, prob.p0, prob.ref)[4]) / prob.N
    verification = pd.DataFrame(columns=["ccl", "constraint", "value", "limit", "margin", "ok"])
    history, ok = None, False
    if opt.verify:
        try:
            verification, dep = S.verify(sized, opt.max_async_deg, opt.allowable_load_N, dt_s=dt / 2,
                                         motorization=opt.motorization)
            stats.update(S.deployment_outcomes(dep))
            history = dep.history
            ok = bool(verification["ok"].all()) and dep.latched
        except (FloatingPointError, ValueError) as exc:
            stats["verification_error"] = str(exc)
    st = dict(stats)
    st.update(N=prob.N, status=status, wall_s=wall, dt_nlp_s=dt, objective=float(S.prob_objective(prob, z)),
              n_scenarios=n_scen, nominal_stats=nominal.stats)
    mult = {"lam_g": np.array(res["lam_g"]).ravel() if res is not None else None,
            "lam_x": np.array(res["lam_x"]).ravel() if res is not None else None, "names_x": prob.names}
    success = solved and (ok or not opt.verify)
    return S.Design(table, status, success, verification, history, active, st, sized, ws, mult)
