"""Why the computed maxima do not match the paper's Table 3: the readings checked.

The faithful model (``ccl_opt.paper_array``, the physical reading of Tables 1-2, the
exact maximum of Eq. 45) gives |tau| 15-40 % larger than Table 3 and peak angles
2-3 deg smaller (n = 6, CCL-1: paper -17.05 N*m at 5.0 deg, computed -20.19 N*m at
2.76 deg). This script evaluates every CCL's maximum for n = 2..6 under alternative
readings of the paper that a careful reader could have made, and reports each next to
the paper and to the faithful value. It does not fit anything and picks no winner: each
reading is fixed in advance and reported with its largest gap to Table 3.

Readings (ids in the output):

(a) Table 2's springs
    a0  faithful: every spring drives its hinge toward 0 and keeps 0.081 N*m at full
        deployment (0.324 N*m at the stowed angle, root and panel hinges alike);
    a1  no residual torque: the springs are neutral at theta = 0;
    a2  Table 2's sign labels literal: the torque at theta = 0 is -0.081 N*m (root),
        -0.081 N*m (odd panel hinges, stowed -180 deg), +0.081 N*m (even, stowed
        +180 deg), signed in the sense of theta_i; the panel springs then go neutral
        60 deg before latching and resist the last 60 deg;
    a3  the preload is the torque at the stowed angle (0.081 N*m toward 0 there): the
        spring reverses 30 deg (root) / 60 deg (panels) into the deployment.
(b) b1  the yoke's mass centre measured from its outer end, e1 = l1 - e1 = 0.24 m (the
        panels' e = l/2 is unchanged by this reading).
(c) c1  Table 1's inertia is about the hinge, J_c = J - m e^2;
    c2  the parallel-axis term counted twice, J_c = J + m e^2.
(d) numerics of locating the maximum on the faithful curve:
    d1  1-deg grid, d2 0.1-deg grid, d3 ccl_opt's cubic (5 points 2 deg apart around the
        1-deg peak), d4-d6 the cubic of Eqs. 46-49 through 4 equally spaced samples on
        [0, W] for W = 10, 20, 30 deg (the "second interval" read wide);
    d7  diagnostic, not a reading: the faithful curve evaluated at Table 3's angle.
(e) Eq. 34's cross term, implemented independently here (the model's M, V and spring
    torques from ccl_opt.build_model; J, J', Eqs. 40-41 and Eq. 45 in numpy):
    e0  cos((d_j - d_k) theta_1), the reading Eq. 17 implies (check: equals a0);
    e1  literal cos(d_j - d_k) * theta_1, with J' its derivative;
    e2  literal Eq. 34 and literal Eq. 36, -(d_j - d_k) sin(d_j - d_k) * theta_1.
(f) f1  the yoke's mass centre at mid-length, l1/2 = 0.33 m;
    f2  spring stiffness in N*mm/deg used as if per radian (k / 57.3);
    f3  n counting panels without the yoke (checked against Table 3's structure);
    f4  cable parameters (stiffness, pretension, pulley radii; checked analytically).

Output (``results/paper_table3_gap/``, written atomically by ccl_opt.study.output.folders):

* ``gap_analysis.csv`` — one row per reading, n and CCL;
* ``gap_summary.csv`` and ``gap_summary.md`` — per reading, the largest gap to Table 3.

Run from the repository root::

    python -m ccl_opt.paper.table3_gap [--out DIR]
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd
from scipy.optimize import minimize_scalar

from ccl_opt.array import DEG, Array, Body, Hinge, paper_array
from ccl_opt.ideal import ideal_sync_torques, max_sync_torque
from ccl_opt.model import build_model
from ccl_opt.paper.data import table3
from ccl_opt.study.output.folders import results_folder

N_VALUES = (2, 3, 4, 5, 6)
DEFAULT_OUT = Path("results") / "paper_table3_gap"  # relative to the working directory (the repository root)
GRID_DEG = np.linspace(0.0, 90.0, 9001)  # 0.01 deg, for the bracket of the custom curves


@dataclass(frozen=True)
class Reading:
    id: str
    group: str
    label: str
    #: n -> list of dicts (ccl, tau_Nm, theta1_deg, status, note), one per CCL
    evaluate: Callable[[int], list[dict]]


# -- arrays of the readings (public Array/Body/Hinge API) ---------------------------------------
def with_hinges(arr: Array, fn: Callable[[int, Hinge], Hinge]) -> Array:
    return replace(arr, hinges=tuple(fn(i, h) for i, h in enumerate(arr.hinges)))


def with_bodies(arr: Array, fn: Callable[[int, Body], Body]) -> Array:
    return replace(arr, bodies=tuple(fn(i, b) for i, b in enumerate(arr.bodies)))


def springs_no_residual(arr: Array) -> Array:
    return with_hinges(arr, lambda i, h: replace(h, residual_torque_Nm=0.0))


def springs_literal_signs(arr: Array) -> Array:
    """Table 2 signs as printed: root -0.081, odd panel hinges (stowed -180) -0.081, even
    (stowed +180) +0.081 N*m at theta = 0, in the sense of theta_i."""

    def f(i, h):
        if i == 0:
            return replace(h, residual_torque_Nm=-0.081)
        odd = (i - 1) % 2 == 0  # hinge 2 is the first (odd) panel-panel hinge, stowed at -180 deg
        assert (h.stowed_angle_rad < 0) == odd
        return replace(h, residual_torque_Nm=-0.081 if odd else 0.081)

    return with_hinges(arr, f)


def springs_preload_at_stow(arr: Array) -> Array:
    """0.081 N*m toward 0 at the stowed angle: neutral angle theta_s - sign(theta_s) 0.081/k."""

    def f(i, h):
        th_n = h.stowed_angle_rad - math.copysign(0.081 / h.stiffness_Nm_per_rad, h.stowed_angle_rad)
        return replace(h, residual_torque_Nm=h.stiffness_Nm_per_rad * th_n)

    return with_hinges(arr, f)


def springs_per_rad_slip(arr: Array) -> Array:
    return with_hinges(arr, lambda i, h: replace(h, stiffness_Nm_per_rad=h.stiffness_Nm_per_rad * DEG))


def yoke_com(value: Callable[[Body], float]) -> Callable[[Array], Array]:
    return lambda arr: with_bodies(arr, lambda i, b: replace(b, com_m=value(b)) if i == 0 else b)


def inertia(fn: Callable[[Body], float]) -> Callable[[Array], Array]:
    return lambda arr: with_bodies(arr, lambda i, b: replace(b, inertia_kgm2=fn(b)))


# -- energy check: does the ideal motion reach theta_1 = 0? (Eqs. 37, 39) -------------------------
def stop_angle_deg(arr: Array) -> float | None:
    """None when U(theta_1) < U0 on the whole way to 0; else the first theta_1 (deg) where the
    spring energy runs out, T = U0 - U = 0 (Eq. 39)."""
    c = arr.sync_ratios
    k = np.array([h.stiffness_Nm_per_rad for h in arr.hinges])
    thn = np.array([h.neutral_angle_rad for h in arr.hinges])
    t = np.linspace(arr.stowed_angles_rad[0], 0.0, 90001)[1:]
    U = 0.5 * np.sum(k[:, None] * (thn[:, None] - c[:, None] * t[None, :]) ** 2, axis=0)
    U0 = 0.5 * np.sum(k * (thn - c * arr.stowed_angles_rad[0]) ** 2)
    bad = np.nonzero(U >= U0)[0]
    return None if bad.size == 0 else float(t[bad[0]] / DEG)


def exact_of(make: Callable[[Array], Array], note: str = "") -> Callable[[int], list[dict]]:
    def ev(n: int) -> list[dict]:
        arr = make(paper_array(n))
        stop = stop_angle_deg(arr)
        if stop is not None:
            return [
                dict(ccl=i + 1, tau_Nm=math.nan, theta1_deg=math.nan, status="does not deploy",
                     note=f"spring energy runs out at theta1 = {stop:.2f} deg (T = U0 - U = 0, Eq. 39)")
                for i in range(n - 1)
            ]
        mx = max_sync_torque(arr, "exact")
        return [dict(ccl=int(r.ccl), tau_Nm=float(r.tau_max_Nm), theta1_deg=float(r.theta1_deg),
                     status="evaluated", note=note) for r in mx.itertuples()]

    return ev


def nonphysical(reason_of: Callable[[int], str | None], make: Callable[[Array], Array]):
    def ev(n: int) -> list[dict]:
        reason = reason_of(n)
        if reason:
            return [dict(ccl=i + 1, tau_Nm=math.nan, theta1_deg=math.nan, status="nonphysical", note=reason)
                    for i in range(n - 1)]
        return exact_of(make)(n)

    return ev


def inertia_about_hinge_reason(n: int) -> str | None:
    arr = paper_array(n)
    parts = []
    for i, b in enumerate(arr.bodies[:2]):
        jc = b.inertia_kgm2 - b.mass_kg * b.com_m**2
        if jc <= 0:
            what = "yoke" if i == 0 else "panel"
            parts.append(f"{what}: J - m e^2 = {b.inertia_kgm2:g} - {b.mass_kg:g}*{b.com_m:g}^2 = {jc:.3f} kg*m^2 < 0")
    if not parts:
        return None
    return ("; ".join(parts) + "; a uniform body gives J_c = m l^2/12 = 0.053 (yoke) and 1.58 kg*m^2 "
            "(panel), consistent with Table 1 being about the mass centre")


# -- numerics on the faithful curve --------------------------------------------------------------
def grid_max(step_deg: float) -> Callable[[int], list[dict]]:
    def ev(n: int) -> list[dict]:
        th = np.linspace(0.0, 90.0, int(round(90.0 / step_deg)) + 1)
        df = ideal_sync_torques(paper_array(n), th)
        out = []
        for i in range(n - 1):
            tau = df[f"tau_ccl{i + 1}_Nm"].to_numpy()
            j = int(np.argmax(np.abs(tau)))
            out.append(dict(ccl=i + 1, tau_Nm=float(tau[j]), theta1_deg=float(th[j]), status="evaluated",
                            note=f"largest |tau| on a {step_deg:g}-deg grid"))
        return out

    return ev


def cubic_ccl_opt(n: int) -> list[dict]:
    mx = max_sync_torque(paper_array(n), "cubic")
    return [dict(ccl=int(r.ccl), tau_Nm=float(r.tau_max_Nm), theta1_deg=float(r.theta1_deg), status="evaluated",
                 note="ccl_opt.max_sync_torque(method='cubic')") for r in mx.itertuples()]


def cubic_window(width_deg: float, points: int = 4) -> Callable[[int], list[dict]]:
    """Eqs. 46-49 (coefficient-index errata corrected) through ``points`` equally spaced
    samples on [0, width_deg]; the extremum of |cubic| inside the window."""

    def ev(n: int) -> list[dict]:
        th = np.linspace(0.0, width_deg, points)
        df = ideal_sync_torques(paper_array(n), th)
        x = th * DEG
        out = []
        for i in range(n - 1):
            tau = df[f"tau_ccl{i + 1}_Nm"].to_numpy()
            a1, a2, a3, a4 = np.polyfit(x, tau, 3)  # Eq. 46
            poly = lambda t: a1 * t**3 + a2 * t**2 + a3 * t + a4
            disc = (2 * a2) ** 2 - 12 * a1 * a3
            best = None
            if a1 != 0 and disc >= 0:
                for s in (1.0, -1.0):
                    t = (-2 * a2 + s * math.sqrt(disc)) / (6 * a1)  # Eq. 47
                    if 0 <= t <= x[-1] and np.sign(poly(t)) * (6 * a1 * t + 2 * a2) < 0:  # Eq. 48
                        if best is None or abs(poly(t)) > abs(poly(best)):
                            best = t
            note = f"{points} samples at {', '.join(f'{v:g}' for v in th)} deg"
            if best is None:
                out.append(dict(ccl=i + 1, tau_Nm=math.nan, theta1_deg=math.nan, status="no extremum",
                                note=note + "; the cubic has no maximum of |tau| in the window"))
            else:
                out.append(dict(ccl=i + 1, tau_Nm=float(poly(best)), theta1_deg=best / DEG, status="evaluated",
                                note=note))  # Eq. 49
        return out

    return ev


def at_paper_angle(n: int) -> list[dict]:
    t3 = table3()
    rows = t3[t3.n == n].sort_values("ccl")
    df = ideal_sync_torques(paper_array(n), rows.theta1_paper_deg.to_numpy())
    return [dict(ccl=int(r.ccl), tau_Nm=float(df[f"tau_ccl{int(r.ccl)}_Nm"].iloc[k]),
                 theta1_deg=float(r.theta1_paper_deg), status="diagnostic",
                 note="faithful curve at Table 3's angle (not a maximum)")
            for k, r in enumerate(rows.itertuples())]


# -- Eq. 34 readings: an independent ideal-motion evaluation -------------------------------------
def custom_curve(arr: Array, th1_rad: np.ndarray, mode: str) -> dict[str, np.ndarray]:
    """tau_ii(theta_1) along the ideal motion with J and J' from Eq. 34/36 in one of three
    readings (``mode``: 'eq17', 'literal', 'literal36'); M, V and the spring torques from
    ccl_opt.build_model (Eqs. 22, 23, 28); Eqs. 40-41 and 43-45 here.

    Returns tau (n-1, N), residual_n (N), J (N)."""
    n = arr.n
    model = build_model(n)
    p = model.layout.pack(arr)
    c = arr.sync_ratios
    d = np.cumsum(c)  # Eq. 35
    m = np.array([b.mass_kg for b in arr.bodies])
    Jc = np.array([b.inertia_kgm2 for b in arr.bodies])
    l = np.array([b.length_m for b in arr.bodies])
    e = np.array([b.com_m for b in arr.bodies])
    g = lambda i, j: e[j] if i == j else l[j]  # Eq. 12
    t = np.atleast_1d(np.asarray(th1_rad, dtype=float))
    N = t.size
    Jdiag = sum(Jc[i] * d[i] ** 2 + sum(m[i] * g(i, j) ** 2 * d[j] ** 2 for j in range(i + 1)) for i in range(n))
    J = np.full(N, Jdiag)
    dJ = np.zeros(N)
    for i in range(1, n):
        for j in range(i):
            for k in range(j + 1, i + 1):
                w = 2 * m[i] * g(i, j) * g(i, k) * d[j] * d[k]
                dd = d[j] - d[k]
                if mode == "eq17":
                    J += w * np.cos(dd * t)
                    dJ += -w * dd * np.sin(dd * t)  # Eq. 36
                elif mode == "literal":
                    J += w * np.cos(dd) * t
                    dJ += w * np.cos(dd)
                elif mode == "literal36":
                    J += w * np.cos(dd) * t
                    dJ += -w * dd * np.sin(dd) * t  # Eq. 36 as printed
                else:
                    raise ValueError(f"custom_curve: field 'mode' = {mode!r}; expected 'eq17', 'literal' or 'literal36'")
    k_s = np.array([h.stiffness_Nm_per_rad for h in arr.hinges])
    thn = np.array([h.neutral_angle_rad for h in arr.hinges])
    U = 0.5 * np.sum(k_s[:, None] * (thn[:, None] - c[:, None] * t) ** 2, axis=0)  # Eq. 37
    dU = -np.sum((k_s * c)[:, None] * (thn[:, None] - c[:, None] * t), axis=0)  # Eq. 38
    t0 = arr.stowed_angles_rad[0]
    U0 = 0.5 * np.sum(k_s * (thn - c * t0) ** 2)
    E = U0 - U
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = (J > 0) & (E >= 0)
        dth1 = np.where(ok, -np.sign(t0) * np.sqrt(np.where(ok, 2 * E / J, 0.0)), np.nan)  # Eq. 40
        ddth1 = np.where(ok, -dJ / J**2 * E - dU / J, np.nan)  # Eq. 41
    TH = np.outer(c, t)
    Mall = np.array(model.mass_matrix.map(N)(TH, p)).reshape(n, N, n)  # [row, point, col]
    V = np.array(model.bias.map(N)(TH, np.outer(c, np.nan_to_num(dth1)), p))
    ts = np.array(model.spring_torque.map(N)(TH, p))
    tau_c = np.einsum("rkc,c->rk", Mall, c) * ddth1 + V - ts  # Eq. 43
    tcc = np.zeros((n - 1, N))
    for i in range(n - 1):  # Eq. 45
        tcc[i] = tau_c[i] + (c[i - 1] / c[i] * tcc[i - 1] if i > 0 else 0.0)
    residual = tau_c[n - 1] + c[n - 2] / c[n - 1] * tcc[n - 2]
    tcc[:, ~ok] = np.nan
    return {"tau": tcc, "residual_n": np.where(ok, residual, np.nan), "J": J}


def custom_max(mode: str) -> Callable[[int], list[dict]]:
    def ev(n: int) -> list[dict]:
        arr = paper_array(n)
        x = GRID_DEG * DEG
        r = custom_curve(arr, x, mode)
        Jmin = float(np.min(r["J"]))
        res = float(np.nanmax(np.abs(r["residual_n"])))
        out = []
        for i in range(n - 1):
            tau = r["tau"][i]
            if not np.any(np.isfinite(tau)):
                out.append(dict(ccl=i + 1, tau_Nm=math.nan, theta1_deg=math.nan, status="nonphysical",
                                note=f"J(theta1) <= 0 everywhere (min {Jmin:.3g} kg*m^2)"))
                continue
            j = int(np.nanargmax(np.abs(tau)))
            lo, hi = x[max(j - 1, 0)], x[min(j + 1, x.size - 1)]
            f = lambda s: -abs(float(custom_curve(arr, np.array([s]), mode)["tau"][i][0]))
            sol = minimize_scalar(f, bounds=(lo, hi), method="bounded", options={"xatol": 1e-10})
            s = float(sol.x) if -sol.fun >= abs(tau[j]) else x[j]
            v = float(custom_curve(arr, np.array([s]), mode)["tau"][i][0])
            nonfinite = int(np.sum(~np.isfinite(tau)))
            note = f"min J = {Jmin:.4g} kg*m^2; max |n-th joint residual| = {res:.3g} N*m"
            if nonfinite:
                note += f"; J <= 0 or T < 0 at {nonfinite} of {tau.size} grid points"
            if j in (0, x.size - 1):
                note += f"; the largest |tau| sits at the end of the deployment range (theta1 = {x[j] / DEG:g} deg)"
            out.append(dict(ccl=i + 1, tau_Nm=v, theta1_deg=s / DEG,
                            status="evaluated" if nonfinite == 0 else "partly nonphysical", note=note))
        return out

    return ev


def structural_only(note: str, status: str = "ruled out") -> Callable[[int], list[dict]]:
    return lambda n: [dict(ccl=i + 1, tau_Nm=math.nan, theta1_deg=math.nan, status=status, note=note)
                      for i in range(n - 1)]


READINGS: tuple[Reading, ...] = (
    Reading("a0", "a", "faithful (ccl_opt.paper_array, exact maximum)", exact_of(lambda a: a)),
    Reading("a1", "a", "springs: no residual torque (neutral at theta = 0)", exact_of(springs_no_residual)),
    Reading("a2", "a", "springs: Table 2 sign labels literal (-0.081 root/odd, +0.081 even, at theta = 0)",
            exact_of(springs_literal_signs)),
    Reading("a3", "a", "springs: preload 0.081 N*m is the torque at the stowed angle",
            exact_of(springs_preload_at_stow)),
    Reading("b1", "b", "yoke mass centre from the other end, e1 = l1 - e1 = 0.24 m",
            exact_of(yoke_com(lambda b: b.length_m - b.com_m))),
    Reading("c1", "c", "Table 1 inertia about the hinge, J_c = J - m e^2",
            nonphysical(inertia_about_hinge_reason, inertia(lambda b: b.inertia_kgm2 - b.mass_kg * b.com_m**2))),
    Reading("c2", "c", "parallel-axis term counted twice, J_c = J + m e^2",
            exact_of(inertia(lambda b: b.inertia_kgm2 + b.mass_kg * b.com_m**2))),
    Reading("d1", "d", "maximum on a 1-deg grid (faithful curve)", grid_max(1.0)),
    Reading("d2", "d", "maximum on a 0.1-deg grid (faithful curve)", grid_max(0.1)),
    Reading("d3", "d", "cubic of ccl_opt (5 samples 2 deg apart at the 1-deg peak)", cubic_ccl_opt),
    Reading("d4", "d", "cubic through 4 samples on [0, 10] deg", cubic_window(10.0)),
    Reading("d5", "d", "cubic through 4 samples on [0, 20] deg", cubic_window(20.0)),
    Reading("d6", "d", "cubic through 4 samples on [0, 30] deg", cubic_window(30.0)),
    Reading("d7", "d", "diagnostic: faithful curve at Table 3's angle", at_paper_angle),
    Reading("e0", "e", "Eq. 34 as cos((d_j - d_k) theta1), independent evaluation (check = a0)", custom_max("eq17")),
    Reading("e1", "e", "Eq. 34 literal, cos(d_j - d_k)*theta1, J' = dJ/dtheta1", custom_max("literal")),
    Reading("e2", "e", "Eq. 34 and Eq. 36 literal (J' = -2 sum ... (d_j-d_k) sin(d_j-d_k)*theta1)",
            custom_max("literal36")),
    Reading("f1", "f", "yoke mass centre at mid-length, e1 = l1/2 = 0.33 m", exact_of(yoke_com(lambda b: b.length_m / 2))),
    Reading("f2", "f", "spring stiffness N*mm/deg used as per radian (k/57.3)", exact_of(springs_per_rad_slip)),
    Reading("f3", "f", "n counts panels without the yoke",
            structural_only("Table 3 lists n - 1 CCLs for each n and its header says 'including yoke'; "
                            "an n-panel-plus-yoke array would have n CCLs")),
    Reading("f4", "f", "cable stiffness, pretension or pulley radii",
            structural_only("tau_ii of Eq. 45 does not contain k_c, T0 or R: the ideal torques are "
                            "constraint torques (only dF = tau/(2R) depends on R)")),
)

NOTES = {
    "e1": "dimensionally the literal term is an inertia times an angle: its value changes 57x between "
          "theta1 in rad and in deg, it makes the cross terms vanish at theta1 = 0 where Eq. 17 has "
          "cos(alpha_j - alpha_k) = 1 (the straight, deployed array), and Eq. 36 is the derivative of "
          "the cos((d_j - d_k) theta1) reading, not of this one",
    "e2": "literal Eq. 36 is not the derivative of literal Eq. 34, so Eqs. 40-41 contradict each other "
          "(energy is not conserved along this motion)",
    "a3": "with the printed signs at the stowed angle the odd panel springs would even push away from "
          "deployment; either way the array stops before latching",
}


def evaluate_all(n_values=N_VALUES, readings=READINGS) -> pd.DataFrame:
    t3 = table3().set_index(["n", "ccl"])
    faithful = {n: max_sync_torque(paper_array(n), "exact").set_index("ccl") for n in n_values}
    rows = []
    for rd in readings:
        for n in n_values:
            for r in rd.evaluate(n):
                tp, thp = t3.loc[(n, r["ccl"])]
                tf = float(faithful[n].loc[r["ccl"], "tau_max_Nm"])
                thf = float(faithful[n].loc[r["ccl"], "theta1_deg"])
                tau, th = r["tau_Nm"], r["theta1_deg"]
                note = r["note"]
                if rd.id in NOTES and NOTES[rd.id] not in note:
                    note = (note + "; " if note else "") + NOTES[rd.id]
                rows.append(
                    {
                        "reading": rd.id,
                        "group": rd.group,
                        "label": rd.label,
                        "n": n,
                        "ccl": r["ccl"],
                        "status": r["status"],
                        "tau_paper_Nm": tp,
                        "theta1_paper_deg": thp,
                        "tau_faithful_Nm": tf,
                        "theta1_faithful_deg": thf,
                        "tau_reading_Nm": tau,
                        "theta1_reading_deg": th,
                        "dev_tau_vs_paper_pct": 100 * (tau - tp) / tp,
                        "dev_theta1_vs_paper_pct": 100 * (th - thp) / thp,
                        "diff_theta1_vs_paper_deg": th - thp,
                        "dev_tau_vs_faithful_pct": 100 * (tau - tf) / tf,
                        "note": note,
                    }
                )
    return pd.DataFrame(rows)


def summarize(df: pd.DataFrame) -> pd.DataFrame:
    out = []
    for rid, g in df.groupby("reading", sort=False):
        fin = g[np.isfinite(g.dev_tau_vs_paper_pct)]
        row = {"reading": rid, "group": g.group.iloc[0], "label": g.label.iloc[0],
               "status": ", ".join(sorted(set(g.status))), "rows": len(g), "rows_evaluated": len(fin)}
        if len(fin):
            k = fin.dev_tau_vs_paper_pct.abs().idxmax()
            c1 = fin[fin.ccl == 1]
            row.update(
                max_abs_dev_tau_vs_paper_pct=float(abs(fin.dev_tau_vs_paper_pct.loc[k])),
                min_dev_tau_vs_paper_pct=float(fin.dev_tau_vs_paper_pct.min()),
                max_dev_tau_vs_paper_pct=float(fin.dev_tau_vs_paper_pct.max()),
                worst_n=int(fin.n.loc[k]),
                worst_ccl=int(fin.ccl.loc[k]),
                max_abs_dev_tau_ccl1_vs_paper_pct=float(c1.dev_tau_vs_paper_pct.abs().max()) if len(c1) else math.nan,
                max_abs_diff_theta1_vs_paper_deg=float(fin.diff_theta1_vs_paper_deg.abs().max()),
                max_abs_dev_tau_vs_faithful_pct=float(fin.dev_tau_vs_faithful_pct.abs().max()),
            )
        else:
            row.update(max_abs_dev_tau_vs_paper_pct=math.nan, min_dev_tau_vs_paper_pct=math.nan,
                       max_dev_tau_vs_paper_pct=math.nan, worst_n=None, worst_ccl=None,
                       max_abs_dev_tau_ccl1_vs_paper_pct=math.nan, max_abs_diff_theta1_vs_paper_deg=math.nan,
                       max_abs_dev_tau_vs_faithful_pct=math.nan)
        row["note"] = g.note.iloc[0]
        out.append(row)
    res = pd.DataFrame(out)
    for col in ("worst_n", "worst_ccl"):
        res[col] = res[col].astype("Int64")
    return res


def markdown(summary: pd.DataFrame) -> str:
    lines = [
        "# Table 3 gap analysis: largest gap per reading",
        "",
        "Gap = 100 (reading - paper)/paper on the signed maximum torque, largest |gap| over all rows",
        "n = 2..6, every CCL (a positive gap: the reading's |tau| is larger than the paper's). Each",
        "reading is fixed in advance; none is fitted. 'faithful' is a0; 'change vs faithful' is the",
        "largest |reading - a0|/|a0| in %.",
        "",
        "| reading | what was read differently | status | largest gap to Table 3 | range of gaps | CCL-1 only | largest angle gap | change vs faithful |",
        "|---|---|---|---|---|---|---|---|",
    ]
    fmt = lambda v, u: "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.1f}{u}"
    for r in summary.itertuples():
        where = "" if pd.isna(r.worst_n) else f" (n={int(r.worst_n)}, CCL-{int(r.worst_ccl)})"
        rng = ("—" if not math.isfinite(r.min_dev_tau_vs_paper_pct)
               else f"{r.min_dev_tau_vs_paper_pct:+.1f} .. {r.max_dev_tau_vs_paper_pct:+.1f} %")
        lines.append(
            f"| {r.reading} | {r.label} | {r.status} | {fmt(r.max_abs_dev_tau_vs_paper_pct, ' %')}{where} | {rng} | "
            f"{fmt(r.max_abs_dev_tau_ccl1_vs_paper_pct, ' %')} | {fmt(r.max_abs_diff_theta1_vs_paper_deg, ' deg')} | "
            f"{fmt(r.max_abs_dev_tau_vs_faithful_pct, ' %')} |"
        )
    lines += ["", "Notes per reading (first row's note):", ""]
    for r in summary.itertuples():
        if r.note:
            lines.append(f"- **{r.reading}**: {r.note}")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"results folder (default {DEFAULT_OUT})")
    args = ap.parse_args(argv)
    with results_folder(args.out, "table3_gap_analysis", "script",
                        resolved={"script": "python -m ccl_opt.paper.table3_gap", "n_values": list(N_VALUES),
                                  "readings": {r.id: r.label for r in READINGS}}) as rf:
        df = evaluate_all()
        # the independent evaluation must reproduce the faithful maximum, or its readings mean nothing
        e0 = df[df.reading == "e0"]
        check = float(e0.dev_tau_vs_faithful_pct.abs().max())
        check_th = float((e0.theta1_reading_deg - e0.theta1_faithful_deg).abs().max())
        if not (check < 1e-6 and check_th < 1e-5):
            raise RuntimeError(f"e0 (independent Eq. 34 evaluation) differs from a0 by {check:.3g} % / {check_th:.3g} deg")
        summary = summarize(df)
        rf.write_csv("gap_analysis.csv", df)
        rf.write_csv("gap_summary.csv", summary)
        rf.write_text("gap_summary.md", markdown(summary))
        rf.meta["checks"] = {"e0_vs_a0_max_abs_dev_tau_pct": check, "e0_vs_a0_max_abs_diff_theta1_deg": check_th}
    print(markdown(summary))
    print(f"results in {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
