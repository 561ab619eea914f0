"""Study runners: one function per study ``kind``, looked up in :data:`RUNNERS`.

A runner receives the validated study (:mod:`ccl_opt.config`) and the temporary results
folder (:class:`ccl_opt.reports.ResultsFolder`), writes its files there, and returns
the list of criteria the study failed (empty when it passed). :func:`execute` wraps it
in the atomic writer; :func:`run_study` returns just the results folder.

Kinds:

* ``paper_table3`` (:func:`run_paper_table3`) — the paper's Table 3 and Figure 3.

A new kind registers its runner with ``@register("kind")``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pandas as pd

from .array import DEG, Array, paper_array
from .config import StudyError, load_study, resolved_dict
from .ideal import (
    CUBIC_POINTS,
    CUBIC_SPACING_DEG,
    build_ideal,
    cubic_fit_extremum,
    ideal_curve_arrays,
    ideal_sync_torques,
    max_sync_torque,
)
from .model import build_model
from .paper_data import table3
from .reports import ResultsFolder, results_folder

Runner = Callable[[Any, ResultsFolder], list[str]]
#: kind -> runner(study, results_folder) -> list of failed criteria (empty: passed).
RUNNERS: dict[str, Runner] = {}


def register(kind: str) -> Callable[[Runner], Runner]:
    """Decorator: register ``fn`` as the runner of study ``kind``."""

    def deco(fn: Runner) -> Runner:
        RUNNERS[kind] = fn
        return fn

    return deco


@dataclass(frozen=True)
class RunOutcome:
    """What a study run produced.

    Attributes:
        path: the results folder.
        passed: True when the study met all its criteria.
        failures: one line per failed criterion.
        summary: the runner's summary (also in meta.json).
    """

    path: Path
    passed: bool
    failures: tuple[str, ...] = ()
    summary: dict = field(default_factory=dict)


def _as_study(study):
    if isinstance(study, (str, Path)):
        return load_study(study)
    return study


def execute(study, out: str | Path | None = None) -> RunOutcome:
    """Run a study (a model from :func:`ccl_opt.config.load_study`, or a path to a study
    file) into ``out`` (default: the study's ``out``, i.e. ``results/<name>``)."""
    study = _as_study(study)
    runner = RUNNERS.get(study.kind)
    if runner is None:
        raise StudyError(f"kind = {study.kind!r}: no runner; expected one of {sorted(RUNNERS)}", "kind")
    target = Path(out) if out is not None else study.out_dir
    resolved = resolved_dict(study)
    resolved["out"] = str(target)
    with results_folder(target, study.name, study.kind, resolved) as rf:
        failures = list(runner(study, rf))
        rf.meta["criteria"] = {"passed": not failures, "failures": failures}
    return RunOutcome(target, not failures, tuple(failures), dict(rf.meta.get("summary", {})))


def run_study(study, out: str | Path | None = None) -> Path:
    """Run a study and return its results folder (see :func:`execute`)."""
    return execute(study, out).path


# -- paper_table3 ---------------------------------------------------------------------------
#: Criterion of the exact maximum: stationary to this (N*m/rad) and inside (0, theta_1(0)).
STATIONARY_TOL_NM_PER_RAD = 1e-6


def _pct(a: float, b: float) -> float:
    """100 (a - b)/b: with a and b of one sign, positive means |a| > |b|."""
    return 100.0 * (a - b) / b if b != 0 else math.nan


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
                    "dev_tau_exact_vs_paper_pct": _pct(te, tp),
                    "dev_theta1_exact_vs_paper_pct": _pct(the, thp),
                    "dev_tau_cubic_vs_paper_pct": _pct(tc, tp),
                    "dev_theta1_cubic_vs_paper_pct": _pct(thc, thp),
                    "dev_tau_cubic_vs_exact_pct": _pct(tc, te),
                    "dev_theta1_cubic_vs_exact_pct": _pct(thc, the),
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
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    m = n - 1
    # A bare Figure on the Agg canvas: no pyplot state, no display needed.
    fig = Figure(figsize=(3.6 * m + 0.8, 6.4), layout="constrained")
    FigureCanvasAgg(fig)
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


@register("paper_table3")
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
