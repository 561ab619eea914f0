"""The paper's Tables 4-5 (study kind ``paper_table45``): the cable stiffness of Eq. 50
put into the flexible model (Eq. 21 with Eqs. 26-29), its maximum CCL torque against the
ideal maximum (Eq. 45), plus a stiffness-convergence table of the flexible maxima toward
the ideal ones and the modal damping of the cable modes.

Writes table45.csv, convergence.csv, convergence_rates.csv, damping.csv,
history_n{n}_async{a}.csv/.png, convergence.png and findings.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import pandas as pd
from pydantic import Field, StrictBool, StrictInt, ValidationInfo, field_validator

from ccl_opt.array import DEG, Array, paper_array
from ccl_opt.ideal import eq50_stiffness, ideal_sync_torques, max_sync_torque
from ccl_opt.model import build_model
from ccl_opt.paper.data import ASYNC_DEG_ROWS, TABLE3_N, TABLE4_N, table4, table5
from ccl_opt.paper.text import md_table, pct_dev, value_range
from ccl_opt.study.output.folders import ResultsFolder
from ccl_opt.study.output.plots import figure, save
from ccl_opt.study.output.report import report_markdown
from ccl_opt.study.registry import register
from ccl_opt.study.schema.base import Real, StudyBase, Strict


# -- paper_table45 --------------------------------------------------------------------------------
#: n of Table 4 (3..6): the columns of Tables 4-5.
Table4N = Annotated[StrictInt, Field(ge=min(TABLE4_N), le=max(TABLE4_N))]
#: n of the convergence table: any n of Table 3 (2..6), whose ideal maxima are known.
ConvergenceN = Annotated[StrictInt, Field(ge=min(TABLE3_N), le=max(TABLE3_N))]
#: Design asynchronous angle of Eq. 50, deg: > 0 and at most 10 (Eq. 29 is linear in it).
AsyncDeg = Annotated[Real, Field(gt=0.0, le=10.0)]
#: Cable stiffness, N/m. Bounded because the default step scales as k^-1/2: 1e10 N/m is
#: already 1.3e6 RK4 steps (about 6 s and 1 GB of history) for n = 6.
StiffnessNPerM = Annotated[Real, Field(ge=1e3, le=1e10)]

#: Tables 4-5 asynchronous angles (deg), erratum applied, without the 0.0 (ideal) row.
TABLE45_ASYNC_DEG: tuple[float, ...] = tuple(c for _, c in ASYNC_DEG_ROWS if c > 0)
#: Default convergence stiffnesses: 1e4..1e10 N/m, one per half decade (13 values).
DEFAULT_K_VALUES_N_PER_M: tuple[float, ...] = tuple(float(f"{10 ** (4 + 0.5 * j):.6g}") for j in range(13))


def _unique_list(v: list, what: str) -> list:
    seen = set()
    for x in v:
        if x in seen:
            raise ValueError(f"each {what} at most once; {x!r} is repeated")
        seen.add(x)
    return v


class HistoryCase(Strict):
    """The case whose time histories are plotted (history_*.png/csv)."""

    n: Table4N = Field(4, description="Number of bodies n (3..6).")
    async_deg: AsyncDeg = Field(2.5, description="Design asynchronous angle of Eq. 50, deg (0 < x <= 10).")


class PaperTable45Study(StudyBase):
    """The paper's Tables 4-5 and a stiffness-convergence study of the flexible model.

    For each n and design asynchronous angle dtheta (deg), one cable stiffness for all
    CCLs from Eq. 50 sized on CCL-1, k = |tau_11,max|/(2 R1 R2 dtheta), with tau_11,max
    the ideal maximum of ``sizing_method``; the flexible model (Eq. 21 with Eqs. 28-29)
    is deployed to latch with it and its max |tau_11| and max |async| are set next to
    the ideal maximum and the paper's Tables 4-5. The convergence table runs the
    flexible model over ``k_values_N_per_m`` with and without cable damping of the ratio
    ``cable_damping_ratio``. Nothing is tuned toward the paper.
    """

    kind: Literal["paper_table45"]
    n_values: list[Table4N] = Field(
        default_factory=lambda: list(TABLE4_N),
        min_length=1,
        description="Numbers of bodies n (yoke included) of the Tables 4-5 comparison; each in 3..6 "
        "(Table 4's columns), each once.",
    )
    async_deg: list[AsyncDeg] = Field(
        default_factory=lambda: list(TABLE45_ASYNC_DEG),
        min_length=1,
        description="Design asynchronous angles of Eq. 50, deg (0 < x <= 10), each once. Angles not in "
        "Tables 4-5 (0.5, 1.0, ..., 3.0) get empty paper columns.",
    )
    sizing_method: Literal["exact", "cubic"] = Field(
        "exact",
        description="Ideal maximum that sizes k by Eq. 50: 'exact' (Newton on d tau/d theta_1) or "
        "'cubic' (the paper's Eqs. 46-49). The k of the other method is reported beside it.",
    )
    pretension_N: Annotated[Real, Field(gt=0.0)] | None = Field(
        None,
        description="Cable pretension T0 of every CCL, N (> 0). Default (null): each CCL's T0 equals its "
        "ideal max |dF_i| (the paper's lower bound). It only sets the slack flags: the linear cable law "
        "is kept and every |dF_i| > T0_i is flagged, never hidden.",
    )
    cable_damping_ratio: Annotated[Real, Field(gt=0.0, le=0.5)] = Field(
        0.02,
        description="Damping ratio zeta (0 < zeta <= 0.5) of the damped runs. Each CCL i gets the viscous "
        "cable damping c_i = zeta*sqrt(2 k m_eff,i) N*s/m, with 2k the stiffness of the CCL's stretch "
        "s_i = R_a theta_i + R_b theta_(i+1) (m) and m_eff,i = 1/(g_i^T M(0)^-1 g_i) kg its effective "
        "mass at the deployed configuration, g_i = (R_a at hinge i, R_b at hinge i+1).",
    )
    table45_damped: StrictBool = Field(
        True,
        description="Also run every Tables 4-5 case with the cable damping (columns damped_*). The "
        "paper's model, and the main columns, are undamped.",
    )
    convergence_n_values: list[ConvergenceN] = Field(
        default_factory=lambda: list(TABLE4_N),
        description="Numbers of bodies n of the convergence table (2..6), each once; [] skips it.",
    )
    k_values_N_per_m: list[StiffnessNPerM] = Field(
        default_factory=lambda: list(DEFAULT_K_VALUES_N_PER_M),
        min_length=2,
        description="Cable stiffnesses of the convergence table, N/m, strictly increasing, each in "
        "1e3..1e10 (the default step, and so the run time, grows as k^1/2).",
    )
    rate_fit_min_k_N_per_m: Annotated[Real, Field(gt=0.0)] = Field(
        1e8,
        validate_default=True,
        description="The convergence rate is the slope of log10|relative error| against log10 k "
        "fitted over the k_values_N_per_m >= this, N/m (at least 2 of them).",
    )
    late_window_theta1_deg: Annotated[Real, Field(gt=0.0, lt=45.0)] = Field(
        20.0,
        description="The 'late' window theta_1 <= this (deg, 0 < x < 45), where the ideal torque peak "
        "lies; the late_* columns are restricted to it, the early_* ones to theta_1 > 45 deg (the release "
        "transient), the mid_* ones to the swing in between.",
    )
    history: HistoryCase = Field(default_factory=HistoryCase, description="The case of the history plots.")
    scheme: Literal["rk4", "rk6", "gl4"] = Field("rk4", description="Integration scheme of ccl_opt.simulate.")
    dt_s: Annotated[Real, Field(gt=0.0, le=0.01)] | None = Field(
        None,
        description="Fixed step, s (0 < dt <= 0.01). Default (null): simulate's default step, 1/60 of the "
        "period of the fastest linearized mode (capped at 2 ms), so it shrinks as k^-1/2.",
    )

    @field_validator("n_values", "convergence_n_values")
    @classmethod
    def _unique_n(cls, v: list[int]) -> list[int]:
        return _unique_list(v, "n")

    @field_validator("async_deg")
    @classmethod
    def _unique_async(cls, v: list[float]) -> list[float]:
        return _unique_list(v, "angle")

    @field_validator("k_values_N_per_m")
    @classmethod
    def _increasing(cls, v: list[float]) -> list[float]:
        for a, b in zip(v, v[1:]):
            if not b > a:
                raise ValueError(f"strictly increasing stiffnesses; {b!r} follows {a!r}")
        return v

    @field_validator("rate_fit_min_k_N_per_m")
    @classmethod
    def _fit_range(cls, v: float, info: ValidationInfo) -> float:
        ks = info.data.get("k_values_N_per_m")
        if ks is None or not info.data.get("convergence_n_values"):  # already invalid, or no table
            return v
        m = sum(1 for k in ks if k >= v)
        if m < 2:
            raise ValueError(
                f"a bound that leaves at least 2 of k_values_N_per_m to fit (k >= {v!r} leaves {m})"
            )
        return v


# -- paper_table45 --------------------------------------------------------------------------
#: Undamped runs conserve energy; a drift above this fails the study (the step is too large).
ENERGY_TOL = 1e-6
#: theta_1 grid (deg, ascending) on which the ideal curves are tabulated for comparison
#: with a flexible run at its own theta_1(t): 0.005 deg spacing.
IDEAL_GRID_POINTS = 18001
#: Damping-formula text, copied into meta.json and findings.md.
DAMPING_FORMULA = (
    "c_i = zeta * sqrt(2 k m_eff,i) [N*s/m], m_eff,i = 1/(g_i^T M(theta=0)^-1 g_i) [kg], "
    "g_i = (R_a at hinge i, R_b at hinge i+1) [m]: the CCL's stretch s_i = R_a theta_i + R_b theta_(i+1) "
    "has stiffness 2k and damping 2c_i (two strands), so zeta is the damping ratio of that one "
    "coordinate at the deployed configuration (where the torque peak lies). Cable force "
    "dF_i = R_b (k async_i + c_i d async_i/dt) (Eq. 29 plus damping); tau_ii includes the damping force."
)


def _ccl_vector(array: Array, i: int) -> np.ndarray:
    g = np.zeros(array.n)
    g[i], g[i + 1] = array.ccls[i].radius_a_m, array.ccls[i].radius_b_m
    return g


def _mass_matrix(array: Array, theta1_rad: float) -> np.ndarray:
    """M (Eq. 22) on the ideal path theta = c theta_1."""
    model = build_model(array.n)
    return np.array(model.mass_matrix(array.sync_ratios * theta1_rad, model.layout.pack(array)))


def cable_damping(array: Array, zeta: float) -> list[float]:
    """Viscous cable damping c_i (N*s/m) of damping ratio ``zeta`` per CCL (DAMPING_FORMULA)."""
    M = _mass_matrix(array, 0.0)
    out = []
    for i, c in enumerate(array.ccls):
        g = _ccl_vector(array, i)
        m_eff = 1.0 / float(g @ np.linalg.solve(M, g))
        out.append(zeta * math.sqrt(2.0 * c.stiffness_N_per_m * m_eff))
    return out


def ccl_period_s(array: Array, i: int, theta1_rad: float = 0.0) -> float:
    """Period (s) of CCL i's stretch s_i alone: 2 pi sqrt(m_eff,i/(2k_i)), m_eff,i =
    1/(g_i^T M^-1 g_i) with the other CCLs removed (the array otherwise free)."""
    g = _ccl_vector(array, i)
    m_eff = 1.0 / float(g @ np.linalg.solve(_mass_matrix(array, theta1_rad), g))
    return 2 * math.pi * math.sqrt(m_eff / (2.0 * array.ccls[i].stiffness_N_per_m))


def cable_periods_s(array: Array, theta1_rad: float = 0.0) -> np.ndarray:
    """Periods (s, descending) of the n-1 cable modes on the ideal path at theta_1: the
    non-zero eigenvalues of M^-1 K_c, K_c = sum 2 k_i g_i g_i^T (hinge springs left out;
    they are 3-5 orders of magnitude softer)."""
    M = _mass_matrix(array, theta1_rad)
    Kc = sum(2 * c.stiffness_N_per_m * np.outer(_ccl_vector(array, i), _ccl_vector(array, i))
             for i, c in enumerate(array.ccls))
    w2 = np.sort(np.linalg.eigvals(np.linalg.solve(M, Kc)).real)[1:]  # drop the synchronous (zero) mode
    return 2 * math.pi / np.sqrt(w2)


def modal_damping(array: Array, theta1_rad: float, hinge_springs: bool = False) -> pd.DataFrame:
    """Modes of the linearized damped array (cables, cable dampers, and the hinge springs
    if ``hinge_springs``) on the ideal path at theta_1: natural period 2 pi/|lambda| and
    damping ratio -Re(lambda)/|lambda| of each oscillating mode, slowest first. Without the hinge
    springs the synchronous motion is a rigid mode and is left out: the n-1 rows are the
    cable modes."""
    n = array.n
    M = _mass_matrix(array, theta1_rad)
    K = np.diag([h.stiffness_Nm_per_rad for h in array.hinges]) if hinge_springs else np.zeros((n, n))
    C = np.zeros((n, n))
    for i, c in enumerate(array.ccls):
        g = _ccl_vector(array, i)
        K = K + 2 * c.stiffness_N_per_m * np.outer(g, g)
        C = C + 2 * c.damping_Ns_per_m * np.outer(g, g)
    Mi = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Mi @ K, -Mi @ C]])
    lam = np.linalg.eigvals(A)
    lam = lam[(lam.imag > 0) & (np.abs(lam) > 1e-6 * np.abs(lam).max())]
    lam = lam[np.argsort(np.abs(lam))]
    return pd.DataFrame({"mode": np.arange(1, lam.size + 1), "period_s": 2 * math.pi / np.abs(lam),
                         "damping_ratio": -lam.real / np.abs(lam)})


@dataclass
class _Ideal:
    """The ideal analysis of one paper array: maxima, tabulated curves, pulse width."""

    n: int
    exact: pd.DataFrame
    cubic: pd.DataFrame
    grid_deg: np.ndarray  # ascending theta_1
    tau: np.ndarray  # (n-1, grid) tau_ii
    pulse_fwhm_s: float  # duration of |tau_11| >= |tau_11,max|/2 along the ideal motion

    def tau_at(self, i: int, theta1_deg: np.ndarray) -> np.ndarray:
        return np.interp(np.clip(theta1_deg, self.grid_deg[0], self.grid_deg[-1]), self.grid_deg, self.tau[i])


def _ideal_info(n: int) -> _Ideal:
    arr = paper_array(n)
    grid = np.linspace(0.0, arr.stowed_angles_rad[0] / DEG, IDEAL_GRID_POINTS)
    cur = ideal_sync_torques(arr, grid)
    tau = np.array([cur[f"tau_ccl{i + 1}_Nm"].to_numpy() for i in range(n - 1)])
    a = np.abs(tau[0])
    j = int(np.argmax(a))
    lo = j
    while lo > 0 and a[lo - 1] >= a[j] / 2:
        lo -= 1
    hi = j
    while hi < a.size - 1 and a[hi + 1] >= a[j] / 2:
        hi += 1
    w = np.abs(cur.dtheta1_rad_s.to_numpy()[lo : hi + 1])
    fwhm = float(np.trapezoid(1.0 / w, grid[lo : hi + 1] * DEG)) if hi > lo else float("nan")
    return _Ideal(n, max_sync_torque(arr, "exact"), max_sync_torque(arr, "cubic"), grid, tau, fwhm)


def _crossing_value(theta1_deg: np.ndarray, y: np.ndarray, at_deg: float) -> float:
    """y where theta_1(t) first falls to ``at_deg`` (linear between the two nodes)."""
    idx = np.nonzero(theta1_deg <= at_deg)[0]
    if idx.size == 0:
        return float("nan")
    j = int(idx[0])
    if j == 0:
        return float(y[0])
    t0, t1 = theta1_deg[j - 1], theta1_deg[j]
    s = (t0 - at_deg) / (t0 - t1) if t0 != t1 else 1.0
    return float(y[j - 1] + s * (y[j] - y[j - 1]))


#: theta_1 (deg) dividing the 'early' part of the swing (release transient) from the 'mid' part.
EARLY_WINDOW_THETA1_DEG = 45.0


def flexible_metrics(dep, ideal: _Ideal, late_window_deg: float) -> list[dict]:
    """Per CCL: the flexible run's max |tau_ii| (where and when) and max |async|; the max
    |tau_ii| in the early (theta_1 > EARLY_WINDOW_THETA1_DEG) and late (theta_1 <=
    late_window_deg) windows; tau_ii where theta_1 passes the ideal peak; and the max
    deviation |tau_ii - tau_ii,ideal(theta_1)| from the ideal torque at the same theta_1
    in the mid (late_window_deg < theta_1 <= EARLY_WINDOW_THETA1_DEG) and late windows."""
    h = dep.history
    th = h["theta1_deg"].to_numpy()
    t = h["t_s"].to_numpy()
    late = th <= late_window_deg
    early = th > EARLY_WINDOW_THETA1_DEG
    mid = ~late & ~early

    def wmax(x, sel):
        return float(x[sel].max()) if sel.any() else float("nan")
    out = []
    for i in range(ideal.n - 1):
        tau = h[f"tau_ccl{i + 1}_Nm"].to_numpy()
        a = np.abs(tau)
        k = int(np.argmax(a))
        th_pk = float(ideal.exact.theta1_deg.iloc[i])
        dev = np.abs(tau - ideal.tau_at(i, th))
        summ = dep.row()
        out.append(
            {
                # the simulator's peak, refined between the nodes (simulation._refined_peak)
                "max_abs_tau_Nm": float(summ[f"max_abs_tau_ccl{i + 1}_Nm"]),
                "theta1_at_max_deg": float(th[k]),
                "t_at_max_s": float(t[k]),
                "early_max_abs_tau_Nm": wmax(a, early),
                "late_max_abs_tau_Nm": wmax(a, late),
                "tau_at_ideal_peak_Nm": _crossing_value(th, tau, th_pk),
                "mid_max_abs_dev_Nm": wmax(dev, mid),
                "late_max_abs_dev_Nm": wmax(dev, late),
                "max_abs_async_deg": float(summ[f"max_abs_async_ccl{i + 1}_deg"]),
            }
        )
    return out


def _pretension(study, ideal: _Ideal) -> list[float]:
    if study.pretension_N is not None:
        return [float(study.pretension_N)] * (ideal.n - 1)
    arr = paper_array(ideal.n)
    return [abs(float(ideal.exact.tau_max_Nm.iloc[i])) / (2 * arr.ccls[i].radius_a_m) for i in range(ideal.n - 1)]


def _design(study, ideal: _Ideal, k: float, damped: bool) -> Array:
    arr = paper_array(ideal.n).with_ccls(stiffness_N_per_m=k, pretension_N=_pretension(study, ideal))
    if damped:
        arr = arr.with_ccls(damping_Ns_per_m=cable_damping(arr, study.cable_damping_ratio))
    return arr


def _simulate(study, arr: Array):
    from ccl_opt.simulation import simulate

    return simulate(arr, dt_s=study.dt_s, scheme=study.scheme, cable_law="linear")


def _paper45(n: int, async_deg: float) -> dict:
    """Table 4 (0.0 row and the async row) and Table 5 for (n, angle); NaN where absent."""
    t4, t5 = table4(), table5()
    ideal = t4[(t4.n == n) & (t4.async_deg == 0.0)].tau_ccl1_max_abs_Nm
    row4 = t4[(t4.n == n) & np.isclose(t4.async_deg, async_deg)].tau_ccl1_max_abs_Nm
    row5 = t5[(t5.n == n) & np.isclose(t5.async_deg, async_deg)].rel_error_pct
    return {
        "ideal": float(ideal.iloc[0]) if len(ideal) else math.nan,
        "tau": float(row4.iloc[0]) if len(row4) else math.nan,
        "t5": float(row5.iloc[0]) if len(row5) else math.nan,
    }


def table45_rows(study, ideals: dict[int, _Ideal], runs: dict | None = None) -> pd.DataFrame:
    """One row per (n, design async angle): Eq. 50's k, the flexible and the ideal maxima,
    the relative error and Tables 4-5 beside them (see the module's paper_table45 notes).

    ``runs``, when given, receives the history case's (Deployment, k), keyed (n, angle, damped).
    """
    m_all = max(study.n_values) - 1
    rows = []
    for n in study.n_values:
        ide = ideals[n]
        arr0 = paper_array(n)
        ra, rb = arr0.ccls[0].radius_a_m, arr0.ccls[0].radius_b_m
        tau_ex = float(ide.exact.tau_max_Nm.iloc[0])
        tau_cu = float(ide.cubic.tau_max_Nm.iloc[0])
        ref = abs(tau_ex)
        for ang in study.async_deg:
            k_ex = eq50_stiffness(tau_ex, ra, rb, ang)
            k_cu = eq50_stiffness(tau_cu, ra, rb, ang)
            k = k_ex if study.sizing_method == "exact" else k_cu
            pap = _paper45(n, ang)
            k_pap = eq50_stiffness(pap["ideal"], ra, rb, ang) if math.isfinite(pap["ideal"]) else math.nan
            keep = runs is not None and n == study.history.n and math.isclose(ang, study.history.async_deg)
            arr = _design(study, ide, k, damped=False)
            dep = _simulate(study, arr)
            met = flexible_metrics(dep, ide, study.late_window_theta1_deg)
            s = dep.row()
            m1 = met[0]
            asy = [x["max_abs_async_deg"] for x in met]
            worst = int(np.argmax(asy))
            row = {
                "n": n,
                "async_design_deg": ang,
                "sizing_method": study.sizing_method,
                "k_eq50_N_per_m": k,
                "k_eq50_exact_N_per_m": k_ex,
                "k_eq50_cubic_N_per_m": k_cu,
                "k_eq50_paper_tau_N_per_m": k_pap,
                "ideal_tau_ccl1_exact_Nm": tau_ex,
                "ideal_tau_ccl1_cubic_Nm": tau_cu,
                "ideal_theta1_ccl1_exact_deg": float(ide.exact.theta1_deg.iloc[0]),
                "flex_max_abs_tau_ccl1_Nm": m1["max_abs_tau_Nm"],
                "flex_theta1_at_max_tau_ccl1_deg": m1["theta1_at_max_deg"],
                "flex_t_at_max_tau_ccl1_s": m1["t_at_max_s"],
                "flex_early_max_abs_tau_ccl1_Nm": m1["early_max_abs_tau_Nm"],
                "ideal_tau_ccl1_at_release_Nm": float(ide.tau_at(0, np.array([arr0.stowed_angles_rad[0] / DEG]))[0]),
                "flex_late_max_abs_tau_ccl1_Nm": m1["late_max_abs_tau_Nm"],
                "flex_tau_ccl1_at_ideal_peak_Nm": m1["tau_at_ideal_peak_Nm"],
                "rel_error_pct": pct_dev(m1["max_abs_tau_Nm"], ref),
                "abs_rel_error_pct": abs(pct_dev(m1["max_abs_tau_Nm"], ref)),
                "rel_error_vs_cubic_pct": pct_dev(m1["max_abs_tau_Nm"], abs(tau_cu)),
                "late_rel_error_pct": pct_dev(m1["late_max_abs_tau_Nm"], ref),
                "flex_max_abs_async_deg": max(asy),
                "flex_max_abs_async_ccl": worst + 1,
                "flex_max_abs_async_ccl1_deg": asy[0],
                "async_reached_over_design": max(asy) / ang,
                "paper_table4_ideal_Nm": pap["ideal"],
                "paper_table4_tau_ccl1_Nm": pap["tau"],
                "paper_rel_error_pct": pct_dev(pap["tau"], pap["ideal"]) if math.isfinite(pap["tau"]) else math.nan,
                "paper_table5_pct": pap["t5"],
                "dev_flex_vs_paper_table4_pct": pct_dev(m1["max_abs_tau_Nm"], pap["tau"]) if math.isfinite(pap["tau"]) else math.nan,
            }
            if study.table45_damped:
                arr_d = _design(study, ide, k, damped=True)
                dep_d = _simulate(study, arr_d)
                md = flexible_metrics(dep_d, ide, study.late_window_theta1_deg)
                row.update(
                    {
                        "damped_c_ccl1_Ns_per_m": arr_d.ccls[0].damping_Ns_per_m,
                        "damped_flex_max_abs_tau_ccl1_Nm": md[0]["max_abs_tau_Nm"],
                        "damped_rel_error_pct": pct_dev(md[0]["max_abs_tau_Nm"], ref),
                        "damped_flex_late_max_abs_tau_ccl1_Nm": md[0]["late_max_abs_tau_Nm"],
                        "damped_late_rel_error_pct": pct_dev(md[0]["late_max_abs_tau_Nm"], ref),
                        "damped_flex_tau_ccl1_at_ideal_peak_Nm": md[0]["tau_at_ideal_peak_Nm"],
                        "damped_flex_max_abs_async_deg": max(x["max_abs_async_deg"] for x in md),
                        "damped_slack_any": bool(dep_d.row()["slack"]),
                    }
                )
                if keep:
                    runs[(n, ang, True)] = (dep_d, k)
            if keep:
                runs[(n, ang, False)] = (dep, k)
            per = cable_periods_s(arr, 0.0)
            row.update(
                {
                    "ideal_pulse_fwhm_s": ide.pulse_fwhm_s,
                    "ccl1_period_deployed_s": ccl_period_s(arr, 0, 0.0),
                    "cable_period_max_deployed_s": float(per.max()),
                    "cable_period_min_deployed_s": float(per.min()),
                    "t_deploy_s": s["t_deploy_s"],
                    "latched": bool(s["latched"]),
                    "slack_any": bool(s["slack"]),
                    "energy_rel_error": s["energy_rel_error"],
                    "dt_s": s["dt_s"],
                    "n_steps": int(s["n_steps"]),
                }
            )
            for i in range(m_all):
                have = i < n - 1
                c = arr.ccls[i] if have else None
                row[f"ideal_max_abs_tau_ccl{i + 1}_Nm"] = abs(float(ide.exact.tau_max_Nm.iloc[i])) if have else math.nan
                row[f"flex_max_abs_tau_ccl{i + 1}_Nm"] = met[i]["max_abs_tau_Nm"] if have else math.nan
                row[f"flex_max_abs_async_ccl{i + 1}_deg"] = met[i]["max_abs_async_deg"] if have else math.nan
                row[f"eq50_async_ccl{i + 1}_deg"] = (
                    abs(float(ide.exact.tau_max_Nm.iloc[i])) / (2 * c.radius_a_m * c.radius_b_m * k) / DEG
                    if have else math.nan
                )
                row[f"slack_ccl{i + 1}"] = bool(s[f"slack_ccl{i + 1}"]) if have else None
            rows.append(row)
    return pd.DataFrame(rows)


def convergence_rows(study, ideals: dict[int, _Ideal]) -> pd.DataFrame:
    """Flexible max |tau_ii| per CCL against the ideal maximum for each k of
    ``k_values_N_per_m``, undamped and with cable damping ratio ``cable_damping_ratio``."""
    rows = []
    for n in study.convergence_n_values:
        ide = ideals[n]
        for k in study.k_values_N_per_m:
            for damped in (False, True):
                arr = _design(study, ide, k, damped)
                dep = _simulate(study, arr)
                s = dep.row()
                met = flexible_metrics(dep, ide, study.late_window_theta1_deg)
                per = cable_periods_s(arr, 0.0)
                for i, m in enumerate(met):
                    ref = float(ide.exact.tau_max_Nm.iloc[i])
                    rows.append(
                        {
                            "n": n,
                            "ccl": i + 1,
                            "k_N_per_m": k,
                            "damping": "zeta" if damped else "none",
                            "cable_damping_ratio": study.cable_damping_ratio if damped else 0.0,
                            "c_Ns_per_m": arr.ccls[i].damping_Ns_per_m,
                            "ideal_tau_max_Nm": ref,
                            "ideal_theta1_at_max_deg": float(ide.exact.theta1_deg.iloc[i]),
                            "flex_max_abs_tau_Nm": m["max_abs_tau_Nm"],
                            "flex_theta1_at_max_deg": m["theta1_at_max_deg"],
                            "flex_t_at_max_s": m["t_at_max_s"],
                            "rel_error_pct": pct_dev(m["max_abs_tau_Nm"], abs(ref)),
                            "abs_rel_error_pct": abs(pct_dev(m["max_abs_tau_Nm"], abs(ref))),
                            "flex_late_max_abs_tau_Nm": m["late_max_abs_tau_Nm"],
                            "late_rel_error_pct": pct_dev(m["late_max_abs_tau_Nm"], abs(ref)),
                            "flex_tau_at_ideal_peak_Nm": m["tau_at_ideal_peak_Nm"],
                            "flex_early_max_abs_tau_Nm": m["early_max_abs_tau_Nm"],
                            "mid_max_abs_dev_Nm": m["mid_max_abs_dev_Nm"],
                            "late_max_abs_dev_Nm": m["late_max_abs_dev_Nm"],
                            "late_max_abs_dev_rel_pct": 100.0 * m["late_max_abs_dev_Nm"] / abs(ref),
                            "flex_max_abs_async_deg": m["max_abs_async_deg"],
                            "ccl_period_deployed_s": ccl_period_s(arr, i, 0.0),
                            "cable_period_max_deployed_s": float(per.max()),
                            "cable_period_min_deployed_s": float(per.min()),
                            "ideal_pulse_fwhm_s": ide.pulse_fwhm_s,
                            "slack": bool(s[f"slack_ccl{i + 1}"]),
                            "latched": bool(s["latched"]),
                            "t_deploy_s": s["t_deploy_s"],
                            "energy_rel_error": s["energy_rel_error"],
                            "dt_s": s["dt_s"],
                            "n_steps": int(s["n_steps"]),
                            "wall_s": s["wall_s"],
                        }
                    )
    return pd.DataFrame(rows)


def convergence_rates(conv: pd.DataFrame, min_k: float) -> pd.DataFrame:
    """Least-squares slope of log10(error) against log10(k) over k >= ``min_k``, per n,
    CCL and damping, for two errors: |rel_error_pct| of the max |tau_ii| and the late
    window's max deviation from the ideal curve (late_max_abs_dev_rel_pct). A slope of
    -1 means error ~ 1/k; about 0 means no convergence."""
    rows = []
    if conv.empty:
        return pd.DataFrame(rows)
    for (n, ccl, damping), g in conv.groupby(["n", "ccl", "damping"], sort=True):
        g = g[g.k_N_per_m >= min_k].sort_values("k_N_per_m")
        for metric in ("abs_rel_error_pct", "late_max_abs_dev_rel_pct"):
            e = g[metric].to_numpy()
            ok = e > 0
            x, y = np.log10(g.k_N_per_m.to_numpy()[ok]), np.log10(e[ok])
            if x.size >= 2:
                slope, icpt = np.polyfit(x, y, 1)
                res = y - (slope * x + icpt)
                ss = float(np.sum((y - y.mean()) ** 2))
                r2 = 1.0 - float(np.sum(res**2)) / ss if ss > 0 else math.nan
            else:
                slope = r2 = math.nan
            rows.append(
                {
                    "n": n, "ccl": ccl, "damping": damping, "metric": metric,
                    "k_min_N_per_m": float(g.k_N_per_m.min()), "k_max_N_per_m": float(g.k_N_per_m.max()),
                    "points": int(x.size),
                    "slope_log_error_per_log_k": float(slope), "r2": r2,
                    "error_at_k_min_pct": float(e[0]), "error_at_k_max_pct": float(e[-1]),
                }
            )
    return pd.DataFrame(rows)


def damping_table(study) -> pd.DataFrame:
    """Periods and damping ratios of the cable modes (:func:`modal_damping`, hinge springs
    left out) of the damped designs of the convergence table, at the stowed
    (theta_1 = 90 deg) and the deployed (0 deg) configuration."""
    rows = []
    cases = [(n, k) for n in study.convergence_n_values for k in study.k_values_N_per_m]
    for n, k in cases:
        arr = paper_array(n).with_ccls(stiffness_N_per_m=k)
        c = cable_damping(arr, study.cable_damping_ratio)
        arr = arr.with_ccls(damping_Ns_per_m=c)
        for th in (arr.stowed_angles_rad[0], 0.0):
            md = modal_damping(arr, th)
            for r in md.itertuples():
                rows.append({"n": n, "k_N_per_m": k, "theta1_deg": th / DEG, "mode": r.mode,
                             "period_s": r.period_s, "damping_ratio": r.damping_ratio})
    return pd.DataFrame(rows)


def history_frame(dep, dep_damped, ideal: _Ideal) -> pd.DataFrame:
    """The history case's time series (undamped, and damped where run) with the ideal
    dF_i at the same theta_1; every 4th node and the latch, to keep the file small."""
    h = dep.history
    m = ideal.n - 1
    keep = np.r_[np.arange(0, len(h) - 1, 4), len(h) - 1]
    out = {"t_s": h.t_s.to_numpy()[keep]}
    th = h.theta1_deg.to_numpy()
    for i in range(ideal.n):
        out[f"theta{i + 1}_deg"] = h[f"theta{i + 1}_deg"].to_numpy()[keep]
    arr = paper_array(ideal.n)
    for i in range(m):
        out[f"dF_ccl{i + 1}_N"] = h[f"dF_ccl{i + 1}_N"].to_numpy()[keep]
        out[f"async_ccl{i + 1}_deg"] = h[f"async_ccl{i + 1}_deg"].to_numpy()[keep]
        out[f"ideal_dF_ccl{i + 1}_N"] = ideal.tau_at(i, th)[keep] / (2 * arr.ccls[i].radius_a_m)
    df = pd.DataFrame(out)
    if dep_damped is not None:
        hd = dep_damped.history
        keep_d = np.r_[np.arange(0, len(hd) - 1, 4), len(hd) - 1]
        dd = {"t_s": hd.t_s.to_numpy()[keep_d]}
        for i in range(m):
            dd[f"damped_dF_ccl{i + 1}_N"] = hd[f"dF_ccl{i + 1}_N"].to_numpy()[keep_d]
            dd[f"damped_async_ccl{i + 1}_deg"] = hd[f"async_ccl{i + 1}_deg"].to_numpy()[keep_d]
        df = pd.merge_asof(df, pd.DataFrame(dd), on="t_s", direction="nearest", tolerance=1e-9)
    return df


def history_figure(dep, dep_damped, ideal: _Ideal, k: float, async_deg: float, late_deg: float):
    """dF_i(t) and async_i(t) of the history case: whole deployment (left), the late
    window theta_1 <= late_deg (right). Ideal dF_i at the flexible run's theta_1 dashed."""
    fig = figure(figsize=(13, 8))
    axes = fig.subplots(2, 2, squeeze=False)
    h = dep.history
    t = h.t_s.to_numpy()
    th = h.theta1_deg.to_numpy()
    arr = paper_array(ideal.n)
    t_late = float(t[np.nonzero(th <= late_deg)[0][0]]) if (th <= late_deg).any() else t[0]
    for col, (t0, t1) in enumerate(((0.0, t[-1]), (t_late, t[-1]))):
        axF, axA = axes[0, col], axes[1, col]
        for i in range(ideal.n - 1):
            color = f"C{i}"
            axF.plot(t, h[f"dF_ccl{i + 1}_N"], color=color, lw=0.8, label=f"CCL-{i + 1} flexible, undamped")
            axF.plot(t, ideal.tau_at(i, th) / (2 * arr.ccls[i].radius_a_m), "--", color=color, lw=1.6,
                     label=f"CCL-{i + 1} ideal (Eq. 45) at the same θ1")
            axA.plot(t, h[f"async_ccl{i + 1}_deg"], color=color, lw=0.8, label=f"CCL-{i + 1} undamped")
            if dep_damped is not None:
                hd = dep_damped.history
                axF.plot(hd.t_s, hd[f"dF_ccl{i + 1}_N"], ":", color=color, lw=1.2, label=f"CCL-{i + 1} damped")
                axA.plot(hd.t_s, hd[f"async_ccl{i + 1}_deg"], ":", color=color, lw=1.2, label=f"CCL-{i + 1} damped")
        for s in (1, -1):
            axA.axhline(s * async_deg, color="k", lw=0.8, ls="-.")
        axA.text(t0, async_deg, f" design ±{async_deg:g}° (Eq. 50)", va="bottom", fontsize=8)
        for ax in (axF, axA):
            ax.set_xlim(t0, t1)
            ax.grid(True, lw=0.4, alpha=0.6)
            ax.set_xlabel("time t (s)")
        axF.set_ylabel("cable tension change ΔF_i (N)")
        axA.set_ylabel("asynchronous angle (deg)")
        axF.set_title("whole deployment" if col == 0 else f"late window θ1 ≤ {late_deg:g}° (t ≥ {t_late:.2f} s)")
    axes[0, 1].legend(fontsize=7, loc="best", ncol=1)
    axes[1, 1].legend(fontsize=7, loc="best")
    fig.suptitle(
        f"n = {ideal.n}, design asynchronous angle {async_deg:g}°, k = {k:.4g} N/m (Eq. 50 on CCL-1, all CCLs): "
        "flexible model vs ideal synchronization", fontsize=10)
    return fig


def convergence_figure(conv: pd.DataFrame, t45: pd.DataFrame | None, zeta: float):
    """|relative error| of max |tau_ii| (top) and flexible/ideal ratio (bottom) against k,
    one column per n, solid undamped, dashed damped. Shaded: the k of Eq. 50 for 0.5..3 deg."""
    ns = sorted(conv.n.unique())
    fig = figure(figsize=(4.2 * len(ns) + 0.6, 8.2))
    axes = fig.subplots(2, len(ns), squeeze=False)
    for j, n in enumerate(ns):
        g = conv[conv.n == n]
        for ccl in sorted(g.ccl.unique()):
            for damping, ls in (("none", "-"), ("zeta", "--")):
                d = g[(g.ccl == ccl) & (g.damping == damping)].sort_values("k_N_per_m")
                lab = f"CCL-{ccl} " + ("undamped" if damping == "none" else f"ζ = {zeta:g}")
                axes[0, j].loglog(d.k_N_per_m, d.abs_rel_error_pct, ls, marker="o", ms=3, color=f"C{ccl - 1}", label=lab)
                axes[1, j].semilogx(d.k_N_per_m, d.flex_max_abs_tau_Nm / d.ideal_tau_max_Nm.abs(), ls, marker="o",
                                    ms=3, color=f"C{ccl - 1}", label=lab)
        for ax in axes[:, j]:
            if t45 is not None and (t45.n == n).any():
                ks = t45[t45.n == n].k_eq50_N_per_m
                ax.axvspan(ks.min(), ks.max(), color="0.85", zorder=0, label="Eq. 50 k of Tables 4-5")
            ax.grid(True, which="both", lw=0.3, alpha=0.6)
            ax.set_xlabel("cable stiffness k (N/m)")
        axes[0, j].axhline(5.0, color="k", lw=0.8, ls="-.")
        axes[0, j].set_title(f"n = {n}")
        axes[1, j].axhline(1.0, color="k", lw=0.8)
    axes[0, 0].set_ylabel("|max|τ_ii| flexible − ideal| / ideal (%)\n(dash-dot: the paper's 5 %)")
    axes[1, 0].set_ylabel("max|τ_ii| flexible / ideal")
    handles, labels = axes[0, -1].get_legend_handles_labels()
    for ax in axes.ravel():  # collect every CCL and the band once
        for hd, lb in zip(*ax.get_legend_handles_labels()):
            if lb not in labels:
                handles.append(hd)
                labels.append(lb)
    fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 6), fontsize=7)
    fig.suptitle("Convergence of the flexible model's maximum CCL torque to the ideal one as the cable stiffens",
                 fontsize=10)
    return fig


