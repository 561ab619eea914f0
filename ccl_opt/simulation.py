"""Flexible-cable deployment simulation on the project's own integrator (Eq. 21 with
Eqs. 26-29), from release to latch.

The array is released at rest from its stowed angles. The run ends at the latch, when
theta_1 reaches 0; the crossing is located inside the last step by a cubic Hermite
interpolant of theta_1 (:func:`ccl_opt.integrator.hermite_crossing`) and the latch state
by one step of the run's own integrator onto that time (one Newton correction).

By default (no ``dt_s``) the scheme (rk6) and the step are chosen for accuracy: t_deploy
and every max |dF| and max |async| within ``rtol`` (default 1e-4) by a step-halving
probe with a Richardson estimate (see :func:`simulate`). An explicit ``dt_s`` (and
``scheme``) is an expert override, run as given.

``simulate`` is split along its jobs: :func:`_integrate` (compiled chunks to the latch),
:func:`_latch`, :func:`_eval_outputs` (node outputs and their rates), :func:`_peaks`
(cubic Hermite peak refinement), :func:`_history`, :func:`_slack_intervals`,
:func:`_summary` and :func:`_auto` (the accuracy-driven step).

The linear cable law (Eq. 29) holds only while both strands stay taut, |dF_i| <= T0_i.
The simulation keeps the linear law and *flags* every interval where a strand would go
slack (``Deployment.slack_intervals`` and ``slack`` in the summary); it never hides it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np
import pandas as pd

from ccl_opt.array import DEG, Array
from ccl_opt.compile import FastCall, compiled
from ccl_opt.integrator import (_check_scheme, chunked_stepper, hermite_crossing, hermite_peak, hermite_value, scheme_order)
from ccl_opt.model import build_model

#: The former default step (kept as :func:`default_step` for callers that want it): a
#: fraction of the period of the fastest linearized mode; 1/60 of the period keeps RK4's
#: energy error below 1e-6. ``simulate`` no longer uses it.
STEPS_PER_FASTEST_PERIOD = 60.0
DT_MAX_S = 2e-3


@dataclass
class Deployment:
    """Result of :func:`simulate`.

    Attributes:
        history: DataFrame with ``t_s``, per hinge ``theta{i}_deg`` and
            ``dtheta{i}_rad_s``, per CCL ``dF_ccl{i}_N``, ``tau_ccl{i}_Nm`` (tau_ii, the
            torque of CCL i at hinge i, Eq. 29) and ``async_ccl{i}_deg``, and ``E_J``
            (kinetic plus potential energy). The last row is the interpolated latch.
        summary: one-row DataFrame (see :func:`simulate`).
        slack_intervals: rows ``ccl``, ``t_start_s``, ``t_end_s``, ``max_excess_N``
            for every interval with |dF_i| > T0_i at the integrator nodes.
        latched: whether theta_1 reached 0 within ``t_max_s``.
        dt_s, scheme: the step and scheme of the returned run.
        step_rule: ``auto`` (accuracy-driven, see :func:`simulate`) or ``fixed``.
        est_rel_error: the Richardson estimate of the largest relative error of
            t_deploy, max |dF_i| and max |async_i| (``auto`` only, else NaN).
    """

    history: pd.DataFrame
    summary: pd.DataFrame
    slack_intervals: pd.DataFrame
    latched: bool
    dt_s: float
    scheme: str
    step_rule: str = "fixed"
    est_rel_error: float = float("nan")

    def row(self) -> dict:
        return self.summary.iloc[0].to_dict()


@lru_cache(maxsize=None)
def _mass_matrix_map(n: int, samples: int) -> FastCall:
    M = build_model(n).mass_matrix
    return FastCall(compiled(M.map(f"mass_matrix_map{samples}", "serial", samples, [1], [])))


def _fastest_mode_rad_s(array: Array, samples: int = 7) -> float:
    """Largest natural frequency of the linearized model along the ideal path.

    K = d^2 U/d theta^2 (hinge springs plus cables) and M(theta) of Eq. 22, sampled at
    theta = c theta_1 for several theta_1."""
    n = array.n
    p = build_model(n).layout.pack(array)
    K = np.diag([h.stiffness_Nm_per_rad for h in array.hinges])
    for i, c in enumerate(array.ccls):
        g = np.zeros(n)
        g[i], g[i + 1] = c.radius_a_m, c.radius_b_m
        K += 2 * c.stiffness_N_per_m * np.outer(g, g)
    th = np.outer(array.sync_ratios, np.linspace(0, array.stowed_angles_rad[0], samples))
    Ms = _mass_matrix_map(n, samples)(th, p)[0].reshape(samples, n, n)
    w2 = np.linalg.eigvals(np.linalg.solve(Ms, K[None])).real
    return float(math.sqrt(max(w2.max(), 0.0)))


def default_step(array: Array) -> float:
    """Default fixed step: 1/STEPS_PER_FASTEST_PERIOD of the fastest mode's period, capped."""
    w = _fastest_mode_rad_s(array)
    return min(DT_MAX_S, 2 * math.pi / w / STEPS_PER_FASTEST_PERIOD)


