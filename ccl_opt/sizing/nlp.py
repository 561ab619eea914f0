"""The CCL sizing NLP: minimum pretension under synchronization and slack constraints,
with the flexible model in the loop, solved by IPOPT through CasADi, verified by
re-simulation.

Problem (per CCL i = 1..n-1; decision variables may be free, shared or fixed):

    minimize    sum_i T0_i  +  w_k * sum_i log10(k_i / k_ref)              (secondary)
    over        k_i (cable stiffness), T0_i (pretension), s_i (pulley scale), T_f
    subject to  x(t) from the flexible model (Eq. 21 with Eqs. 26-29), integrated by
                the project's own RK4 on N steps of T_f/N from the stowed state at rest
                theta_1(T_f) = 0                                             (latch)
                |async_i(t_k)| <= max_async / (1+eps)  at every node t_k    (sync)
                |dF_i(t_k)|    <= T0_i / (1+eps)       at every node t_k    (no slack)
                T0_i + |dF_i(t_k)| <= allowable load / (1+eps)   (optional)
                bounds from the user (catalogue range of k, pulley that fits its hinge)

eps (``discretization_margin``, default 0.5 %) keeps the design feasible under the
untightened limits when it is re-simulated at a finer step (verified, not assumed).

The pulley scale s_i multiplies both pulleys of CCL i, so their ratio stays fixed by
the stowed angles (the kinematic synchronization condition of Eq. 29).

Secondary objective. The dynamics do not depend on T0 (the linear cable law holds while
no strand is slack), so T0_i = max_t |dF_i| at the optimum; stiffness beyond what the
sync limit needs may leave the objective flat. The small term w_k * sum log10(k_i)
(default w_k = 1e-3 of the scaled pretension objective) picks the least stiffness, i.e.
the lightest cable, among otherwise equal designs.

Scaling. IPOPT sees O(1) numbers: log10(k/k_ref), T0/T_ref, s, T_f/T_f,ref; constraints
divided by the limit (async) or by T_ref (tensions).

Warm start (the paper's method): the ideal maximum synchronous torque (Eq. 45, exact
extremum; Eq. 49 gives nearly the same) gives T0_i = |tau_ii,max|/(2 r_a,i) and Eq. 50
gives k_i for the asynchronous-angle limit.

Constraint nodes. The solution meets every path constraint at *every* integrator node.
IPOPT sees them at a node subset S (every ~N/200-th node plus the local peaks of every
|async_i|); after each solve the constraints are checked at all N nodes and every
violating node (and the new peaks) joins S, until none is violated. A local solution
of the subset NLP that is feasible at all nodes is a local solution of the all-node NLP
(the omitted constraints are inactive, with zero multipliers).

Local optima. The peak tension is not monotone in the stiffness (the release transient
and the end-of-deployment pulse excite the cables at k-dependent phases), so the NLP
has many local optima. A start scan over a common log-stiffness (``start_scan`` points,
with the pulleys as given and at their upper bounds) picks the start for IPOPT.

Optional: an allowable cable load, and an ECSS motorization margin at every hinge with
pretension-dependent pulley bearing friction (:class:`Motorization`).

Latch-up (issue 10). The NLP's deployment ends at theta_1 = 0; with an allowable load and
a latch model (stop or perfect lock) at every hinge, the load through every hinge's
latch-up is constrained by successive linearization (:func:`_latchup_rounds`): the
simulated latch-up peaks and their central-difference gradients give linear rows
L_i(z0) + dL_i/dz (z - z0) <= allowable / (1 + eps), re-linearized after each solve.

Verification. Every optimum is re-simulated by :func:`ccl_opt.simulation.simulate` (the
simulator form: latch located inside the step) at a finer step; the margins of every
constraint there are reported in ``Design.verification``.
"""

from __future__ import annotations

import hashlib
import math
import os
import time
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Callable, Literal

import casadi as ca
import numpy as np
import pandas as pd

from ccl_opt.array import DEG, Array
from ccl_opt import compile as _compile_module
from ccl_opt import integrator as _integrator_module
from ccl_opt import model as _model_module
from ccl_opt.compile import FastCall, compiled, load_alias, source_fingerprint
from ccl_opt.ideal import eq50_stiffness, max_sync_torque
from ccl_opt.integrator import rollout, rollout_sensitivity
from ccl_opt.model import build_model
from ccl_opt.simulation import fastest_mode_rad_s, prebuild_simulate, simulate

Mode = Literal["free", "shared", "fixed"]
#: IPOPT return statuses that count as a solved problem.
SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: NLP grid: steps per period of the fastest linearized mode. Sampling a peak of that
#: mode at nodes h apart can miss it by at most 1 - cos(w h / 2) ~ (w h)^2 / 8 = 0.31 %,
#: inside the default discretization_margin of 0.5 %.
NLP_STEPS_PER_FASTEST_PERIOD = 40.0
#: threads of the start scan's batched rollouts (:meth:`_Problem.evaluate_many`): the
#: candidates are independent, their values do not depend on the thread count
SCAN_THREADS = max(1, min(2, os.cpu_count() or 1))
SCAN_CHUNK = 16
#: the node subsets of the NLP take every peak (and every violated node) with this many
#: neighbours on either side: the peaks move with the design, and a neighbourhood spares
#: refinement rounds, each a new IPOPT solve of 30-35 iterations (measured on the paper's
#: arrays n = 3, 4, 5, 6: 43, 24, 54, 63 iterations against 43, 43, 59, 111 without, the
#: same optima)
PEAK_NEIGHBOURS = 2
#: compiler flags of the NLP's trajectory library (see _trajectory_functions)
TRAJECTORY_CFLAGS = ("-O1",)


@dataclass(frozen=True)
class Motorization:
    """Motorization margin at every hinge, after ECSS-E-ST-33-01C (2009) Sec. 4.7.5.3
    (factors as transcribed in ``../shared/DOMAIN.md``), with pretension-dependent
    pulley friction:

        spring_factor * tau_spring,min,i  >=  margin_factor * (friction_factor * tau_f,i
                                               + other_factor * other_resistive_Nm)
                                              + 1.25 * T_D_Nm + T_L_Nm

    tau_spring,min,i is the smallest spring torque at hinge i over the deployment (Eq. 28
    is linear, so at one end: at release or at theta_i = 0). tau_f,i is the bearing
    friction of the CCL pulleys at hinge i: each pulley carries the radial load of its
    two strands, (T0 + dF) + (T0 - dF) = 2 T0, so tau_f,i = mu * r_bearing * sum 2 T0_j
    over the CCLs j with a pulley at hinge i. The model (a bearing friction torque
    proportional to the radial load) is an assumption to be replaced by measured data.
    """

    friction_coefficient: float = 0.1
    bearing_radius_m: float = 0.004
    friction_factor: float = 3.0  # ECSS: friction, theoretical 3 (measured 1.5)
    other_resistive_Nm: float = 0.0  # harness, hinge friction ... before factors
    other_factor: float = 3.0
    spring_factor: float = 0.8  # a spring's actuation counts at most 0.8x
    margin_factor: float = 2.0  # ECSS: 2 x the sum of factored resistive torques
    T_D_Nm: float = 0.0  # torque for a required acceleration (factor 1.25)
    T_L_Nm: float = 0.0  # customer output torque

    def check(self) -> None:
        for name in ("friction_coefficient", "bearing_radius_m", "friction_factor", "other_resistive_Nm",
                     "other_factor", "spring_factor", "margin_factor", "T_D_Nm", "T_L_Nm"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"size_ccl: field 'motorization.{name}' = {v!r}; expected a finite value >= 0")

    def rows(self, array: Array):
        """(A, b, tau_min): hinge i's constraint is A[i] @ T0 + b[i] <= spring_factor*tau_min[i]."""
        n, m = array.n, array.n - 1
        A = np.zeros((n, m))
        for j in range(m):  # CCL j has pulleys at hinges j and j+1
            for i in (j, j + 1):
                A[i, j] += self.margin_factor * self.friction_factor * self.friction_coefficient * self.bearing_radius_m * 2.0
        b = np.full(n, self.margin_factor * self.other_factor * self.other_resistive_Nm + 1.25 * self.T_D_Nm + self.T_L_Nm)
        tau_min = np.array([min(abs(h.stiffness_Nm_per_rad * (h.neutral_angle_rad - h.stowed_angle_rad)),
                                abs(h.stiffness_Nm_per_rad * h.neutral_angle_rad))
                            if np.sign(h.neutral_angle_rad - h.stowed_angle_rad) == np.sign(h.neutral_angle_rad) else 0.0
                            for h in array.hinges])
        return A, b, tau_min

    def margins(self, array: Array) -> np.ndarray:
        """Margin of safety per hinge, MoS = spring_factor tau_min / resistive - 1."""
        A, b, tau_min = self.rows(array)
        T0 = np.array([c.pretension_N for c in array.ccls])
        resist = A @ T0 + b
        with np.errstate(divide="ignore"):
            return np.where(resist > 0, self.spring_factor * tau_min / resist - 1.0, np.inf)


