"""Ideal-synchronization analysis: the CCL torques as constraint torques (Eqs. 30-50).

Along the ideal motion every hinge follows the yoke, theta_i = c_i theta_1 (Eqs. 30-32),
so the array is a one-degree-of-freedom system whose kinetic energy is
T = 1/2 J(theta_1) dtheta_1^2 (Eq. 33). Energy conservation (Eq. 39) gives dtheta_1
and ddtheta_1 as functions of theta_1 (Eqs. 40-41); the joint equations (Eq. 42-43)
then give the CCL torques one CCL at a time (Eqs. 44-45). The n-th joint equation has
no unknown left; its residual is exposed for the tests.

Public functions:

* :func:`ideal_sync_torques` — the curves on a grid of theta_1 (DataFrame).
* :func:`max_sync_torque` — each CCL's extremum of |tau_ii|, ``exact`` (Newton on the
  CasADi derivative) or ``cubic`` (the paper's Eqs. 46-49, errata corrected).
* :func:`eq50_stiffness` — the cable stiffness for an allowed asynchronous angle (Eq. 50).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np
import pandas as pd

from ccl_opt.array import DEG, Array
from ccl_opt.compile import FastCall, compiled
from ccl_opt.model import ParamLayout, build_model, mass_matrix_expr, bias_expr, spring_torque_expr


@dataclass(frozen=True)
class IdealFunctions:
    """CasADi Functions of the ideal motion for n bodies (scalar theta_1 input).

    ``curve``: (theta1, p) -> dtheta1, ddtheta1, tau_cc (n-1, tau_ii of Eq. 45),
    dF (n-1), residual_n (the n-th joint equation), tau_c (n, the joint CCL torques of
    Eq. 43), J (Eq. 34), dJ (Eq. 36), T (Eq. 33), U (Eq. 37).
    ``curve_map``: the same mapped over a row of theta_1 values.
    ``dtau``: (theta1, p) -> d tau_cc/d theta1, d^2 tau_cc/d theta1^2.
    """

    n: int
    curve: ca.Function
    curve_map_cache: dict
    dtau: ca.Function

    def curve_map(self, npts: int) -> FastCall:
        """``curve`` (compiled to C where a compiler exists) mapped over ``npts`` angles
        with p shared, called through CasADi's buffer API (no matrix conversions)."""
        f = self.curve_map_cache.get(npts)
        if f is None:
            base = self.curve_map_cache.get("compiled")
            if base is None:
                base = self.curve_map_cache["compiled"] = compiled(self.curve)
            f = self.curve_map_cache[npts] = FastCall(base.map(f"ideal_map{npts}", "serial", npts, [1], []))
        return f


def _check_conservative(array: Array) -> None:
    for i, h in enumerate(array.hinges):
        if h.damping_Nms_per_rad != 0.0:
            raise ValueError(
                f"hinge {i + 1}: field 'damping_Nms_per_rad' = {h.damping_Nms_per_rad!r}; the ideal-"
                "synchronization analysis (Eqs. 39-41) is conservative and expects 0. Use "
                "ccl_opt.simulate for damped arrays."
            )
    if array.rhda.damping_Nms_per_rad != 0.0:
        raise ValueError(
            f"rhda: field 'damping_Nms_per_rad' = {array.rhda.damping_Nms_per_rad!r}; the ideal-"
            "synchronization analysis (Eqs. 39-41) is conservative and expects 0."
        )