@lru_cache(maxsize=None)
def _output_functions(n: int, compile_c: bool):
    """Per-node outputs, mapped over columns: dF, tau_c, async, E, P_nc, xdot and the
    time derivatives of dF, async and P_nc along the motion (for the cubic Hermite peak
    refinement and the corrected-trapezoid work integral)."""
    model = build_model(n)
    x = ca.SX.sym("x", 2 * n)
    p = ca.SX.sym("p", model.layout.size)
    dF, tau_c, asyn = model.ccl(x[:n], x[n:], p)
    T, U = model.energy(x, p)
    P = model.layout.split(p)
    # power of the non-conservative forces (dampers, RHDA), for the energy balance
    dasyn = (-P["ra"] / P["rb"]) * x[n : 2 * n - 1] - x[n + 1 :]
    power = (
        -ca.sum1(P["ch"] * x[n:] ** 2)
        + (P["tauA"] - P["cA"] * x[n]) * x[n]
        - ca.sum1(2 * P["cc"] * P["rb"] ** 2 * dasyn**2)
    )
    xdot = model.rhs(x, p)
    f = ca.Function("node_outputs", [x, p],
                    [dF, tau_c, asyn, T + U, power, xdot,
                     ca.jtimes(dF, x, xdot), ca.jtimes(asyn, x, xdot), ca.jtimes(power, x, xdot), T],
                    ["x", "p"], ["dF", "tau_c", "async_angle", "E", "P_nc", "xdot", "dF_dot", "async_dot", "P_nc_dot",
                                 "T"])
    if compile_c:
        f = compiled(f)
    return f


def _refined_peak(t: np.ndarray, y: np.ndarray, k: int) -> tuple[float, float]:
    """Peak of a sampled non-negative signal y (|dF| or |async|) at its largest node k,
    refined between the nodes by the parabola through nodes k-1, k, k+1 (the largest
    node alone can miss a peak by up to (w h)^2/8 of it). An end node is returned as is
    (the latch ends the run there)."""
    if k <= 0 or k >= len(y) - 1:
        return float(y[k]), float(t[k])
    y0, y1, y2 = y[k - 1], y[k], y[k + 1]
    den = y0 - 2 * y1 + y2
    if den >= 0:  # not a strict local maximum: keep the node
        return float(y1), float(t[k])
    s = 0.5 * (y0 - y2) / den  # vertex offset in steps, |s| <= 1/2 for a node maximum
    h = 0.5 * (t[k + 1] - t[k - 1])
    return float(y1 - 0.25 * (y0 - y2) * s), float(t[k] + s * h)


@lru_cache(maxsize=None)
def _mapped(f: ca.Function, width: int) -> ca.Function:
    """``f(x, p)`` mapped over ``width`` columns of x, with p shared (not repeated)."""
    return f.map(f"{f.name()}_map{width}", "serial", width, [1], [])


