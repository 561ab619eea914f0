"""PNG plots of the design studies, drawn from the CSV files of a results folder.

Each design-study kind has a ``plot_<kind>(folder, study)`` (the paper's kinds have
theirs in :mod:`ccl_opt.paper`), registered with the kind; it reads the folder's CSVs and
writes its PNGs; the runner calls it on the temporary folder before the atomic rename,
and ``ccl-opt plot RESULT_DIR`` calls it again on a finished folder (the figures are a
function of the CSVs, so they can be remade, restyled, without rerunning). PNGs are
written atomically (a temporary file renamed over the old one).

Figures: the ideal synchronous torque per CCL (as the paper's Figure 3); dF_i and
async_i histories with the pretension and the limit; Monte Carlo histograms; sweep
maps (a heat map per metric for two axes, lines for one).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from ccl_opt.study import registry

DPI = 110


def figure(**kw):
    """A bare Figure on the Agg canvas (constrained layout): no pyplot state, no display."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(layout="constrained", **kw)
    FigureCanvasAgg(fig)
    return fig


def save(fig, path: Path) -> Path:
    """Write ``fig`` to ``path`` as PNG, atomically."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".png", dir=path.parent)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=DPI, format="png")
        os.chmod(tmp, 0o644)  # mkstemp creates 0600
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _cols(df: pd.DataFrame, fmt: str) -> list[str]:
    out = []
    i = 1
    while fmt.format(i=i) in df.columns:
        out.append(fmt.format(i=i))
        i += 1
    return out


# -- figures ----------------------------------------------------------------------------------
def torque_curves(curves: pd.DataFrame, maxima: pd.DataFrame, title: str):
    """tau_ii(theta_1) per CCL (Eq. 45), exact and cubic maxima marked; top row the whole
    deployment, bottom row 15 deg around the exact maximum (like the paper's Figure 3)."""
    cols = _cols(curves, "tau_ccl{i}_Nm")
    m = len(cols)
    fig = figure(figsize=(3.6 * m + 0.8, 6.4))
    axes = fig.subplots(2, m, squeeze=False)
    th = curves["theta1_deg"].to_numpy()
    lo_all, hi_all = float(min(th.min(), 0.0)), float(max(th.max(), 0.0))
    for i, c in enumerate(cols):
        tau = curves[c].to_numpy()
        r = maxima.iloc[i] if i < len(maxima) else None
        centre = float(r.theta1_exact_deg) if r is not None else 0.0
        win = (max(lo_all, centre - 7.5), min(hi_all, centre + 7.5)) if r is not None else (lo_all, hi_all)
        for row, (ax, xlim) in enumerate(((axes[0, i], (lo_all, hi_all)), (axes[1, i], win))):
            sel = (th >= xlim[0]) & (th <= xlim[1])
            ax.plot(th[sel], tau[sel], color="C0", lw=1.4, label="ideal τ_ii (Eq. 45)")
            if r is not None:
                ax.plot(r.theta1_exact_deg, r.tau_exact_Nm, "o", color="C0", ms=6,
                        label=f"exact max {r.tau_exact_Nm:.4g} N·m at {r.theta1_exact_deg:.2f}°")
                ax.plot(r.theta1_cubic_deg, r.tau_cubic_Nm, "+", color="C2", ms=9, mew=1.5,
                        label=f"cubic (Eqs. 46-49) {r.tau_cubic_Nm:.4g} N·m")
            ax.axhline(0.0, color="0.6", lw=0.6)
            ax.set_xlim(*xlim)
            ax.grid(True, lw=0.4, alpha=0.6)
            ax.set_xlabel("yoke angle θ1 (deg); deployment runs toward 0")
            if row == 0:
                ax.set_title(f"CCL-{i + 1}")
                ax.legend(fontsize=7, loc="best")
            if i == 0:
                ax.set_ylabel("synchronous torque τ_ii (N·m)" + ("\n(around the maximum)" if row else ""))
    fig.suptitle(title, fontsize=10)
    return fig


def history_figure(h: pd.DataFrame, T0: list[float] | None, max_async_deg: float | None, title: str,
                   slack: pd.DataFrame | None = None, latches: pd.DataFrame | None = None):
    """theta_i(t), dF_i(t) with +-T0_i, async_i(t) with +-the limit; the intervals in
    which a strand is slack (``slack``: ccl, t_start_s, t_end_s) shaded in the CCL's
    colour on the dF and async panels, and every hinge's latch (``latches``: hinge,
    t_latch_s) marked by a dotted line on all panels."""
    fig = figure(figsize=(11, 9))
    ax = fig.subplots(3, 1, sharex=True, squeeze=False)[:, 0]
    t = h["t_s"].to_numpy()
    for i, c in enumerate(_cols(h, "theta{i}_deg")):
        ax[0].plot(t, h[c], lw=1.0, color=f"C{i}", label=f"θ{i + 1}")
    for i, c in enumerate(_cols(h, "dF_ccl{i}_N")):
        ax[1].plot(t, h[c], lw=0.9, color=f"C{i}", label=f"CCL-{i + 1}")
        if T0 is not None and i < len(T0):
            for s in (1, -1):
                ax[1].axhline(s * T0[i], color=f"C{i}", lw=0.8, ls="--")
    for i, c in enumerate(_cols(h, "async_ccl{i}_deg")):
        ax[2].plot(t, h[c], lw=0.9, color=f"C{i}", label=f"CCL-{i + 1}")
    if max_async_deg is not None:
        for s in (1, -1):
            ax[2].axhline(s * max_async_deg, color="k", lw=0.9, ls="-.")
        ax[2].text(t[0], max_async_deg, f" limit ±{max_async_deg:g}°", va="bottom", fontsize=8)
    if slack is not None and len(slack):
        seen = set()
        for r in slack.itertuples():
            i = int(r.ccl) - 1
            for a in ax[1:]:
                a.axvspan(r.t_start_s, r.t_end_s, color=f"C{i}", alpha=0.18, lw=0,
                          label=None if i in seen or a is ax[2] else f"CCL-{i + 1} slack")
            seen.add(i)
    if latches is not None and len(latches):
        for r in latches.itertuples():
            for a in ax:
                a.axvline(r.t_latch_s, color="0.3", lw=0.8, ls=":")
            ax[0].text(r.t_latch_s, ax[0].get_ylim()[1], f" latch {int(r.hinge)}", fontsize=7, va="top", rotation=90)
    ax[0].set_ylabel("hinge angle θ_i (deg)")
    ax[1].set_ylabel("tension change ΔF_i (N)" + ("\n(dashed: ±T0_i, slack beyond)" if T0 is not None else ""))
    ax[2].set_ylabel("asynchronous angle (deg)")
    ax[2].set_xlabel("time t (s)")
    for a in ax:
        a.grid(True, lw=0.4, alpha=0.6)
        a.legend(fontsize=7, loc="best", ncol=2)
    fig.suptitle(title, fontsize=10)
    return fig


def mc_histograms(samples: pd.DataFrame, nominal: dict | None, limit_deg: float, title: str, bins: int = 40):
    """Histograms of max tension, max |async| (limit marked), deployment time and the
    worst |dF_i|/T0_i (slack beyond 1), the nominal design marked."""
    fig = figure(figsize=(11, 7.5))
    axes = fig.subplots(2, 2, squeeze=False).ravel()
    m = len(_cols(samples, "max_abs_dF_ccl{i}_N"))
    ratio = np.max(np.stack([samples[f"max_abs_dF_ccl{i + 1}_N"] / samples[f"T0_ccl{i + 1}_N"] for i in range(m)]), axis=0) \
        if m and all(f"T0_ccl{i + 1}_N" in samples for i in range(m)) else None
    panels = [("max_tension_N", "max strand tension T0 + |ΔF| (N)", None),
              ("max_abs_async_deg", "max |asynchronous angle| (deg)", limit_deg),
              ("t_deploy_s", "deployment time (s)", None),
              (None, "worst max|ΔF_i| / T0_i  (> 1: a strand goes slack)", 1.0)]
    for ax, (col, label, line) in zip(axes, panels):
        x = (samples[col].to_numpy(dtype=float) if col else ratio)
        if x is None:
            ax.set_visible(False)
            continue
        x = x[np.isfinite(x)]
        if x.size:
            ax.hist(x, bins=bins, color="C0", alpha=0.8)
        if line is not None:
            ax.axvline(line, color="C3", lw=1.2, ls="-.", label=f"limit {line:g}")
            over = float(np.mean(x > line)) if x.size else math.nan
            ax.text(0.98, 0.95, f"beyond: {100 * over:.2f} %", transform=ax.transAxes, ha="right", va="top", fontsize=8)
        if nominal is not None:
            nv = nominal.get(col) if col else (max(nominal[f"max_abs_dF_ccl{i + 1}_N"] / nominal[f"T0_ccl{i + 1}_N"]
                                                   for i in range(m)) if m else None)
            if nv is not None and np.isfinite(nv):
                ax.axvline(nv, color="k", lw=1.0, label=f"nominal {nv:.4g}")
        if x.size:
            ax.text(0.98, 0.85, f"p5 {np.percentile(x, 5):.4g}\np50 {np.percentile(x, 50):.4g}\np95 {np.percentile(x, 95):.4g}",
                    transform=ax.transAxes, ha="right", va="top", fontsize=8)
        ax.set_xlabel(label)
        ax.set_ylabel("samples")
        ax.grid(True, lw=0.4, alpha=0.6)
        ax.legend(fontsize=7, loc="upper left")
    fig.suptitle(title, fontsize=10)
    return fig


def _is_log(v: np.ndarray) -> bool:
    v = np.asarray(v, dtype=float)
    if v.size < 3 or np.any(v <= 0):
        return False
    r = v[1:] / v[:-1]
    return bool(np.allclose(r, r[0], rtol=1e-6) and abs(r[0] - 1) > 1e-9 and not np.allclose(np.diff(v), np.diff(v)[0], rtol=1e-6))


def sweep_maps(summary: pd.DataFrame, axes: list[dict], metrics: list[str], title: str):
    """One panel per metric: a heat map over the first two axes (values written in the
    cells), or lines over one axis; further axes are fixed at their first value."""
    metrics = [c for c in metrics if c in summary.columns]
    k = max(len(metrics), 1)
    ncol = min(k, 3)
    nrow = math.ceil(k / ncol)
    fig = figure(figsize=(5.2 * ncol, 4.3 * nrow))
    grid = fig.subplots(nrow, ncol, squeeze=False).ravel()
    df = summary.copy()
    for extra in axes[2:]:
        first = df[extra["column"]].iloc[0]
        df = df[df[extra["column"]] == first]
    for ax, col in zip(grid, metrics):
        if len(axes) >= 2:
            xa, ya = axes[1], axes[0]
            xs = sorted(df[xa["column"]].unique())
            ys = sorted(df[ya["column"]].unique())
            Z = np.full((len(ys), len(xs)), np.nan)
            for _, r in df.iterrows():
                v = r[col]
                Z[ys.index(r[ya["column"]]), xs.index(r[xa["column"]])] = float(v) if v == v else np.nan
            im = ax.imshow(Z, origin="lower", aspect="auto", cmap="viridis")
            ax.set_xticks(range(len(xs)), [f"{x:.3g}" for x in xs], rotation=45, fontsize=7)
            ax.set_yticks(range(len(ys)), [f"{y:.3g}" for y in ys], fontsize=7)
            for (yi, xi), v in np.ndenumerate(Z):
                if np.isfinite(v):
                    ax.text(xi, yi, f"{v:.3g}", ha="center", va="center", fontsize=6,
                            color="w" if v < np.nanmean(Z) else "k")
            fig.colorbar(im, ax=ax, shrink=0.85)
            ax.set_xlabel(xa["label"])
            ax.set_ylabel(ya["label"])
        else:
            xa = axes[0]
            d = df.sort_values(xa["column"])
            ax.plot(d[xa["column"]], d[col].astype(float), "o-", ms=4)
            if _is_log(d[xa["column"]].to_numpy()):
                ax.set_xscale("log")
            ax.set_xlabel(xa["label"])
            ax.grid(True, lw=0.4, alpha=0.6)
        ax.set_title(col, fontsize=9)
    for ax in grid[len(metrics):]:
        ax.set_visible(False)
    note = "" if len(axes) <= 2 else " (" + ", ".join(f"{a['label']} = {summary[a['column']].iloc[0]:.4g}" for a in axes[2:]) + ")"
    fig.suptitle(title + note, fontsize=10)
    return fig


# -- per kind: CSVs -> PNGs ------------------------------------------------------------------
def _limit_deg(study) -> float | None:
    v = getattr(study, "max_async", None)
    return v * 180 / math.pi if v is not None else None


def _T0(summary_row: dict) -> list[float]:
    out = []
    i = 1
    while f"T0_ccl{i}_N" in summary_row:
        out.append(float(summary_row[f"T0_ccl{i}_N"]))
        i += 1
    return out


def plot_ideal(folder: Path, study) -> list[str]:
    folder = Path(folder)
    curves = pd.read_csv(folder / "curves.csv")
    maxima = pd.read_csv(folder / "maxima.csv")
    n = len(maxima) + 1
    save(torque_curves(curves, maxima, f"{study.name}: ideal synchronous torque of each CCL, n = {n}"),
         folder / "torque_curves.png")
    return ["torque_curves.png"]


def _plot_history(folder: Path, study, title) -> list[str]:
    """history.png of a one-case study; ``title(summary_row)`` gives the caption."""
    folder = Path(folder)
    if not (folder / "history.csv").exists():
        return []
    row = pd.read_csv(folder / "summary.csv").iloc[0].to_dict()
    h = pd.read_csv(folder / "history.csv")
    extra = {k: pd.read_csv(folder / f"{f}.csv") for k, f in (("slack", "slack_intervals"), ("latches", "latches"))
             if (folder / f"{f}.csv").exists()}
    save(history_figure(h, _T0(row), _limit_deg(study), title(row), **extra), folder / "history.png")
    return ["history.png"]


def plot_simulate(folder: Path, study) -> list[str]:
    """history.png and deployment.gif (:mod:`ccl_opt.study.output.animation`)."""
    from ccl_opt.study.output.animation import deployment_gif

    return _plot_history(folder, study, lambda row: (
        f"{study.name}: flexible deployment, t_deploy = {row['t_deploy_s']:.3f} s, "
        f"max |ΔF| = {row['max_abs_dF_N']:.4g} N, max |async| = {row['max_abs_async_deg']:.3g}°")) \
        + deployment_gif(folder, f"{study.name}: flexible deployment")


def plot_size(folder: Path, study) -> list[str]:
    """history.png and deployment.gif of the sized design's re-simulation; for a robust
    design the histograms of its independent verification Monte Carlo."""
    from ccl_opt.study.output.animation import deployment_gif

    made = _plot_history(folder, study, lambda row: (
        f"{study.name}: the NLP's design re-simulated (status {row['status']}, "
        f"sum T0 = {row['sum_T0_N']:.4g} N)")) + deployment_gif(folder, f"{study.name}: sized design re-simulated")
    f = Path(folder) / "verification_mc.csv"
    if f.exists():  # a robust design: histograms of its independent verification Monte Carlo
        s = pd.read_csv(f)
        m = len(_cols(s, "max_abs_dF_ccl{i}_N"))
        for i in range(m):
            s[f"T0_ccl{i + 1}_N"] = s[f"T0_installed_ccl{i + 1}_N"]
        s["max_tension_N"] = np.max(np.stack([s[f"T0_installed_ccl{i + 1}_N"] + s[f"max_abs_dF_ccl{i + 1}_N"]
                                              for i in range(m)]), axis=0)
        s["max_abs_async_deg"] = np.max(np.stack([s[f"max_abs_async_ccl{i + 1}_deg"] for i in range(m)]), axis=0)
        save(mc_histograms(s, None, _limit_deg(study), f"{study.name}: the robust design over {len(s)} independent "
                           f"verification samples"), Path(folder) / "verification_histograms.png")
        made.append("verification_histograms.png")
    fa = Path(folder) / "attribution.csv"
    if fa.exists():
        save(attribution_figure(pd.read_csv(fa), f"{study.name}: which tolerance the near-failures come from"),
             Path(folder) / "attribution.png")
        made.append("attribution.png")
    return made


def attribution_figure(factors: pd.DataFrame, title: str):
    """Lift of every factor (:mod:`ccl_opt.sizing.attribution`), coloured by tolerance
    item, largest first; the line at 1 is a factor that does not matter."""
    f = factors.sort_values("lift", ascending=True)
    items = list(dict.fromkeys(factors["item"]))
    colour = {it: f"C{i}" for i, it in enumerate(items)}
    fig = figure(figsize=(7.5, 0.28 * len(f) + 1.6))
    ax = fig.subplots()
    ax.barh(np.arange(len(f)), f["lift"], color=[colour[i] for i in f["item"]])
    ax.set_yticks(np.arange(len(f)), [f"{a} ({s})" for a, s in zip(f["factor"], f["worst_side"])], fontsize=7)
    ax.axvline(1.0, color="k", lw=0.8, ls="--")
    ax.set_xlabel("lift: P(tail | factor in its worst decile) / P(tail)   (tail: 1 % of samples nearest a limit)")
    for it in items:
        ax.barh([], [], color=colour[it], label=it)
    ax.legend(fontsize=7, loc="lower right")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


def plot_montecarlo(folder: Path, study) -> list[str]:
    folder = Path(folder)
    samples = pd.read_csv(folder / "summary.csv")
    nominal = pd.read_csv(folder / "nominal.csv").iloc[0].to_dict() if (folder / "nominal.csv").exists() else None
    save(mc_histograms(samples, nominal, _limit_deg(study),
                       f"{study.name}: {len(samples)} samples ({study.distribution}, seed {study.seed})"),
         folder / "histograms.png")
    made = ["histograms.png"]
    for stem, what in (("nominal", "nominal design"), ("worst", "worst sample")):
        f = folder / f"{stem}_history.csv"
        if f.exists() and nominal is not None:
            row = nominal if stem == "nominal" else pd.read_csv(folder / "worst.csv").iloc[0].to_dict()
            save(history_figure(pd.read_csv(f), _T0(row), _limit_deg(study), f"{study.name}: {what}"),
                 folder / f"{stem}_history.png")
            made.append(f"{stem}_history.png")
    return made


DEFAULT_METRICS = {
    "simulate": ["max_tension_N", "max_abs_dF_N", "max_abs_async_deg", "min_slack_margin_N", "t_deploy_s"],
    "montecarlo": ["p_slack", "p_async_broken", "p_any_failure", "max_tension_N_p95", "max_abs_async_deg_p95"],
    "size": ["sum_T0_N", "min_async_margin_deg", "min_slack_margin_N", "iterations"],
    "ideal": ["tau_max_ccl1_Nm", "k_eq50_N_per_m"],
}


def plot_sweep(folder: Path, study) -> list[str]:
    folder = Path(folder)
    summary = pd.read_csv(folder / "summary.csv")
    meta = json.loads((folder / "sweep.json").read_text())
    axes = [a for a in meta["axes"] if a["column"] in summary.columns and pd.api.types.is_numeric_dtype(summary[a["column"]])]
    if not axes:
        return []
    metrics = study.metrics or DEFAULT_METRICS.get(study.study.kind, [])
    save(sweep_maps(summary, axes, metrics, f"{study.name}: {study.study.kind} over "
                    + " × ".join(a["label"] for a in axes[:2])), folder / "sweep_map.png")
    return ["sweep_map.png"]


def make_plots(folder: Path, study) -> list[str]:
    """Draw the PNGs of ``study``'s kind from the CSVs in ``folder``; names of the files."""
    kind = registry.lookup(study.kind)
    return kind.plotter(Path(folder), study) if kind is not None and kind.plotter is not None else []