@lru_cache(maxsize=None)
def build_ideal(n: int) -> IdealFunctions:
    """Build (once per n) the ideal-motion Functions."""
    lay = ParamLayout(n)
    th1 = ca.SX.sym("theta1")
    p = ca.SX.sym("p", lay.size)
    P = lay.split(p)
    c = P["theta_stow"] / P["theta_stow"][0]  # Eq. 32
    th = c * th1  # Eq. 31
    M = mass_matrix_expr(th, P, n)
    J = ca.mtimes(c.T, ca.mtimes(M, c))  # Eq. 34 (J = c^T M(c theta_1) c)
    dJ = ca.jacobian(J, th1)  # Eq. 36
    # Eq. 37 plus a constant RHDA torque, whose potential is -tau_A theta_1 (Eq. 27)
    U_of = lambda t: 0.5 * ca.sum1(P["ks"] * (P["theta0"] - c * t) ** 2) - P["tauA"] * t
    U = U_of(th1)
    U0 = U_of(P["theta_stow"][0])
    dU = ca.jacobian(U, th1)  # Eq. 38
    sgn = -ca.sign(P["theta_stow"][0])  # deployment runs from theta_1(0) toward 0
    Ek = ca.fmax(U0 - U, 0)  # Eq. 39: T = U0 - U
    dth1 = sgn * ca.sqrt(2 * Ek / J)  # Eq. 40
    ddth1 = -dJ / J**2 * (U0 - U) - dU / J  # Eq. 41
    V = bias_expr(th, c * dth1, P, n)
    tau_s = spring_torque_expr(th, P)
    tau_A = ca.vertcat(P["tauA"], ca.SX.zeros(n - 1))
    tau_c = ca.mtimes(M, c * ddth1) + V - tau_s - tau_A  # Eq. 43
    tcc = []
    prev = 0
    for i in range(n - 1):  # Eq. 45
        ti = tau_c[i] + (c[i - 1] / c[i] * prev if i > 0 else 0)
        tcc.append(ti)
        prev = ti
    tcc = ca.vertcat(*tcc)
    dF = tcc / (2 * P["ra"])  # Eq. 29: tau_ii = 2 r_a dF_i
    # n-th joint: tau_n^c = tau_{n,n-1} = -(c_{n-1}/c_n) tau_{n-1,n-1} (Eq. 44)
    residual = tau_c[n - 1] + c[n - 2] / c[n - 1] * tcc[n - 2]
    curve = ca.Function(
        "ideal_curve",
        [th1, p],
        [dth1, ddth1, tcc, dF, residual, tau_c, J, dJ, Ek, U],
        ["theta1", "p"],
        ["dtheta1", "ddtheta1", "tau_cc", "dF", "residual_n", "tau_c", "J", "dJ", "T", "U"],
    )
    d1 = ca.jacobian(tcc, th1)
    d2 = ca.jacobian(d1, th1)
    dtau = ca.Function("ideal_dtau", [th1, p], [d1, d2], ["theta1", "p"], ["dtau", "d2tau"])
    return IdealFunctions(n, curve, {}, dtau)


def _params(array: Array) -> np.ndarray:
    _check_conservative(array)
    return build_model(array.n).layout.pack(array)


def ideal_curve_arrays(array: Array, theta1_rad: np.ndarray) -> dict[str, np.ndarray]:
    """The ideal curves as numpy arrays (rows: quantity index, columns: angles)."""
    theta1_rad = np.atleast_1d(np.asarray(theta1_rad, dtype=float))
    f = build_ideal(array.n).curve_map(theta1_rad.size)
    out = f(theta1_rad[None, :], _params(array))
    return {k: v.T for k, v in zip(f.f.name_out(), out)}


def ideal_sync_torques(array: Array, theta1_deg=None) -> pd.DataFrame:
    """The ideal motion and every CCL's synchronous torque over the deployment.

    Args:
        array: the array.
        theta1_deg: yoke angles in degrees; default 901 points from theta_1(0) to 0.

    Returns:
        DataFrame with ``theta1_deg``, ``dtheta1_rad_s`` (Eq. 40), ``ddtheta1_rad_s2``
        (Eq. 41), and per CCL i ``tau_ccl{i}_Nm`` (tau_ii, Eq. 45) and ``dF_ccl{i}_N``
        (Eq. 29).
    """
    if theta1_deg is None:
        theta1_deg = np.linspace(array.stowed_angles_rad[0] / DEG, 0.0, 901)
    th = np.atleast_1d(np.asarray(theta1_deg, dtype=float))
    if not np.all(np.isfinite(th)):
        raise ValueError("ideal_sync_torques: field 'theta1_deg' contains NaN or inf")
    r = ideal_curve_arrays(array, th * DEG)
    cols = {"theta1_deg": th, "dtheta1_rad_s": r["dtheta1"][0], "ddtheta1_rad_s2": r["ddtheta1"][0]}
    for i in range(array.n - 1):
        cols[f"tau_ccl{i + 1}_Nm"] = r["tau_cc"][i]
        cols[f"dF_ccl{i + 1}_N"] = r["dF"][i]
    return pd.DataFrame(cols)