def _claim_section(study, t45: pd.DataFrame) -> list[str]:
    """Title, the paper's claim and the verdict on it."""
    L: list[str] = []
    L.append("# Findings: the paper's Tables 4-5 in ccl_opt's flexible model\n")
    L.append("Generated by the `paper_table45` study from the numbers of this run "
             "(`table45.csv`, `convergence.csv`, `convergence_rates.csv`, `damping.csv`); nothing was tuned "
             "toward the paper.\n")
    sel = t45[t45.async_design_deg <= 2.5 + 1e-12]
    L.append("## The claim\n")
    L.append("The paper (text after Table 5): with one cable for all CCLs sized on CCL-1 by Eq. 50, the flexible "
             "model's maximum CCL-1 torque is within 5 % of the ideal maximum (Eq. 49) for asynchronous angles "
             "<= 2.5 deg.\n")
    if len(sel):
        holds = bool((sel.abs_rel_error_pct < 5.0).all())
        worst = sel.loc[sel.abs_rel_error_pct.idxmax()]
        best = sel.loc[sel.abs_rel_error_pct.idxmin()]
        L.append(f"**Verdict: the claim {'holds' if holds else 'does NOT hold'} in ccl_opt's model.** "
                 f"Over n = {', '.join(map(str, study.n_values))} and design angles <= 2.5 deg the relative error of "
                 f"the flexible max |tau_11| against the ideal maximum is {value_range(sel.rel_error_pct, '.1f')} % "
                 f"(smallest |error|: n = {int(best.n)}, {best.async_design_deg:g} deg, {best.rel_error_pct:.1f} %; "
                 f"largest: n = {int(worst.n)}, {worst.async_design_deg:g} deg, flexible {worst.flex_max_abs_tau_ccl1_Nm:.3f} "
                 f"N*m against the ideal {abs(worst.ideal_tau_ccl1_exact_Nm):.3f} N*m, where the paper's Table 4 "
                 f"gives {worst.paper_table4_tau_ccl1_Nm:.3f} N*m). The paper's own errors for these rows are "
                 f"{value_range(sel.paper_rel_error_pct, '.1f')} %.\n")
        if "damped_rel_error_pct" in sel:
            dh = bool((sel.damped_rel_error_pct.abs() < 5.0).all())
            L.append(f"With cable damping (zeta = {study.cable_damping_ratio:g}, below) the errors are "
                     f"{value_range(sel.damped_rel_error_pct, '.1f')} %: the claim "
                     f"{'holds' if dh else 'does not hold'} with damping either.\n")
    else:
        L.append("No design angle <= 2.5 deg was run; the claim is not tested.\n")
    return L


