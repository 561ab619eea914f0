"""Runners of the design-study kinds (``ideal``, ``simulate``, ``size``, ``montecarlo``,
``sweep``), registered with their schema models and plotters in
:mod:`ccl_opt.study.registry`.

Every runner writes ``summary.csv`` (one row per case), the per-case CSVs, the PNGs
(:mod:`ccl_opt.study.output.plots`, drawn from those CSVs) and ``array.resolved.yaml``
(the array as built, SI, with how its cable values were obtained);
:func:`ccl_opt.study.execution.run.execute` adds ``study.resolved.yaml`` and ``meta.json`` and renames the folder into place. A
runner returns the criteria its study failed (exit code 1), never raises for a case
that failed (it is reported as such).

Many-case kinds (``montecarlo``, ``sweep``, ``paper_sizing``) hand their cases to
:func:`ccl_opt.study.execution.parallel.run_tasks`: a local process pool by default, a Dask cluster
with ``--scheduler`` or the study's ``execution.scheduler``.

Monte Carlo (:func:`mc_plan`): the nominal array is built once (``eq50``/``ideal``
cable values resolved on it: the design is fixed, the hardware varies), then every
sample multiplies each body's mass and inertia, each hinge spring (rate and residual
torque together), each CCL's stiffness and pretension by its own factor 1 + tol*z.
z is standard normal truncated at +-truncate_sigma (inverse CDF of a uniform) or
uniform in [-1, 1]. The uniforms come from ``numpy.random.default_rng(seed)`` as one
(samples x factors) array, row by row, factors in the order of :func:`factor_names`
(every factor is drawn even when its tolerance is 0), so sample i is the same for any
number of samples > i and any tolerances.
"""

from __future__ import annotations

import math
from contextlib import ExitStack
from typing import Any

import numpy as np
import pandas as pd

from ccl_opt.array import DEG, Array
from ccl_opt.sizing import tolerances as _tol
from ccl_opt.study.execution import cases as C
from ccl_opt.study.execution import interrupt
from ccl_opt.study.execution.parallel import Task, TaskFailure, run_tasks, study_executor
from ccl_opt.study.execution.progress import ignore, iteration_reporter
from ccl_opt.study.output.folders import ResultsFolder
from ccl_opt.study.output.plots import (
    DEFAULT_METRICS,
    make_plots,
    plot_ideal,
    plot_montecarlo,
    plot_simulate,
    plot_size,
    plot_sweep,
)
from ccl_opt.study.output.report import report_ideal, report_montecarlo, report_simulate, report_size, report_sweep
from ccl_opt.study.registry import register
from ccl_opt.study.schema.arrayspec import array_dict
from ccl_opt.study.schema.kinds import IdealStudy, MonteCarloStudy, SimulateStudy, SizeStudy, SweepStudy

#: Probabilities' confidence intervals: two-sided Clopper-Pearson at this level.
CONFIDENCE = 0.95
PERCENTILES = _tol.PERCENTILES
MC_METRICS = ("max_tension_N", "max_abs_dF_N", "max_abs_async_deg", "t_deploy_s", "min_slack_margin_N")


# -- helpers -------------------------------------------------------------------------------
def execution_options(study, rf: ResultsFolder) -> dict:
    """scheduler / workers / chunk_size: the command line's over the study's."""
    ex = getattr(study, "execution", None)
    opt = getattr(rf, "options", {}) or {}
    return {
        "scheduler": opt.get("scheduler") or (ex.scheduler if ex else None),
        "workers": opt.get("workers") or (ex.workers if ex else None),
        "chunk_size": ex.chunk_size if ex else None,
        "progress": opt.get("progress"),
        "checkpoint": opt.get("checkpoint"),
    }


def checkpoint_stage(ex: dict, name: str = "cases"):
    """The checkpoint hook of one run_tasks call (None when the run has no checkpoint)."""
    ck = ex.get("checkpoint")
    return ck.stage(name) if ck is not None else None