@dataclass
class SizingOptions:
    """Options of :func:`size_ccl` (SI units; angles in degrees where the name says so)."""

    max_async_deg: float = 2.5
    stiffness: Mode = "free"
    pretension: Mode = "free"
    pulley: Mode = "free"
    stiffness_bounds_N_per_m: tuple[float, float] = (1e3, 1e7)
    pretension_bounds_N: tuple[float, float] = (0.0, 1e5)
    pulley_scale_bounds: tuple[float, float] = (0.5, 2.0)
    #: largest pulley radius that fits at each hinge (None: no limit beyond the scale bound)
    max_radius_m: float | None = None
    #: cable EA in N; with stiffness="shared", k_i = EA/l_i (strand span = body length)
    derive_k_from_EA: bool = False
    allowable_load_N: float | None = None
    #: optional motorization-margin constraint at every hinge (ECSS factors)
    motorization: Motorization | None = None
    stiffness_weight: float = 1e-3
    #: strand law of the NLP's deployment: "linear" (Eq. 29; default) or "smooth" (the
    #: tension-only law with a softplus of width 1e-3 T0, ccl_opt.model): identical on a
    #: design that meets the slack constraint, but T0 then enters the deployment (more
    #: Jacobian directions) and infeasible iterates see strands that do not push
    cable_law: Literal["linear", "smooth"] = "linear"
    #: with allowable_load_N and a latch model (stop or lock) at every hinge: rounds of the
    #: latch-up load constraint (successive linearization, see _latchup_rounds; 0: only
    #: verified, never constrained)
    latchup_rounds: int = 6
    #: the NLP's path constraints are tightened by this fraction (0.5 %) so that the design
    #: still meets the untightened limits when re-simulated at a finer step; the
    #: verification reports the real margins against the untightened limits
    discretization_margin: float = 0.005
    n_steps: int | None = None
    warm_start: Literal["paper", "cold"] = "paper"
    #: points of the start scan over a common log-stiffness (0: off); see _scan_start
    start_scan: int = 48
    max_refinements: int = 3
    verify: bool = True
    ipopt: dict = field(default_factory=dict)
    # -- issue 9 (global search), see ccl_opt.sizing.robust.multistart ------------------------
    #: space-filling starts over the per-CCL log-stiffnesses (and free pulley scales); 0: off
    multistart: int = 0
    #: the best-scored starts solved by IPOPT (plus the start-scan point)
    multistart_solves: int = 4
    multistart_seed: int = 0
    #: optional map(fn, iterable) to solve the starts in parallel (e.g. an executor's map)
    multistart_map: object = None
    # -- end issue 9 ------------------------------------------------------------------
    # --- progress (issue 12) ----------------------------------------------------------
    #: None, or a callable receiving one dict per IPOPT iteration: iteration, objective,
    #: inf_pr (largest constraint violation), round (grid and node refinements so far),
    #: grid, nodes, N. Plain Python: the caller decides how to show it.
    progress: Callable[[dict], None] | None = None
    # --- end progress -----------------------------------------------------------------

    def check(self, array: Array) -> None:
        for name in ("stiffness", "pretension", "pulley"):
            v = getattr(self, name)
            if v not in ("free", "shared", "fixed"):
                raise ValueError(f"size_ccl: field '{name}' = {v!r}; expected 'free', 'shared' or 'fixed'")
        if self.cable_law not in ("linear", "smooth"):
            raise ValueError(f"size_ccl: field 'cable_law' = {self.cable_law!r}; expected 'linear' or 'smooth' (the "
                             "NLP needs a smooth law; the exact tension-only law is the verification's)")
        if not (math.isfinite(self.max_async_deg) and 0 < self.max_async_deg < 45):
            raise ValueError(f"size_ccl: field 'max_async_deg' = {self.max_async_deg!r}; expected 0 < value < 45 deg")
        for name, (lo, hi) in (("stiffness_bounds_N_per_m", self.stiffness_bounds_N_per_m),
                               ("pretension_bounds_N", self.pretension_bounds_N),
                               ("pulley_scale_bounds", self.pulley_scale_bounds)):
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi):
                raise ValueError(f"size_ccl: field '{name}' = ({lo!r}, {hi!r}); expected finite 0 <= lower < upper")
        if self.stiffness_bounds_N_per_m[0] <= 0 or self.pulley_scale_bounds[0] <= 0:
            raise ValueError("size_ccl: fields 'stiffness_bounds_N_per_m' and 'pulley_scale_bounds' need lower > 0")
        if self.max_radius_m is not None and not (self.max_radius_m > 0):
            raise ValueError(f"size_ccl: field 'max_radius_m' = {self.max_radius_m!r}; expected > 0")
        if self.allowable_load_N is not None and not (self.allowable_load_N > 0):
            raise ValueError(f"size_ccl: field 'allowable_load_N' = {self.allowable_load_N!r}; expected > 0")
        if not (0 <= self.discretization_margin < 0.5):
            raise ValueError(f"size_ccl: field 'discretization_margin' = {self.discretization_margin!r}; expected 0 <= value < 0.5")
        if self.derive_k_from_EA and self.stiffness != "shared":
            raise ValueError("size_ccl: field 'derive_k_from_EA' = True needs stiffness = 'shared'")
        if not (isinstance(self.latchup_rounds, int) and not isinstance(self.latchup_rounds, bool)
                and 0 <= self.latchup_rounds <= 50):
            raise ValueError(f"size_ccl: field 'latchup_rounds' = {self.latchup_rounds!r}; expected an integer 0..50")
        for name in ("multistart", "multistart_solves"):  # issue 9
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= (0 if name == "multistart" else 1)):
                raise ValueError(f"size_ccl: field '{name}' = {v!r}; expected an integer >= {0 if name == 'multistart' else 1}")
        if self.motorization is not None:
            if not isinstance(self.motorization, Motorization):
                raise ValueError(f"size_ccl: field 'motorization' = {self.motorization!r}; expected a Motorization")
            self.motorization.check()


@dataclass
class Design:
    """Result of :func:`size_ccl`. Never raised on a failed solve: read ``status``.

    Attributes:
        table: per CCL ``ccl``, ``k_N_per_m``, ``T0_N``, ``radius_a_m``, ``radius_b_m``,
            ``pulley_scale``, ``max_abs_dF_N``, ``max_abs_async_deg``, ``binding``.
        status: IPOPT's return status (``Solve_Succeeded`` ...); ``success`` is True only
            for a solved NLP whose re-simulation meets every constraint.
        verification: per CCL and constraint, the value in the fine re-simulation, its
            limit and the margin (limit - value); ``ok`` per row.
        history: the optimal deployment (re-simulation) as a DataFrame.
        active: the active (or, on failure, the most violated) constraints by name.
        stats: iterations, wall time, time per iteration, refinements, N.
        array: the sized array (last iterate on failure).
    """

    table: pd.DataFrame
    status: str
    success: bool
    verification: pd.DataFrame
    history: pd.DataFrame | None
    active: pd.DataFrame
    stats: dict
    array: Array
    warm_start: pd.DataFrame
    multipliers: dict
    #: issue 9: robust sizing's verification Monte Carlo and its bookkeeping (None: nominal sizing)
    robustness: dict | None = None
    #: issue 9: every distinct local optimum of the multi-start (None: no multi-start)
    local_optima: pd.DataFrame | None = None


def _deploy_time_guess(array: Array) -> float:
    """Ideal deployment time, integral of dtheta_1/|dtheta_1(theta_1)| (Eq. 40)."""
    from ccl_opt.ideal import ideal_curve_arrays

    th = np.linspace(array.stowed_angles_rad[0], 0.0, 2001)
    # near release |dtheta_1| ~ sqrt(theta_1(0) - theta_1), integrable: midpoint rule
    mid = 0.5 * (th[1:] + th[:-1])
    wm = np.abs(ideal_curve_arrays(array, mid)["dtheta1"][0])
    return float(np.sum(np.abs(np.diff(th)) / wm))


def paper_design(array: Array, max_async_deg: float = 2.5, method: str = "exact") -> pd.DataFrame:
    """The paper's sizing: Eq. 49 (or the exact extremum) plus Eq. 50, one cable for all
    CCLs sized on CCL-1, pretension = the largest ideal tension change of each CCL."""
    mx = max_sync_torque(array, method=method)
    c1 = array.ccls[0]
    k = eq50_stiffness(mx.tau_max_Nm.iloc[0], c1.radius_a_m, c1.radius_b_m, max_async_deg)
    rows = []
    for i, c in enumerate(array.ccls):
        rows.append(dict(ccl=i + 1, k_N_per_m=k, T0_N=abs(mx.tau_max_Nm.iloc[i]) / (2 * c.radius_a_m),
                         radius_a_m=c.radius_a_m, radius_b_m=c.radius_b_m,
                         tau_ideal_max_Nm=mx.tau_max_Nm.iloc[i]))
    return pd.DataFrame(rows)