def _tables_section(study, t45: pd.DataFrame) -> list[str]:
    """Tables 4-5, paper and computed side by side."""
    L: list[str] = []
    L.append("## Tables 4-5: paper and computed side by side\n")
    L.append(f"k from Eq. 50 with the {study.sizing_method} ideal maximum of CCL-1, one k for all CCLs (the cubic's k "
             "is in `k_eq50_cubic_N_per_m`, the k the paper's own 0.0-deg row would give in "
             "`k_eq50_paper_tau_N_per_m`). Flexible = the undamped flexible model (the paper's model), released at "
             "rest from the stowed angles and run to latch (theta_1 = 0). rel. error = 100 (flexible - ideal)/ideal "
             "of max |tau_11|; the paper's is 100 (Table 4 row - Table 4 0.0 row)/(0.0 row), the same sign "
             "convention (Table 5 prints its magnitude).\n")
    tab = t45[["n", "async_design_deg", "k_eq50_N_per_m", "ideal_tau_ccl1_exact_Nm", "paper_table4_ideal_Nm",
               "flex_max_abs_tau_ccl1_Nm", "paper_table4_tau_ccl1_Nm", "rel_error_pct", "paper_rel_error_pct",
               "flex_theta1_at_max_tau_ccl1_deg", "flex_late_max_abs_tau_ccl1_Nm", "flex_tau_ccl1_at_ideal_peak_Nm",
               "flex_max_abs_async_ccl1_deg", "flex_max_abs_async_deg", "flex_max_abs_async_ccl"]].copy()
    tab.columns = ["n", "design async (deg)", "k (N/m)", "ideal tau_11 (N*m)", "paper ideal (N*m)",
                   "flex max|tau_11| (N*m)", "paper Table 4 (N*m)", "rel. error (%)", "paper rel. error (%)",
                   "theta_1 at flex max (deg)", f"flex max|tau_11|, theta_1 <= {study.late_window_theta1_deg:g} deg (N*m)",
                   "flex tau_11 at ideal peak theta_1 (N*m)", "max|async| CCL-1 (deg)", "max|async| all CCLs (deg)",
                   "CCL of that max"]
    L.append(md_table(tab, {"k (N/m)": ".4g", "ideal tau_11 (N*m)": ".4g", "flex max|tau_11| (N*m)": ".4g",
                             "rel. error (%)": ".1f", "paper rel. error (%)": ".1f",
                             "theta_1 at flex max (deg)": ".1f"}) + "\n")
    return L