# -- maximum synchronous torque ---------------------------------------------------------
#: Cubic-fit sampling (Eqs. 46-49): points spaced CUBIC_SPACING_DEG apart, CUBIC_POINTS
#: of them, centred on the coarse-grid peak (1 deg grid), clipped to the deployment range.
CUBIC_POINTS = 5
CUBIC_SPACING_DEG = 2.0
EXACT_TOL_DEG = 1e-6


def _exact_one(fd, p, i, th_lo, th_hi, guess):
    """Newton on d tau_ii/d theta1 = 0, safeguarded by bisection within [th_lo, th_hi]."""
    x = guess
    for _ in range(100):
        d1, d2 = fd(x, p)
        g, h = float(d1[i]), float(d2[i])
        step = -g / h if h != 0 else 0.0
        xn = x + step
        if not (th_lo <= xn <= th_hi):
            xn = 0.5 * (x + (th_hi if xn > th_hi else th_lo))
        if abs(xn - x) < EXACT_TOL_DEG * DEG * 1e-3:
            x = xn
            break
        x = xn
    return x


def max_sync_torque(array: Array, method: str = "exact", grid_points: int = 9001) -> pd.DataFrame:
    """Each CCL's extremum of |tau_ii| over the deployment.

    Args:
        method: ``"exact"`` locates the extremum to 1e-6 deg by Newton's method on the
            CasADi derivative d tau_ii/d theta_1, started from the best point of a dense
            grid (goes beyond the paper). ``"cubic"`` is the paper's Eqs. 46-49: a cubic
            least-squares fit through ``CUBIC_POINTS`` samples ``CUBIC_SPACING_DEG`` apart
            centred on the peak of a 1-deg grid, then the analytic extremum.
        grid_points: size of the dense grid for ``exact``.

    Returns:
        DataFrame with ``ccl``, ``tau_max_Nm`` (signed), ``theta1_deg``, ``method``;
        ``exact`` adds ``dtau_dtheta1_Nm_per_rad`` (the derivative at the extremum) and
        ``interior`` (False when the extremum sits at an end of the deployment).
    """
    if method not in ("exact", "cubic"):
        raise ValueError(f"max_sync_torque: field 'method' = {method!r}; expected 'exact' or 'cubic'")
    p = _params(array)
    a0 = abs(array.stowed_angles_rad[0])
    sgn0 = math.copysign(1.0, array.stowed_angles_rad[0])
    lo, hi = (0.0, a0) if sgn0 > 0 else (-a0, 0.0)
    fi = build_ideal(array.n)
    rows = []
    if method == "exact":
        grid = np.linspace(lo, hi, grid_points)
        tau = ideal_curve_arrays(array, grid)["tau_cc"]
        for i in range(array.n - 1):
            j = int(np.argmax(np.abs(tau[i])))
            interior = 0 < j < grid.size - 1
            x = grid[j]
            if interior:
                x = _exact_one(fi.dtau, p, i, grid[j - 1], grid[j + 1], grid[j])
            val = float(fi.curve(x, p)[2][i])
            d1 = float(fi.dtau(x, p)[0][i])
            rows.append(
                dict(ccl=i + 1, tau_max_Nm=val, theta1_deg=x / DEG, method="exact",
                     dtau_dtheta1_Nm_per_rad=d1, interior=interior)
            )
    else:
        coarse = np.linspace(lo, hi, int(round((hi - lo) / DEG)) + 1)
        tau_c = ideal_curve_arrays(array, coarse)["tau_cc"]
        for i in range(array.n - 1):
            fit = cubic_fit_extremum(array, i, coarse[int(np.argmax(np.abs(tau_c[i])))], p, fi, lo, hi)
            rows.append(dict(ccl=i + 1, tau_max_Nm=fit["tau"], theta1_deg=fit["theta"] / DEG, method="cubic"))
    return pd.DataFrame(rows)