#: The code that writes the trajectory's expressions: its fingerprint keys the library alias.
_TRAJECTORY_SOURCES = (_model_module.__file__, _integrator_module.__file__, _compile_module.__file__, __file__)


@lru_cache(maxsize=32)
def _trajectory_functions(n: int, N: int, nz: int, key: tuple, derive_k_from_EA: bool, friction: bool = False,
                          cable_law: str = "linear", damped: bool = True):
    """The NLP's symbolic core, built and compiled once per structure (n, N, which design
    variables are free/shared/fixed) and reused for every array, bound and reference of
    that structure (p0 and ref are inputs): ``params_fun(z, p0, ref) -> k, T0, ra, rb,
    T_f`` and the compiled ``traj(z, p0, ref) -> Y`` with its z-only Jacobian.

    Jacobian by the dynamic parameters (linear cable law, no friction): with both radii of
    CCL i scaled by s_i, Eq. 29's joint torques 2 ra_i dF_i and 2 rb_i dF_i are
    s_i^2 (k_i, c_i) times those of the base radii, so the motion depends on the design only
    through q = (k_i s_i^2, [c_i s_i^2 if ``damped``], T_f) (m + 1 directions for undamped
    cables against 2m + 1 for the k, s and T_f columns; with friction or another cable law
    the directions are z's entries). The Jacobian is the states' forward sensitivities along
    q, propagated with the states in one sweep (:func:`ccl_opt.integrator.rollout_sensitivity`:
    n = 6, N = 3700: 40 ms against 219 ms for CasADi's AD of the rollout, one sweep per
    column, same values to 5e-14), chained by hand with dq/dz and with the node outputs'
    own dependence on z (Y = G(z, X), linear in X). ``damped=False`` asserts that the
    array's cable damping is zero (part of the structure key)."""
    lay = build_model(n).layout
    m = n - 1
    idx_k, idx_T, idx_s, idx_Tf = key
    extra = ((True,) if friction else ()) + ((cable_law,) if cable_law != "linear" else ())
    # a compiled library of this structure (and of this code) is loaded without generating
    # its C source or building its symbolic Jacobian again (seconds for n = 6)
    reduced = not friction and cable_law == "linear"
    if reduced and not damped:
        extra = extra + ("undamped",)
    tag = hashlib.sha1(repr((key, derive_k_from_EA) + extra).encode()).hexdigest()[:8]
    fname = f"ccl_traj_n{n}_N{N}_{tag}"
    alias = source_fingerprint(*_TRAJECTORY_SOURCES) + "_" + hashlib.sha1(repr(
        (n, N, nz, key, derive_k_from_EA, friction, cable_law, reduced and not damped)).encode()).hexdigest()[:12]
    z = ca.MX.sym("z", nz)
    P0 = ca.MX.sym("p0", lay.size)
    R = ca.MX.sym("ref", 4)
    kc0, T00 = P0[lay.slices["kc"]], P0[lay.slices["T0"]]
    ra_0, rb_0 = P0[lay.slices["ra"]], P0[lay.slices["rb"]]
    l0 = P0[lay.slices["l"]]
    kk, TT, ss = [], [], []
    for i in range(m):
        jk, jT, js = idx_k[i], idx_T[i], idx_s[i]
        if derive_k_from_EA:
            kk.append(R[3] * 10 ** z[jk] / l0[i])
        else:
            kk.append(kc0[i] if jk is None else R[0] * 10 ** z[jk])
        TT.append(T00[i] if jT is None else R[1] * z[jT])
        ss.append(1.0 if js is None else z[js])
    kk, TT, ss = ca.vertcat(*kk), ca.vertcat(*TT), ca.vertcat(*ss)
    Tf = R[2] * z[idx_Tf]
    params_fun = ca.Function("design_params", [z, P0, R], [kk, TT, ss * ra_0, ss * rb_0, Tf],
                             ["z", "p0", "ref"], ["k", "T0", "ra", "rb", "T_f"])
    hit = load_alias(fname, alias)
    if hit is not None:
        return params_fun, hit
    p = ca.vertcat(*[
        {"kc": kk, "T0": TT, "ra": ss * ra_0, "rb": ss * rb_0}.get(name, P0[sl])
        for name, sl in lay.slices.items()
    ])
    # dynamics: one rollout, nodes 1..N
    # no latch stops (the run ends at theta_1 = 0); the friction torques only for an array
    # with friction, where T0 then enters the deployment (bearing friction ~ T+ + T-)
    F = rollout(n, N, "rk4", contact=False, friction=friction, cable_law=cable_law)
    th_stow = P0[lay.slices["theta_stow"]]
    x0 = ca.vertcat(th_stow, ca.MX.zeros(n))
    cc = P0[lay.slices["cc"]]

    def outputs(X):
        """Node outputs Y of the states X (nx, N+1) and z: latch, async, dF (Eq. 29)."""
        th, dth = X[:n, 1:], X[n:, 1:]
        rho = -ra_0 / rb_0
        asyn = ca.repmat(rho, 1, N) * th[: n - 1, :] - th[1:, :]  # Eq. 29, (m, N)
        dasyn = ca.repmat(rho, 1, N) * dth[: n - 1, :] - dth[1:, :]
        # the same law as model.ccl_expr: elastic plus (optional) cable damping force
        dF = ca.repmat(kk * ss * rb_0, 1, N) * asyn + ca.repmat(cc * ss * rb_0, 1, N) * dasyn
        return ca.vertcat(X[0, N] / th_stow[0], ca.vec(asyn.T), ca.vec(dF.T))  # CCL-major

    if reduced:
        # the motion depends on z only through the dynamic parameters q (see the
        # docstring): the rollout with base radii and (k s^2, c s^2) in place of (k, c) is
        # the same motion
        q = ca.vertcat(kk * ss**2, *([cc * ss**2] if damped else []), Tf)
        qs = ca.MX.sym("q", q.numel())
        p_qs = ca.vertcat(*[
            {"kc": qs[:m], "ra": ra_0, "rb": rb_0, "cc": qs[m : 2 * m] if damped else cc}.get(name, P0[sl])
            for name, sl in lay.slices.items()
        ])
        dp, dTf = ca.jacobian(p_qs, qs), ca.jacobian(qs[-1], qs)  # constant, structurally sparse
        p_dyn = ca.substitute(p_qs, qs, q)
    else:  # the design enters through p (k, T0, radii) and T_f: directions are z's entries
        q, p_dyn = z, p
        dp, dTf = ca.jacobian(p, z), ca.jacobian(Tf, z)
    nq = q.numel()
    traj = ca.Function(fname, [z, P0, R], [outputs(F(x0, p_dyn, Tf))], ["z", "p0", "ref"], ["Y"])
    # the Jacobian in CasADi's signature for jac_<name> (see compile._partial_jacobian):
    # states and dX/dq in one sweep; Y is linear in the states, so dY/dq_j = outputs(dX/dq_j)
    sens = rollout_sensitivity(n, N, dp.sparsity(), "rk4", contact=False, friction=friction, cable_law=cable_law)
    XA = sens(x0, p_dyn, Tf, dp, ca.densify(dTf))
    nx = 2 * n
    X_nom = XA[:nx, :]
    Xs = ca.MX.sym("X", nx, N + 1)
    dYdz_direct = ca.substitute(ca.jacobian(outputs(Xs), z), Xs, X_nom)  # Y's own dependence on z
    dYdq = ca.horzcat(*[outputs(XA[nx * (1 + j) : nx * (2 + j), :]) for j in range(nq)])
    J = dYdz_direct + (ca.mtimes(dYdq, ca.jacobian(q, z)) if reduced else dYdq)
    nom = ca.MX.sym("out_Y", ca.Sparsity(traj.numel_out(0), 1))
    ny = traj.numel_out(0)
    jac = ca.Function("jac_" + fname, [z, P0, R, nom],
                      [J, ca.MX(ca.Sparsity(ny, P0.numel())), ca.MX(ca.Sparsity(ny, R.numel()))],
                      ["z", "p0", "ref", "out_Y"], ["jac_Y_z", "jac_Y_p0", "jac_Y_ref"])
    # -O1: gcc 6.4 s instead of 9.2 s for n = 6 (N = 3700), bit-identical values, the
    # Jacobian 4 % slower (39.8 against 38.1 ms): the cold build is what a user waits for
    return params_fun, compiled(traj, jacobian_fun=jac, alias=alias, flags=TRAJECTORY_CFLAGS)