def _why_pulse(study, t45: pd.DataFrame, ideals: dict[int, _Ideal]) -> list[str]:
    """Reason 1: the ideal peak is a short end pulse the soft cable cannot follow."""
    L: list[str] = []
    L.append("## Why\n")
    ide_rows = []
    for n in sorted(ideals):
        ide = ideals[n]
        ide_rows.append((n, float(ide.tau_at(0, np.array([ide.grid_deg[-1]]))[0]),
                         float(ide.exact.tau_max_Nm.iloc[0]), float(ide.exact.theta1_deg.iloc[0]), ide.pulse_fwhm_s))
    L.append("**1. The ideal torque peak is a short pulse at the very end of the deployment.** Ideal tau_11 at "
             "release (theta_1 = 90 deg), its maximum, where, and for how long |tau_11| stays above half its maximum "
             "along the ideal motion (FWHM in time):\n")
    L.append(md_table(pd.DataFrame(ide_rows, columns=["n", "tau_11 at release (N*m)", "tau_11 max (N*m)",
                                                       "theta_1 at max (deg)", "pulse FWHM (s)"]),
                       {"tau_11 at release (N*m)": ".4f", "tau_11 max (N*m)": ".4f", "theta_1 at max (deg)": ".2f",
                        "pulse FWHM (s)": ".3f"}) + "\n")
    pmin, pmax = float(t45.cable_period_min_deployed_s.min()), float(t45.cable_period_max_deployed_s.max())
    per_ratio = t45.ccl1_period_deployed_s / t45.ideal_pulse_fwhm_s
    opp = np.sign(t45.flex_tau_ccl1_at_ideal_peak_Nm) != np.sign(t45.ideal_tau_ccl1_exact_Nm)
    L.append("At the Eq. 50 stiffnesses CCL-1's own stretch (`ccl1_period_deployed_s`: 2 pi sqrt(m_eff,1/(2k)) at the "
             f"deployed configuration) has a period of {value_range(t45.ccl1_period_deployed_s)} s, {value_range(per_ratio, '.1f')} "
             f"times the pulse; the n - 1 coupled cable modes there have periods of {pmin:.2f} s to {pmax:.1f} s "
             "(`cable_period_*_deployed_s`). "
             + ("A cable that soft cannot build up the ideal constraint torque within the pulse. "
                if (per_ratio > 1).all() else "")
             + f"In the late window (theta_1 <= {study.late_window_theta1_deg:g} deg) the flexible max |tau_11| is "
             f"{value_range(t45.flex_late_max_abs_tau_ccl1_Nm)} N*m (ideal: {value_range(t45.ideal_tau_ccl1_exact_Nm.abs())} N*m), and "
             f"where theta_1 passes the ideal peak the flexible tau_11 is {value_range(t45.flex_tau_ccl1_at_ideal_peak_Nm)} N*m "
             f"against an ideal of {value_range(t45.ideal_tau_ccl1_exact_Nm)} N*m"
             + (f", of the opposite sign in {int(opp.sum())} of {len(t45)} runs" if opp.any() else "")
             + ". Late in the swing the other CCLs carry most of the synchronizing load (see the history plot).\n")
    at_l = t45.flex_theta1_at_max_tau_ccl1_deg < 0.05
    if at_l.any():
        which = ", ".join(f"n = {int(r.n)} at {r.async_design_deg:g} deg" for r in t45[at_l].itertuples())
        L.append(f"In {int(at_l.sum())} of {len(t45)} runs ({which}) the flexible |tau_11| is largest at the latch, "
                 "still rising when the run stops at theta_1 = 0.\n")
    return L