def _eval_outputs(outs: ca.Function, X: np.ndarray, p: np.ndarray, width: int) -> dict[str, np.ndarray]:
    """Node outputs over the columns of X, in mapped blocks of a fixed width (the mapped
    Function is built once per width; the last block is padded). Returns a dict of
    (rows, N) arrays keyed by the output names of :func:`_output_functions`."""
    N = X.shape[1]
    F = _fast(_mapped(outs, width))
    no = outs.n_out()
    parts = []
    for s in range(0, N, width):
        blk = X[:, s : s + width]
        m = blk.shape[1]
        if m < width:
            blk = np.hstack([blk, np.repeat(blk[:, -1:], width - m, axis=1)])
        parts.append([v[:m].T for v in F(blk, p)[:no]])
    return {outs.name_out(i): np.hstack([q[i] for q in parts]) for i in range(no)}


@lru_cache(maxsize=None)
def _fast(f: ca.Function) -> FastCall:
    return FastCall(f)


# -- the jobs of simulate ------------------------------------------------------------------
@dataclass
class _Trajectory:
    """Integrator nodes from release to the latch (or to t_max): times t (N,), states X
    (nx, N) -- the last column the interpolated latch state when ``latched`` -- node
    outputs ``out`` (see :func:`_eval_outputs`), and the steps taken."""

    t: np.ndarray
    X: np.ndarray
    latched: bool
    steps: int
    dt_s: float
    scheme: str
    out: dict | None = None


def _integrate(array: Array, p: np.ndarray, scheme: str, dt_s: float, t_max_s: float, chunk_steps: int,
               compile_c: bool) -> _Trajectory:
    """Fixed-step integration in compiled chunks until theta_1 crosses 0 or t_max_s."""
    n = array.n
    chunk = _fast(chunked_stepper(n, scheme, chunk_steps, compile_c).chunk)
    x0 = np.r_[array.stowed_angles_rad, np.zeros(n)]
    s0 = math.copysign(1.0, x0[0])
    max_steps = int(math.ceil(t_max_s / dt_s - 1e-9))
    blocks = [x0[:, None]]
    x = x0
    steps = 0
    while steps < max_steps:
        X = chunk(x, p, dt_s)[0].T
        take = min(chunk_steps, max_steps - steps)
        X = X[:, :take]
        if not np.all(np.isfinite(X)):
            raise FloatingPointError(
                f"simulate: the state became non-finite near t = {(steps + take) * dt_s:.4g} s "
                f"(step dt_s = {dt_s:g} s with scheme {scheme!r}); try a smaller dt_s"
            )
        crossed = np.nonzero(s0 * X[0] <= 0.0)[0]
        if crossed.size:
            j = int(crossed[0])
            xa = X[:, j - 1] if j > 0 else x
            blocks.append(X[:, :j])
            ta = (steps + j) * dt_s
            t_l, x_l = _latch(array, p, xa, X[:, j], ta, ta + dt_s, scheme, compile_c)
            blocks.append(x_l[:, None])
            steps += j + 1
            Xall = np.hstack(blocks)
            t = np.arange(Xall.shape[1]) * dt_s
            t[-1] = t_l
            return _Trajectory(t, Xall, True, steps, dt_s, scheme)
        blocks.append(X)
        steps += take
        x = X[:, -1]
    Xall = np.hstack(blocks)
    return _Trajectory(np.arange(Xall.shape[1]) * dt_s, Xall, False, steps, dt_s, scheme)