def _sim_arg(case, array: Any, history_rows) -> dict:
    return dict(array=array, dt_s=case.dt, scheme=case.scheme, rtol=case.rtol, t_max_s=case.t_max, max_async_rad=case.max_async,
                allowable_load_N=case.allowable_load, history_rows=history_rows, cable_law=case.cable_law, stop=case.stop)


def _write_frames(rf: ResultsFolder, prefix: str, frames: dict) -> list[str]:
    out = []
    for name, df in frames.items():
        if df is None:
            continue
        rf.write_csv(f"{prefix}{name}.csv", df)
        out.append(f"{prefix}{name}.csv")
    return out


def _write_array(rf: ResultsFolder, array: Array, notes: dict, name: str = "array.resolved.yaml") -> None:
    rf.write_yaml(name, {"units": "SI; keys carry the unit (stowed_angle_deg repeats stowed_angle_rad for the reader)", "array": array_dict(array),
                         "cable_values": notes or "as given"})


def _failure_row(f: TaskFailure) -> dict:
    return {"error": f.line()}


def _deployment_failures(row: dict, criteria, case) -> list[str]:
    out = []
    if "latch" in criteria and not row["latched"]:
        out.append(f"latch: theta_1 did not reach 0 within t_max = {case.t_max:g} s; expected a latched deployment")
    if "async" in criteria and row["async_broken"]:
        out.append(f"async: max |async| = {row['max_abs_async_deg']:.4g} deg at CCL-{row['worst_async_ccl']}; "
                   f"expected <= {case.max_async / DEG:g} deg")
    if "slack" in criteria and row["slack"]:
        bad = [i for i in range(1, row["n"]) if row[f"slack_ccl{i}"]]
        out.append("slack: " + ", ".join(f"CCL-{i} max |dF| = {row[f'max_abs_dF_ccl{i}_N']:.4g} N > T0 = "
                                          f"{row[f'T0_ccl{i}_N']:.4g} N" for i in bad) + "; expected |dF_i| <= T0_i")
    if "load" in criteria and row.get("load_broken"):
        out.append(f"load: max tension {row['max_tension_N']:.4g} N; expected <= allowable load "
                   f"{case.allowable_load:.4g} N")
    return out


# -- ideal ---------------------------------------------------------------------------------
def _ideal_arg(case, array) -> dict:
    return dict(array=array, theta1_points=case.theta1_points, max_async_rad=case.max_async)


@register(IdealStudy, plotter=plot_ideal, reporter=report_ideal)
def run_ideal(study, rf: ResultsFolder) -> list[str]:
    """summary.csv (one row), maxima.csv (per CCL: exact and cubic maxima), curves.csv,
    torque_curves.png, array.resolved.yaml. No criteria."""
    res = C.ideal_case(_ideal_arg(study, study.array))
    rf.write_csv("summary.csv", pd.DataFrame([res["row"]]))
    _write_frames(rf, "", res["frames"])
    _write_array(rf, res["array"], res["notes"])
    make_plots(rf.tmp, study)
    rf.meta["summary"] = {k: v for k, v in res["row"].items() if k.startswith(("tau_max", "k_eq50"))}
    rf.meta["timing"] = {"case_s": res["wall_s"]}
    return []


# -- simulate ------------------------------------------------------------------------------
@register(SimulateStudy, plotter=plot_simulate, reporter=report_simulate)
def run_simulate(study, rf: ResultsFolder) -> list[str]:
    """summary.csv (one row, see :mod:`ccl_opt.study.execution.cases`), history.csv, slack_intervals.csv,
    history.png, array.resolved.yaml. Criteria: ``criteria`` of the study."""
    res = C.simulate_case(_sim_arg(study, study.array, study.history_rows))
    row = res["row"]
    rf.write_csv("summary.csv", pd.DataFrame([row]))
    _write_frames(rf, "", res["frames"])
    _write_array(rf, res["array"], res["notes"])
    make_plots(rf.tmp, study)
    rf.meta["summary"] = {k: row[k] for k in ("latched", "t_deploy_s", "max_tension_N", "max_abs_dF_N",
                                             "max_abs_async_deg", "slack", "async_broken")}
    rf.meta["timing"] = {"case_s": res["wall_s"]}
    return _deployment_failures(row, study.criteria, study)


