"""The accuracy-driven step: one rule, applied by :func:`auto` to one deployment and by
the ensemble engine (:mod:`ccl_opt.simulation.ensemble`) to each of many, elementwise.

A step-halving probe with a Richardson error estimate. Trial step h0 = the scheme's auto
step (``Scheme.auto_step_rad``) / w_max (w_max the fastest linearized mode along the
ideal path) scaled by (rtol/1e-4)^(1/order), capped at ``AUTO_DT_MAX_S``
(:func:`trial_step`). The array is run at h and at H = 2h; the quantities of interest Q
(t_deploy, every max |dF_i|, every max |async_i|) of the two runs give
d = max_i |Q_i(H) - Q_i(h)| / |Q_i(h)| and the Richardson error estimates
err(h) = d / (r^q - 1), err(H) = d r^q / (r^q - 1), r = H/h, with q = ``PEAK_ORDER`` (the
cubic Hermite peak refinement's order 4, or the scheme's if lower). The larger step whose
estimate is <= rtol and whose measured energy error is <= ``ENERGY_TOL_PER_RTOL`` rtol is
accepted (:func:`judge`). Otherwise the old fine run becomes the coarse one and a new
fine step h' = f h is run, with the one refinement factor of :func:`refine_factor`.
"""

from __future__ import annotations

import math
import os

import numpy as np

from ccl_opt.integrator import scheme_of, scheme_order
from ccl_opt.simulation.kernels import fastest_mode_rad_s, out_layout, output_functions
from ccl_opt.simulation.loop import TransitionBudgetExceeded, run
from ccl_opt.simulation.outputs import energy_error, peaks, quantities

#: Scheme of the accuracy-driven default (explicit, order 6: the cheapest per accuracy
#: on these non-stiff-in-practice problems, see the ``simulate`` docstring).
AUTO_SCHEME = "rk6"
DEFAULT_RTOL = 1e-4
#: Order assumed in the Richardson estimate: the smaller of the scheme's order and the
#: cubic Hermite peak refinement's 4 (the conservative choice).
PEAK_ORDER = 4
#: Energy criterion of the accuracy-driven step: energy_rel_error <= ENERGY_TOL_PER_RTOL * rtol.
ENERGY_TOL_PER_RTOL = 1e-2
MAX_HALVINGS = 12
#: Bounds of the refinement factor f (h' = f h, :func:`refine_factor`). At most a halving
#: per refinement: the pair the factor is extrapolated from has just failed, and a failed
#: pair is the least asymptotic one (stiff cables, paper n = 3 and 6 at k = 1e8-1e9 N/m: the
#: run at 2h had 140-520x the error of the run at h, where q = 4 assumes 16x, so f_Q came
#: out 0.25-0.43 where 0.5 met rtol).
REFINE_MIN, REFINE_MAX = 0.5, 0.75
#: The probe's run at 2h is given up (as a diverged run is) once it has located more than
#: FACTOR x (the run at h's transitions) + EXTRA transitions: n = 6 at k = 1e10 N/m, where
#: the run at h has 9, the run at 2h went through thousands of spurious slack intervals
#: (70 s of the 74 s simulate took). A genuine grazing slack interval adds two.
TRANSITION_BUDGET_FACTOR, TRANSITION_BUDGET_EXTRA = 2, 8
#: Cap of the first trial step (s).
AUTO_DT_MAX_S = 0.05
#: Share of the machine's memory that a refined run of the accuracy-driven step may take
#: with the run it is compared with (its nodes: states and outputs); None: no limit.
AUTO_MEMORY_FRACTION = 0.5


def rel_diff(a: np.ndarray, b: np.ndarray) -> float:
    """max_i |a_i - b_i| / |b_i| over the entries both runs have (inf where a latch or a
    lock is in one run and not in the other)."""
    if a.shape != b.shape or not np.array_equal(np.isnan(a), np.isnan(b)):
        return math.inf
    keep = ~np.isnan(a)
    a, b = a[keep], b[keep]
    scale = np.maximum(np.abs(b), 1e-300)
    return float(np.max(np.abs(a - b) / scale)) if a.size else 0.0


