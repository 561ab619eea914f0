"""The unit computations of the design studies, run by :mod:`ccl_opt.study.execution.parallel` in worker
processes: one function per kind of case, each a deterministic function of its argument
(a dict of SI values and an :class:`~ccl_opt.array.Array` or an array spec), returning
``{"row": {...}, "frames": {name: DataFrame}, "wall_s": float}``.

``row`` is the case's line of summary.csv: measured quantities only, no wall times (so
that two runs of a study give identical rows); the wall time is returned beside it.
Column names carry their units (``max_abs_dF_ccl2_N``, ``max_abs_async_deg``).

Row of a deployment (:func:`deployment_row`), per CCL i and overall:

* ``max_abs_dF_ccl{i}_N`` / ``max_abs_dF_N`` — largest tension change |dF_i| (Eq. 29);
* ``max_tension_ccl{i}_N`` / ``max_tension_N`` — the taut strand's peak tension
  T0_i + max |dF_i|;
* ``max_abs_async_ccl{i}_deg`` / ``max_abs_async_deg`` — largest asynchronous angle;
* ``slack_margin_ccl{i}_N`` — T0_i - max |dF_i| (< 0: a strand goes slack); ``slack``;
* ``async_margin_deg`` — the limit minus the largest |async|; ``async_broken``;
* ``load_margin_N``, ``load_broken`` — allowable load minus the largest tension;
* ``t_deploy_s``, ``latched``, ``energy_rel_error``, ``dt_s``, ``n_steps``;
* the design: ``k_ccl{i}_N_per_m``, ``T0_ccl{i}_N``, ``radius_a_ccl{i}_m``, ``radius_b_ccl{i}_m``.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import pandas as pd

from ccl_opt.array import DEG, Array


def as_array(spec_or_array: Any) -> tuple[Array, dict]:
    """(Array, notes): an Array as it is, or an array spec built (its cable resolved)."""
    if isinstance(spec_or_array, Array):
        return spec_or_array, {}
    return spec_or_array.build()


def decimate(df: pd.DataFrame, max_rows: int | None) -> pd.DataFrame | None:
    """Every k-th row and the last one, at most ``max_rows`` rows; None for 0 rows,
    the frame itself for ``max_rows`` None."""
    if max_rows is None:
        return df
    if max_rows == 0:
        return None
    N = len(df)
    if N <= max_rows:
        return df
    stride = math.ceil((N - 1) / max(max_rows - 1, 1))
    keep = np.r_[np.arange(0, N - 1, stride), N - 1]
    return df.iloc[keep].reset_index(drop=True)


def design_columns(array: Array) -> dict:
    out = {"n": array.n}
    for i, c in enumerate(array.ccls):
        out[f"k_ccl{i + 1}_N_per_m"] = c.stiffness_N_per_m
        out[f"T0_ccl{i + 1}_N"] = c.pretension_N
        out[f"radius_a_ccl{i + 1}_m"] = c.radius_a_m
        out[f"radius_b_ccl{i + 1}_m"] = c.radius_b_m
    return out


def deployment_row(array: Array, dep, max_async_rad: float, allowable_load_N: float | None) -> dict:
    """The summary row of a deployment (see the module docstring)."""
    s = dep.row()
    m = array.n - 1
    lim = max_async_rad / DEG
    row: dict = {"latched": bool(s["latched"]), "t_deploy_s": float(s["t_deploy_s"])}
    dF = [float(s[f"max_abs_dF_ccl{i + 1}_N"]) for i in range(m)]
    T0 = [c.pretension_N for c in array.ccls]
    asy = [float(s[f"max_abs_async_ccl{i + 1}_deg"]) for i in range(m)]
    tens = [t + f for t, f in zip(T0, dF)]
    row["max_abs_dF_N"] = max(dF)
    row["max_tension_N"] = max(tens)
    row["max_abs_async_deg"] = max(asy)
    row["worst_async_ccl"] = int(np.argmax(asy)) + 1
    row["async_margin_deg"] = lim - max(asy)
    row["async_broken"] = bool(max(asy) > lim)
    row["min_slack_margin_N"] = min(t - f for t, f in zip(T0, dF))
    row["slack"] = bool(s["slack"])
    if allowable_load_N is not None:
        row["load_margin_N"] = allowable_load_N - max(tens)
        row["load_broken"] = bool(max(tens) > allowable_load_N)
    for i in range(m):
        j = i + 1
        row[f"max_abs_dF_ccl{j}_N"] = dF[i]
        row[f"max_tension_ccl{j}_N"] = tens[i]
        row[f"max_abs_async_ccl{j}_deg"] = asy[i]
        row[f"max_abs_tau_ccl{j}_Nm"] = float(s[f"max_abs_tau_ccl{j}_Nm"])
        row[f"t_max_dF_ccl{j}_s"] = float(s[f"t_max_dF_ccl{j}_s"])
        row[f"slack_margin_ccl{j}_N"] = T0[i] - dF[i]
        row[f"slack_ccl{j}"] = bool(s[f"slack_ccl{j}"])
    row["T_latch_J"] = float(s["T_latch_J"])
    # strand law, slack, friction, motorization and latch-up columns
    row["cable_law"] = s.get("cable_law", "linear")
    row["stop"] = s.get("stop", "latch1")
    for i in range(m):
        j = i + 1
        row[f"max_strand_tension_ccl{j}_N"] = float(s.get(f"max_tension_ccl{j}_N", float("nan")))
        row[f"slack_time_ccl{j}_s"] = float(s.get(f"slack_time_ccl{j}_s", 0.0))
        row[f"max_abs_async_slack_ccl{j}_deg"] = float(s.get(f"max_abs_async_slack_ccl{j}_deg", float("nan")))
        row[f"peak_tension_retaut_ccl{j}_N"] = float(s.get(f"peak_tension_retaut_ccl{j}_N", float("nan")))
    row["max_strand_tension_N"] = max(row[f"max_strand_tension_ccl{i + 1}_N"] for i in range(m))
    row["W_friction_J"] = float(s.get("W_friction_J", 0.0))
    row["mos_sim_min"] = float(s.get("mos_sim_min", float("inf")))
    for i in range(array.n):
        j = i + 1
        row[f"mos_sim_hinge{j}"] = float(s.get(f"mos_sim_hinge{j}", float("inf")))
        for q in ("t_latch_hinge{}_s", "latch_speed_hinge{}_rad_s", "peak_latch_torque_hinge{}_Nm",
                  "peak_tension_latchup_hinge{}_N", "latch_impulse_hinge{}_Nms"):
            row[q.format(j)] = float(s.get(q.format(j), float("nan")))
    row["settled"] = bool(s.get("settled", False))
    row["t_end_s"] = float(s.get("t_end_s", s["t_deploy_s"]))
    row["energy_rel_error"] = float(s["energy_rel_error"])
    row["dt_s"] = float(s["dt_s"])
    row["n_steps"] = int(s["n_steps"])
    row.update(design_columns(array))
    return row


def simulate_case(arg: dict) -> dict:
    """One flexible deployment. ``arg``: array (Array or spec), dt_s, scheme, rtol, t_max_s,
    max_async_rad, allowable_load_N, history_rows (None: all; 0: no history)."""
    from ccl_opt.simulation import simulate

    t0 = time.perf_counter()
    array, notes = as_array(arg["array"])
    dep = simulate(array, dt_s=arg.get("dt_s"), scheme=arg.get("scheme"), t_max_s=arg.get("t_max_s", 600.0),
                   cable_law=arg.get("cable_law", "tension_only"), stop=arg.get("stop", "latch1"),
                   **({"rtol": arg["rtol"]} if arg.get("rtol") is not None else {}))
    row = deployment_row(array, dep, arg["max_async_rad"], arg.get("allowable_load_N"))
    frames = {}
    keep = arg.get("history_rows", 0)
    hist = decimate(dep.history, keep) if keep != 0 else None  # no history built for a summary-only case
    if hist is not None:
        frames["history"] = hist
        frames["slack_intervals"] = dep.slack_intervals
        if len(dep.latches):
            frames["latches"] = dep.latches
    return {"row": row, "frames": frames, "wall_s": time.perf_counter() - t0, "array": array, "notes": notes}


class _Row:
    """A summary row in the place of a Deployment (what :func:`deployment_row` reads)."""

    def __init__(self, s: dict):
        self._s = s

    def row(self) -> dict:
        return self._s


def deployment_case(arg: dict) -> dict:
    """One deployment's summary row, no history (a Monte Carlo sample): the row of
    :func:`simulate_case`, ``frames`` empty. Consecutive cases of one chunk are run
    together by :func:`deployment_batch` (the ``batch`` attribute, see
    :func:`ccl_opt.study.execution.parallel._run_chunk`)."""
    res = simulate_case({**arg, "history_rows": 0})
    return {"row": res["row"], "frames": {}, "wall_s": res["wall_s"]}


def _batchable(arg: dict) -> bool:
    return (arg.get("dt_s") is None and arg.get("stop", "latch1") == "latch1"
            and arg.get("cable_law", "tension_only") in ("linear", "tension_only")
            and arg.get("scheme") in (None, "rk6") and isinstance(arg.get("array"), Array))


def deployment_batch(args: list) -> list:
    """:func:`deployment_case` of many cases at once: the cases that
    :func:`ccl_opt.simulation.ensemble.simulate_rows` decides (accuracy-driven step, latch of
    hinge 1, linear or tension-only law, its hand-back rule, see that module) get their
    rows from it, in groups of one n, latch-stop layout and settings; the others get
    None and are run one by one by :func:`deployment_case` (the caller's job)."""
    from ccl_opt.simulation.ensemble import simulate_rows

    out: list = [None] * len(args)
    groups: dict = {}
    for j, a in enumerate(args):
        if _batchable(a):
            arr = a["array"]
            key = (arr.n, tuple(h.has_latch for h in arr.hinges), a.get("cable_law", "tension_only"),
                   a.get("rtol"), float(a.get("t_max_s", 600.0)))
            groups.setdefault(key, []).append(j)
    for (n, _, law, rtol, t_max), idx in groups.items():
        t0 = time.perf_counter()
        kw = {"rtol": rtol} if rtol is not None else {}
        rows = simulate_rows([args[j]["array"] for j in idx], cable_law=law, t_max_s=t_max, **kw)
        share = (time.perf_counter() - t0) / len(idx)
        for j, s in zip(idx, rows):
            if s is not None:
                a = args[j]
                row = deployment_row(a["array"], _Row(s), a["max_async_rad"], a.get("allowable_load_N"))
                out[j] = {"row": row, "frames": {}, "wall_s": share}
    return out


deployment_case.batch = deployment_batch


def ideal_case(arg: dict) -> dict:
    """The ideal analysis: curves, exact and cubic maxima per CCL, Eq. 50's k.
    ``arg``: array, theta1_points, max_async_rad."""
    from ccl_opt.ideal import eq50_stiffness, ideal_sync_torques, max_sync_torque

    t0 = time.perf_counter()
    array, notes = as_array(arg["array"])
    th0 = array.stowed_angles_rad[0] / DEG
    curves = ideal_sync_torques(array, np.linspace(th0, 0.0, arg["theta1_points"]))
    ex = max_sync_torque(array, "exact")
    cu = max_sync_torque(array, "cubic")
    c1 = array.ccls[0]
    lim_deg = arg["max_async_rad"] / DEG
    row: dict = {"n": array.n, "max_async_design_deg": lim_deg,
                 "k_eq50_N_per_m": eq50_stiffness(float(ex.tau_max_Nm.iloc[0]), c1.radius_a_m, c1.radius_b_m, lim_deg),
                 "k_eq50_cubic_N_per_m": eq50_stiffness(float(cu.tau_max_Nm.iloc[0]), c1.radius_a_m, c1.radius_b_m, lim_deg)}
    maxima = []
    for i, c in enumerate(array.ccls):
        j = i + 1
        te, tc = float(ex.tau_max_Nm.iloc[i]), float(cu.tau_max_Nm.iloc[i])
        row[f"tau_max_ccl{j}_Nm"] = te
        row[f"theta1_at_max_ccl{j}_deg"] = float(ex.theta1_deg.iloc[i])
        row[f"tau_max_cubic_ccl{j}_Nm"] = tc
        row[f"max_abs_dF_ideal_ccl{j}_N"] = abs(te) / (2 * c.radius_a_m)
        row[f"interior_ccl{j}"] = bool(ex.interior.iloc[i])
        maxima.append({"ccl": j, "tau_exact_Nm": te, "theta1_exact_deg": float(ex.theta1_deg.iloc[i]),
                       "dtau_dtheta1_exact_Nm_per_rad": float(ex.dtau_dtheta1_Nm_per_rad.iloc[i]),
                       "interior": bool(ex.interior.iloc[i]),
                       "tau_cubic_Nm": tc, "theta1_cubic_deg": float(cu.theta1_deg.iloc[i]),
                       "dev_tau_cubic_vs_exact_pct": 100 * (tc - te) / te if te else math.nan,
                       "radius_a_m": c.radius_a_m, "max_abs_dF_ideal_N": abs(te) / (2 * c.radius_a_m),
                       "eq50_async_at_k_eq50_deg": abs(te) / (2 * c.radius_a_m * c.radius_b_m * row["k_eq50_N_per_m"]) / DEG})
    row.update(design_columns(array))
    return {"row": row, "frames": {"curves": curves, "maxima": pd.DataFrame(maxima)},
            "wall_s": time.perf_counter() - t0, "array": array, "notes": notes}


def size_case(arg: dict) -> dict:
    """The sizing NLP. ``arg``: array, max_async_deg, options (size_ccl keywords),
    history_rows. The row holds the design, IPOPT's status and iterations and the
    verification margins; ``ipopt_wall_s``/``size_wall_s`` are measured times."""
    from ccl_opt.sizing import size_ccl

    t0 = time.perf_counter()
    array, notes = as_array(arg["array"])
    d = size_ccl(array, arg["max_async_deg"], **arg["options"])
    frames = design_frames(d, arg.get("history_rows", 0))
    row = design_row(d)
    if d.robustness is not None:
        row.update(robustness_row(d.robustness))
        frames.update(robustness_frames(d, array, arg["max_async_deg"], arg["options"]))
        row.update({f"{r.design}_{k}": getattr(r, k) for r in frames["price_of_robustness"].itertuples()
                    for k in ("sum_T0_N", "p_any", "p_any_upper95")})
    if d.local_optima is not None:
        frames["local_optima"] = d.local_optima
    if d.worst_case is not None:
        wc = d.worst_case
        row.update({"worst_case": True, "worst_case_holds": wc.holds, "worst_case_rounds": wc.rounds,
                    "worst_case_scenarios": wc.n_scenarios, "worst_case_best_violation": wc.best_violation,
                    "worst_case_best_violation_constraint": wc.best_violation_constraint,
                    "worst_case_search_points": wc.search_points, "worst_case_check_samples": wc.check_samples,
                    "worst_case_check_seed": wc.check_seed, "worst_case_check_failures": wc.check_failures,
                    "worst_case_check_axis_failures": wc.check_axis_failures,
                    "worst_case_check_max_score": wc.check_max_score,
                    "probabilistic_sum_T0_N": wc.start_sum_T0_N, "probabilistic_accepted": wc.start_accepted,
                    "probabilistic_p_any_upper95": wc.start_p_any_upper95,
                    "probabilistic_max_failure_probability": wc.start_max_failure_probability,
                    **{f"worst_case_{k}": v for k, v in wc.timing.items()}})
        frames.update({"worst_case_history": wc.history, "worst_case_scenarios": wc.scenarios,
                       "worst_case_box": wc.box})
    return {"row": row, "frames": frames, "wall_s": time.perf_counter() - t0, "array": d.array, "notes": notes}


def robustness_row(rb: dict) -> dict:
    """Summary columns of a robust design: its verification Monte Carlo's probabilities
    (p, two-sided 95 % interval, one-sided 95 % upper bound), samples, seed, acceptance."""
    row = {"robust": True, "accepted": bool(rb["accepted"]), "max_failure_probability": rb["max_failure_probability"],
           "verification_samples": int(rb["samples"]), "verification_seed": int(rb["seed"]),
           "allowed_failures": int(rb["allowed_failures"]), "pretension_loss": rb["pretension_loss"],
           "n_scenarios": int(rb["n_scenarios"]), "rounds": int(rb["rounds"]),
           "most_frequent_failure": rb["most_frequent_failure"] or "none"}
    for ev in ("P_slack", "P_async", "P_any"):
        pr, key = rb[ev], ev[2:].lower()
        row[f"{key}_count"] = int(pr["count"])
        row[f"p_{key}"] = float(pr["p"])
        row[f"p_{key}_ci95_low"], row[f"p_{key}_ci95_high"] = (float(x) for x in pr["ci95"])
        row[f"p_{key}_upper95"] = float(pr["upper95"])
    for k, v in rb["timing"].items():
        if k != "shares":
            row[f"robust_{k}"] = float(v)
    return row


def robustness_frames(d, array: Array, max_async_deg: float, options: dict) -> dict:
    """CSVs of a robust design: the verification Monte Carlo (one row per sample), the
    probabilities, the scenario rounds, the scenarios, the pretension stage, and the
    price of robustness: the nominal NLP's, the robust NLP's and the paper rule's designs
    on the *same* verification samples."""
    from ccl_opt.sizing import paper_design
    from ccl_opt.sizing.tolerances import compare_on_samples, probability_row

    rb = d.robustness
    probs = pd.DataFrame([{"event": ev[2:].lower(), "count": pr["count"], "samples": pr["samples"], "probability": pr["p"],
                           "ci95_low": pr["ci95"][0], "ci95_high": pr["ci95"][1], "upper95_one_sided": pr["upper95"]}
                          for ev, pr in ((e, rb[e]) for e in ("P_slack", "P_async", "P_any"))])
    designs = {"nominal_nlp": rb["nominal_array"]}
    try:
        pdz = paper_design(array, max_async_deg)
        designs["paper_rule"] = array.with_ccls(stiffness_N_per_m=pdz.k_N_per_m.values, pretension_N=pdz.T0_N.values)
    except ValueError:  # the paper's ideal analysis needs an undamped array
        pass
    # the robust design on these samples is its verification Monte Carlo: not simulated again
    robust_row = probability_row("robust_nlp", d.array, {e: rb[e] for e in ("P_slack", "P_async", "P_any")},
                                 rb["samples"], rb["seed"])
    price = pd.concat([pd.DataFrame([robust_row]),
                       compare_on_samples(designs, rb["tolerances"], rb["samples"], rb["seed"], max_async_deg,
                                          rb["pretension_loss"], workers=options.get("workers", 1))],
                      ignore_index=True)
    pre = rb.get("pretension_stage")
    return {"robustness": probs, "verification_mc": rb["verification_mc"], "round_history": rb["round_history"],
            "scenarios": rb["scenarios"], "failing_by_ccl": rb["failing_by_ccl"], "price_of_robustness": price,
            "attribution": rb["attribution"], "attribution_items": rb["attribution_items"],
            "tolerance_prices": rb["tolerance_prices"], "robust_starts": rb.get("starts"),
            "pretension_stage": (pd.DataFrame({"ccl": np.arange(1, len(pre["T0_after_N"]) + 1),
                                               "T0_before_N": pre["T0_before_N"], "T0_after_N": pre["T0_after_N"]})
                                 if pre else None)}


#: verification constraint (ccl_opt.sizing.verify) -> (column stem, unit)
_VERIFY_COLUMNS = {"max |async| (deg)": ("async_margin", "deg"), "max |dF| <= T0 (N)": ("slack_margin", "N"),
                   "T0 + max |dF| <= allowable (N)": ("load_margin", "N")}


def design_row(d) -> dict:
    """Summary row of a sizing Design."""
    st = d.stats
    row: dict = {"status": d.status, "success": bool(d.success),
                 "verified": bool(len(d.verification)) and bool(d.verification["ok"].all()),
                 "iterations": int(st.get("iterations", 0)), "N": int(st.get("N", 0)),
                 "node_refinements": int(st.get("node_refinements", 0)),
                 "grid_refinements": int(st.get("grid_refinements", 0)),
                 "objective": float(st.get("objective", math.nan)),
                 "sum_T0_N": float(d.table.T0_N.sum()),
                 "ipopt_wall_s": float(st.get("solve_s", math.nan)), "size_wall_s": float(st.get("wall_s", math.nan)),
                 "search": str(st.get("search", "")), "search_points": int(st.get("search_points", 0)),
                 "search_solves": int(st.get("search_solves", 0)),
                 "local_optima": int(len(d.local_optima)) if d.local_optima is not None else 0,
                 "event_plan": " ".join(f"hinge {h}" for h in st.get("plan", ())),
                 "failure": d.failure or ""}
    for r in d.table.itertuples():
        j = int(r.ccl)
        row[f"k_ccl{j}_N_per_m"] = float(r.k_N_per_m)
        row[f"T0_ccl{j}_N"] = float(r.T0_N)
        row[f"radius_a_ccl{j}_m"] = float(r.radius_a_m)
        row[f"radius_b_ccl{j}_m"] = float(r.radius_b_m)
        row[f"pulley_scale_ccl{j}"] = float(r.pulley_scale)
        row[f"binding_ccl{j}"] = str(r.binding)
    v = d.verification
    if len(v):
        for r in v.itertuples():
            what, unit = _VERIFY_COLUMNS.get(r.constraint, ("margin", "SI"))
            row[f"{what}_ccl{int(r.ccl)}_{unit}"] = float(r.margin)
        row["min_async_margin_deg"] = float(v[v.constraint == "max |async| (deg)"].margin.min())
        row["min_slack_margin_N"] = float(v[v.constraint == "max |dF| <= T0 (N)"].margin.min())
    for k in ("t_deploy_s", "W_friction_J", "mos_sim_min"):  # what the pretension buys (verification run)
        if k in st:
            row[k] = float(st[k])
    if "verification_error" in st:
        row["verification_error"] = str(st["verification_error"])
    return row


def design_frames(d, history_rows: int | None) -> dict:
    frames = {"design": d.table, "verification": d.verification, "active": d.active, "warm_start": d.warm_start}
    if d.history is not None:
        h = decimate(d.history, history_rows)
        if h is not None:
            frames["history"] = h
    return frames


def paper_design_case(arg: dict) -> dict:
    """The paper's sizing re-simulated: ``paper_design`` (Eq. 50 k
    sized on CCL-1 for every CCL, T0_i = ideal max |dF_i|) then ``verify``.
    ``arg``: n, max_async_deg, allowable_load_N, history_rows."""
    from ccl_opt.array import paper_array
    from ccl_opt.sizing import paper_design, verify

    t0 = time.perf_counter()
    base = paper_array(arg["n"])
    pd_ = paper_design(base, arg["max_async_deg"])
    arr = base.with_ccls(stiffness_N_per_m=pd_.k_N_per_m.values, pretension_N=pd_.T0_N.values)
    v, dep = verify(arr, arg["max_async_deg"], arg.get("allowable_load_N"))
    frames = {"design": pd_, "verification": v}
    h = decimate(dep.history, arg.get("history_rows", 0))
    if h is not None:
        frames["history"] = h
    row = {"latched": bool(dep.latched), "verified": bool(v["ok"].all()) and bool(dep.latched),
           "sum_T0_N": float(pd_.T0_N.sum()),
           "min_async_margin_deg": float(v[v.constraint == "max |async| (deg)"].margin.min()),
           "min_slack_margin_N": float(v[v.constraint == "max |dF| <= T0 (N)"].margin.min())}
    row.update(deployment_row(arr, dep, arg["max_async_deg"] * DEG, arg.get("allowable_load_N")))
    return {"row": row, "frames": frames, "wall_s": time.perf_counter() - t0, "array": arr, "notes": {}}
