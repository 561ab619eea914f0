"""Flexible-cable deployment simulation on the project's own integrator (Eq. 21 with
Eqs. 26-29), from release to latch.

The array is released at rest from its stowed angles. The run ends at the latch, when
theta_1 reaches 0; the crossing is located inside the last step by a cubic Hermite
interpolant of theta_1 (values and rates at both ends of the step), and the state there
by Hermite interpolation with the model's rates.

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
from ccl_opt.integrator import _check_scheme, chunked_stepper, hermite_crossing, hermite_state
from ccl_opt.model import build_model

#: Default step as a fraction of the period of the fastest linearized mode (see
#: :func:`default_step`): 1/60 of the period keeps RK4's energy error below 1e-6.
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
    """

    history: pd.DataFrame
    summary: pd.DataFrame
    slack_intervals: pd.DataFrame
    latched: bool
    dt_s: float
    scheme: str

    def row(self) -> dict:
        return self.summary.iloc[0].to_dict()


def _fastest_mode_rad_s(array: Array, samples: int = 7) -> float:
    """Largest natural frequency of the linearized model along the ideal path.

    K = d^2 U/d theta^2 (hinge springs plus cables) and M(theta) of Eq. 22, sampled at
    theta = c theta_1 for several theta_1."""
    model = build_model(array.n)
    p = model.layout.pack(array)
    ks = np.diag([h.stiffness_Nm_per_rad for h in array.hinges])
    K = ks.copy()
    for i, c in enumerate(array.ccls):
        g = np.zeros(array.n)
        g[i], g[i + 1] = c.radius_a_m, c.radius_b_m
        K += 2 * c.stiffness_N_per_m * np.outer(g, g)
    cs = array.sync_ratios
    wmax = 0.0
    for t in np.linspace(0, array.stowed_angles_rad[0], samples):
        M = np.array(model.mass_matrix(cs * t, p))
        w2 = np.linalg.eigvals(np.linalg.solve(M, K)).real
        wmax = max(wmax, math.sqrt(max(w2.max(), 0.0)))
    return wmax


def default_step(array: Array) -> float:
    """Default fixed step: 1/STEPS_PER_FASTEST_PERIOD of the fastest mode's period, capped."""
    w = _fastest_mode_rad_s(array)
    return min(DT_MAX_S, 2 * math.pi / w / STEPS_PER_FASTEST_PERIOD)


@lru_cache(maxsize=None)
def _output_functions(n: int, compile_c: bool):
    """Per-node outputs, mapped over columns: dF, tau_c, async, E, xdot."""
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
    f = ca.Function("node_outputs", [x, p], [dF, tau_c, asyn, T + U, power, model.rhs(x, p)],
                    ["x", "p"], ["dF", "tau_c", "async_angle", "E", "P_nc", "xdot"])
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


def _eval_outputs(outs: ca.Function, X: np.ndarray, p: np.ndarray, width: int):
    """Node outputs over the columns of X, in mapped blocks of a fixed width (the mapped
    Function is built once per width; the last block is padded)."""
    N = X.shape[1]
    F = _fast(_mapped(outs, width))
    parts = []
    for s in range(0, N, width):
        blk = X[:, s : s + width]
        m = blk.shape[1]
        if m < width:
            blk = np.hstack([blk, np.repeat(blk[:, -1:], width - m, axis=1)])
        parts.append([v[:m].T for v in F(blk, p)[:5]])
    return [np.hstack([q[i] for q in parts]) for i in range(5)]


@lru_cache(maxsize=None)
def _fast(f: ca.Function) -> FastCall:
    return FastCall(f)