def _latch(array: Array, p, xa, xb, ta, tb, scheme: str, compile_c: bool):
    """Latch inside the step [ta, tb]: the time first by the cubic Hermite crossing of
    theta_1 (:func:`ccl_opt.integrator.hermite_crossing`), then the state by one step of
    the run's own integrator from xa onto that time, with one Newton correction of the
    time (t -= theta_1/dtheta_1) and a second step: so the latch time and state have the
    integrator's order, not the O(h^4) of a Hermite state (which dominated the energy
    error at large steps)."""
    n = array.n
    one = _fast(chunked_stepper(n, scheme, 1, compile_c).chunk)
    t_l = hermite_crossing(ta, tb, xa[0], xb[0], xa[n], xb[n])
    x_l = one(xa, p, t_l - ta)[0].ravel()
    if x_l[n] != 0.0:
        t_l = min(max(t_l - x_l[0] / x_l[n], ta), tb)
        x_l = one(xa, p, t_l - ta)[0].ravel()
    x_l = x_l.copy()
    x_l[0] = 0.0
    return t_l, x_l


def _peaks(tr: _Trajectory) -> dict:
    """Every CCL's max |dF| and max |async| refined by the cubic Hermite of the signal
    between the nodes (values and exact rates at the nodes, :func:`hermite_peak`)."""
    o = tr.out
    res = {"dF": [], "t_dF": [], "k_dF": [], "async": []}
    for i in range(o["dF"].shape[0]):
        v, tp, k = hermite_peak(tr.t, o["dF"][i], o["dF_dot"][i])
        res["dF"].append(v), res["t_dF"].append(tp), res["k_dF"].append(k)
        res["async"].append(hermite_peak(tr.t, o["async_angle"][i], o["async_dot"][i])[0])
    return res


def _quantities(tr: _Trajectory, pk: dict) -> np.ndarray:
    """The quantities the accuracy-driven step controls: t_deploy (if latched), every
    max |dF| and every max |async|."""
    q = list(pk["dF"]) + list(pk["async"])
    return np.array(([tr.t[-1]] if tr.latched else []) + q)


def _energy_error(tr: _Trajectory) -> float:
    """max |E(t) - E(0) - W_nc(t)| / E(0); W_nc = the work of dampers and RHDA by the
    corrected trapezoidal rule (node powers and their rates: error O(h^4))."""
    o = tr.out
    E, P, dP = o["E"].ravel(), o["P_nc"].ravel(), o["P_nc_dot"].ravel()
    h = np.diff(tr.t)
    dW = 0.5 * h * (P[1:] + P[:-1]) + h**2 / 12.0 * (dP[:-1] - dP[1:])
    W = np.concatenate([[0.0], np.cumsum(dW)])
    return float(np.max(np.abs(E - E[0] - W)) / abs(E[0]))


def _history(array: Array, tr: _Trajectory) -> pd.DataFrame:
    n, X, o = array.n, tr.X, tr.out
    ra = np.array([c.radius_a_m for c in array.ccls])[:, None]
    names = (["t_s"] + [f"theta{i + 1}_deg" for i in range(n)] + [f"dtheta{i + 1}_rad_s" for i in range(n)]
             + [f"{q}_ccl{i + 1}_{u}" for i in range(n - 1) for q, u in (("dF", "N"), ("tau", "Nm"), ("async", "deg"))]
             + ["E_J"])
    ccl = np.stack([o["dF"], 2 * ra * o["dF"], o["async_angle"] / DEG], axis=1).reshape(3 * (n - 1), -1)
    data = np.vstack([tr.t[None, :], X[:n] / DEG, X[n:], ccl, o["E"].reshape(1, -1)])
    return pd.DataFrame(data.T, columns=names)


SLACK_COLUMNS = ["ccl", "t_start_s", "t_end_s", "max_excess_N"]


def _slack_intervals(array: Array, tr: _Trajectory) -> pd.DataFrame:
    """Intervals with |dF_i| > T0_i at the integrator nodes (the linear law is kept)."""
    rows = []
    t = tr.t
    for i, c in enumerate(array.ccls):
        a = np.abs(tr.out["dF"][i])
        over = a > c.pretension_N
        if over.any():
            edges = np.diff(np.r_[0, over.astype(int), 0])
            for s_, e_ in zip(np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]):
                rows.append(dict(ccl=i + 1, t_start_s=float(t[s_]), t_end_s=float(t[e_ - 1]),
                                 max_excess_N=float(np.max(a[s_:e_]) - c.pretension_N)))
    return pd.DataFrame(rows, columns=SLACK_COLUMNS)


