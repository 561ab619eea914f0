"""The allowable cable load through every hinge's latch-up as rows of the sizing problem.

The deployment the problem sizes ends at the latch of hinge 1 (theta_1 = 0); with an
allowable load and a latch model (stop or perfect lock) at every hinge, the strand
tensions may peak later, through the latch-up. Those peaks L_i(z) come from the
simulator (:func:`latchup_peaks`, ``simulate(stop="settled")``), so they enter by
successive linearization: each round adds, for every hinge with L_i above LATCHUP_NEAR of
the tightened allowable A, the row

    L_i(z0) + dL_i/dz (z - z0) <= A        (dL/dz by central differences)

linearized at the last solution z0, re-solves from z0 and re-evaluates, until every peak
is within A or ``latchup_rounds`` rounds are spent (the verification then decides: it
re-simulates every latch-up against the untightened allowable).
"""

from __future__ import annotations

import numpy as np

from ccl_opt.array import Array
from ccl_opt.simulation import simulate
from ccl_opt.sizing import local as L
from ccl_opt.sizing.problem import SizingProblem

#: Central-difference step of the latch-up gradients in the problem's scaled variables
#: (log10 k/k_ref, T0/T_ref, pulley scale); the peaks come from simulate at LATCHUP_RTOL,
#: so the noise (~ LATCHUP_RTOL / step) stays ~2e-4 of the peak per unit of z. Measured on
#: the paper's n = 3 array with stops (tests/test_latchup_nlp.py): steps 1e-2 and 5e-3
#: differ by 2.6 % of the largest entry (the log10 k columns are curved), 5e-3 and 2.5e-3 by
#: 0.7 %: the truncation error at 5e-3 is about 1 %, enough for a linearization that the
#: next round corrects and the verification checks.
LATCHUP_FD_STEP = 5e-3
LATCHUP_RTOL = 1e-6
#: A hinge whose latch-up peak is above this fraction of the tightened allowable gets a row.
LATCHUP_NEAR = 0.9
#: The rounds stop once every peak is within the tightened allowable to this relative
#: tolerance (the linearization converges onto its bound from either side; the verification
#: still holds the design to the untightened allowable, 0.5 % above).
LATCHUP_TOL = 1e-4


def latchup_peaks(array: Array, rtol: float = 1e-4, t_max_s: float = 600.0) -> tuple[np.ndarray, float]:
    """Per hinge, the peak strand tension of the CCLs at that hinge from its latch on
    (``simulate(stop="settled")``, the latch-up load of the verification), NaN for a hinge
    that did not latch; and the latest time of those peaks (s)."""
    d = simulate(array, stop="settled", rtol=rtol, t_max_s=t_max_s)
    lat = d.latches.set_index("hinge")
    h = d.history
    t = h.t_s.to_numpy()
    peaks = np.full(array.n, np.nan)
    t_last = 0.0
    for i in range(array.n):
        if (i + 1) not in lat.index:
            continue
        after = t >= float(lat.t_latch_s[i + 1])
        T = np.zeros(int(after.sum()))
        for j in (i - 1, i):
            if 0 <= j < array.n - 1:
                T = np.maximum.reduce([T, h[f"T_plus_ccl{j + 1}_N"].to_numpy()[after],
                                       h[f"T_minus_ccl{j + 1}_N"].to_numpy()[after]])
        peaks[i] = float(lat.peak_tension_latchup_N[i + 1])
        t_last = max(t_last, float(t[after][int(np.argmax(T))]))
    return peaks, t_last


def _gradient(prob: SizingProblem, w: np.ndarray, t_peak_s: float) -> np.ndarray:
    """(n, nz) central differences of :func:`latchup_peaks` in z (one-sided at a bound),
    each run to a little past the latest peak (the peak is decided by then)."""
    t_max = t_peak_s + max(2.0, 0.1 * t_peak_s)
    G = np.zeros((prob.n, prob.nz))
    for j in range(prob.nz):
        hp = min(LATCHUP_FD_STEP, prob.ubz[j] - w[j])
        hm = min(LATCHUP_FD_STEP, w[j] - prob.lbz[j])
        wp, wm = w.copy(), w.copy()
        wp[j] += hp
        wm[j] -= hm
        Lp, _ = latchup_peaks(prob.sized_array(wp), LATCHUP_RTOL, t_max)
        Lm, _ = latchup_peaks(prob.sized_array(wm), LATCHUP_RTOL, t_max)
        G[:, j] = (Lp - Lm) / (hp + hm)
    return G


def latchup_rounds(prob: SizingProblem, sol: L.Solved, stats: dict, solve) -> L.Solved:
    """The rounds of the module docstring, from the solution ``sol``; ``solve(prob, w,
    stats)`` re-solves. Returns the last solution."""
    opt = prob.opt
    A = opt.allowable_load_N / (1.0 + opt.discretization_margin)
    hist = []
    stats["latchup_rounds"] = 0
    exit_ = "rounds spent"
    w = sol.w
    for r in range(opt.latchup_rounds + 1):
        L0, t_pk = latchup_peaks(prob.sized_array(w))
        hist.append(float(np.nanmax(L0)) if np.isfinite(L0).any() else float("nan"))
        if not np.isfinite(L0).all():
            exit_ = "a hinge did not latch"
            break
        if np.nanmax(L0) <= A * (1 + LATCHUP_TOL):
            exit_ = "within the allowable"
            break
        if r == opt.latchup_rounds:
            break
        G = _gradient(prob, w, t_pk)
        near = [i for i in range(prob.n) if L0[i] > LATCHUP_NEAR * A and np.all(np.isfinite(G[i]))]
        if not near:
            exit_ = "no finite gradient"
            break
        prob.cuts = [(G[i], float(L0[i] - G[i] @ w[: prob.nz]), i + 1) for i in near]
        sol = solve(prob, w, stats)
        w = sol.w
        stats["latchup_rounds"] += 1
        if not sol.ok:
            exit_ = f"IPOPT: {sol.status}"
            break
    stats["latchup_peak_N_history"] = hist
    stats["latchup_exit"] = exit_
    return sol