# -- size ----------------------------------------------------------------------------------
def _size_arg(case, array) -> dict:
    # progress=ignore: a Python callback per IPOPT iteration lets a signal through at once
    return dict(array=array, max_async_deg=case.max_async / DEG, options={**case.sizing_options(), **case.robust_options(), "workers": case.worker_count(),
                                                                                  "progress": ignore},
                history_rows=case.history_rows)


def size_failures(row: dict, label: str = "") -> list[str]:
    pre = f"{label}: " if label else ""
    # a design that verified (robust: and was accepted) passes whatever its last solve's status
    # (a robust round that kept its feasible lifted start, a nominal start that needed no round)
    if row["status"] not in ("Solve_Succeeded", "Solved_To_Acceptable_Level") and not row.get("success"):
        if not row.get("iterations") and isinstance(row.get("failure"), str) and row["failure"]:
            return [f"{pre}{row['failure']}"]  # refused before any solve (no start meets the limit)
        return [f"{pre}IPOPT returned {row['status']} after {row['iterations']} iterations; expected a solved NLP "
                "(see active.csv for the most violated constraints)"]
    if not row["success"]:
        why = row.get("verification_error") or (
            f"min async margin {row.get('min_async_margin_deg', math.nan):.3g} deg, min slack margin "
            f"{row.get('min_slack_margin_N', math.nan):.3g} N")
        if row.get("worst_case") and not row.get("worst_case_holds"):
            return [f"{pre}the worst-case design does not hold: the adversarial search's best violation is "
                    f"{row['worst_case_best_violation']:.4f} ({row['worst_case_best_violation_constraint']}; expected "
                    f"<= 1), the check found {row['worst_case_check_failures']} failing samples of "
                    f"{row['worst_case_check_samples']} and {row['worst_case_check_axis_failures']} failing axis "
                    "extremes (expected 0)"]
        if row.get("robust") and not row.get("accepted"):
            return [f"{pre}the robust design is not accepted: P(any failure) <= {row['p_any_upper95']:.3%} (one-sided "
                    f"95 %, {row['any_count']} failures in {row['verification_samples']} independent samples, most "
                    f"often {row['most_frequent_failure']}); expected <= {row['max_failure_probability']:.3%}"]
        return [f"{pre}the design does not pass the re-simulation ({why}); expected every margin >= 0"]
    return []


@register(SizeStudy, plotter=plot_size, reporter=report_size)
def run_size(study, rf: ResultsFolder) -> list[str]:
    """summary.csv (one row: status, iterations, design, margins), design.csv,
    verification.csv, active.csv, warm_start.csv, history.csv, history.png,
    array.resolved.yaml (the sized array). Criterion: IPOPT solved and the re-simulation
    meets every constraint."""
    arg = _size_arg(study, study.array)
    ex = execution_options(study, rf)
    reporter = iteration_reporter(study.name, ex["progress"])
    if ex["progress"] is not False:  # the run's expected duration, before it starts
        from ccl_opt.study.estimate import describe
        from ccl_opt.study.execution.progress import log

        est = describe(study)
        if est:
            log(f"{study.name}: {est}")
    arg["options"] = {**arg["options"], "progress": reporter}
    if study.tolerances is not None and ex["checkpoint"] is not None:  # robust sizing's Monte Carlos resume
        arg["options"]["checkpoint"] = ex["checkpoint"].stage
    with ExitStack() as stack:
        if study.tolerances is not None and ex["scheduler"] is not None:  # robust sizing's Monte Carlos there
            arg["options"]["map"] = stack.enter_context(study_executor(ex["scheduler"])).map
        try:
            res = C.size_case(arg)
        finally:
            getattr(reporter, "close", lambda: None)()
    interrupt.check()  # a signal that stopped IPOPT (User_Requested_Stop): stop here, write nothing
    row = res["row"]
    rf.write_csv("summary.csv", pd.DataFrame([row]))
    _write_frames(rf, "", res["frames"])
    _write_array(rf, res["array"], res["notes"])
    make_plots(rf.tmp, study)
    rf.meta["summary"] = {k: row[k] for k in ("status", "success", "iterations", "sum_T0_N", "ipopt_wall_s", "size_wall_s")}
    rf.meta["timing"] = {"case_s": res["wall_s"]}
    return size_failures(row)