def _summary(array: Array, model, p, tr: _Trajectory, pk: dict, slack: pd.DataFrame) -> dict:
    n = array.n
    X, t = tr.X, tr.t
    summ = {"latched": tr.latched, "t_deploy_s": float(t[-1]) if tr.latched else float("nan")}
    for i, c in enumerate(array.ccls):
        peak_dF, t_peak, j = pk["dF"][i], pk["t_dF"][i], pk["k_dF"][i]
        summ[f"max_abs_dF_ccl{i + 1}_N"] = peak_dF
        summ[f"t_max_dF_ccl{i + 1}_s"] = t_peak
        if j + 1 < len(t) and t[j] < t_peak:
            xd = tr.out["xdot"]
            th1 = hermite_value(t[j], t[j + 1], X[0, j], X[0, j + 1], xd[0, j], xd[0, j + 1], t_peak)
        else:
            th1 = X[0, j]
        summ[f"theta1_at_max_dF_ccl{i + 1}_deg"] = float(th1 / DEG)
        summ[f"max_abs_tau_ccl{i + 1}_Nm"] = 2 * c.radius_a_m * peak_dF
        summ[f"max_abs_async_ccl{i + 1}_deg"] = pk["async"][i] / DEG
        summ[f"slack_ccl{i + 1}"] = bool(np.any(np.abs(tr.out["dF"][i]) > c.pretension_N))
    for i in range(n):
        summ[f"dtheta{i + 1}_latch_rad_s"] = float(X[n + i, -1])
    summ["T_latch_J"] = float(tr.out["T"].ravel()[-1])
    summ["energy_rel_error"] = _energy_error(tr)
    summ["slack"] = bool(len(slack))
    return summ


def _run(array, p, scheme, dt_s, t_max_s, chunk_steps, compile_c) -> _Trajectory:
    tr = _integrate(array, p, scheme, dt_s, t_max_s, chunk_steps, compile_c)
    tr.out = _eval_outputs(_output_functions(array.n, compile_c), tr.X, p, chunk_steps)
    return tr


# -- accuracy-driven step ---------------------------------------------------------------------
#: Scheme of the accuracy-driven default (explicit, order 6: the cheapest per accuracy
#: on these non-stiff-in-practice problems, see the ``simulate`` docstring).
AUTO_SCHEME = "rk6"
DEFAULT_RTOL = 1e-4
#: First trial step h0 = AUTO_STEP_RAD / w_max * (rtol / 1e-4)^(1/order), w_max the fastest
#: linearized mode (:func:`_fastest_mode_rad_s`). Calibrated so that the first probe
#: usually succeeds; the probe, not this constant, guarantees the accuracy.
AUTO_STEP_RAD = {"rk6": 0.45, "rk4": 0.15, "gl4": 0.15}
#: Order assumed in the Richardson estimate: the smaller of the scheme's order and the
#: cubic Hermite peak refinement's 4 (the conservative choice).
PEAK_ORDER = 4
#: Energy criterion of the accuracy-driven step: energy_rel_error <= ENERGY_TOL_PER_RTOL * rtol.
ENERGY_TOL_PER_RTOL = 1e-2
MAX_HALVINGS = 12
#: Cap of the first trial step (s).
AUTO_DT_MAX_S = 0.05


def _rel_diff(a: np.ndarray, b: np.ndarray) -> float:
    if a.shape != b.shape:
        return math.inf
    scale = np.maximum(np.abs(b), 1e-300)
    return float(np.max(np.abs(a - b) / scale)) if a.size else 0.0