def path_constraints(latch, asyn, dF, T0_slack, T0_load, lim, shrink, Tref, allowable_N, block):
    """The NLP's constraint rows at a node subset (``block`` = CCLs x nodes entries each):
    latch theta_1(T_f) = 0; sync |async| <= lim; slack+/- +-dF <= shrink T0_slack (the
    installed pretension); optional load+/- T0_load +- dF <= shrink allowable. Returns
    (g list, lbg list, ubg list, family names), all scaled to O(1)."""
    g = [latch, asyn / lim, (dF - shrink * T0_slack) / Tref, (-dF - shrink * T0_slack) / Tref]
    lbg = [np.zeros(1), -np.ones(block), np.full(block, -np.inf), np.full(block, -np.inf)]
    ubg = [np.zeros(1), np.ones(block), np.zeros(block), np.zeros(block)]
    fams = ["sync", "slack+", "slack-"]
    if allowable_N is not None:
        A = allowable_N * shrink
        g += [(T0_load + dF) / A, (T0_load - dF) / A]
        lbg += [np.full(block, -np.inf)] * 2
        ubg += [np.ones(block)] * 2
        fams += ["load+", "load-"]
    return g, lbg, ubg, fams


class _Problem:
    """The NLP for one array, option set and grid size N.

    The whole deployment is one compiled CasADi Function ``traj(z, p0, ref) -> Y`` (with
    its Jacobian, cached on disk) of the scaled decision vector z, the array's base
    parameter vector p0 and the reference scales; Y holds theta_1(T_f) and every CCL's
    asynchronous angle and tension change at every node. The NLP imposes the path
    constraints at a node subset S (see :meth:`solver_for`), refined until the solution
    meets them at every node.
    """

    def __init__(self, array: Array, opt: SizingOptions, N: int, refs: dict):
        self.array, self.opt, self.N, self.refs = array, opt, N, refs
        n = array.n
        m = n - 1
        self.n, self.m = n, m
        model = build_model(n)
        lay = model.layout
        self.p0 = lay.pack(array)
        names, lbz, ubz = [], [], []
        index = {}

        def add(kind, mode, lo, hi, label):
            if mode == "fixed":
                index[kind] = [None] * m
                return
            if mode == "shared":
                index[kind] = [len(names)] * m
                names.append(f"{label} (shared)")
                lbz.append(float(np.min(lo)))
                ubz.append(float(np.min(hi)))
                return
            index[kind] = []
            for i in range(m):
                index[kind].append(len(names))
                names.append(f"{label}, CCL-{i + 1}")
                lbz.append(float(np.broadcast_to(lo, (m,))[i]))
                ubz.append(float(np.broadcast_to(hi, (m,))[i]))

        kref = refs["k"]
        klo, khi = opt.stiffness_bounds_N_per_m
        lengths = np.array([b.length_m for b in array.bodies[:m]])
        refs["EA"] = kref * lengths[0]
        if opt.derive_k_from_EA:
            lo = math.log10(klo * lengths.max() / refs["EA"])
            hi = math.log10(khi * lengths.min() / refs["EA"])
            add("k", "shared", lo, hi, "log10 EA/EA_ref")
        else:
            add("k", opt.stiffness, math.log10(klo / kref), math.log10(khi / kref), "log10 k/k_ref")
        Tref = refs["T0"]
        add("T0", opt.pretension, opt.pretension_bounds_N[0] / Tref, opt.pretension_bounds_N[1] / Tref, "T0/T_ref")
        slo, shi = opt.pulley_scale_bounds
        ra0 = np.array([c.radius_a_m for c in array.ccls])
        rb0 = np.array([c.radius_b_m for c in array.ccls])
        shi_i = np.full(m, shi)
        if opt.max_radius_m is not None:
            shi_i = np.minimum(shi_i, opt.max_radius_m / np.maximum(ra0, rb0))
        if np.any(shi_i <= slo):
            raise ValueError(
                f"size_ccl: field 'max_radius_m' = {opt.max_radius_m!r} leaves no room above the "
                f"pulley scale lower bound {slo!r} for CCL(s) {list(np.nonzero(shi_i <= slo)[0] + 1)}"
            )
        add("s", opt.pulley, slo, shi_i, "pulley scale")
        names.append("T_f/T_ref")
        index["Tf"] = len(names) - 1
        lbz.append(0.3)
        ubz.append(5.0)
        self.names, self.index = names, index
        self.lbz, self.ubz = np.array(lbz), np.array(ubz)
        nz = len(names)
        self.ref = np.array([kref, Tref, refs["Tf"], refs["EA"]])

        key = tuple(tuple(index[k]) for k in ("k", "T0", "s")) + (index["Tf"],)
        self.friction = bool(array.has_friction)
        self.cable_law = opt.cable_law
        #: cable damping present (the structure key of the trajectory's Jacobian)
        self.damped = bool(np.any(self.p0[lay.slices["cc"]] != 0.0))
        self.params_fun, self.traj = _trajectory_functions(n, N, nz, key, bool(opt.derive_k_from_EA), self.friction,
                                                           opt.cable_law, self.damped)
        #: linearized latch-up load rows (_latchup_rounds): (gradient in z, constant, hinge),
        #: meaning gradient . z + constant <= shrink * allowable
        self.cuts: list[tuple[np.ndarray, float, int]] = []
        self._map = None  # evaluate_many's mapped trajectory (built on first use, with _one, _P0s)

    # ---------------------------------------------------------------------------------
    def rows(self, S: np.ndarray) -> dict:
        """Rows of Y for node subset S (node numbers 1..N)."""
        N, m = self.N, self.m
        s0 = np.asarray(S) - 1
        sync = np.concatenate([1 + i * N + s0 for i in range(m)])
        dfr = np.concatenate([1 + m * N + i * N + s0 for i in range(m)])
        return {"sync": sync, "dF": dfr}

    def solver_for(self, S: np.ndarray):
        """IPOPT on the path constraints at nodes S (all CCLs). The constraint vector is
        [latch; sync (m*|S|); slack+ ; slack- ; (load+ ; load-)]."""
        opt, m = self.opt, self.m
        nS = len(S)
        z = ca.MX.sym("z", len(self.names))
        P = ca.MX.sym("P", self.p0.size + 4)
        P0, R = P[: self.p0.size], P[self.p0.size :]
        kk, TT, _, _, _ = self.params_fun(z, P0, R)
        Y = self.traj(z, P0, R)
        r = self.rows(S)
        shrink = 1.0 / (1.0 + opt.discretization_margin)
        lim = opt.max_async_deg * DEG * shrink
        Tref = R[1]
        asyn = Y[r["sync"]]
        dF = Y[r["dF"]]
        T0r = ca.vec(ca.repmat(TT.T, nS, 1))  # CCL-major, matches rows()
        g, lbg, ubg, fams = path_constraints(Y[0], asyn, dF, T0r, T0r, lim, shrink, Tref, opt.allowable_load_N, m * nS)
        motor = None
        if opt.motorization is not None:
            A_, b_, tau_min = opt.motorization.rows(self.array)
            scale = np.maximum(opt.motorization.spring_factor * tau_min, 1e-12)
            g.append((ca.mtimes(ca.DM(A_), TT) + b_ - opt.motorization.spring_factor * tau_min) / scale)
            lbg.append(np.full(self.n, -np.inf))
            ubg.append(np.zeros(self.n))
            motor = (1 + len(fams) * m * nS, self.n)
        cuts = None
        if self.cuts:
            A_load = opt.allowable_load_N * shrink
            Gc = np.array([c[0] for c in self.cuts]) / A_load
            bc = np.array([c[1] for c in self.cuts]) / A_load
            cuts = (1 + len(fams) * m * nS + (self.n if motor is not None else 0), [c[2] for c in self.cuts])
            g.append(ca.mtimes(ca.DM(Gc), z) + bc)
            lbg.append(np.full(len(self.cuts), -np.inf))
            ubg.append(np.ones(len(self.cuts)))
        f = ca.sum1(TT) / Tref / m
        if opt.stiffness != "fixed" and opt.stiffness_weight > 0:
            f = f + opt.stiffness_weight * ca.sum1(ca.log10(kk / R[0])) / m
        ipopt = {
            "hessian_approximation": "limited-memory",
            "tol": 1e-8,
            "acceptable_tol": 1e-6,
            "max_iter": 300,
            "print_level": 0,
            "sb": "yes",
            "nlp_scaling_method": "none",
            # thousands of path constraints: their barrier terms would swamp an O(1)
            # objective in the first iterations and push T0 away; weight the objective up
            "obj_scaling_factor": 1000.0,
            # few variables: a longer quasi-Newton memory cut iterations 3x for n = 6
            "limited_memory_max_history": 30,
        }
        ipopt.update(opt.ipopt)
        gv = ca.vertcat(*g)
        nlp_opts = {"ipopt": ipopt, "print_time": False}
        # --- progress (issue 12) --------------------------------------------------------
        if opt.progress is not None:
            self._callback = _IterationCallback(self, len(self.names), gv.numel(), P.numel(),
                                                np.concatenate(lbg), np.concatenate(ubg))
            nlp_opts["iteration_callback"] = self._callback
        # --- end progress ---------------------------------------------------------------
        solver = ca.nlpsol("ccl_sizing", "ipopt", {"x": z, "p": P, "f": f, "g": gv}, nlp_opts)
        layout = {"S": np.asarray(S), "families": fams, "block": m * nS, "motor": motor, "cuts": cuts,
                  "g_fun": ca.Function("g", [z, P], [gv]), "f_fun": ca.Function("f", [z, P], [f])}
        return solver, np.concatenate(lbg), np.concatenate(ubg), layout

    def Pvec(self) -> np.ndarray:
        return np.r_[self.p0, self.ref]

    def evaluate_all(self, z: np.ndarray) -> dict:
        """Every node's constraint values for z: latch, async (m, N), dF (m, N)."""
        return self._unpack(np.array(self.traj(z, self.p0, self.ref)).ravel())

    def _unpack(self, Y: np.ndarray) -> dict:
        N, m = self.N, self.m
        return {"latch": Y[0], "async": Y[1 : 1 + m * N].reshape(m, N), "dF": Y[1 + m * N :].reshape(m, N)}

    def evaluate_many(self, Z: np.ndarray) -> np.ndarray:
        """Y (one column per row of Z) for several z at once: full chunks of SCAN_CHUNK rows
        through the trajectory mapped in SCAN_THREADS threads, the remaining rows one call
        each (a padded chunk would compute 16 rollouts for one), all through the buffer API
        (the same values as one call each)."""
        if self._map is None:
            threads = SCAN_THREADS
            f = self.traj.map(SCAN_CHUNK, "thread", threads) if threads > 1 else self.traj.map(SCAN_CHUNK, "serial")
            self._map, self._one = FastCall(f), FastCall(self.traj)
            self._P0s = np.tile(self.p0[:, None], SCAN_CHUNK), np.tile(self.ref[:, None], SCAN_CHUNK)
        B = Z.shape[0]
        out = np.empty((self.traj.numel_out(0), B))
        full = B - B % SCAN_CHUNK
        for a in range(0, full, SCAN_CHUNK):
            out[:, a : a + SCAN_CHUNK] = self._map(Z[a : a + SCAN_CHUNK].T, *self._P0s)[0].T  # FastCall's transpose
        for r in range(full, B):
            out[:, r] = self._one(Z[r], self.p0, self.ref)[0].ravel()
        return out

    def violations_by_family(self, z: np.ndarray) -> dict[str, np.ndarray]:
        """(m, N) scaled violation of each tightened path constraint at every node:
        ``sync`` (|async| vs limit), ``slack`` (|dF| vs T0), ``load`` (T0 + |dF| vs allowable)."""
        opt = self.opt
        shrink = 1.0 / (1.0 + opt.discretization_margin)
        ev = self.evaluate_all(z)
        _, TT, _, _, _ = (np.array(v).ravel() for v in self.params_fun(z, self.p0, self.ref))
        lim = opt.max_async_deg * DEG * shrink
        out = {"sync": np.abs(ev["async"]) / lim - 1.0,
               "slack": (np.abs(ev["dF"]) - shrink * TT[:, None]) / self.ref[1]}
        if opt.allowable_load_N is not None:
            out["load"] = (TT[:, None] + np.abs(ev["dF"])) / (opt.allowable_load_N * shrink) - 1.0
        return out

    def full_violations(self, z: np.ndarray) -> np.ndarray:
        """(m, N) largest scaled violation of the tightened path constraints at every node."""
        return np.maximum.reduce(list(self.violations_by_family(z).values()))

    def peak_nodes(self, z: np.ndarray) -> np.ndarray:
        """Nodes (1..N) of the local maxima of every |async_i| (and so of |dF_i|)."""
        a = np.abs(self.evaluate_all(z)["async"])
        nodes = [np.array([self.N])]
        for row in a:
            left = np.r_[-np.inf, row[:-1]]
            right = np.r_[row[1:], -np.inf]
            nodes.append(np.nonzero((row >= left) & (row >= right))[0] + 1)
        return np.unique(np.concatenate(nodes))