# -- montecarlo ----------------------------------------------------------------------------
# factor_names, mc_factors, perturb and clopper_pearson delegate to the one tolerance
# model of ccl_opt.tolerances (shared with robust sizing)
factor_names = _tol.factor_names
perturb = _tol.perturb


def mc_factors(case, n: int) -> pd.DataFrame:
    """(samples x factors) multiplicative factors, see :mod:`ccl_opt.tolerances`."""
    return _tol.sample_factors(case.tolerance_model(), n, case.samples, case.seed)


def mc_plan(case) -> dict:
    """Nominal array, factors and the tasks (nominal first, then the samples)."""
    nominal, notes = case.nominal()
    factors = mc_factors(case, nominal.n)
    # deployment_case: simulate_case's row without history; a worker runs a chunk of them
    # together through the ensemble engine (ccl_opt.simulation.ensemble), the same rows to rounding
    tasks = [Task(C.deployment_case, _sim_arg(case, nominal, 0))]
    for f in factors.to_dict("records"):
        tasks.append(Task(C.deployment_case, _sim_arg(case, perturb(nominal, f), 0)))
    return {"nominal": nominal, "notes": notes, "factors": factors, "tasks": tasks}


def clopper_pearson(k: int, n: int, level: float = CONFIDENCE) -> tuple[float, float]:
    """Exact two-sided confidence interval of a binomial proportion k/n."""
    return _tol.clopper_pearson(k, n, level)


def mc_samples_frame(factors: pd.DataFrame, results: list) -> pd.DataFrame:
    rows = []
    for j, res in enumerate(results):
        base = {"sample": j + 1}
        if isinstance(res, TaskFailure):
            base.update(_failure_row(res))
        else:
            base.update(res["row"])
            base["error"] = ""
        rows.append(base)
    df = pd.DataFrame(rows)
    return pd.concat([df[["sample"]], factors.reset_index(drop=True), df.drop(columns=["sample"])], axis=1)


def mc_statistics(samples: pd.DataFrame, has_load: bool) -> tuple[pd.DataFrame, pd.DataFrame, dict]:
    """(statistics per metric, probabilities with Clopper-Pearson intervals, flat dict)."""
    N = len(samples)
    ok = samples["error"].fillna("") == "" if "error" in samples else pd.Series(True, index=samples.index)
    good = samples[ok]
    stats, flat = [], {"samples": N, "errors": int((~ok).sum())}
    per_ccl = sorted(c for c in samples.columns if c.startswith(("max_abs_dF_ccl", "max_abs_async_ccl", "max_tension_ccl")))
    for col in list(MC_METRICS) + per_ccl:
        if col not in good:
            continue
        q = _tol.quantiles(good[col].astype(float).to_numpy(), PERCENTILES)
        if q is None:
            continue
        d = {"metric": col, **q}
        stats.append(d)
        if col in MC_METRICS:
            for key in ("mean", "std", "p5", "p50", "p95", "max"):
                flat[f"{col}_{key}"] = d[key]

    def flag(col):
        return samples[col].fillna(False).astype(bool) & ok if col in samples else pd.Series(False, index=samples.index)

    events = {"slack": flag("slack"), "async_broken": flag("async_broken"), "not_latched": ~flag("latched") & ok,
              "error": ~ok}
    if has_load:
        events["load_broken"] = flag("load_broken")
    anyf = np.logical_or.reduce([v.to_numpy() for v in events.values()])
    events["any_failure"] = pd.Series(anyf, index=samples.index)
    probs = []
    for name, ev in events.items():
        pr = _tol.probability(int(ev.sum()), N, CONFIDENCE)
        lo, hi = pr["ci95"]
        probs.append({"event": name, "count": pr["count"], "samples": N, "probability": pr["p"],
                      f"ci{int(CONFIDENCE * 100)}_low": lo, f"ci{int(CONFIDENCE * 100)}_high": hi})
        flat[f"p_{name}"] = pr["p"]
        flat[f"p_{name}_ci_high"] = hi
    return pd.DataFrame(stats), pd.DataFrame(probs), flat