def _why_release(study, t45: pd.DataFrame, conv: pd.DataFrame) -> list[str]:
    """Reason 2: the release transient of the unstretched cables."""
    L: list[str] = []
    rel = t45.flex_theta1_at_max_tau_ccl1_deg > EARLY_WINDOW_THETA1_DEG
    ratio = t45.flex_early_max_abs_tau_ccl1_Nm / t45.ideal_tau_ccl1_at_release_Nm.abs()
    most = "most" if rel.sum() > len(t45) / 2 else "some" if rel.any() else "none"
    p2 = ("**2. The release excites the cable modes"
          + (f"; in {most} runs the max |tau_11| is that release transient.** " if rel.any() else ".** ")
          + "The array is released at rest with the cables unstretched, but the ideal motion needs a CCL torque "
          "from the first instant (a step load on a spring, whose response overshoots to about twice the static "
          f"value). Over theta_1 > {EARLY_WINDOW_THETA1_DEG:g} deg the flexible max |tau_11| is {value_range(ratio)} times "
          f"the ideal release torque, and in {int(rel.sum())} of {len(t45)} Tables 4-5 runs the overall max |tau_11| "
          f"lies there, not near the ideal peak.")
    if not conv.empty:
        u = conv[(conv.damping == "none") & (conv.ccl == 1)]
        d = conv[(conv.damping == "zeta") & (conv.ccl == 1)]
        kmin, kmax = float(conv.k_N_per_m.min()), float(conv.k_N_per_m.max())
        u_max = u[u.k_N_per_m == kmax].mid_max_abs_dev_Nm
        d_max = d[d.k_N_per_m == kmax].mid_max_abs_dev_Nm
        persists = bool(u_max.min() > 10 * d_max.max())
        p2 += (" Without damping this oscillation "
               + ("persists through the swing and does not vanish as k grows" if persists else "persists")
               + f": the max deviation |tau_11 - tau_11,ideal(theta_1)| over {study.late_window_theta1_deg:g} < theta_1 "
               f"<= {EARLY_WINDOW_THETA1_DEG:g} deg (`mid_max_abs_dev_Nm`, range over the n of the convergence table) is "
               f"{value_range(u[u.k_N_per_m == kmin].mid_max_abs_dev_Nm, '.3f')} N*m at k = {kmin:.3g} N/m and "
               f"{value_range(u_max, '.3f')} N*m at k = {kmax:.3g} N/m; with zeta = {study.cable_damping_ratio:g} it is "
               f"{value_range(d[d.k_N_per_m == kmin].mid_max_abs_dev_Nm, '.3f')} and {value_range(d_max, '.3f')} N*m.")
    L.append(p2 + "\n")
    return L


