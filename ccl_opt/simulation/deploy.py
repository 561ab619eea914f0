"""``simulate()``: one flexible-cable deployment on the project's own integrator (Eq. 21
with Eqs. 26-29), from release to the latch or to the settled motion, and its result,
:class:`Deployment`.

The array is released at rest from its stowed angles. The run ends at the latch, when
theta_1 reaches 0 (the crossing located inside the last step by a cubic Hermite
interpolant of theta_1 and one step of the run's own integrator onto that time), or goes
on through every hinge's latch-up until the motion has settled. The jobs are the
package's modules: the event loop (:mod:`~ccl_opt.simulation.loop`), the events
(:mod:`~ccl_opt.simulation.events`), the step control
(:mod:`~ccl_opt.simulation.step_control`) and the outputs
(:mod:`~ccl_opt.simulation.outputs`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ccl_opt.array import DEG, Array
from ccl_opt.compile import Prebuilt, compiler, prebuild
from ccl_opt.integrator import check_scheme, chunked_steppers_build
from ccl_opt.laws import cable_law as cable_law_of
from ccl_opt.model import build_model
from ccl_opt.simulation import outputs
from ccl_opt.simulation.kernels import SMALL_CHUNK, mass_matrix_build, output_build, rhs_build
from ccl_opt.simulation.loop import run
from ccl_opt.simulation.outputs import LATCH_COLUMNS, SLACK_COLUMNS
from ccl_opt.simulation.step_control import AUTO_SCHEME, DEFAULT_RTOL, auto

#: Default cable law of :func:`simulate`: strands carry tension only. The paper's
#: reproductions pass ``cable_law="linear"``.
DEFAULT_CABLE_LAW = "tension_only"
STOP_MODES = ("latch1", "settled")


@dataclass
class Deployment:
    """Result of :func:`simulate`.

    Attributes:
        history: DataFrame with ``t_s``, per hinge ``theta{i}_deg`` and
            ``dtheta{i}_rad_s``, per CCL ``dF_ccl{i}_N``, ``tau_ccl{i}_Nm`` (tau_ii, the
            torque of CCL i at hinge i, Eq. 29) and ``async_ccl{i}_deg``, and ``E_J``
            (kinetic plus potential energy). The last row is the interpolated latch.
        summary: one-row DataFrame (see :func:`simulate`).
        slack_intervals: rows ``ccl``, ``t_start_s``, ``t_end_s``, ``max_excess_N``
            for every interval with |dF_i| > T0_i at the integrator nodes.
        latched: whether theta_1 reached 0 within ``t_max_s``.
        dt_s, scheme: the step and scheme of the returned run.
        step_rule: ``auto`` (accuracy-driven, see :func:`simulate`) or ``fixed``.
        est_rel_error: the Richardson estimate of the largest relative error of
            t_deploy, max |dF_i| and max |async_i| (``auto`` only, else NaN).
        latches: per hinge that latched (``LATCH_COLUMNS``): latch time, latch speed,
            stop contacts, peak latch torque (NaN without a stop) and its time, peak
            strand tension of its CCLs from the latch on.
        cable_law, stop: as passed to :func:`simulate`.
        settled: with ``stop="settled"``, whether the settling test was met before t_max.

    The history also has per CCL ``T_plus_ccl{i}_N``, ``T_minus_ccl{i}_N`` (strand
    tensions) and per hinge ``tau_spring{i}_Nm``, ``F_fric{i}_Nm`` (Coulomb capacity),
    ``tau_fric{i}_Nm`` (the smoothed friction torque) and ``tau_latch{i}_Nm`` (stop
    force, >= 0). ``slack_intervals`` has the columns ``SLACK_COLUMNS`` (see
    :func:`~ccl_opt.simulation.outputs.slack_intervals`).
    """

    #: the summary's values (one dict; :attr:`summary` is its one-row DataFrame, built on
    #: first access, as are :attr:`slack_intervals` and :attr:`latches` from their rows:
    #: the four DataFrames cost 1-2 ms a call, as much as a Monte Carlo sample's
    #: integration, and the Monte Carlo path reads only :meth:`row`)
    _summary_row: dict = field(repr=False)
    _slack_rows: list = field(repr=False)
    latched: bool
    dt_s: float
    scheme: str
    step_rule: str = "fixed"
    est_rel_error: float = float("nan")
    _latch_rows: list = field(default_factory=list, repr=False)
    cable_law: str = "linear"
    stop: str = "latch1"
    settled: bool = False
    #: the history's source: ``(array, trajectory)``, built into the DataFrame on first
    #: access of :attr:`history` (a stiff run has 10^5-10^6 nodes: 0.3 s and 100+ MB that
    #: a caller reading only the summary, as the Monte Carlo and sizing paths do, never
    #: pays for)
    _history_source: tuple | None = field(default=None, repr=False, compare=False)
    _frames: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def history(self) -> pd.DataFrame:
        """The node history (see the class docstring), built on first access."""
        if "history" not in self._frames:
            array, tr = self._history_source
            self._frames["history"] = outputs.history(array, tr)
            self._history_source = None
        return self._frames["history"]

    @property
    def summary(self) -> pd.DataFrame:
        """One-row DataFrame of the summary values (see :func:`simulate`)."""
        if "summary" not in self._frames:
            self._frames["summary"] = pd.DataFrame([self._summary_row])
        return self._frames["summary"]

    @property
    def slack_intervals(self) -> pd.DataFrame:
        """The slack intervals (``SLACK_COLUMNS``, see :func:`~ccl_opt.simulation.outputs.slack_intervals`)."""
        if "slack" not in self._frames:
            self._frames["slack"] = pd.DataFrame(self._slack_rows, columns=SLACK_COLUMNS)
        return self._frames["slack"]

    @property
    def latches(self) -> pd.DataFrame:
        """The latch rows (``LATCH_COLUMNS``, see :func:`~ccl_opt.simulation.outputs.latch_rows`)."""
        if "latches" not in self._frames:
            self._frames["latches"] = pd.DataFrame(self._latch_rows, columns=LATCH_COLUMNS)
        return self._frames["latches"]

    def row(self) -> dict:
        """The summary values as a dict of Python scalars (what ``summary.iloc[0]`` holds)."""
        return {k: (v.item() if isinstance(v, np.generic) else v) for k, v in self._summary_row.items()}


#: structure key -> its Prebuilt (waited for by the next simulate of that structure)
_PREBUILT: dict = {}


_PREBUILT: dict = {}


def prebuild_simulate(array: Array, dt_s: float | None = None, scheme: str | None = None, chunk_steps: int = 128,
                      cable_law: str = DEFAULT_CABLE_LAW, wait: bool = True) -> Prebuilt:
    """Compile what :func:`simulate` with these arguments runs (its chunks, right-hand
    side, node outputs and mass-matrix maps) with the gcc runs side by side
    (:func:`ccl_opt.compile.prebuild`): a cold cache's first simulate at n = 6 needs
    about 2.5 s of gcc in 4-5 libraries. simulate calls it once per structure and
    process; ``wait=False`` lets a caller compile something else meanwhile (the sizing
    NLP's trajectory). Of ``dt_s`` only whether it is given matters (the fixed-step
    default scheme, no trial-step mass matrices). A warm cache: a few file lookups."""
    n = array.n
    scheme = scheme or ("rk4" if dt_s is not None else AUTO_SCHEME)
    lock = any(h.latch_lock for h in array.hinges)
    key = (n, scheme, chunk_steps, cable_law, lock, dt_s is None)
    if key in _PREBUILT:
        if wait:
            _PREBUILT[key].wait()  # started with wait=False: finished before its libraries are used
        return _PREBUILT[key]
    if compiler() is None:
        return Prebuilt([])
    builds = [chunked_steppers_build(n, scheme, (chunk_steps, min(SMALL_CHUNK, chunk_steps), 1), cable_law, lock),
              output_build(n, cable_law, lock), rhs_build(n, cable_law, lock)]
    if dt_s is None:
        builds.append(mass_matrix_build(n, 7))
    if lock:
        builds.append(mass_matrix_build(n, 1))
    pending = _PREBUILT[key] = prebuild(builds, wait=wait)
    return pending


def simulate(
    array: Array,
    dt_s: float | None = None,
    scheme: str | None = None,
    t_max_s: float = 600.0,
    chunk_steps: int = 128,
    compile_c: bool = True,
    rtol: float = DEFAULT_RTOL,
    cable_law: str = DEFAULT_CABLE_LAW,
    stop: str = "latch1",
) -> Deployment:
    """Deploy ``array`` from its stowed angles at rest to the latch (theta_1 = 0), or
    through every hinge's latch-up until the motion has settled.

    Args:
        dt_s: fixed step in s (expert override: the run is taken as is, no error
            control). Default: the accuracy-driven step below.
        scheme: a name of :data:`ccl_opt.integrator.SCHEMES` (``rk4``, ``rk6``, ``gl4``, or
            one registered). Default ``rk6`` for the accuracy-driven step, ``rk4`` with an
            explicit ``dt_s``.
        t_max_s: give up (``latched=False``) if theta_1 has not reached 0 by then.
        chunk_steps: steps per compiled call.
        compile_c: compile to C (cached); False runs on CasADi's VM.
        rtol: relative accuracy of the accuracy-driven step (ignored with ``dt_s``).
        cable_law: a name of :data:`ccl_opt.laws.CABLE_LAWS`: ``"tension_only"`` (the
            default: a strand never pushes) or ``"linear"`` (Eq. 29 as the paper writes it,
            both strands always carrying T0 +- dF; the paper's reproductions use it so that
            their numbers stay comparable), or one registered. With ``"linear"`` the slack
            intervals are only flagged at the nodes.
        stop: ``"latch1"`` (default): the run ends when theta_1 reaches 0, as in the
            paper. ``"settled"``: the run goes on through every hinge's latch-up, which
            needs a latch stop (``Hinge.latch_stiffness_Nm_per_rad > 0``) at every hinge,
            until every hinge has latched and, for a trailing window of
            ``SETTLE_PERIODS`` periods of the slowest mode of the latched array, every
            |dtheta_i| stays below ``SETTLE_RTOL`` x the largest latch speed (or t_max_s).

    **Transitions.** Every kink or jump of the force laws -- a strand going slack or taut
    again (T0_i +- dF_i = 0), a hinge meeting or leaving its stop (pen_i = 0), the stop
    force's clamp at 0 -- is a zero of an affine switching function of the state. After
    each compiled chunk the switching functions are evaluated at the nodes; in the first
    step where one changes sign the crossing is located (cubic Hermite of g with its
    rates, then Newton on the step fraction with the run's own integrator), two nodes a
    hair before and past it are stored, the rest of the chunk is discarded and the
    integration restarts from the node past it. So no step straddles a transition and the
    scheme keeps its order (measured in ``tests/test_physics.py``).

    **Accuracy-driven step** (no ``dt_s``): a step-halving probe with a Richardson error
    estimate. Trial step h0 = the scheme's ``auto_step_rad`` / w_max (w_max the fastest
    linearized mode along the ideal path) scaled by (rtol/1e-4)^(1/order). The array is
    run at h and at H = 2h; the quantities of interest Q = (t_deploy, every max |dF_i|,
    every max |async_i|) of the two runs give d = max_i |Q_i(H) - Q_i(h)| / |Q_i(h)| and
    the Richardson error estimates err(h) = d / (r^q - 1), err(H) = d r^q / (r^q - 1),
    r = H/h, with q = 4 (the cubic Hermite peak refinement's order; rk6 is order 6, so
    the estimate is conservative in the asymptotic range). The larger step whose
    estimate is <= rtol and whose measured energy error (``energy_rel_error``, no
    reference needed) is <= 1e-2 rtol is accepted. Otherwise the old fine run becomes
    the coarse one and a new fine step h' = f h is run, f = 0.9 (rtol/err(h))^(1/q)
    (or what the energy error asks, with order 6, if smaller), clipped to [1/2, 3/4]
    (:func:`refine_factor`: at most a halving, since the pair it extrapolates from has
    just failed and is the least asymptotic one), and the test repeated on (h', h).
    Three shortcuts (they change which runs are made, not the acceptance test):

    * a first run at h over the energy criterion skips the run at 2h (whose energy error
      is about 2^6 times larger, 45-64x measured, so it would not be returned) and
      refines from its energy error alone;
    * a pair of runs through different sequences of transitions (a coarse run with
      spurious slack intervals, as stiff cables give at 2h) is not extrapolated from:
      the refinement is a halving;
    * a run at 2h that locates more than ``TRANSITION_BUDGET_FACTOR`` x (the run at h's
      transitions) + ``TRANSITION_BUDGET_EXTRA`` is given up there, as a diverged run is
      (n = 6 at k = 1e10 N/m: 185,650 spurious slack transitions and 62 s before this
      guard).

    Cost: typically 1.5 runs (one at h, one at 2h), or 2.3 runs (h, then 0.75 h) when the
    run at h misses the energy criterion; each refinement adds one run at the new step. A
    refinement whose run would take more than ``AUTO_MEMORY_FRACTION`` (half) of the
    machine's memory with the run it is compared with is refused with a RuntimeError (pass
    ``dt_s`` for a fixed step, or a larger rtol), as is a 13th refinement.
    The chosen run is returned, with ``dt_s``, ``scheme``,
    ``est_rel_error`` and the probe steps in the summary.

    Stiff cables: the explicit rk6 step shrinks like 1/sqrt(k) because the cable modes
    excited at release are never damped out in an undamped array and must be resolved
    for max |dF| (n = 6 at k = 1e9 N/m: 191k steps kept and 1.1 s; k = 1e10: 605k steps
    and 8 s, measured by ``benchmarks/bench_default_simulate.py``). The deployment time
    tends to the rigid-CCL limit's (:mod:`ccl_opt.ideal`; 2.3e-8 at k = 1e10), max |dF|
    only slowly (the ``paper_table45`` study's convergence rates, CCL-1 on the linear law:
    error ~ k^-0.1 to k^-0.6 undamped, 1.8-4.6 % at k = 1e10; k^-0.5 to k^-1 at a fixed
    cable damping ratio, 0.03-1.6 %) and not at all where a strand goes slack, so no
    automatic switch to the rigid limit is made.

    Peaks are refined between the nodes by the cubic Hermite interpolant of dF_i (and
    async_i) with their exact rates at the nodes (:func:`ccl_opt.integrator.hermite_peak`);
    slack intervals are flagged at the nodes.

    Summary columns: ``latched``, ``t_deploy_s``, per CCL ``max_abs_dF_ccl{i}_N``,
    ``t_max_dF_ccl{i}_s``, ``theta1_at_max_dF_ccl{i}_deg``, ``max_abs_tau_ccl{i}_Nm``,
    ``max_abs_async_ccl{i}_deg``, ``slack_ccl{i}``; per hinge ``dtheta{i}_latch_rad_s``;
    ``T_latch_J`` (kinetic energy at latch), ``energy_rel_error`` (max |E(t) - E(0)
    - W_nc(t)| / E(0), with W_nc the work of dampers and RHDA by the corrected
    trapezoidal rule; for an undamped array this is the plain energy drift), ``slack``,
    ``dt_s``, ``scheme``, ``n_steps``, ``step_rule`` (``auto`` or ``fixed``), ``rtol``
    and ``est_rel_error`` (auto only, else NaN), ``n_probe_steps`` (all steps computed,
    probes included), ``wall_s`` (the history DataFrame is built on the first access of
    ``Deployment.history``, outside this time).
    """
    if dt_s is not None and not (math.isfinite(dt_s) and dt_s > 0):
        raise ValueError(f"simulate: field 'dt_s' = {dt_s!r} must be a finite step > 0")
    if not (math.isfinite(t_max_s) and t_max_s > 0):
        raise ValueError(f"simulate: field 't_max_s' = {t_max_s!r} must be > 0")
    if not (math.isfinite(rtol) and 0 < rtol < 1):
        raise ValueError(f"simulate: field 'rtol' = {rtol!r} must be in (0, 1)")
    if scheme is None:
        scheme = "rk4" if dt_s is not None else AUTO_SCHEME
    check_scheme(scheme)
    if not cable_law_of(cable_law).simulated:
        raise ValueError(f"simulate: field 'cable_law' = {cable_law!r} is the sizing NLP's smoothed law; expected "
                         "'tension_only' (exact, the default) or 'linear'")
    if stop not in STOP_MODES:
        raise ValueError(f"simulate: field 'stop' = {stop!r}; expected one of {list(STOP_MODES)}")
    if stop == "settled":
        bad = [i + 1 for i, h in enumerate(array.hinges) if not h.has_latch]
        if bad:
            raise ValueError(f"simulate: stop = 'settled' needs a latch model at every hinge; hinge {bad[0]} has "
                             f"field 'latch_stiffness_Nm_per_rad' = 0.0 and 'latch_lock' = False, expected a "
                             f"stiffness > 0 or the lock")
    t_wall = time.perf_counter()
    if compile_c:
        prebuild_simulate(array, dt_s, scheme, chunk_steps, cable_law)
    model = build_model(array.n, cable_law)
    p = model.layout.pack(array)
    if dt_s is None:
        (tr, pk, _, e_err), est, probes = auto(array, p, scheme, rtol, t_max_s, chunk_steps, compile_c, cable_law, stop)
        probe_steps = sum(k for _, k in probes if k is not None)
        rule = "auto"
    else:
        tr = run(array, p, scheme, dt_s, t_max_s, chunk_steps, compile_c, cable_law, stop)
        pk, e_err = outputs.peaks(tr), outputs.energy_error(tr)
        est, rule, probe_steps = float("nan"), "fixed", tr.steps
    slack = outputs.slack_intervals(array, tr)
    summ = outputs.summary(array, model, p, tr, pk, slack, e_err)
    lrows = outputs.latch_rows(array, tr, pk)
    summ.update(cable_law=cable_law, stop=stop, settled=tr.settled, t_end_s=float(tr.t[-1]),
                n_transitions=sum(1 for e in tr.events if e["kind"] != "end"))
    lat = {r["hinge"]: r for r in lrows}
    for i in range(array.n):
        r = lat.get(i + 1)
        for key, col in (("t_latch_hinge{}_s", "t_latch_s"), ("latch_speed_hinge{}_rad_s", "latch_speed_rad_s"),
                         ("peak_latch_torque_hinge{}_Nm", "peak_latch_torque_Nm"),
                         ("peak_tension_latchup_hinge{}_N", "peak_tension_latchup_N"),
                         ("latch_impulse_hinge{}_Nms", "latch_impulse_Nms")):
            summ[key.format(i + 1)] = float(r[col]) if r is not None else float("nan")
    summ.update(dt_s=tr.dt_s, scheme=scheme, n_steps=tr.steps, step_rule=rule,
                rtol=rtol if rule == "auto" else float("nan"), est_rel_error=est, n_probe_steps=probe_steps,
                wall_s=math.nan)
    # the motorization margin from the node arrays (motorization_margin's numbers: the
    # history's columns are these arrays), into the summary before it becomes a DataFrame
    n = array.n
    mos = [r["mos"] for r in outputs.margin_rows(array, tr.t, tr.out["tau_s"], tr.out["F_fr"], tr.X[:n] / DEG, lrows)]
    for i, v in enumerate(mos):
        summ[f"mos_sim_hinge{i + 1}"] = v
    summ["mos_sim_min"] = float(np.min(mos))
    summ["wall_s"] = time.perf_counter() - t_wall
    return Deployment(summ, slack, tr.latched, tr.dt_s, scheme, rule, est, _latch_rows=lrows,
                      cable_law=cable_law, stop=stop, settled=tr.settled, _history_source=(array, tr))