def _worst(samples: pd.DataFrame, limit_deg: float) -> int | None:
    """Index of the sample closest to (or furthest beyond) a limit: the largest of
    max|async|/limit and max_i max|dF_i|/T0_i."""
    ok = samples["error"].fillna("") == ""
    if not ok.any():
        return None
    m = len([c for c in samples.columns if c.startswith("max_abs_dF_ccl")])
    ratio = np.max(np.stack([samples[f"max_abs_dF_ccl{i + 1}_N"] / samples[f"T0_ccl{i + 1}_N"] for i in range(m)]), axis=0)
    score = np.maximum(samples["max_abs_async_deg"].to_numpy(dtype=float) / limit_deg, ratio)
    score = np.where(ok.to_numpy(), score, -np.inf)
    return int(np.argmax(score))


def _mc_failures(case, probs: pd.DataFrame, flat: dict) -> list[str]:
    out = []
    if flat["errors"]:
        out.append(f"{flat['errors']} of {flat['samples']} samples could not be simulated (see the 'error' column); "
                   "expected every sample to run")
    lim = case.max_failure_probability
    if lim is not None and flat["p_any_failure"] > lim:
        p = probs.set_index("event")
        parts = ", ".join(f"{e} {p.loc[e, 'probability']:.4g}" for e in p.index if e != "any_failure" and p.loc[e, "count"])
        out.append(f"probability of a failure {flat['p_any_failure']:.4g} ({parts}); expected <= {lim:g}")
    return out