def _why_async(study, t45: pd.DataFrame) -> list[str]:
    """Reason 3: CCL-1's asynchronous angle against the design angle."""
    L: list[str] = []
    arr_p = paper_array(max(study.n_values))
    pul = ", ".join(f"CCL-{i + 1} {1000 * c.radius_a_m:g}/{1000 * c.radius_b_m:g} mm" for i, c in enumerate(arr_p.ccls))
    r1 = t45.flex_max_abs_async_ccl1_deg / t45.async_design_deg
    exceed = bool((t45.async_reached_over_design > 1).any())
    L.append("**3. CCL-1's asynchronous angle stays "
             + ("below" if (r1 < 1).all() else "not below")
             + " the design angle; "
             + ("other CCLs' exceed it." if exceed else "the other CCLs' stay below it too.")
             + "** Eq. 50 assumes CCL-1 carries the ideal peak torque, so that its |async| reaches the design angle. The flexible "
             f"max |async| of CCL-1 is {value_range(r1)} times the design angle. Over all CCLs (same k, pulleys {pul}) it is "
             f"{value_range(t45.async_reached_over_design)} times (`async_reached_over_design`), at CCL-"
             f"{', CCL-'.join(map(str, sorted(t45.flex_max_abs_async_ccl.unique())))}"
             + (f"; {int((t45.async_reached_over_design > 1).sum())} of {len(t45)} runs exceed the design angle"
                if (t45.async_reached_over_design > 1).any() else "")
             + ".\n")
    return L