def cubic_fit_extremum(array, i, centre_rad, p, fi, lo, hi):
    """Eqs. 46-49 for CCL i+1 around ``centre_rad``.

    Errata corrected (``docs/domain.md``): with Eq. 46, tau = a1 th^3 + a2 th^2 + a3 th + a4,
    the stationary points are th = (-2 a2 +- sqrt(4 a2^2 - 12 a1 a3)) / (6 a1): the paper's
    Eq. 47 divides by 6 a3. The selection rule Eq. 48 uses the second derivative
    6 a1 th + 2 a2 (the paper writes 6 a3); we keep the root where |tau| has a maximum,
    sign(tau)*tau'' < 0. Eq. 49 evaluates Eq. 46 at that root (the paper reverses the
    coefficient indices there).
    """
    h = CUBIC_SPACING_DEG * DEG
    half = (CUBIC_POINTS - 1) / 2 * h
    a, b = centre_rad - half, centre_rad + half
    if a < lo:
        a, b = lo, lo + 2 * half
    if b > hi:
        a, b = hi - 2 * half, hi
    pts = np.linspace(a, b, CUBIC_POINTS)
    tau = ideal_curve_arrays(array, pts)["tau_cc"][i]
    return cubic_extremum(pts, tau)


def cubic_extremum(pts: np.ndarray, tau: np.ndarray) -> dict:
    """Eqs. 46-49 (errata corrected, see :func:`cubic_fit_extremum`) on samples ``tau`` at
    ``pts`` (rad): the least-squares cubic of Eq. 46, its stationary points (Eq. 47), the
    one where |tau| has a maximum inside the sample window (Eq. 48) and the cubic's value
    there (Eq. 49). Without an interior extremum, the sample of largest |tau|."""
    a, b = float(pts[0]), float(pts[-1])
    a1, a2, a3, a4 = np.polyfit(pts, tau, 3)  # Eq. 46
    disc = (2 * a2) ** 2 - 12 * a1 * a3
    cands = []
    if a1 != 0 and disc >= 0:
        for s in (1.0, -1.0):
            cands.append((-2 * a2 + s * math.sqrt(disc)) / (6 * a1))  # Eq. 47 (corrected)
    poly = lambda t: a1 * t**3 + a2 * t**2 + a3 * t + a4  # Eq. 46 / Eq. 49 (corrected)
    best = None
    for t in cands:
        if a <= t <= b and np.sign(poly(t)) * (6 * a1 * t + 2 * a2) < 0:  # Eq. 48 (corrected)
            best = t
    if best is None:  # no interior extremum in the window: take the window's largest |tau|
        best = pts[int(np.argmax(np.abs(tau)))]
    return {"theta": best, "tau": float(poly(best)), "coeffs": (a1, a2, a3, a4), "samples_rad": pts}


def eq50_stiffness(tau_max_Nm: float, radius_a_m: float, radius_b_m: float, async_deg: float) -> float:
    """Cable stiffness for an allowed asynchronous angle, Eq. 50:

        k = |tau_max| / (2 r_a r_b dtheta)

    with tau_max the CCL's maximum synchronous torque at its hinge-i pulley r_a and
    dtheta the allowed asynchronous angle (Eq. 29: tau = 2 r_a k r_b dtheta). Returns N/m.
    """
    for name, v in (("tau_max_Nm", tau_max_Nm), ("radius_a_m", radius_a_m), ("radius_b_m", radius_b_m), ("async_deg", async_deg)):
        if not math.isfinite(float(v)):
            raise ValueError(f"eq50_stiffness: field '{name}' = {v!r} must be finite")
    for name, v in (("radius_a_m", radius_a_m), ("radius_b_m", radius_b_m), ("async_deg", async_deg)):
        if v <= 0:
            raise ValueError(f"eq50_stiffness: field '{name}' = {v!r} must be > 0")
    return abs(tau_max_Nm) / (2.0 * radius_a_m * radius_b_m * async_deg * DEG)


def ideal_deploy_time(array: Array, points: int = 4001) -> float:
    """Deployment time of the ideal (rigid-CCL) motion, t = int dtheta_1 / |dtheta_1/dt|
    from theta_1(0) to 0 (Eq. 40). The release singularity (dtheta_1 = 0) is removed by
    theta_1 = theta_1(0) - sign * u^2, so t = int 2u du / |dtheta_1|: a smooth integrand,
    integrated by Gauss-Legendre on ``points`` nodes."""
    a0 = array.stowed_angles_rad[0]
    umax = math.sqrt(abs(a0))
    x, w = np.polynomial.legendre.leggauss(points)
    u = 0.5 * umax * (x + 1)
    th = a0 - math.copysign(1.0, a0) * u**2
    v = np.abs(ideal_curve_arrays(array, th)["dtheta1"][0])
    return float(np.sum(0.5 * umax * w * 2 * u / v))