@register(MonteCarloStudy, plotter=plot_montecarlo, reporter=report_montecarlo)
def run_montecarlo(study, rf: ResultsFolder) -> list[str]:
    """summary.csv (one row per sample: its factors and results), nominal.csv,
    statistics.csv, probabilities.csv, nominal_history.csv, worst.csv and
    worst_history.csv (the sample nearest a limit, rerun with its history),
    histograms.png, *_history.png, array.resolved.yaml (the nominal array).
    Criteria: every sample ran; ``max_failure_probability`` if given."""
    import time

    ex = execution_options(study, rf)
    plan = mc_plan(study)
    t0 = time.perf_counter()
    results, info = run_tasks(plan["tasks"], scheduler=ex["scheduler"], workers=ex["workers"],
                              chunk_size=ex["chunk_size"], desc=f"{study.name}: samples", progress=ex["progress"],
                              checkpoint=checkpoint_stage(ex, "samples"))
    wall = time.perf_counter() - t0
    nominal_res, sample_res = results[0], results[1:]
    samples = mc_samples_frame(plan["factors"], sample_res)
    rf.write_csv("summary.csv", samples)
    if isinstance(nominal_res, TaskFailure):
        raise RuntimeError(f"the nominal design could not be simulated: {nominal_res.line()}")
    rf.write_csv("nominal.csv", pd.DataFrame([nominal_res["row"]]))
    stats, probs, flat = mc_statistics(samples, study.allowable_load is not None)
    rf.write_csv("statistics.csv", stats)
    rf.write_csv("probabilities.csv", probs)
    if study.history_rows != 0:
        nom = C.simulate_case(_sim_arg(study, plan["nominal"], study.history_rows))
        rf.write_csv("nominal_history.csv", nom["frames"]["history"])
        w = _worst(samples, study.max_async / DEG)
        if w is not None:
            arr_w = perturb(plan["nominal"], plan["factors"].iloc[w].to_dict())
            worst = C.simulate_case(_sim_arg(study, arr_w, study.history_rows))
            rf.write_csv("worst.csv", pd.DataFrame([{"sample": w + 1, **worst["row"]}]))
            rf.write_csv("worst_history.csv", worst["frames"]["history"])
    _write_array(rf, plan["nominal"], plan["notes"])
    make_plots(rf.tmp, study)
    rf.meta["summary"] = flat
    rf.meta["execution"] = info
    if study.design is not None:  # where the nominal design came from, and what the study added to it
        rf.meta["design"] = plan["notes"]
    rf.meta["timing"] = {"samples_s": wall, "cases_per_s": len(plan["tasks"]) / wall if wall > 0 else None}
    rf.meta["sampling"] = {"seed": study.seed, "distribution": study.distribution, "truncate_sigma": study.truncate_sigma,
                           "factor_order": list(plan["factors"].columns),
                           "rule": "factor = 1 + tolerance * z; z from numpy default_rng(seed).random((samples, factors)) "
                                   "by inverse CDF (normal, truncated) or 2u - 1 (uniform)"}
    return _mc_failures(study, probs, flat)


# -- sweep ---------------------------------------------------------------------------------
def _axis_columns(sweep, cases: list[dict]) -> tuple[list[dict], list[dict]]:
    """Per case, {column: value} of every axis; and the axes' descriptions for the plots.

    A quantity axis gives the value as written (column ``<path>``) and its value in the
    column's unit (``<path>_<unit>``, e.g. ``array.cable.stiffness_N_per_m``); a
    dimensionless axis gives the validated number (``<path>``, plus ``<path>_as_written``
    where some were written in percent); anything else the value as written."""
    from ccl_opt.study.schema.kinds import get_path
    from ccl_opt.study.schema.units import KINDS, kind_of

    rows = [dict() for _ in cases]
    axes = []

    def is_num(v):
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    for k, a in enumerate(sweep.axes):
        written = [c["values"][k] for c in cases]
        model = [get_path(c["study"], a.path) for c in cases]
        kinds = {kind_of(v) for v in written if isinstance(v, str)}
        kind = kinds.pop() if len(kinds) == 1 and all(isinstance(v, str) for v in written) else None
        if kind is not None and all(is_num(v) for v in model):
            kd = KINDS[kind]
            col = f"{a.path}_{kd.suffix}"
            for r, w, v in zip(rows, written, model):
                r[a.path] = w
                r[col] = float(v) * kd.suffix_scale
            axes.append({"path": a.path, "column": col, "label": a.label or f"{a.path} ({kd.suffix.replace('_per_', '/')})"})
        elif all(is_num(v) for v in model):
            for r, w, v in zip(rows, written, model):
                r[a.path] = float(v)
                if not all(is_num(x) for x in written):
                    r[f"{a.path}_as_written"] = str(w)
            axes.append({"path": a.path, "column": a.path, "label": a.label or a.path})
        else:
            for r, w in zip(rows, written):
                r[a.path] = w if is_num(w) else str(w)
            axes.append({"path": a.path, "column": a.path, "label": a.label or a.path})
    return rows, axes