def trial_step(w_max, scheme: str, rtol: float):
    """First trial step, elementwise: the scheme's ``auto_step_rad`` / w_max (w_max the
    fastest linearized mode, :func:`ccl_opt.simulation.kernels.fastest_mode_rad_s`) scaled
    by (rtol/1e-4)^(1/order), capped at AUTO_DT_MAX_S."""
    s = scheme_of(scheme)
    return np.minimum(AUTO_DT_MAX_S, s.auto_step_rad / w_max * (rtol / 1e-4) ** (1.0 / s.order))


def judge(d, ratio, order: int, energy_coarse, energy_fine, rtol: float, e_tol: float):
    """The acceptance test of a pair of runs at H = ratio h (coarse) and h (fine), elementwise:
    d the relative difference of their quantities. Returns (take_coarse, take_fine,
    est_coarse, est_fine): the coarse run is taken when its Richardson estimate
    err(H) = d r^q / (r^q - 1) is <= rtol and its energy error <= e_tol, else the fine one
    when err(h) = d / (r^q - 1) and its energy error pass."""
    d, ratio = np.asarray(d, dtype=float), np.asarray(ratio, dtype=float)
    rq = ratio**order
    with np.errstate(invalid="ignore"):
        est_fine = d / (rq - 1)
        est_coarse = d * rq / (rq - 1)
        take_coarse = (est_coarse <= rtol) & (np.asarray(energy_coarse) <= e_tol)
        take_fine = ~take_coarse & (est_fine <= rtol) & (np.asarray(energy_fine) <= e_tol)
    return take_coarse, take_fine, est_coarse, est_fine


