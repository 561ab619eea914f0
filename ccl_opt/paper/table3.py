"""The paper's Table 3 and Figure 3 (study kind ``paper_table3``): the maximum ideal
synchronous torque of every CCL for n = 2..6 (Eqs. 30-45, exact extremum, and the cubic
method of Eqs. 46-49 with its errata corrected in :mod:`ccl_opt.ideal`), set next to the
published values. The gap is reported, never tuned away: nothing here fits Table 3.

Writes table3.csv, curves_n{n}.csv, figure3.png and cubic_samples.csv.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import pandas as pd
from pydantic import Field, StrictInt, field_validator

from ccl_opt.array import DEG, Array, paper_array
from ccl_opt.ideal import (
    CUBIC_POINTS,
    CUBIC_SPACING_DEG,
    build_ideal,
    cubic_fit_extremum,
    ideal_curve_arrays,
    ideal_sync_torques,
    max_sync_torque,
)
from ccl_opt.model import build_model
from ccl_opt.paper.data import TABLE3_N, table3
from ccl_opt.paper.text import pct_dev
from ccl_opt.study.output.folders import ResultsFolder
from ccl_opt.study.output.plots import figure, save
from ccl_opt.study.registry import register
from ccl_opt.study.schema.base import StudyBase


#: n of Table 3 (2..6): the study compares against the paper row by row.
Table3N = Annotated[StrictInt, Field(ge=min(TABLE3_N), le=max(TABLE3_N))]


class PaperTable3Study(StudyBase):
    """The paper's Table 3 (maximum ideal synchronous torque per n and CCL, Eqs. 45-49)
    and Figure 3 (the torque curves), computed by the exact and cubic methods and set
    next to the published values."""

    kind: Literal["paper_table3"]
    n_values: list[Table3N] = Field(
        default_factory=lambda: list(TABLE3_N),
        min_length=1,
        description=f"Numbers of bodies n (yoke included) to compute; each in "
        f"{min(TABLE3_N)}..{max(TABLE3_N)}, the n of Table 3. Each n once.",
    )
    figure3_n: Table3N = Field(4, description="n of the Figure 3 curves (one subplot per CCL).")

    @field_validator("n_values")
    @classmethod
    def _unique(cls, v: list[int]) -> list[int]:
        seen = set()
        for x in v:
            if x in seen:
                raise ValueError(f"each n at most once; {x} is repeated")
            seen.add(x)
        return v


# -- paper_table3 ---------------------------------------------------------------------------
#: Criterion of the exact maximum: stationary to this (N*m/rad) and inside (0, theta_1(0)).
STATIONARY_TOL_NM_PER_RAD = 1e-6


def table3_comparison(n_values) -> pd.DataFrame:
    """One row per n and CCL: Table 3 next to the exact and the cubic maximum (Eqs. 45-49).

    Deviations are 100 (computed - reference)/reference, in % of the reference, for the
    signed torque and for the angle; for same-sign torques a positive value means the
    computed |tau| is larger.
    """
    paper = table3()
    rows = []
    for n in n_values:
        arr = paper_array(n)
        ex = max_sync_torque(arr, "exact")
        cu = max_sync_torque(arr, "cubic")
        for i in range(n - 1):
            p = paper[(paper.n == n) & (paper.ccl == i + 1)]
            if len(p) != 1:
                raise ValueError(f"n_values: n = {n}: Table 3 has no row for CCL-{i + 1}")
            tp, thp = float(p.tau_paper_Nm.iloc[0]), float(p.theta1_paper_deg.iloc[0])
            te, the = float(ex.tau_max_Nm.iloc[i]), float(ex.theta1_deg.iloc[i])
            tc, thc = float(cu.tau_max_Nm.iloc[i]), float(cu.theta1_deg.iloc[i])
            rows.append(
                {
                    "n": n,
                    "ccl": i + 1,
                    "tau_paper_Nm": tp,
                    "theta1_paper_deg": thp,
                    "tau_exact_Nm": te,
                    "theta1_exact_deg": the,
                    "tau_cubic_Nm": tc,
                    "theta1_cubic_deg": thc,
                    "dev_tau_exact_vs_paper_pct": pct_dev(te, tp),
                    "dev_theta1_exact_vs_paper_pct": pct_dev(the, thp),
                    "dev_tau_cubic_vs_paper_pct": pct_dev(tc, tp),
                    "dev_theta1_cubic_vs_paper_pct": pct_dev(thc, thp),
                    "dev_tau_cubic_vs_exact_pct": pct_dev(tc, te),
                    "dev_theta1_cubic_vs_exact_pct": pct_dev(thc, the),
                    "diff_theta1_exact_vs_paper_deg": the - thp,
                    "sign_agrees": bool(np.sign(te) == np.sign(tp)),
                    "dtau_dtheta1_exact_Nm_per_rad": float(ex.dtau_dtheta1_Nm_per_rad.iloc[i]),
                    "exact_interior": bool(ex.interior.iloc[i]),
                }
            )
    return pd.DataFrame(rows)


def cubic_samples(array: Array) -> pd.DataFrame:
    """The sample points of the cubic method (Eqs. 46-49) for each CCL of ``array``.

    Mirrors :func:`ccl_opt.ideal.max_sync_torque` (``method="cubic"``): the peak of |tau_ii|
    on a 1-deg grid is the centre of ``CUBIC_POINTS`` samples ``CUBIC_SPACING_DEG`` apart
    (shifted to stay within the deployment), then the cubic's analytic extremum. The
    result is checked against ``max_sync_torque`` so the file documents the cubic that
    produced table3.csv. Coefficients a1..a4 of Eq. 46 are for theta_1 in rad.
    """
    p = build_model(array.n).layout.pack(array)
    fi = build_ideal(array.n)
    a0 = abs(array.stowed_angles_rad[0])
    lo, hi = (0.0, a0) if array.stowed_angles_rad[0] > 0 else (-a0, 0.0)
    coarse = np.linspace(lo, hi, int(round((hi - lo) / DEG)) + 1)
    tau_c = ideal_curve_arrays(array, coarse)["tau_cc"]
    ref = max_sync_torque(array, "cubic")
    rows = []
    for i in range(array.n - 1):
        centre = coarse[int(np.argmax(np.abs(tau_c[i])))]
        fit = cubic_fit_extremum(array, i, centre, p, fi, lo, hi)
        if not math.isclose(fit["theta"] / DEG, float(ref.theta1_deg.iloc[i]), rel_tol=1e-9, abs_tol=1e-9):
            raise RuntimeError(
                f"CCL-{i + 1}: cubic_samples reproduces theta1 = {fit['theta'] / DEG!r} deg but "
                f"max_sync_torque(method='cubic') gives {float(ref.theta1_deg.iloc[i])!r} deg; "
                "ccl_opt.ideal's cubic sampling changed and this writer must follow it"
            )
        pts = np.asarray(fit["samples_rad"])
        tau = ideal_curve_arrays(array, pts)["tau_cc"][i]
        a1, a2, a3, a4 = fit["coeffs"]
        for k, (t, v) in enumerate(zip(pts, tau)):
            rows.append(
                {
                    "n": array.n,
                    "ccl": i + 1,
                    "sample": k + 1,
                    "theta1_deg": t / DEG,
                    "tau_Nm": float(v),
                    "tau_fit_Nm": float(a1 * t**3 + a2 * t**2 + a3 * t + a4),
                    "grid_peak_theta1_deg": centre / DEG,
                    "a1_Nm_per_rad3": a1,
                    "a2_Nm_per_rad2": a2,
                    "a3_Nm_per_rad": a3,
                    "a4_Nm": a4,
                    "theta1_ext_deg": fit["theta"] / DEG,
                    "tau_ext_Nm": fit["tau"],
                }
            )
    return pd.DataFrame(rows)


def figure3(curves: pd.DataFrame, comparison: pd.DataFrame, n: int):
    """Figure 3: tau_ii(theta_1) for each CCL of the n-body array (Eq. 45), the exact
    maximum and the paper's Table 3 point marked. Top row: the whole deployment; bottom
    row: the last 15 deg, where the maximum lies. theta_1 increases to the right as in
    the paper (deployment runs right to left, 90 -> 0 deg)."""
    m = n - 1
    fig = figure(figsize=(3.6 * m + 0.8, 6.4))
    axes = fig.subplots(2, m, squeeze=False)
    th = curves["theta1_deg"].to_numpy()
    rows = comparison[comparison.n == n].set_index("ccl")
    for i in range(m):
        tau = curves[f"tau_ccl{i + 1}_Nm"].to_numpy()
        r = rows.loc[i + 1] if (i + 1) in rows.index else None
        for row, (ax, xlim) in enumerate(((axes[0, i], (0, 90)), (axes[1, i], (0, 15)))):
            sel = (th >= xlim[0]) & (th <= xlim[1])
            ax.plot(th[sel], tau[sel], color="C0", lw=1.4, label="computed (ideal, Eq. 45)")
            if r is not None:
                ax.plot(r.theta1_exact_deg, r.tau_exact_Nm, "o", color="C0", ms=6,
                        label=f"exact max {r.tau_exact_Nm:.3g} N·m at {r.theta1_exact_deg:.2f}°")
                ax.plot(r.theta1_cubic_deg, r.tau_cubic_Nm, "+", color="C2", ms=9, mew=1.5,
                        label=f"cubic max {r.tau_cubic_Nm:.3g} N·m at {r.theta1_cubic_deg:.2f}°")
                ax.plot(r.theta1_paper_deg, r.tau_paper_Nm, "s", mfc="none", color="C3", ms=7, mew=1.5,
                        label=f"paper Table 3 {r.tau_paper_Nm:.3g} N·m at {r.theta1_paper_deg:.1f}°")
            ax.axhline(0.0, color="0.6", lw=0.6)
            ax.set_xlim(*xlim)
            ax.grid(True, lw=0.4, alpha=0.6)
            if row == 0:
                ax.set_title(f"({chr(ord('a') + i)}) CCL-{i + 1}")
                ax.legend(fontsize=7, loc="best")
            ax.set_xlabel("yoke angle θ1 (deg); deployment runs 90° → 0°" if row == 1 else "yoke angle θ1 (deg)")
            if i == 0:
                ax.set_ylabel("synchronous torque τ_ii (N·m)" + ("\n(last 15°)" if row == 1 else ""))
    fig.suptitle(
        f"Ideal synchronous torque of each CCL, n = {n} (yoke + {n - 1} panels), paper's array (Tables 1-2)",
        fontsize=10,
    )
    return fig


def plot_paper_table3(folder: Path, study) -> list[str]:
    """figure3.png of a finished folder, from curves_n{n}.csv and table3.csv."""
    folder = Path(folder)
    n = study.figure3_n
    f = folder / f"curves_n{n}.csv"
    if not f.exists():
        return []
    save(figure3(pd.read_csv(f), pd.read_csv(folder / "table3.csv"), n), folder / "figure3.png")
    return ["figure3.png"]


@register(PaperTable3Study, plotter=plot_paper_table3)
def run_paper_table3(study, rf: ResultsFolder) -> list[str]:
    """Write table3.csv, curves_n{n}.csv, figure3.png and cubic_samples.csv.

    Criteria: every exact maximum is an interior stationary point
    (|d tau/d theta_1| <= STATIONARY_TOL_NM_PER_RAD). The gap to the paper is reported,
    not a criterion: nothing is tuned toward Table 3.
    """
    comp = table3_comparison(study.n_values)
    rf.write_csv("table3.csv", comp)

    samples = pd.concat([cubic_samples(paper_array(n)) for n in study.n_values], ignore_index=True)
    rf.write_csv("cubic_samples.csv", samples)

    n3 = study.figure3_n
    curves = ideal_sync_torques(paper_array(n3), np.linspace(90.0, 0.0, 1801))
    rf.write_csv(f"curves_n{n3}.csv", curves)
    comp_fig = comp if n3 in study.n_values else table3_comparison([n3])
    figure3(curves, comp_fig, n3).savefig(rf.path("figure3.png"), dpi=130)

    def worst(col: str) -> dict:
        k = int(comp[col].abs().idxmax())
        return {"pct": float(comp[col].iloc[k]), "n": int(comp.n.iloc[k]), "ccl": int(comp.ccl.iloc[k])}

    rf.meta["summary"] = {
        "rows": len(comp),
        "largest_dev_tau_exact_vs_paper": worst("dev_tau_exact_vs_paper_pct"),
        "largest_dev_theta1_exact_vs_paper": worst("dev_theta1_exact_vs_paper_pct"),
        "largest_dev_tau_cubic_vs_paper": worst("dev_tau_cubic_vs_paper_pct"),
        "largest_dev_theta1_cubic_vs_paper": worst("dev_theta1_cubic_vs_paper_pct"),
        "largest_dev_tau_cubic_vs_exact": worst("dev_tau_cubic_vs_exact_pct"),
        "largest_dev_theta1_cubic_vs_exact": worst("dev_theta1_cubic_vs_exact_pct"),
    }
    rf.meta["cubic_sampling"] = {
        "points": CUBIC_POINTS,
        "spacing_deg": CUBIC_SPACING_DEG,
        "centre": "peak of |tau_ii| on a 1-deg grid, window shifted to stay in [0, theta_1(0)]",
    }
    rf.meta["deviation_definition"] = "100*(computed - reference)/reference, signed values"

    failures = []
    for r in comp.itertuples():
        if not r.exact_interior or abs(r.dtau_dtheta1_exact_Nm_per_rad) > STATIONARY_TOL_NM_PER_RAD:
            failures.append(
                f"n = {r.n}, CCL-{r.ccl}: exact maximum at theta1 = {r.theta1_exact_deg:.6g} deg is not an "
                f"interior stationary point (d tau/d theta1 = {r.dtau_dtheta1_exact_Nm_per_rad:.3g} N*m/rad, "
                f"interior = {r.exact_interior}); expected |d tau/d theta1| <= {STATIONARY_TOL_NM_PER_RAD:g}"
            )
    return failures