def _undamped(array: Array) -> Array:
    """The conservative twin of an array (no dampers, constant RHDA torque kept): the ideal
    analysis behind the warm start (Eqs. 39-41) needs it; the NLP itself keeps the dampers."""
    from dataclasses import replace

    from ccl_opt.array import RHDA

    hinges = tuple(replace(h, damping_Nms_per_rad=0.0) for h in array.hinges)
    return replace(array, hinges=hinges, rhda=RHDA(array.rhda.torque_Nm, 0.0)).with_ccls(damping_Ns_per_m=0.0)


def _refs(array: Array, opt: SizingOptions) -> tuple[dict, np.ndarray, pd.DataFrame]:
    ideal_array = array if array.conservative else _undamped(array)
    ws = paper_design(ideal_array, opt.max_async_deg)
    k_ws = float(np.clip(ws.k_N_per_m.iloc[0], *opt.stiffness_bounds_N_per_m))
    T_ws = ws.T0_N.values
    refs = {"k": k_ws, "T0": float(max(np.max(T_ws), 1e-3)), "Tf": _deploy_time_guess(ideal_array)}
    return refs, T_ws, ws


def _warm_start(prob: _Problem, ws: pd.DataFrame, opt: SizingOptions) -> np.ndarray:
    z = np.zeros(len(prob.names))
    m = prob.m
    for i in range(m):
        jk, jT, js = prob.index["k"][i], prob.index["T0"][i], prob.index["s"][i]
        if jk is not None:
            if opt.derive_k_from_EA:
                # k_1 = EA / l_1 equal to the paper's k
                z[jk] = math.log10(ws.k_N_per_m.iloc[0] * prob.array.bodies[0].length_m / prob.refs["EA"])
            else:
                z[jk] = math.log10(ws.k_N_per_m.iloc[i] / prob.refs["k"])
        if jT is not None:
            z[jT] = max(z[jT], ws.T0_N.iloc[i] / prob.refs["T0"]) if opt.pretension == "shared" else ws.T0_N.iloc[i] / prob.refs["T0"]
        if js is not None:
            z[js] = 1.0
    z[prob.index["Tf"]] = 1.0
    return np.clip(z, prob.lbz, prob.ubz)


def _cold_start(prob: _Problem) -> np.ndarray:
    """Middle of the box for k (in log) and s; T0 at 1 reference; T_f at its reference."""
    z = 0.5 * (prob.lbz + prob.ubz)
    for j in prob.index["T0"]:
        if j is not None:
            z[j] = 1.0
    z[prob.index["Tf"]] = 1.0
    return z


def _latch_time(prob: _Problem, z: np.ndarray, iters: int = 30) -> np.ndarray:
    """z with its T_f entry set so that theta_1(T_f) = 0 on the NLP grid (secant steps)."""
    return _latch_times(prob, z[None, :], iters)[0][0]