def _why_bound(study, t45: pd.DataFrame) -> list[str]:
    """Reason 4: the ideal maximum is not an upper bound for every CCL."""
    L: list[str] = []
    ex = []
    for r in t45.itertuples():
        for i in range(int(r.n) - 1):
            f_, id_ = getattr(r, f"flex_max_abs_tau_ccl{i + 1}_Nm"), getattr(r, f"ideal_max_abs_tau_ccl{i + 1}_Nm")
            ex.append((int(r.n), r.async_design_deg, i + 1, f_, id_, f_ / id_))
    ex = pd.DataFrame(ex, columns=["n", "async_deg", "ccl", "flex", "ideal", "ratio"])
    over = ex[ex.ratio > 1.0]
    L.append(("**4. The ideal maximum is not an upper bound for every CCL.** " if len(over) else
              "**4. The ideal maxima bound the flexible ones here.** ")
             + "CCL-1's flexible max |tau_11| is "
             f"{value_range(ex[ex.ccl == 1].ratio)} times its ideal maximum; over all CCLs (one k for all, sized on CCL-1) "
             f"{len(over)} of {len(ex)} (n, angle, CCL) cases exceed their ideal maximum"
             + (f", up to {over.ratio.max():.2f} times (n = {int(over.loc[over.ratio.idxmax()].n)}, "
                f"{over.loc[over.ratio.idxmax()].async_deg:g} deg, CCL-{int(over.loc[over.ratio.idxmax()].ccl)})" if len(over) else "")
             + ". With the pretension "
             + ("sized on the ideal |dF_i|, " if study.pretension_N is None else "")
             + f"{int(t45.slack_any.sum())} of {len(t45)} runs are flagged slack somewhere (pretension "
             + ("= each CCL's ideal max |dF_i|" if study.pretension_N is None else f"{study.pretension_N:g} N") + ").\n")
    return L


def _convergence_section(study, conv: pd.DataFrame, rates: pd.DataFrame, ideals: dict[int, _Ideal]) -> list[str]:
    """Convergence of the flexible maxima with the cable stiffness."""
    L: list[str] = []
    if not conv.empty:
        L.append("## Convergence with k\n")
        L.append(f"`convergence.csv`: n = {', '.join(map(str, study.convergence_n_values))}, k = "
                 f"{min(study.k_values_N_per_m):.3g}..{max(study.k_values_N_per_m):.3g} N/m, undamped and damped "
                 f"(zeta = {study.cable_damping_ratio:g}), every CCL. Relative error of CCL-1's max |tau_11| (%):\n")
        c1 = conv[conv.ccl == 1].pivot_table(index="k_N_per_m", columns=["n", "damping"], values="rel_error_pct")
        c1.columns = [f"n={a} {'undamped' if b == 'none' else 'damped'}" for a, b in c1.columns]
        c1 = c1.reset_index().rename(columns={"k_N_per_m": "k (N/m)"})
        L.append(md_table(c1, {c: ".1f" for c in c1.columns if c != "k (N/m)"} | {"k (N/m)": ".3g"}) + "\n")
        arr_c = {n: paper_array(n) for n in study.convergence_n_values}
        thr = []
        for (n, damping), g in conv[conv.ccl == 1].groupby(["n", "damping"]):
            g = g.sort_values("k_N_per_m")
            bad = np.nonzero(g.abs_rel_error_pct.to_numpy() >= 5.0)[0]
            j = int(bad[-1]) + 1 if bad.size else 0
            k5 = float(g.k_N_per_m.iloc[j]) if j < len(g) else math.nan
            c0 = arr_c[n].ccls[0]
            ang = abs(float(ideals[n].exact.tau_max_Nm.iloc[0])) / (2 * c0.radius_a_m * c0.radius_b_m * k5) / DEG
            thr.append((n, "undamped" if damping == "none" else "damped", k5, ang))
        L.append("Smallest k of the grid from which on CCL-1's |rel. error| stays below 5 %, and the design angle "
                 "for which Eq. 50 gives that k (empty: not reached within the grid):\n")
        L.append(md_table(pd.DataFrame(thr, columns=["n", "damping", "k (N/m)", "Eq. 50 design angle (deg)"]),
                           {"k (N/m)": ".3g", "Eq. 50 design angle (deg)": ".2g"}) + "\n")
        at_latch = conv[conv.flex_theta1_at_max_deg < 0.05]
        L.append(f"In {len(at_latch)} of {len(conv)} (n, k, damping, CCL) rows the flexible max |tau_ii| is at the latch "
                 "(theta_1 < 0.05 deg), where the run stops: there the torque is still rising and the max is set by "
                 "the end of the simulation, not by a peak.\n")
        for metric, what in (("abs_rel_error_pct", "|rel. error| of max |tau_ii|"),
                             ("late_max_abs_dev_rel_pct", f"the late window's max |tau_ii - tau_ii,ideal(theta_1)| "
                                                          f"(theta_1 <= {study.late_window_theta1_deg:g} deg) in % of "
                                                          "the ideal max")):
            r1 = rates[rates.metric == metric]
            if r1.empty:
                continue
            rt = r1[["n", "ccl", "damping", "k_min_N_per_m", "k_max_N_per_m", "points", "slope_log_error_per_log_k",
                     "r2", "error_at_k_min_pct", "error_at_k_max_pct"]]
            L.append(f"Rate of {what}: least-squares slope of log10 error against log10 k over k >= "
                     f"{study.rate_fit_min_k_N_per_m:.3g} N/m (-1: error ~ 1/k; about 0: no convergence; a low r2 "
                     "means the error is not yet a power of k there):\n")
            L.append(md_table(rt, {"slope_log_error_per_log_k": ".2f", "r2": ".2f", "error_at_k_min_pct": ".3g",
                                    "error_at_k_max_pct": ".3g", "k_min_N_per_m": ".3g", "k_max_N_per_m": ".3g"}) + "\n")
        for damping, name in (("none", "undamped"), ("zeta", "damped")):
            r = rates[(rates.metric == "abs_rel_error_pct") & (rates.damping == damping) & (rates.ccl == 1)]
            if not r.empty:
                L.append(f"- CCL-1, {name}: slope {value_range(r.slope_log_error_per_log_k)}, error at the largest k "
                         f"{value_range(r.error_at_k_max_pct)} %.")
        L.append("")
    return L