def _case_tasks(case) -> tuple[list[Task], Any]:
    """Tasks of one sweep point and what the aggregation needs."""
    if case.kind == "simulate":
        return [Task(C.simulate_case, _sim_arg(case, case.array, case.history_rows))], None
    if case.kind == "ideal":
        return [Task(C.ideal_case, _ideal_arg(case, case.array))], None
    if case.kind == "size":
        return [Task(C.size_case, _size_arg(case, case.array))], None
    plan = mc_plan(case)
    return plan["tasks"], plan


@register(SweepStudy, plotter=plot_sweep, reporter=report_sweep)
def run_sweep(study, rf: ResultsFolder) -> list[str]:
    """summary.csv (one row per point: case, the axis values, the point's results; for a
    Monte Carlo point its statistics and probabilities), cases/case_NNNN/*.csv (per-point
    histories and tables), sweep_map.png, sweep.json (the axes). Criteria: those of the
    inner kind, per point."""
    import time

    from ccl_opt.study.schema.loader import sweep_cases

    ex = execution_options(study, rf)
    points = sweep_cases(study)
    tasks, spans, plans = [], [], []
    for p in points:
        ts, plan = _case_tasks(p["study"])
        spans.append((len(tasks), len(tasks) + len(ts)))
        tasks.extend(ts)
        plans.append(plan)
    t0 = time.perf_counter()
    results, info = run_tasks(tasks, scheduler=ex["scheduler"], workers=ex["workers"], chunk_size=ex["chunk_size"],
                              desc=f"{study.name}: cases", progress=ex["progress"],
                              checkpoint=checkpoint_stage(ex, "cases"))
    wall = time.perf_counter() - t0
    axis_rows, axes = _axis_columns(study, points)
    rows, failures = [], []
    kind = study.study.kind
    for j, (p, (a, b), plan, arow) in enumerate(zip(points, spans, plans, axis_rows)):
        cid = f"case_{j + 1:04d}"
        row = {"case": j + 1, "case_id": cid, **arow}
        res = results[a:b]
        label = f"{cid} (" + ", ".join(f"{ax.path} = {v}" for ax, v in zip(study.axes, p["values"])) + ")"
        if kind == "montecarlo":
            nominal, samples_res = res[0], res[1:]
            samples = mc_samples_frame(plan["factors"], samples_res)
            stats, probs, flat = mc_statistics(samples, p["study"].allowable_load is not None)
            rf.write_csv(f"cases/{cid}/samples.csv", samples)
            rf.write_csv(f"cases/{cid}/statistics.csv", stats)
            rf.write_csv(f"cases/{cid}/probabilities.csv", probs)
            row.update(flat)
            if not isinstance(nominal, TaskFailure):
                row.update({f"nominal_{k}": v for k, v in nominal["row"].items() if k in MC_METRICS})
            failures += [f"{label}: {f}" for f in _mc_failures(p["study"], probs, flat)]
        else:
            r0 = res[0]
            if isinstance(r0, TaskFailure):
                row.update(_failure_row(r0))
                failures.append(f"{label}: {r0.line()}")
            else:
                row.update(r0["row"])
                row["error"] = ""
                _write_frames(rf, f"cases/{cid}/", r0["frames"])
                if kind == "simulate":
                    failures += [f"{label}: {f}" for f in _deployment_failures(r0["row"], p["study"].criteria, p["study"])]
                elif kind == "size":
                    failures += size_failures(r0["row"], label)
        rows.append(row)
    summary = pd.DataFrame(rows)
    rf.write_csv("summary.csv", summary)
    rf.write_json("sweep.json", {"kind": kind, "mode": study.mode, "axes": axes, "cases": len(points),
                                 "metrics": study.metrics or DEFAULT_METRICS.get(kind, [])})
    make_plots(rf.tmp, study)
    rf.meta["summary"] = {"cases": len(points), "tasks": len(tasks), "failed_criteria": len(failures)}
    rf.meta["execution"] = info
    rf.meta["timing"] = {"cases_s": wall, "tasks_per_s": len(tasks) / wall if wall > 0 else None}
    return failures