def refine_factor(est_fine, energy_fine, rtol: float, e_tol: float, order: int, energy_order: int):
    """The next fine step's factor f (h' = f h) of the accuracy-driven step, elementwise:

    * from the Richardson estimate of the fine run, f_Q = 0.9 (rtol / est_fine)^(1/order),
      where the estimate is finite (NaN or inf: no usable coarse run);
    * where the fine run's energy error is above e_tol, f_E = 0.9 (e_tol / E)^(1/energy_order)
      (the energy error of an explicit scheme goes like h^order: measured 45-64x between
      h and 2h for rk6 on the paper's n = 4 array);
    * the smaller of the two that exist, else 0.5 (halving), clipped to
      [``REFINE_MIN``, ``REFINE_MAX``] = [1/2, 3/4]."""
    est = np.asarray(est_fine, dtype=float)
    E = np.asarray(energy_fine, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        fq = np.where(np.isfinite(est), 0.9 * (rtol / np.maximum(est, 1e-300)) ** (1.0 / order), np.nan)
        fe = np.where(E > e_tol, 0.9 * (e_tol / E) ** (1.0 / energy_order), np.nan)
    f = np.fmin(fq, fe)
    return np.clip(np.where(np.isnan(f), 0.5, f), REFINE_MIN, REFINE_MAX)


def signature(tr) -> tuple:
    """The sequence of located transitions of a run (kind, hinge or CCL, strand, sense)."""
    return tuple((e["kind"], e["index"], e["strand"], e["rising"]) for e in tr.events)


def auto(array, p, scheme, rtol, t_max_s, chunk_steps, compile_c, cable_law="linear", stop="latch1"):
    """Step-halving probe with a Richardson error estimate (module docstring; the
    shortcuts are in :func:`ccl_opt.simulation.simulate`'s docstring). Returns ((trajectory,
    peaks, quantities, energy error) of the chosen run, its estimate, the probes: (step,
    steps computed; None where it diverged))."""
    order = min(scheme_order(scheme), PEAK_ORDER)
    h = float(trial_step(fastest_mode_rad_s(array), scheme, rtol))
    e_tol = ENERGY_TOL_PER_RTOL * rtol
    probes = []

    def attempt(hh, max_transitions=None):
        try:
            tr = run(array, p, scheme, hh, t_max_s, chunk_steps, compile_c, cable_law, stop,
                     max_transitions=max_transitions)
        except FloatingPointError:
            probes.append((hh, None))
            return None
        except TransitionBudgetExceeded as err:
            probes.append((hh, err.steps))
            return None
        probes.append((hh, tr.steps))
        pk = peaks(tr)
        return tr, pk, quantities(tr, pk, stop), energy_error(tr)

    fine = attempt(h)
    coarse = None
    if fine is not None and fine[3] <= e_tol:  # a fine run over the energy criterion: 2h cannot be returned
        # a run at 2h through many more transitions than the run at h is no partner for it
        # (its slack intervals are the step's, not the array's): given up like a diverged run
        coarse = attempt(2 * h, TRANSITION_BUDGET_FACTOR * len(fine[0].events) + TRANSITION_BUDGET_EXTRA)
    h_coarse = 2 * h
    for _ in range(MAX_HALVINGS):
        est_fine = math.inf
        if fine is not None and coarse is not None and fine[0].latched == coarse[0].latched:
            take_c, take_f, est_c, est_f = judge(rel_diff(coarse[2], fine[2]), h_coarse / h, order, coarse[3],
                                                 fine[3], rtol, e_tol)
            if take_c:
                return coarse, float(est_c), probes
            if take_f:
                return fine, float(est_f), probes
            est_fine = float(est_f)
            if signature(fine[0]) != signature(coarse[0]):
                est_fine = math.inf  # runs through different transitions: no extrapolation from them
        f = float(refine_factor(est_fine, fine[3] if fine is not None else math.nan, rtol, e_tol, order,
                                scheme_order(scheme)))
        if fine is not None:
            coarse, h_coarse = fine, h
        h = h * f
        if coarse is not None:  # the length of a finished run (none finished yet: nothing to scale)
            check_refined_run_size(array, h, float(coarse[0].t[-1]), rtol, probes, compile_c, cable_law)
        fine = attempt(h)
    raise RuntimeError(f"simulate: no step met rtol = {rtol:g} after {MAX_HALVINGS} refinements (last h = {h:g} s)")


def physical_memory_bytes() -> float:
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return math.inf


def check_refined_run_size(array, h, t_end_s, rtol, probes, compile_c, cable_law) -> None:
    """Refuse a refinement whose run would not fit in memory: each refinement makes the
    step at most 2x smaller, and runs that keep missing rtol (or keep disagreeing on their
    transitions) would otherwise go on until the machine's memory is exhausted (seen at
    n = 6, k = 1e10 N/m before a detection bug was fixed: 5.7 GB after 10 minutes)."""
    if AUTO_MEMORY_FRACTION is None:
        return
    outs = output_functions(array.n, compile_c, cable_law, any(hg.latch_lock for hg in array.hinges))
    rows = 2 * array.n + sum(out_layout(outs)[1])
    nodes = t_end_s / h
    need = 2 * nodes * rows * 8.0
    have = AUTO_MEMORY_FRACTION * physical_memory_bytes()
    if need > have:
        tried = ", ".join(f"{hh:.3g} s" + ("" if k is None else f" ({k} steps)") for hh, k in probes)
        raise RuntimeError(
            f"simulate: no step met rtol = {rtol:g} at the steps tried ({tried}); the next refinement, "
            f"h = {h:.3g} s, would take about {nodes:.3g} steps and {need / 1e9:.1f} GB with the run it is "
            f"compared with, over {AUTO_MEMORY_FRACTION:.0%} of this machine's {have / AUTO_MEMORY_FRACTION / 1e9:.1f} "
            f"GB; pass dt_s (and scheme) for a fixed step, or a larger rtol")