def _damping_section(study, checks: dict) -> list[str]:
    """The cable damping model and the modal damping it gives."""
    L: list[str] = []
    L.append("## Cable damping\n")
    L.append(f"zeta = {study.cable_damping_ratio:g}. {DAMPING_FORMULA}\n")
    L.append("The modal damping ratios this gives (linearized about the ideal path, cable modes) are in `damping.csv`"
             + (f": {checks['modal_zeta_min']:.4f} to {checks['modal_zeta_max']:.4f} over the cable modes of the "
                "convergence designs at the stowed and deployed configurations" if "modal_zeta_min" in checks else "")
             + ". A damping ratio of a few per cent is the usual order for cables and mechanisms; zeta is held fixed "
             "as k varies, so c grows as k^1/2 and the release transient decays within about 1/(zeta omega), which "
             "shrinks as k grows, while the quasi-static cable force is unchanged.\n")
    return L


def _checks_section(checks: dict) -> list[str]:
    """The run's own checks."""
    L: list[str] = []
    L.append("## Checks of this run\n")
    for key, v in checks.items():
        L.append(f"- {key}: {v}")
    L.append("")
    return L


def findings_text(study, t45: pd.DataFrame, conv: pd.DataFrame, rates: pd.DataFrame,
                  ideals: dict[int, _Ideal], checks: dict) -> str:
    """findings.md: the verdict on the paper's claim and its reasons, every number taken
    from this run; statements that depend on the data are worded from the data."""
    return "\n".join(
        _claim_section(study, t45) + _tables_section(study, t45) + _why_pulse(study, t45, ideals)
        + _why_release(study, t45, conv) + _why_async(study, t45) + _why_bound(study, t45)
        + _convergence_section(study, conv, rates, ideals) + _damping_section(study, checks) + _checks_section(checks))


def plot_paper_table45(folder: Path, study) -> list[str]:
    """convergence.png of a finished folder (the history plot needs the runs themselves:
    ``ccl-opt run`` remakes it)."""
    folder = Path(folder)
    if not (folder / "convergence.csv").exists():
        return []
    save(convergence_figure(pd.read_csv(folder / "convergence.csv"), pd.read_csv(folder / "table45.csv"),
                            study.cable_damping_ratio), folder / "convergence.png")
    return ["convergence.png"]


@register(PaperTable45Study, plotter=plot_paper_table45, reporter=report_markdown("findings.md"))
def run_paper_table45(study, rf: ResultsFolder) -> list[str]:
    """Write table45.csv, convergence.csv, convergence_rates.csv, damping.csv,
    history_n{n}_async{a}.csv/.png, convergence.png and findings.md.

    Criteria: every flexible run latched; every undamped run conserves energy to
    ENERGY_TOL (relative). The gap to the paper is reported, not a criterion.
    """
    import time

    t0 = time.perf_counter()
    ns = sorted(set(study.n_values) | set(study.convergence_n_values) | {study.history.n})
    ideals = {n: _ideal_info(n) for n in ns}
    timing = {"ideal_s": time.perf_counter() - t0}

    hist_study = study
    if study.history.n not in study.n_values or not any(math.isclose(a, study.history.async_deg) for a in study.async_deg):
        hist_study = study.model_copy(update={"n_values": [study.history.n], "async_deg": [study.history.async_deg]})
    t1 = time.perf_counter()
    runs: dict = {}
    t45 = table45_rows(study, ideals, runs)
    if hist_study is not study:
        table45_rows(hist_study, ideals, runs)
    hn, ha = study.history.n, study.history.async_deg
    key = next(k for k in runs if k[0] == hn and math.isclose(k[1], ha) and not k[2])
    dep, k_hist = runs[key]
    dep_d = runs.get((key[0], key[1], True), (None, None))[0]
    timing["table45_s"] = time.perf_counter() - t1
    rf.write_csv("table45.csv", t45)

    t2 = time.perf_counter()
    conv = convergence_rows(study, ideals)
    timing["convergence_s"] = time.perf_counter() - t2
    rates = convergence_rates(conv, study.rate_fit_min_k_N_per_m)
    damp = damping_table(study)
    if not conv.empty:
        rf.write_csv("convergence.csv", conv)
        rf.write_csv("convergence_rates.csv", rates)
        rf.write_csv("damping.csv", damp)
        convergence_figure(conv, t45, study.cable_damping_ratio).savefig(rf.path("convergence.png"), dpi=120)

    stem = f"history_n{hn}_async{ha:g}"
    rf.write_csv(f"{stem}.csv", history_frame(dep, dep_d, ideals[hn]))
    history_figure(dep, dep_d, ideals[hn], k_hist, ha, study.late_window_theta1_deg).savefig(rf.path(f"{stem}.png"), dpi=110)

    # step check: the history case again at half the step
    t3 = time.perf_counter()
    arr_h = _design(study, ideals[hn], k_hist, damped=False)
    from ccl_opt.simulation import simulate

    half = simulate(arr_h, dt_s=dep.dt_s / 2, scheme=study.scheme, cable_law="linear").row()
    full = dep.row()
    step_change = max(
        abs(half[f"max_abs_tau_ccl{i + 1}_Nm"] - full[f"max_abs_tau_ccl{i + 1}_Nm"]) / full[f"max_abs_tau_ccl{i + 1}_Nm"]
        for i in range(hn - 1)
    )
    timing["step_check_s"] = time.perf_counter() - t3

    failures = []
    checks: dict = {}
    for name, df, runs_col in (("table45", t45, "latched"), ("convergence", conv, "latched")):
        if not df.empty and not df[runs_col].all():
            bad = df[~df[runs_col]].iloc[0]
            failures.append(f"{name}: a flexible run did not latch (n = {int(bad.n)}); expected every run to reach theta_1 = 0")
    e_und = [float(t45.energy_rel_error.max())]
    if not conv.empty:
        e_und.append(float(conv[conv.damping == "none"].energy_rel_error.max()))
    e_max = max(e_und)
    checks["max relative energy error of the undamped runs"] = f"{e_max:.2e} (criterion <= {ENERGY_TOL:g})"
    if e_max > ENERGY_TOL:
        failures.append(f"undamped energy error {e_max:.3g} > {ENERGY_TOL:g}; expected a step small enough to conserve energy")
    checks[f"history case n = {hn}, {ha:g} deg at half the step: largest relative change of max |tau_ii|"] = f"{step_change:.2e}"
    if not damp.empty:
        checks["modal_zeta_min"] = float(damp.damping_ratio.min())
        checks["modal_zeta_max"] = float(damp.damping_ratio.max())
    checks["slack flagged (|dF_i| > T0_i) in Tables 4-5 runs"] = int(t45.slack_any.sum())
    if not conv.empty:
        checks["slack flagged in convergence runs (CCL rows)"] = int(conv.slack.sum())
    checks["pretension"] = ("ideal max |dF_i| per CCL" if study.pretension_N is None else f"{study.pretension_N:g} N")
    timing["total_s"] = time.perf_counter() - t0
    checks["run time of the runner (s)"] = f"{timing['total_s']:.1f}"
    rf.write_text("findings.md", findings_text(study, t45, conv, rates, ideals, checks))

    sel = t45[t45.async_design_deg <= 2.5 + 1e-12]
    rf.meta["summary"] = {
        "rows_table45": len(t45),
        "rows_convergence": len(conv),
        "claim_error_below_5pct_for_async_le_2p5deg_holds": bool(len(sel)) and bool((sel.abs_rel_error_pct < 5).all()),
        "abs_rel_error_pct_range_async_le_2p5deg": [float(sel.abs_rel_error_pct.min()), float(sel.abs_rel_error_pct.max())] if len(sel) else None,
        "history_step_halving_rel_change": step_change,
        "timing_s": timing,
    }
    rf.meta["damping_formula"] = DAMPING_FORMULA
    rf.meta["error_definition"] = "rel_error_pct = 100*(flexible max|tau_ii| - |ideal max tau_ii|)/|ideal max tau_ii| (exact ideal)"
    return failures
