"""What a deployment's nodes give: its peaks (cubic Hermite between the nodes), the
quantities the accuracy-driven step controls, the energy balance, the history table, the
slack intervals, the latch rows, the motorization margin and the summary values.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from ccl_opt.array import DEG, Array
from ccl_opt.laws import cable_law as cable_law_of
from ccl_opt.simulation.hermite import hermite_peak, hermite_peaks, hermite_value
from ccl_opt.simulation.loop import Trajectory


def refined_peak(t: np.ndarray, y: np.ndarray, k: int) -> tuple[float, float]:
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


def peaks(tr: Trajectory) -> dict:
    """Every CCL's max |dF|, max |async| and max strand tension, and every hinge's peak
    latch-stop force, refined by the cubic Hermite of the signal between the nodes
    (values and exact rates at the nodes, :func:`hermite_peak`)."""
    o = tr.out
    res = {"dF": [], "t_dF": [], "k_dF": [], "async": [], "T": [], "fL": [], "t_fL": []}
    pk = {q: hermite_peaks(tr.t, o[q], o[q + "_dot"] if q != "async_angle" else o["async_dot"])
          for q in ("dF", "async_angle", "T_plus", "T_minus")}
    for i in range(o["dF"].shape[0]):
        v, tp, k = pk["dF"][i]
        res["dF"].append(v), res["t_dF"].append(tp), res["k_dF"].append(k)
        res["async"].append(pk["async_angle"][i][0])
        res["T"].append(max(pk["T_plus"][i][0], pk["T_minus"][i][0]))
    for i in range(o["f_L"].shape[0]):
        if np.any(o["f_L"][i] != 0):
            v, tp, _ = hermite_peak(tr.t, o["f_L"][i], o["f_L_dot"][i])
        else:
            v, tp = 0.0, float("nan")
        res["fL"].append(v), res["t_fL"].append(tp)
    return res


def quantities(tr: Trajectory, pk: dict, stop: str = "latch1") -> np.ndarray:
    """The quantities the accuracy-driven step controls: t_deploy (if latched), every
    max |dF| and every max |async|; with ``stop="settled"`` also every hinge's latch time,
    peak latch torque and lock impulse (NaN without a lock)."""
    q = list(pk["dF"]) + list(pk["async"])
    if stop == "settled":
        fc = tr.first_contact
        q += [fc.get(i, math.nan) for i in range(tr.X.shape[0] // 2)] + list(pk["fL"])
        imp = {ev["index"]: ev["impulse_Nms"] for ev in tr.events if ev["kind"] == "lock"}
        q += [imp.get(i, math.nan) for i in range(tr.X.shape[0] // 2)]
    return np.array(([tr.t[tr.k_latch1]] if tr.latched else []) + q)


def work(t, P, dP=None) -> np.ndarray:
    """Cumulative integral of a power: the corrected trapezoidal rule with the node
    rates dP (error O(h^4)), or the plain one without."""
    h = np.diff(t)
    dW = 0.5 * h * (P[1:] + P[:-1])
    if dP is not None:
        dW = dW + h**2 / 12.0 * (dP[:-1] - dP[1:])
    return np.concatenate([[0.0], np.cumsum(dW)])


def energy_error(tr: Trajectory) -> float:
    """max |E(t) - E(0) - W_nc(t)| / E(0); W_nc = the work of every non-conservative force
    (dampers, RHDA, friction, strand and stop damping) by the corrected trapezoidal rule
    (node powers and their rates: error O(h^4); every kink and jump of the laws sits at
    a node pair a hair apart, so no step straddles one), and the kinetic energy lost in
    the plastic impacts of perfect locks (:func:`ccl_opt.simulation.events.lock_impact`), counted from their
    post-impact node on."""
    o = tr.out
    E = o["E"].ravel()
    W = work(tr.t, o["P_nc"].ravel(), o["P_nc_dot"].ravel())
    lost = np.zeros_like(E)
    for ev in tr.events:
        if ev["kind"] == "lock" and ev["node"] < len(E):
            lost[ev["node"]:] += ev["dE_J"]
    return float(np.max(np.abs(E - E[0] - W + lost)) / abs(E[0]))


def history(array: Array, tr: Trajectory) -> pd.DataFrame:
    n, X, o = array.n, tr.X, tr.out
    m = n - 1
    names = (["t_s"] + [f"theta{i + 1}_deg" for i in range(n)] + [f"dtheta{i + 1}_rad_s" for i in range(n)]
             + [f"{q}_ccl{i + 1}_{u}" for i in range(m) for q, u in (("dF", "N"), ("tau", "Nm"), ("async", "deg"))]
             + ["E_J"]
             + [f"T_{s}_ccl{i + 1}_N" for i in range(m) for s in ("plus", "minus")]
             + [f"{q}{i + 1}_Nm" for i in range(n) for q in ("tau_spring", "F_fric", "tau_fric", "tau_latch")])
    ccl = np.stack([o["dF"], o["tau_ccl"], o["async_angle"] / DEG], axis=1).reshape(3 * m, -1)
    strands = np.stack([o["T_plus"], o["T_minus"]], axis=1).reshape(2 * m, -1)
    hinge = np.stack([o["tau_s"], o["F_fr"], o["tau_f"], o["f_L"]], axis=1).reshape(4 * n, -1)
    data = np.vstack([tr.t[None, :], X[:n] / DEG, X[n:], ccl, o["E"].reshape(1, -1), strands, hinge])
    return pd.DataFrame(data.T, columns=names)


SLACK_COLUMNS = ["ccl", "strand", "t_start_s", "t_end_s", "max_excess_N", "max_abs_async_deg",
                 "peak_tension_after_N"]


def slack_intervals(array: Array, tr: Trajectory) -> list[dict]:
    """Every interval in which a strand is slack (rows with ``SLACK_COLUMNS``, by CCL and
    start). A cable law that clips its strands (tension-only): from the located
    transitions (strand '+' carries T0 + dF, '-' T0 - dF); ``peak_tension_after_N`` is
    that strand's largest tension from its re-tautening to its next slack interval or
    the end (NaN while still slack at the end). The linear law: the intervals with
    |dF_i| > T0_i at the integrator nodes (the law is kept, the slack only flagged).
    ``max_excess_N`` = max |dF_i| - T0_i over the interval, ``max_abs_async_deg`` the
    largest |async_i| in it."""
    rows = []
    t, o = tr.t, tr.out
    end = len(t) - 1
    if cable_law_of(tr.cable_law).clips:
        spans = {}
        opened = {}
        for ev in tr.events:
            if ev["kind"] != "strand":
                continue
            key = (ev["index"], ev["strand"])
            if not ev["rising"]:
                opened[key] = ev
            elif key in opened:
                spans.setdefault(key, []).append((opened.pop(key), ev))
        for key, ev in opened.items():
            spans.setdefault(key, []).append((ev, None))
        for (i, sg), lst in spans.items():
            lst.sort(key=lambda se: se[0]["t_s"])
            Tn = o["T_plus"][i] if sg > 0 else o["T_minus"][i]
            for j, (s_, e_) in enumerate(lst):
                k0, k1 = s_["node"], (e_["node"] if e_ is not None else end)
                nxt = lst[j + 1][0]["node"] if j + 1 < len(lst) else end
                after = float(np.max(Tn[k1 : nxt + 1])) if e_ is not None else float("nan")
                rows.append(dict(ccl=i + 1, strand="+" if sg > 0 else "-", t_start_s=float(s_["t_s"]),
                                 t_end_s=float(e_["t_s"]) if e_ is not None else float(t[end]),
                                 max_excess_N=float(np.max(np.abs(o["dF"][i][k0 : k1 + 1])) - array.ccls[i].pretension_N),
                                 max_abs_async_deg=float(np.max(np.abs(o["async_angle"][i][k0 : k1 + 1])) / DEG),
                                 peak_tension_after_N=after))
    else:
        for i, c in enumerate(array.ccls):
            a = np.abs(o["dF"][i])
            over = a > c.pretension_N
            if over.any():
                edges = np.diff(np.r_[0, over.astype(int), 0])
                for s_, e_ in zip(np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]):
                    sg = "-" if o["dF"][i][s_] > 0 else "+"
                    rows.append(dict(ccl=i + 1, strand=sg, t_start_s=float(t[s_]), t_end_s=float(t[e_ - 1]),
                                     max_excess_N=float(np.max(a[s_:e_]) - c.pretension_N),
                                     max_abs_async_deg=float(np.max(np.abs(o["async_angle"][i][s_:e_])) / DEG),
                                     peak_tension_after_N=float("nan")))
    return sorted(rows, key=lambda r: (r["ccl"], r["t_start_s"]))


LATCH_COLUMNS = ["hinge", "t_latch_s", "latch_speed_rad_s", "contacts", "peak_latch_torque_Nm",
                 "t_peak_latch_torque_s", "peak_tension_latchup_N", "latch_impulse_Nms"]


def latch_rows(array: Array, tr: Trajectory, pk: dict) -> list[dict]:
    """Per hinge: the latch (first contact with its stop at theta_i = 0; hinge 1 also
    without a stop, at the end of a ``latch1`` run), the latch speed |dtheta_i| there,
    the contacts with the stop (1 + rebounds), the peak stop torque and the peak strand
    tension of the CCLs at that hinge from the latch on (the latch-up load). A perfect
    lock: one contact, the latch speed just before the impact, its angular impulse
    ``latch_impulse_Nms`` (:func:`ccl_opt.simulation.events.lock_impact`; NaN for a stop) and, as the peak latch
    torque, the largest |holding torque| after it (the impulse itself is not a torque)."""
    n, o = array.n, tr.out
    contact = {}
    for ev in tr.events:
        if (ev["kind"] in ("pen", "lock") and ev["rising"]) or ev["kind"] == "end":
            contact.setdefault(ev["index"], []).append(ev)
    rows = []
    for i in range(n):
        evs = contact.get(i, [])
        if not evs:
            continue
        k = evs[0]["node"] - (1 if evs[0]["kind"] in ("pen", "lock") else 0)
        tl = float(evs[0]["t_s"])
        Tmax = 0.0
        for j in (i - 1, i):
            if 0 <= j < n - 1:
                Tmax = max(Tmax, float(np.max(o["T_plus"][j][k:])), float(np.max(o["T_minus"][j][k:])))
        has = array.hinges[i].has_latch
        rows.append(dict(hinge=i + 1, t_latch_s=tl, latch_speed_rad_s=float(abs(tr.X[n + i, k])),
                         contacts=len(evs), peak_latch_torque_Nm=pk["fL"][i] if has else float("nan"),
                         t_peak_latch_torque_s=pk["t_fL"][i] if has else float("nan"),
                         peak_tension_latchup_N=Tmax,
                         latch_impulse_Nms=evs[0].get("impulse_Nms", float("nan"))))
    return rows


def motorization_margin(dep: "Deployment", array: Array, spring_factor: float = 0.8, margin_factor: float = 2.0,
                        friction_factor: float = 3.0, T_D_Nm: float = 0.0, T_L_Nm: float = 0.0) -> pd.DataFrame:
    """The simulated motorization margin per hinge along the deployment, after
    ECSS-E-ST-33-01C (2009) Sec. 4.7.5.3 (factors as in ``../shared/DOMAIN.md`` and
    :class:`ccl_opt.sizing.Motorization`, the static counterpart):

        MoS_i(t) = spring_factor * tau_drive,i(t)
                   / (margin_factor * friction_factor * F_i(t) + 1.25 T_D + T_L) - 1

    with tau_drive,i = the hinge spring torque in the deploying sense (Eq. 28) and F_i the
    Coulomb friction capacity at hinge i along the simulated motion (hinge friction plus
    mu r_bear (T+ + T-) of every pulley there; under the tension-only law a slack CCL
    loads its bearings with T0 + |dF|, not 2 T0). The minimum over the nodes from
    release to the hinge's latch (the end of the run for a hinge that did not latch).

    Returns per hinge: ``hinge``, ``mos``, ``t_min_s``, ``theta_at_min_deg``,
    ``drive_Nm`` and ``resist_Nm`` at the minimum (``mos`` inf without any resistance).
    """
    h = dep.history
    n = array.n
    cols = [h[f"{q}{i + 1}_{u}"].to_numpy() for q, u in (("tau_spring", "Nm"), ("F_fric", "Nm"), ("theta", "deg"))
            for i in range(n)]
    return pd.DataFrame(margin_rows(array, h.t_s.to_numpy(), np.array(cols[:n]), np.array(cols[n:2 * n]),
                                     np.array(cols[2 * n:]), dep.latches, spring_factor, margin_factor,
                                     friction_factor, T_D_Nm, T_L_Nm))


def margin_rows(array: Array, t, tau_s, F_fr, theta_deg, latches, spring_factor: float = 0.8,
                 margin_factor: float = 2.0, friction_factor: float = 3.0, T_D_Nm: float = 0.0,
                 T_L_Nm: float = 0.0) -> list[dict]:
    """:func:`motorization_margin`'s rows from the node arrays (hinges x nodes): what
    simulate uses before its DataFrames exist (the same arrays as the history's columns).
    ``latches``: the latch rows (a DataFrame or :func:`latch_rows`' dicts)."""
    if isinstance(latches, pd.DataFrame):
        latches = latches.to_dict("records")
    t_latch = {int(r["hinge"]): float(r["t_latch_s"]) for r in latches}
    rows = []
    for i, hg in enumerate(array.hinges):
        sg = math.copysign(1.0, hg.stowed_angle_rad)
        t_end = t_latch.get(i + 1, t[-1])
        keep = t <= t_end
        drive = -sg * tau_s[i][keep]
        resist = margin_factor * friction_factor * F_fr[i][keep] + 1.25 * T_D_Nm + T_L_Nm
        with np.errstate(divide="ignore", invalid="ignore"):
            mos = np.where(resist > 0, spring_factor * drive / np.where(resist > 0, resist, 1.0) - 1.0, np.inf)
        k = int(np.argmin(mos))
        rows.append(dict(hinge=i + 1, mos=float(mos[k]), t_min_s=float(t[keep][k]),
                         theta_at_min_deg=float(theta_deg[i][keep][k]),
                         drive_Nm=float(drive[k]), resist_Nm=float(resist[k])))
    return rows


def summary(array: Array, model, p, tr: Trajectory, pk: dict, slack: list[dict], energy_error: float) -> dict:
    n = array.n
    X, t = tr.X, tr.t
    kl = tr.k_latch1
    summ = {"latched": tr.latched, "t_deploy_s": float(t[kl]) if tr.latched else float("nan")}
    for i, c in enumerate(array.ccls):
        peak_dF, t_peak, j = pk["dF"][i], pk["t_dF"][i], pk["k_dF"][i]
        summ[f"max_abs_dF_ccl{i + 1}_N"] = peak_dF
        summ[f"t_max_dF_ccl{i + 1}_s"] = t_peak
        if j + 1 < len(t) and t[j] < t_peak:  # the rate of theta_1 is the state dtheta_1 (rhs = (dtheta, ddtheta))
            th1 = hermite_value(t[j], t[j + 1], X[0, j], X[0, j + 1], X[n, j], X[n, j + 1], t_peak)
        else:
            th1 = X[0, j]
        summ[f"theta1_at_max_dF_ccl{i + 1}_deg"] = float(th1 / DEG)
        summ[f"max_abs_tau_ccl{i + 1}_Nm"] = 2 * c.radius_a_m * peak_dF
        summ[f"max_abs_async_ccl{i + 1}_deg"] = pk["async"][i] / DEG
        sl = [r for r in slack if r["ccl"] == i + 1]
        after = [r["peak_tension_after_N"] for r in sl if not math.isnan(r["peak_tension_after_N"])]
        summ[f"slack_ccl{i + 1}"] = bool(sl)
        summ[f"max_tension_ccl{i + 1}_N"] = pk["T"][i]
        summ[f"slack_time_ccl{i + 1}_s"] = float(sum(r["t_end_s"] - r["t_start_s"] for r in sl)) if sl else 0.0
        summ[f"max_abs_async_slack_ccl{i + 1}_deg"] = (float(max(r["max_abs_async_deg"] for r in sl)) if sl
                                                       else float("nan"))
        summ[f"peak_tension_retaut_ccl{i + 1}_N"] = float(max(after)) if after else float("nan")
    for i in range(n):
        summ[f"dtheta{i + 1}_latch_rad_s"] = float(X[n + i, kl])
    summ["T_latch_J"] = float(tr.out["T"].ravel()[kl])
    summ["energy_rel_error"] = energy_error  # energy_error(tr), computed once by the caller
    summ["slack"] = bool(len(slack))
    P_f = np.sum(tr.out["tau_f"] * X[n:], axis=0)
    summ["W_friction_J"] = float(work(t, P_f)[kl if tr.latched else -1])
    return summ