def _auto(array, p, scheme, rtol, t_max_s, chunk_steps, compile_c):
    """Step-halving probe with a Richardson error estimate (see :func:`simulate`)."""
    order = min(scheme_order(scheme), PEAK_ORDER)
    w = _fastest_mode_rad_s(array)
    h = min(AUTO_DT_MAX_S, AUTO_STEP_RAD[scheme] / w * (rtol / 1e-4) ** (1.0 / scheme_order(scheme)))
    e_tol = ENERGY_TOL_PER_RTOL * rtol

    def attempt(hh):
        try:
            tr = _run(array, p, scheme, hh, t_max_s, chunk_steps, compile_c)
        except FloatingPointError:
            return None
        pk = _peaks(tr)
        return tr, pk, _quantities(tr, pk), _energy_error(tr)

    fine = attempt(h)
    coarse = attempt(2 * h) if fine is not None else None
    probes = [(h, fine[0].steps if fine else None), (2 * h, coarse[0].steps if coarse else None)]
    h_coarse = 2 * h
    for _ in range(MAX_HALVINGS):
        r = h_coarse / h
        est_fine = math.inf
        if fine is not None and coarse is not None and fine[0].latched == coarse[0].latched:
            d = _rel_diff(coarse[2], fine[2])
            est_fine = d / (r**order - 1)
            est_coarse = d * r**order / (r**order - 1)
            if est_coarse <= rtol and coarse[3] <= e_tol:
                return coarse, est_coarse, probes
            if est_fine <= rtol and fine[3] <= e_tol:
                return fine, est_fine, probes
        # next fine step: from the estimate (and the measured energy error), between h/4 and h/1.33
        f = 0.5
        if fine is not None and math.isfinite(est_fine):
            f = 0.9 * (rtol / max(est_fine, 1e-300)) ** (1.0 / order)
            if fine[3] > e_tol:
                f = min(f, 0.9 * (e_tol / fine[3]) ** (1.0 / scheme_order(scheme)))
        f = min(max(f, 0.25), 0.75)
        if fine is not None:
            coarse, h_coarse = fine, h
        h = h * f
        fine = attempt(h)
        probes.append((h, fine[0].steps if fine else None))
    raise RuntimeError(f"simulate: no step met rtol = {rtol:g} after {MAX_HALVINGS} refinements (last h = {h:g} s)")