def simulate(
    array: Array,
    dt_s: float | None = None,
    scheme: str = "rk4",
    t_max_s: float = 600.0,
    chunk_steps: int = 128,
    compile_c: bool = True,
) -> Deployment:
    """Deploy ``array`` from its stowed angles at rest to the latch (theta_1 = 0).

    Args:
        dt_s: fixed step in s; default :func:`default_step`.
        scheme: ``rk4``, ``rk6`` or ``gl4`` (see :mod:`ccl_opt.integrator`).
        t_max_s: give up (``latched=False``) if theta_1 has not reached 0 by then.
        chunk_steps: steps per compiled call.
        compile_c: compile to C (cached); False runs on CasADi's VM.

    Peaks are refined between the nodes by a parabola through the three nodes around
    the largest one (:func:`_refined_peak`); slack intervals are flagged at the nodes.

    Summary columns: ``latched``, ``t_deploy_s``, per CCL ``max_abs_dF_ccl{i}_N``,
    ``t_max_dF_ccl{i}_s``, ``theta1_at_max_dF_ccl{i}_deg``, ``max_abs_tau_ccl{i}_Nm``,
    ``max_abs_async_ccl{i}_deg``, ``slack_ccl{i}``; per hinge ``dtheta{i}_latch_rad_s``;
    ``T_latch_J`` (kinetic energy at latch), ``energy_rel_error`` (max |E(t) - E(0)
    - W_nc(t)| / E(0), with W_nc the work of dampers and RHDA by the trapezoidal rule;
    for an undamped array this is the plain energy drift), ``slack``, ``dt_s``,
    ``scheme``, ``n_steps``, ``wall_s``.
    """
    _check_scheme(scheme)
    if dt_s is None:
        dt_s = default_step(array)
    if not (math.isfinite(dt_s) and dt_s > 0):
        raise ValueError(f"simulate: field 'dt_s' = {dt_s!r} must be a finite step > 0")
    if not (math.isfinite(t_max_s) and t_max_s > 0):
        raise ValueError(f"simulate: field 't_max_s' = {t_max_s!r} must be > 0")
    t_wall = time.perf_counter()
    n = array.n
    model = build_model(n)
    p = model.layout.pack(array)
    stepper = chunked_stepper(n, scheme, chunk_steps, compile_c)
    outs = _output_functions(n, compile_c)
    chunk = _fast(stepper.chunk)
    x0 = np.r_[array.stowed_angles_rad, np.zeros(n)]
    s0 = math.copysign(1.0, x0[0])
    blocks = [x0[:, None]]
    x = x0
    latched = False
    t_latch = None
    steps = 0
    max_chunks = int(math.ceil(t_max_s / dt_s / chunk_steps))
    for _ in range(max_chunks):
        X = chunk(x, p, dt_s)[0].T
        if not np.all(np.isfinite(X)):
            raise FloatingPointError(
                f"simulate: the state became non-finite near t = {(steps + chunk_steps) * dt_s:.4g} s "
                f"(step dt_s = {dt_s:g} s with scheme {scheme!r}); try a smaller dt_s"
            )
        crossed = np.nonzero(s0 * X[0] <= 0.0)[0]
        if crossed.size:
            j = int(crossed[0])
            xa = X[:, j - 1] if j > 0 else x
            xb = X[:, j]
            ta, tb = (steps + j) * dt_s, (steps + j + 1) * dt_s
            t_latch = hermite_crossing(ta, tb, xa[0], xb[0], xa[n], xb[n])
            fa = np.array(outs(xa, p)[5]).ravel()
            fb = np.array(outs(xb, p)[5]).ravel()
            xl = hermite_state(ta, tb, xa, xb, fa, fb, t_latch)
            xl[0] = 0.0
            blocks.append(X[:, :j])
            blocks.append(xl[:, None])
            steps += j + 1
            latched = True
            break
        blocks.append(X)
        steps += chunk_steps
        x = X[:, -1]
    Xall = np.hstack(blocks)
    N = Xall.shape[1]
    t = np.arange(N) * dt_s
    if latched:
        t[-1] = t_latch
    dF, tau_c, asyn, E, Pnc = _eval_outputs(outs, Xall, p, chunk_steps)
    E = E.ravel()
    Pnc = Pnc.ravel()
    W = np.concatenate([[0.0], np.cumsum(0.5 * (Pnc[1:] + Pnc[:-1]) * np.diff(t))])
    e_err = float(np.max(np.abs(E - E[0] - W)) / abs(E[0]))
    ra = np.array([c.radius_a_m for c in array.ccls])[:, None]
    tau_ii = 2 * ra * dF
    hist = {"t_s": t}
    for i in range(n):
        hist[f"theta{i + 1}_deg"] = Xall[i] / DEG
    for i in range(n):
        hist[f"dtheta{i + 1}_rad_s"] = Xall[n + i]
    for i in range(n - 1):
        hist[f"dF_ccl{i + 1}_N"] = dF[i]
        hist[f"tau_ccl{i + 1}_Nm"] = tau_ii[i]
        hist[f"async_ccl{i + 1}_deg"] = asyn[i] / DEG
    hist["E_J"] = E
    history = pd.DataFrame(hist)
    slack_rows = []
    summ = {"latched": latched, "t_deploy_s": t_latch if latched else float("nan")}
    for i, c in enumerate(array.ccls):
        a = np.abs(dF[i])
        k = int(np.argmax(a))
        peak_dF, t_peak = _refined_peak(t, a, k)
        summ[f"max_abs_dF_ccl{i + 1}_N"] = peak_dF
        summ[f"t_max_dF_ccl{i + 1}_s"] = t_peak
        summ[f"theta1_at_max_dF_ccl{i + 1}_deg"] = float(Xall[0, k] / DEG)
        summ[f"max_abs_tau_ccl{i + 1}_Nm"] = 2 * c.radius_a_m * peak_dF
        aa = np.abs(asyn[i])
        summ[f"max_abs_async_ccl{i + 1}_deg"] = _refined_peak(t, aa, int(np.argmax(aa)))[0] / DEG
        over = a > c.pretension_N
        summ[f"slack_ccl{i + 1}"] = bool(over.any())
        if over.any():
            edges = np.diff(np.r_[0, over.astype(int), 0])
            for s_, e_ in zip(np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]):
                slack_rows.append(dict(ccl=i + 1, t_start_s=float(t[s_]), t_end_s=float(t[e_ - 1]),
                                       max_excess_N=float(np.max(a[s_:e_]) - c.pretension_N)))
    for i in range(n):
        summ[f"dtheta{i + 1}_latch_rad_s"] = float(Xall[n + i, -1])
    T_l, _ = model.energy(Xall[:, -1], p)
    summ["T_latch_J"] = float(T_l)
    summ["energy_rel_error"] = e_err
    summ["slack"] = bool(slack_rows)
    summ.update(dt_s=dt_s, scheme=scheme, n_steps=steps, wall_s=time.perf_counter() - t_wall)
    slack = pd.DataFrame(slack_rows, columns=["ccl", "t_start_s", "t_end_s", "max_excess_N"])
    return Deployment(history, pd.DataFrame([summ]), slack, latched, dt_s, scheme)
