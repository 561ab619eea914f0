"""Where a sizing starts: the paper's method (Eqs. 30-50) as warm start and as the scales
of the problem.

The paper's design (:func:`paper_design`): the ideal maximum synchronous torque (Eq. 45,
exact extremum; Eq. 49 gives nearly the same) gives T0_i = |tau_ii,max| / (2 r_a,i) and
Eq. 50 gives one k for every CCL from CCL-1's maximum and the asynchronous-angle limit.
It sets the references k_ref, T_ref (scales of the NLP's variables) and the start of a
local solve; the ideal deployment time (Eq. 40) sets T_f,ref.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pandas as pd

from ccl_opt.array import RHDA, Array
from ccl_opt.ideal import eq50_stiffness, ideal_curve_arrays, max_sync_torque
from ccl_opt.sizing.options import SizingOptions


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


def deploy_time_guess(array: Array) -> float:
    """Ideal deployment time, the integral of dtheta_1 / |dtheta_1(theta_1)| (Eq. 40)."""
    th = np.linspace(array.stowed_angles_rad[0], 0.0, 2001)
    # near release |dtheta_1| ~ sqrt(theta_1(0) - theta_1), integrable: midpoint rule
    mid = 0.5 * (th[1:] + th[:-1])
    wm = np.abs(ideal_curve_arrays(array, mid)["dtheta1"][0])
    return float(np.sum(np.abs(np.diff(th)) / wm))


def conservative_twin(array: Array) -> Array:
    """The array without dampers and friction (a constant RHDA torque kept): the ideal
    analysis behind the warm start (Eqs. 39-41) needs it; the NLP itself keeps them all."""
    hinges = tuple(replace(h, damping_Nms_per_rad=0.0, friction_torque_Nm=0.0) for h in array.hinges)
    return replace(array, hinges=hinges, rhda=RHDA(array.rhda.torque_Nm, 0.0)).with_ccls(
        damping_Ns_per_m=0.0, bearing_friction=0.0)


def references(array: Array, opt: SizingOptions) -> tuple[dict, pd.DataFrame]:
    """(refs, paper design): k_ref (Eq. 50, within the bounds), T_ref (the largest ideal
    T0) and T_f,ref (the ideal deployment time)."""
    ideal = array if array.conservative else conservative_twin(array)
    ws = paper_design(ideal, opt.max_async_deg)
    k_ws = float(np.clip(ws.k_N_per_m.iloc[0], *opt.stiffness_bounds_N_per_m))
    refs = {"k": k_ws, "T0": float(max(np.max(ws.T0_N.values), 1e-3)), "Tf": deploy_time_guess(ideal)}
    return refs, ws


def z_of_design(index: dict, names: list, lbz: np.ndarray, ubz: np.ndarray, ref: np.ndarray, array: Array,
                opt: SizingOptions, k: np.ndarray, T0: np.ndarray, s: np.ndarray) -> np.ndarray:
    """The scaled design vector z of a design (k, T0, pulley scale per CCL), within bounds;
    a shared variable takes the largest of its CCLs' values."""
    z = np.zeros(len(names))
    m = array.n - 1
    for i in range(m):
        jk, jT, js = index["k"][i], index["T0"][i], index["s"][i]
        if jk is not None:
            if opt.derive_k_from_EA:
                v = math.log10(k[i] * array.bodies[i].length_m / ref[3])
            else:
                v = math.log10(k[i] / ref[0])
            z[jk] = v if opt.stiffness != "shared" or i == 0 else max(z[jk], v)
        if jT is not None:
            z[jT] = T0[i] / ref[1] if opt.pretension != "shared" or i == 0 else max(z[jT], T0[i] / ref[1])
        if js is not None:
            z[js] = s[i] if opt.pulley != "shared" or i == 0 else max(z[js], s[i])
    return np.clip(z, lbz, ubz)


def start_design(array: Array, opt: SizingOptions, ws: pd.DataFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(k, T0, s) per CCL where a local solve starts: ``opt.start`` if given (columns
    k_N_per_m, T0_N, pulley_scale), else the paper's design (``warm_start='paper'``) or the
    middle of the bounds (``'cold'``). Raises ValueError naming a bad start."""
    m = array.n - 1
    if opt.start is not None:
        st = pd.DataFrame(opt.start)
        miss = [c for c in ("k_N_per_m", "T0_N", "pulley_scale") if c not in st.columns]
        if miss or len(st) != m:
            raise ValueError(f"size_ccl: field 'start' has columns {list(st.columns)} and {len(st)} rows; expected "
                             f"k_N_per_m, T0_N, pulley_scale for each of the {m} CCLs")
        vals = st[["k_N_per_m", "T0_N", "pulley_scale"]].to_numpy(float)
        if not np.all(np.isfinite(vals)) or np.any(vals[:, 0] <= 0) or np.any(vals[:, 2] <= 0):
            raise ValueError("size_ccl: field 'start' needs finite values, k_N_per_m > 0 and pulley_scale > 0")
        return vals[:, 0], vals[:, 1], vals[:, 2]
    if opt.warm_start == "cold":
        klo, khi = opt.stiffness_bounds_N_per_m
        slo, shi = opt.pulley_scale_bounds
        return (np.full(m, math.sqrt(klo * khi)), np.full(m, float(np.max(ws.T0_N))), np.full(m, 0.5 * (slo + shi)))
    return ws.k_N_per_m.to_numpy(float), ws.T0_N.to_numpy(float), np.ones(m)