def _latch_times(prob: _Problem, Z: np.ndarray, iters: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_latch_time` for every row of Z at once (the secant steps of the rows still
    iterating evaluated in one mapped call, :meth:`_Problem.evaluate_many`; each row's
    iterates are those of its own secant). Returns (Z with T_f set, Y at those rows)."""
    j = prob.index["Tf"]
    B = Z.shape[0]
    za = Z.copy()  # the older iterate of each secant
    f0 = prob.evaluate_many(za)[0]
    zb = za.copy()
    zb[:, j] *= 1.01
    Yb = prob.evaluate_many(zb)
    f1 = Yb[0].copy()
    live = np.ones(B, dtype=bool)
    for _ in range(iters):
        live &= np.isfinite(f0) & np.isfinite(f1) & (f1 != f0)
        idx = np.nonzero(live)[0]
        if idx.size == 0:
            break
        nxt = zb[idx, j] - f1[idx] * (zb[idx, j] - za[idx, j]) / (f1[idx] - f0[idx])
        za[idx], f0[idx] = zb[idx], f1[idx]
        zb[idx, j] = np.clip(nxt, prob.lbz[j], prob.ubz[j])
        Yb[:, idx] = prob.evaluate_many(zb[idx])
        f1[idx] = Yb[0, idx]
        live[idx[np.abs(f1[idx]) < 1e-12]] = False
    return zb, Yb


def _scan_start(prob: _Problem, z0: np.ndarray, npts: int):
    """Start scan: the peak tension is not monotone in the cable stiffness (the release
    transient and the end-of-deployment pulse excite the cable at k-dependent phases), so
    the NLP has local optima. Before IPOPT, every free log-stiffness is set to one common
    value on ``npts`` points across its bounds (the other variables as in ``z0``); for
    each, T_f is found from the latch condition and T0 from the peak tensions; the best
    feasible point (or ``z0``, if better or if none is feasible) starts the NLP. Free
    pulley scales are tried as given and at their upper bounds.
    Returns (z, objective of the start)."""
    opt = prob.opt
    shrink = 1.0 / (1.0 + opt.discretization_margin)
    lim = opt.max_async_deg * DEG * shrink
    kidx = sorted({j for j in prob.index["k"] if j is not None})
    Tidx = prob.index["T0"]

    def score(z, Y):
        ev = prob._unpack(Y)
        if not (np.all(np.isfinite(ev["async"])) and abs(ev["latch"]) < 1e-9):
            return None, np.inf
        if np.max(np.abs(ev["async"])) > lim:
            return None, np.inf
        T0 = np.max(np.abs(ev["dF"]), axis=1) / shrink
        if opt.allowable_load_N is not None and np.any(2 * T0 > opt.allowable_load_N):
            return None, np.inf
        for i, j in enumerate(Tidx):
            if j is not None:
                z[j] = max(T0[i] / prob.ref[1], z[j]) if opt.pretension == "shared" and i else T0[i] / prob.ref[1]
        z = np.clip(z, prob.lbz, prob.ubz)
        return z, float(prob_objective(prob, z))

    sidx = sorted({j for j in prob.index["s"] if j is not None})
    # pulley scales: as given, and at their upper bounds (bigger pulleys, smaller tensions)
    s_options = [z0[sidx]] + ([prob.ubz[sidx]] if sidx else [])
    cands = [z0.copy()]
    if kidx:
        for sv in s_options:
            for v in np.linspace(prob.lbz[kidx[0]], prob.ubz[kidx[0]], npts):
                z = z0.copy()
                z[kidx] = v
                z[sidx] = sv
                cands.append(z)
    # every candidate's latch time at once (the scan's cost: secant steps of the rollout)
    Z, Y = _latch_times(prob, np.array(cands))
    best_z, best_f = score(Z[0], Y[:, 0])
    for c in range(1, Z.shape[0]):
        zz, f = score(Z[c], Y[:, c])
        if f < best_f:
            best_z, best_f = zz, f
    if best_z is None:
        return z0, None
    return best_z, best_f


def prob_objective(prob: _Problem, z: np.ndarray) -> float:
    """The NLP objective at z (same expression IPOPT minimizes)."""
    kk, TT, _, _, _ = (np.array(v).ravel() for v in prob.params_fun(z, prob.p0, prob.ref))
    f = np.sum(TT) / prob.ref[1] / prob.m
    if prob.opt.stiffness != "fixed" and prob.opt.stiffness_weight > 0:
        f += prob.opt.stiffness_weight * np.sum(np.log10(kk / prob.ref[0])) / prob.m
    return f


def _sized_array(prob: _Problem, z: np.ndarray) -> Array:
    kk, TT, ra, rb, _ = (np.array(v).ravel() for v in prob.params_fun(z, prob.p0, prob.ref))
    return prob.array.with_ccls(stiffness_N_per_m=kk, pretension_N=np.maximum(TT, 0.0),
                                radius_a_m=ra, radius_b_m=rb)


def _required_steps(arr: Array, Tf: float) -> int:
    w = fastest_mode_rad_s(arr)
    return int(math.ceil(Tf * w * NLP_STEPS_PER_FASTEST_PERIOD / (2 * math.pi)))


_LABELS = {"sync": "async angle <= limit", "slack+": "slack (|dF| <= T0), dF > 0",
           "slack-": "slack (|dF| <= T0), dF < 0", "load+": "allowable load, dF > 0",
           "load-": "allowable load, dF < 0"}


def _active_table(prob: _Problem, lay: dict, res, lbg, ubg, dt: float, tol=1e-6) -> pd.DataFrame:
    """Active constraints by name with their multipliers: per family and CCL, the node of
    the largest multiplier; then the variable bounds that hold."""
    g = np.array(res["g"]).ravel()
    lam = np.array(res["lam_g"]).ravel()
    rows = []
    nS = len(lay["S"])
    for f, fam in enumerate(lay["families"]):
        for c in range(prob.m):
            sl = slice(1 + f * lay["block"] + c * nS, 1 + f * lay["block"] + (c + 1) * nS)
            gg, ll = g[sl], lam[sl]
            slack = np.minimum(np.where(np.isfinite(ubg[sl]), ubg[sl] - gg, np.inf),
                               np.where(np.isfinite(lbg[sl]), gg - lbg[sl], np.inf))
            if np.min(slack) <= tol or np.max(np.abs(ll)) > tol:
                jl = int(np.argmax(np.abs(ll)))
                rows.append(dict(constraint=_LABELS[fam], ccl=c + 1, t_s=int(lay["S"][jl]) * dt,
                                 multiplier=float(ll[jl]), scaled_slack=float(slack[jl]),
                                 n_active_nodes=int(np.sum(slack <= tol))))
    if lay.get("motor") is not None:
        start, nh = lay["motor"]
        for i in range(nh):
            gg, ll = g[start + i], lam[start + i]
            if -gg <= tol or abs(ll) > tol:
                rows.append(dict(constraint=f"motorization margin, hinge {i + 1}", ccl=None, t_s=None,
                                 multiplier=float(ll), scaled_slack=float(-gg), n_active_nodes=None))
    if lay.get("cuts") is not None:
        start, hinges = lay["cuts"]
        for j, hg in enumerate(hinges):
            gg, ll = g[start + j], lam[start + j]
            if 1.0 - gg <= tol or abs(ll) > tol:
                rows.append(dict(constraint=f"latch-up load <= allowable (linearized), hinge {hg}", ccl=None,
                                 t_s=None, multiplier=float(ll), scaled_slack=float(1.0 - gg), n_active_nodes=None))
    lamx = np.array(res["lam_x"]).ravel()
    zz = np.array(res["x"]).ravel()
    for j, nm in enumerate(prob.names):
        at_lo = abs(zz[j] - prob.lbz[j]) <= tol * max(1, abs(prob.lbz[j]))
        at_hi = abs(zz[j] - prob.ubz[j]) <= tol * max(1, abs(prob.ubz[j]))
        if at_lo or at_hi:
            ccl = int(nm.rsplit("CCL-", 1)[1]) if "CCL-" in nm else None
            rows.append(dict(constraint=f"bound {'lower' if at_lo else 'upper'}: {nm}", ccl=ccl, t_s=None,
                             multiplier=float(lamx[j]), scaled_slack=0.0, n_active_nodes=None))
    return pd.DataFrame(rows, columns=["constraint", "ccl", "t_s", "multiplier", "scaled_slack", "n_active_nodes"])


def _violations(prob: _Problem, z: np.ndarray, top: int = 10) -> pd.DataFrame:
    """The most violated constraints over every node, by name (for a failed solve)."""
    dt = float(prob.params_fun(z, prob.p0, prob.ref)[4]) / prob.N
    rows = []
    latch = float(prob.evaluate_all(z)["latch"])
    if abs(latch) > 1e-6:
        rows.append(dict(constraint="latch theta_1(T_f) = 0", ccl=None, t_s=None, scaled_violation=abs(latch)))
    label = {"sync": _LABELS["sync"], "slack": "slack (|dF| <= T0)", "load": "allowable load"}
    for fam, v in prob.violations_by_family(z).items():
        for c in range(v.shape[0]):  # per family and CCL: the worst node
            k = int(np.argmax(v[c]))
            if v[c, k] > 0:
                rows.append(dict(constraint=label[fam], ccl=c + 1, t_s=(k + 1) * dt, scaled_violation=float(v[c, k])))
    if prob.opt.motorization is not None:
        arr = _sized_array(prob, z)
        for i, mos in enumerate(prob.opt.motorization.margins(arr)):
            if mos < 0:
                rows.append(dict(constraint=f"motorization margin, hinge {i + 1}", ccl=None, t_s=None,
                                 scaled_violation=float(-mos)))
    df = pd.DataFrame(rows, columns=["constraint", "ccl", "t_s", "scaled_violation"])
    return df.sort_values("scaled_violation", ascending=False, ignore_index=True).head(top)


# --- progress (issue 12) ------------------------------------------------------------------
class _IterationCallback(ca.Callback):
    """CasADi's ``iteration_callback`` of nlpsol: called once per IPOPT iteration with the
    iterate; hands SizingOptions.progress a plain dict (see there). Never stops IPOPT."""

    def __init__(self, prob, nx: int, ng: int, npar: int, lbg: np.ndarray, ubg: np.ndarray):
        ca.Callback.__init__(self)
        self.prob, self.nx, self.ng, self.npar = prob, nx, ng, npar
        self.lbg, self.ubg = lbg, ubg
        self.iteration = 0
        self.construct("ccl_sizing_progress", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        name = ca.nlpsol_out(i)
        if name == "f":
            return ca.Sparsity.scalar()
        if name in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if name in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        if name == "lam_p":
            return ca.Sparsity.dense(self.npar)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        g = np.array(arg[ca.nlpsol_out().index("g")]).ravel()
        viol = float(np.max(np.r_[0.0, self.lbg - g, g - self.ubg])) if g.size else 0.0
        st = self.prob.progress_state
        info = {"iteration": self.iteration, "objective": float(arg[ca.nlpsol_out().index("f")]),
                "inf_pr": viol, "round": st["grid"] + st["nodes"], "grid": st["grid"], "nodes": st["nodes"],
                "N": self.prob.N}
        self.iteration += 1
        self.prob.opt.progress(info)
        return [0]


def _set_round(prob: "_Problem", stats: dict) -> None:
    prob.progress_state = {"grid": stats["grid_refinements"], "nodes": stats["node_refinements"]}
# --- end progress ---------------------------------------------------------------------


def _widen(nodes: np.ndarray, k: int, N: int) -> np.ndarray:
    """``nodes`` (1..N) with their k neighbours on either side."""
    if k <= 0:
        return np.asarray(nodes)
    w = np.unique((np.asarray(nodes)[:, None] + np.arange(-k, k + 1)[None, :]).ravel())
    return w[(w >= 1) & (w <= N)]


def _initial_nodes(prob: _Problem, z: np.ndarray, target: int = 200) -> np.ndarray:
    """Every (N / target)-th node and the peaks at z with PEAK_NEIGHBOURS on either side."""
    stride = max(1, prob.N // target)
    return np.unique(np.r_[np.arange(stride, prob.N + 1, stride), _widen(prob.peak_nodes(z), PEAK_NEIGHBOURS, prob.N)])


def _solve_with_refinement(prob: _Problem, z: np.ndarray, stats: dict, tol: float = 1e-7):
    """Solve on a node subset S, then add every node where the solution violates a path
    constraint (and the new peaks) until none does.

    Why this is sufficient: the subset NLP is a relaxation of the all-node NLP. If its
    local solution z* meets the constraints at every node, every all-node-feasible point
    near z* is subset-feasible, so z* is also a local solution of the all-node NLP (the
    omitted constraints get zero multipliers).
    """
    S = _initial_nodes(prob, z)
    while True:
        # each subset restarts IPOPT from the last z (a multiplier warm restart with a small
        # barrier was measured: n = 4 took 448 iterations instead of 43)
        _set_round(prob, stats)  # progress (issue 12)
        solver, lbg, ubg, lay = prob.solver_for(S)
        t0 = time.perf_counter()
        res = solver(x0=z, p=prob.Pvec(), lbx=prob.lbz, ubx=prob.ubz, lbg=lbg, ubg=ubg)
        stats["solve_s"] += time.perf_counter() - t0
        st = solver.stats()
        stats["iterations"] += int(st.get("iter_count", 0))
        for key, val in st.items():  # IPOPT's evaluation counts (n_call_nlp_f, n_call_nlp_jac_g, ...)
            if key.startswith("n_call_"):
                stats["evaluations"][key] = stats["evaluations"].get(key, 0) + int(val)
        stats["subset_sizes"].append(int(len(S)))
        z = np.array(res["x"]).ravel()
        status = st.get("return_status", "unknown")
        if status not in SUCCESS:
            return res, z, status, lay, lbg, ubg
        v = prob.full_violations(z)
        bad = np.unique(np.nonzero(v > tol)[1] + 1)
        if bad.size == 0:
            return res, z, status, lay, lbg, ubg
        S = np.unique(np.r_[S, _widen(bad, PEAK_NEIGHBOURS, prob.N), _widen(prob.peak_nodes(z), PEAK_NEIGHBOURS, prob.N)])
        stats["node_refinements"] += 1


def verify(array: Array, max_async_deg: float, allowable_load_N: float | None, dt_s: float | None = None,
           motorization: Motorization | None = None):
    """Re-simulate ``array`` (simulator form, latch located in the step) and return the
    margins of every constraint: DataFrame rows (ccl, constraint, value, limit, margin, ok);
    with ``allowable_load_N`` and a latch model (stop or lock) at every hinge, one row per hinge with the
    peak strand tension through its latch-up (a second run, ``stop="settled"``); with
    ``motorization``, one row per hinge with its margin of safety (limit 0)."""
    d = simulate(array, dt_s=dt_s)
    r = d.row()
    rows = []
    for i, c in enumerate(array.ccls):
        a = r[f"max_abs_async_ccl{i + 1}_deg"]
        rows.append(dict(ccl=i + 1, constraint="max |async| (deg)", value=a, limit=max_async_deg, margin=max_async_deg - a))
        f = r[f"max_abs_dF_ccl{i + 1}_N"]
        rows.append(dict(ccl=i + 1, constraint="max |dF| <= T0 (N)", value=f, limit=c.pretension_N, margin=c.pretension_N - f))
        if allowable_load_N is not None:
            rows.append(dict(ccl=i + 1, constraint="T0 + max |dF| <= allowable (N)", value=c.pretension_N + f,
                             limit=allowable_load_N, margin=allowable_load_N - c.pretension_N - f))
    if allowable_load_N is not None and all(h.has_latch for h in array.hinges):
        # the latch-up of every hinge (issue 10): the strand tensions may peak after the
        # latch of hinge 1, where the NLP's deployment ends; checked here on the
        # simulation through every latch-up (stop="settled"; constrained by _latchup_rounds)
        lat = simulate(array, stop="settled").latches
        for r_ in lat.itertuples():
            rows.append(dict(ccl=None, constraint=f"peak tension through latch-up <= allowable (N), hinge {r_.hinge}",
                             value=r_.peak_tension_latchup_N, limit=allowable_load_N,
                             margin=allowable_load_N - r_.peak_tension_latchup_N))
    if motorization is not None:
        for i, mos in enumerate(motorization.margins(array)):
            rows.append(dict(ccl=None, constraint=f"motorization MoS, hinge {i + 1}", value=mos, limit=0.0, margin=mos))
    v = pd.DataFrame(rows)
    v["ok"] = v["margin"] >= -1e-9 * np.maximum(1.0, v["limit"].abs())
    return v, d


def deployment_outcomes(dep) -> dict:
    """What the pretension buys, read off the verification deployment: t_deploy, the
    friction work and the simulated motorization margin (the smallest over the hinges of
    :func:`ccl_opt.simulation.motorization_margin`, ECSS factors). With bearing friction
    (mu r_bearing (T+ + T-) at each pulley) a lower T0 deploys faster with more margin."""
    r = dep.row()
    return {"t_deploy_s": float(r["t_deploy_s"]), "W_friction_J": float(r.get("W_friction_J", 0.0)),
            "mos_sim_min": float(r.get("mos_sim_min", float("nan")))}


# --- latch-up load (issue 10) -----------------------------------------------------------------
#: Central-difference step of the latch-up gradients in the NLP's scaled variables
#: (log10 k/k_ref, T0/T_ref, pulley scale); the peaks come from simulate at LATCHUP_RTOL,
#: so the noise (~ LATCHUP_RTOL / step) stays ~2e-4 of the peak per unit of z. Measured on
#: the paper's n = 3 array with stops (tests/test_latchup_nlp.py): steps 1e-2 and 5e-3
#: differ by 2.6 % of the largest entry (the log10 k columns are curved), 5e-3 and 2.5e-3 by
#: 0.7 %: the truncation error at 5e-3 is about 1 %, enough for a linearization that the
#: next round corrects and the verification checks.
LATCHUP_FD_STEP = 5e-3
LATCHUP_RTOL = 1e-6
#: A hinge whose latch-up peak is above this fraction of the tightened allowable gets a row.
LATCHUP_NEAR = 0.9
#: The rounds stop once every peak is within the tightened allowable to this relative
#: tolerance (the linearization converges onto its bound from either side; the verification
#: still holds the design to the untightened allowable, 0.5 % above).
LATCHUP_TOL = 1e-4


def latchup_peaks(array: Array, rtol: float = 1e-4, t_max_s: float = 600.0) -> tuple[np.ndarray, float]:
    """Per hinge, the peak strand tension of the CCLs at that hinge from its latch on
    (``simulate(stop="settled")``, the latch-up load of :func:`verify`), NaN for a hinge
    that did not latch; and the latest time of those peaks (s)."""
    d = simulate(array, stop="settled", rtol=rtol, t_max_s=t_max_s)
    lat = d.latches.set_index("hinge")
    h = d.history
    t = h.t_s.to_numpy()
    peaks = np.full(array.n, np.nan)
    t_last = 0.0
    for i in range(array.n):
        if (i + 1) not in lat.index:
            continue
        after = t >= float(lat.t_latch_s[i + 1])
        T = np.zeros(int(after.sum()))
        for j in (i - 1, i):
            if 0 <= j < array.n - 1:
                T = np.maximum.reduce([T, h[f"T_plus_ccl{j + 1}_N"].to_numpy()[after],
                                       h[f"T_minus_ccl{j + 1}_N"].to_numpy()[after]])
        peaks[i] = float(lat.peak_tension_latchup_N[i + 1])
        t_last = max(t_last, float(t[after][int(np.argmax(T))]))
    return peaks, t_last


def _latchup_gradient(prob: "_Problem", z: np.ndarray, t_peak_s: float) -> np.ndarray:
    """(n, nz) central differences of :func:`latchup_peaks` in z (T_f excluded: the
    simulation does not see it; one-sided at a bound), each run to a little past the
    latest peak (the peak is decided by then)."""
    t_max = t_peak_s + max(2.0, 0.1 * t_peak_s)
    G = np.zeros((prob.n, len(z)))
    for j in range(len(z)):
        if j == prob.index["Tf"]:
            continue
        hp = min(LATCHUP_FD_STEP, prob.ubz[j] - z[j])
        hm = min(LATCHUP_FD_STEP, z[j] - prob.lbz[j])
        zp, zm = z.copy(), z.copy()
        zp[j] += hp
        zm[j] -= hm
        Lp, _ = latchup_peaks(_sized_array(prob, zp), LATCHUP_RTOL, t_max)
        Lm, _ = latchup_peaks(_sized_array(prob, zm), LATCHUP_RTOL, t_max)
        G[:, j] = (Lp - Lm) / (hp + hm)
    return G


def _latchup_rounds(prob: "_Problem", z: np.ndarray, solved: tuple, stats: dict) -> tuple:
    """The allowable load through the latch-up of every hinge as an NLP constraint, by
    successive linearization: the NLP's deployment ends at theta_1 = 0, so the latch-up
    peaks L_i(z) (:func:`latchup_peaks`) come from the simulator, and each round adds to
    the NLP, for every hinge with L_i > LATCHUP_NEAR of the tightened allowable A, the row

        L_i(z0) + dL_i/dz (z - z0) <= A        (dL/dz by central differences)

    linearized at the last solution z0, re-solves from z0 and re-evaluates, until every
    peak is within A or ``latchup_rounds`` rounds are spent (the verification then
    decides: it re-simulates every latch-up against the untightened allowable). Returns
    the solve tuple (res, z, status, layout, lbg, ubg) of the last solve."""
    opt = prob.opt
    A = opt.allowable_load_N / (1.0 + opt.discretization_margin)
    hist = []
    stats["latchup_rounds"] = 0
    exit_ = "rounds spent"
    for r in range(opt.latchup_rounds + 1):
        L0, t_pk = latchup_peaks(_sized_array(prob, z))
        hist.append(float(np.nanmax(L0)) if np.isfinite(L0).any() else float("nan"))
        if not np.isfinite(L0).all():
            exit_ = "a hinge did not latch"
            break
        if np.nanmax(L0) <= A * (1 + LATCHUP_TOL):
            exit_ = "within the allowable"
            break
        if r == opt.latchup_rounds:
            break
        G = _latchup_gradient(prob, z, t_pk)
        near = [i for i in range(prob.n) if L0[i] > LATCHUP_NEAR * A and np.all(np.isfinite(G[i]))]
        if not near:
            exit_ = "no finite gradient"
            break
        prob.cuts = [(G[i], float(L0[i] - G[i] @ z), i + 1) for i in near]
        solved = _solve_with_refinement(prob, z, stats)
        z = solved[1]
        stats["latchup_rounds"] += 1
        if solved[2] not in SUCCESS:
            exit_ = f"IPOPT: {solved[2]}"
            break
    stats["latchup_peak_N_history"] = hist
    stats["latchup_exit"] = exit_
    return solved


def size_nominal(array: Array, max_async_deg: float = 2.5, first_solve=None, **options) -> Design:
    """Size the CCLs of ``array`` on the nominal hardware: minimum total pretension such
    that every asynchronous angle stays within ``max_async_deg`` and no strand goes slack,
    over the whole flexible deployment. See the module docstring for the problem;
    ``options`` are the fields of :class:`SizingOptions`. ``first_solve(prob, z, stats)``,
    if given, replaces the first grid's solve (the multi-start of
    :mod:`ccl_opt.sizing.search` plugs in here) and returns (solve result, local optima).
    The public entry point is :func:`ccl_opt.sizing.size_ccl`.

    Never raises on a failed solve: the Design carries IPOPT's status, the last iterate
    (``Design.array``) and the most violated constraints (``Design.active``).
    """
    local_optima = None
    opt = SizingOptions(max_async_deg=max_async_deg, **options)
    opt.check(array)
    t_start = time.perf_counter()
    refs, _, ws = _refs(array, opt)
    ws_arr = array.with_ccls(stiffness_N_per_m=ws.k_N_per_m.values)
    N = opt.n_steps or _required_steps(ws_arr, refs["Tf"])
    stats = {"grid_refinements": 0, "node_refinements": 0, "iterations": 0, "solve_s": 0.0,
             "build_s": 0.0, "N_history": [], "subset_sizes": [], "evaluations": {}}
    z = None
    # the verification's simulate (rk4 at a fixed step) compiles beside the trajectory's gcc
    prebuild_simulate(array, dt_s=1.0, wait=False)
    for _ in range(opt.max_refinements + 1):
        tb = time.perf_counter()
        prob = _Problem(array, opt, N, dict(refs))
        stats["build_s"] += time.perf_counter() - tb
        if z is None:
            z = _warm_start(prob, ws, opt) if opt.warm_start == "paper" else _cold_start(prob)
        if opt.start_scan > 0:  # on every grid: the local optima move with the grid
            z, stats["start_objective"] = _scan_start(prob, z, opt.start_scan)
        if first_solve is not None and local_optima is None:  # e.g. the multi-start, first grid only
            (res, z, status, lay, lbg, ubg), local_optima = first_solve(prob, z, stats)
        else:
            res, z, status, lay, lbg, ubg = _solve_with_refinement(prob, z, stats)
        stats["N_history"].append(N)
        if status not in SUCCESS or opt.n_steps is not None:
            break
        # is the grid fine enough for the optimum's stiffness? (verified, not assumed)
        need = _required_steps(_sized_array(prob, z), float(prob.params_fun(z, prob.p0, prob.ref)[4]))
        if need <= N:
            break
        N = int(math.ceil(need * 1.1))
        stats["grid_refinements"] += 1
    if (status in SUCCESS and opt.allowable_load_N is not None and opt.latchup_rounds > 0
            and all(h.has_latch for h in array.hinges)):
        res, z, status, lay, lbg, ubg = _latchup_rounds(prob, z, (res, z, status, lay, lbg, ubg), stats)
    dt = float(prob.params_fun(z, prob.p0, prob.ref)[4]) / prob.N
    stats.update(N=prob.N, status=status, wall_s=time.perf_counter() - t_start,
                 s_per_iteration=stats["solve_s"] / max(stats["iterations"], 1),
                 dt_nlp_s=dt, objective=float(res["f"]))
    sized = _sized_array(prob, z)
    solved = status in SUCCESS
    active = _active_table(prob, lay, res, lbg, ubg, dt) if solved else _violations(prob, z)
    ev = prob.evaluate_all(z)
    table_rows = []
    for i, c in enumerate(sized.ccls):
        binds = active[active.ccl == i + 1]["constraint"].tolist() if solved and len(active) else []
        table_rows.append(dict(
            ccl=i + 1, k_N_per_m=c.stiffness_N_per_m, T0_N=c.pretension_N, radius_a_m=c.radius_a_m,
            radius_b_m=c.radius_b_m, pulley_scale=c.radius_a_m / array.ccls[i].radius_a_m,
            max_abs_dF_N=float(np.max(np.abs(ev["dF"][i]))),
            max_abs_async_deg=float(np.max(np.abs(ev["async"][i])) / DEG),
            binding="; ".join(sorted(set(binds))) if binds else ("none" if solved else "unsolved"),
        ))
    table = pd.DataFrame(table_rows)
    verification = pd.DataFrame(columns=["ccl", "constraint", "value", "limit", "margin", "ok"])
    history = None
    ok = False
    if opt.verify:
        try:
            verification, dep = verify(sized, opt.max_async_deg, opt.allowable_load_N, dt_s=dt / 2,
                                       motorization=opt.motorization)
            stats.update(deployment_outcomes(dep))
            history = dep.history
            ok = bool(verification["ok"].all()) and dep.latched
        except (FloatingPointError, ValueError) as exc:  # a wild last iterate: report, don't raise
            stats["verification_error"] = str(exc)
    success = solved and (ok or not opt.verify)
    mult = {"lam_g": np.array(res["lam_g"]).ravel(), "lam_x": np.array(res["lam_x"]).ravel(), "names_x": prob.names}
    return Design(table, status, success, verification, history, active, stats, sized, ws, mult,
                  local_optima=local_optima)
