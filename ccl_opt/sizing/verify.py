"""Verification of a design by re-simulation (:func:`ccl_opt.simulation.simulate`, the
simulator form: every event located inside its step, the exact tension-only law) and
the explanation of a failed one: which constraint, which CCL, when, and what to try."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ccl_opt.array import Array
from ccl_opt.simulation import simulate
from ccl_opt.sizing.options import Motorization


def verify(array: Array, max_async_deg: float, allowable_load_N: float | None, dt_s: float | None = None,
           motorization: Motorization | None = None):
    """Re-simulate ``array`` and return the margins of every constraint: DataFrame rows
    (ccl, constraint, value, limit, margin, ok, t_s); with ``allowable_load_N`` and a latch
    model (stop or lock) at every hinge, one row per hinge with the peak strand tension
    through its latch-up (a second run, ``stop="settled"``); with ``motorization``, one row
    per hinge with its margin of safety (limit 0). Returns (rows, deployment)."""
    d = simulate(array, dt_s=dt_s)
    r = d.row()
    rows = []
    for i, c in enumerate(array.ccls):
        a = r[f"max_abs_async_ccl{i + 1}_deg"]
        ta = r.get(f"t_max_async_ccl{i + 1}_s", r.get(f"t_max_dF_ccl{i + 1}_s", np.nan))
        rows.append(dict(ccl=i + 1, constraint="max |async| (deg)", value=a, limit=max_async_deg,
                         margin=max_async_deg - a, t_s=ta))
        f = r[f"max_abs_dF_ccl{i + 1}_N"]
        rows.append(dict(ccl=i + 1, constraint="max |dF| <= T0 (N)", value=f, limit=c.pretension_N,
                         margin=c.pretension_N - f, t_s=r.get(f"t_max_dF_ccl{i + 1}_s", np.nan)))
        if allowable_load_N is not None:
            rows.append(dict(ccl=i + 1, constraint="T0 + max |dF| <= allowable (N)", value=c.pretension_N + f,
                             limit=allowable_load_N, margin=allowable_load_N - c.pretension_N - f,
                             t_s=r.get(f"t_max_dF_ccl{i + 1}_s", np.nan)))
    if allowable_load_N is not None and all(h.has_latch for h in array.hinges):
        # the strand tensions may peak after the latch of hinge 1, where the deployment the
        # NLP sizes ends; checked on the simulation through every latch-up
        lat = simulate(array, stop="settled").latches
        for r_ in lat.itertuples():
            rows.append(dict(ccl=None, constraint=f"peak tension through latch-up <= allowable (N), hinge {r_.hinge}",
                             value=r_.peak_tension_latchup_N, limit=allowable_load_N,
                             margin=allowable_load_N - r_.peak_tension_latchup_N, t_s=np.nan))
    if motorization is not None:
        for i, mos in enumerate(motorization.margins(array)):
            rows.append(dict(ccl=None, constraint=f"motorization MoS, hinge {i + 1}", value=mos, limit=0.0, margin=mos,
                             t_s=np.nan))
    v = pd.DataFrame(rows)
    v["ok"] = v["margin"] >= -1e-9 * np.maximum(1.0, v["limit"].abs())
    return v, d


def deployment_outcomes(dep) -> dict:
    """What the pretension buys, read off the verification deployment: t_deploy, the
    friction work and the simulated motorization margin (the smallest over the hinges of
    :func:`ccl_opt.simulation.motorization_margin`, ECSS factors)."""
    r = dep.row()
    return {"t_deploy_s": float(r["t_deploy_s"]), "W_friction_J": float(r.get("W_friction_J", 0.0)),
            "mos_sim_min": float(r.get("mos_sim_min", float("nan")))}


def when(t_s: float, dep) -> str:
    """Where in the deployment a time lies: before the first lock, after hinge h locks, ..."""
    if not np.isfinite(t_s):
        return ""
    lat = dep.latches
    locked = lat[(lat.t_latch_s <= t_s + 1e-12) & (lat.hinge != 1)].sort_values("t_latch_s")
    if len(locked):
        last = locked.iloc[-1]
        return f"at t = {t_s:.3f} s, after hinge {int(last.hinge)} locks (t = {float(last.t_latch_s):.3f} s)"
    return f"at t = {t_s:.3f} s"


def explain(verification: pd.DataFrame, dep, what_to_try: str) -> str:
    """One paragraph on a failed verification: the most violated constraint, its CCL and
    when, and what to try."""
    bad = verification[~verification.ok].copy()
    if not len(bad):
        return ""
    bad["rel"] = -bad.margin / np.maximum(bad.limit.abs(), 1e-12)
    worst = bad.sort_values("rel", ascending=False).iloc[0]
    who = f"CCL-{int(worst.ccl)}" if worst.ccl is not None and np.isfinite(worst.ccl) else "the array"
    at = when(float(worst.t_s), dep) if "t_s" in worst and worst.t_s is not None else ""
    return (f"{worst.constraint}: {who} reaches {worst.value:.6g} against the limit {worst.limit:.6g} "
            f"(margin {worst.margin:.3g}){', ' + at if at else ''}; {len(bad)} row(s) violated. {what_to_try}")