def simulate(
    array: Array,
    dt_s: float | None = None,
    scheme: str | None = None,
    t_max_s: float = 600.0,
    chunk_steps: int = 128,
    compile_c: bool = True,
    rtol: float = DEFAULT_RTOL,
) -> Deployment:
    """Deploy ``array`` from its stowed angles at rest to the latch (theta_1 = 0).

    Args:
        dt_s: fixed step in s (expert override: the run is taken as is, no error
            control). Default: the accuracy-driven step below.
        scheme: ``rk4``, ``rk6`` or ``gl4`` (see :mod:`ccl_opt.integrator`). Default
            ``rk6`` for the accuracy-driven step, ``rk4`` with an explicit ``dt_s``.
        t_max_s: give up (``latched=False``) if theta_1 has not reached 0 by then.
        chunk_steps: steps per compiled call.
        compile_c: compile to C (cached); False runs on CasADi's VM.
        rtol: relative accuracy of the accuracy-driven step (ignored with ``dt_s``).

    **Accuracy-driven step** (no ``dt_s``): a step-halving probe with a Richardson error
    estimate. Trial step h0 = ``AUTO_STEP_RAD[scheme]`` / w_max (w_max the fastest
    linearized mode along the ideal path) scaled by (rtol/1e-4)^(1/order). The array is
    run at h and at H = 2h; the quantities of interest Q = (t_deploy, every max |dF_i|,
    every max |async_i|) of the two runs give d = max_i |Q_i(H) - Q_i(h)| / |Q_i(h)| and
    the Richardson error estimates err(h) = d / (r^q - 1), err(H) = d r^q / (r^q - 1),
    r = H/h, with q = 4 (the cubic Hermite peak refinement's order; rk6 is order 6, so
    the estimate is conservative in the asymptotic range). The larger step whose
    estimate is <= rtol and whose measured energy error (``energy_rel_error``, no
    reference needed) is <= 1e-2 rtol is accepted. Otherwise the old fine run becomes
    the coarse one and a new fine step h' = f h is run, f = 0.9 (rtol/err(h))^(1/q)
    (or what the energy error asks, with order 6), clipped to [1/4, 3/4], and the test
    repeated on (h', h). Cost: typically 1.5 runs (one at h, one at 2h); each
    refinement adds one run at the new step. The chosen run is returned, with ``dt_s``, ``scheme``,
    ``est_rel_error`` and the probe steps in the summary.

    Stiff cables: the explicit rk6 step shrinks like 1/sqrt(k) because the cable modes
    excited at release are never damped out in an undamped array and must be resolved
    for max |dF| (n = 6 at k = 1e9 N/m: about 380k steps kept and 2-4 s, measured by
    ``benchmarks/bench_default_simulate.py``). The rigid-CCL
    limit (:mod:`ccl_opt.ideal`) is *not* the limit of max |dF| as k -> infinity for a
    release from rest (the vibration of amplitude ~ |dF_ideal(release)| survives), so
    no automatic switch to it is made; see ``benchmarks/bench_default_simulate.py``.

    Peaks are refined between the nodes by the cubic Hermite interpolant of dF_i (and
    async_i) with their exact rates at the nodes (:func:`ccl_opt.integrator.hermite_peak`);
    slack intervals are flagged at the nodes.

    Summary columns: ``latched``, ``t_deploy_s``, per CCL ``max_abs_dF_ccl{i}_N``,
    ``t_max_dF_ccl{i}_s``, ``theta1_at_max_dF_ccl{i}_deg``, ``max_abs_tau_ccl{i}_Nm``,
    ``max_abs_async_ccl{i}_deg``, ``slack_ccl{i}``; per hinge ``dtheta{i}_latch_rad_s``;
    ``T_latch_J`` (kinetic energy at latch), ``energy_rel_error`` (max |E(t) - E(0)
    - W_nc(t)| / E(0), with W_nc the work of dampers and RHDA by the corrected
    trapezoidal rule; for an undamped array this is the plain energy drift), ``slack``,
    ``dt_s``, ``scheme``, ``n_steps``, ``step_rule`` (``auto`` or ``fixed``), ``rtol``
    and ``est_rel_error`` (auto only, else NaN), ``n_probe_steps`` (all steps computed,
    probes included), ``wall_s``.
    """
    if dt_s is not None and not (math.isfinite(dt_s) and dt_s > 0):
        raise ValueError(f"simulate: field 'dt_s' = {dt_s!r} must be a finite step > 0")
    if not (math.isfinite(t_max_s) and t_max_s > 0):
        raise ValueError(f"simulate: field 't_max_s' = {t_max_s!r} must be > 0")
    if not (math.isfinite(rtol) and 0 < rtol < 1):
        raise ValueError(f"simulate: field 'rtol' = {rtol!r} must be in (0, 1)")
    if scheme is None:
        scheme = "rk4" if dt_s is not None else AUTO_SCHEME
    _check_scheme(scheme)
    t_wall = time.perf_counter()
    model = build_model(array.n)
    p = model.layout.pack(array)
    if dt_s is None:
        (tr, pk, _, _), est, probes = _auto(array, p, scheme, rtol, t_max_s, chunk_steps, compile_c)
        probe_steps = sum(k for _, k in probes if k is not None)
        rule = "auto"
    else:
        tr = _run(array, p, scheme, dt_s, t_max_s, chunk_steps, compile_c)
        pk = _peaks(tr)
        est, rule, probe_steps = float("nan"), "fixed", tr.steps
    slack = _slack_intervals(array, tr)
    summ = _summary(array, model, p, tr, pk, slack)
    summ.update(dt_s=tr.dt_s, scheme=scheme, n_steps=tr.steps, step_rule=rule,
                rtol=rtol if rule == "auto" else float("nan"), est_rel_error=est, n_probe_steps=probe_steps,
                wall_s=time.perf_counter() - t_wall)
    return Deployment(_history(array, tr), pd.DataFrame([summ]), slack, tr.latched, tr.dt_s, scheme,
                      rule, est)
