"""Flexible-cable deployment simulation on the project's own integrator (Eq. 21 with
Eqs. 26-29), from release to latch.

The array is released at rest from its stowed angles. The run ends at the latch, when
theta_1 reaches 0; the crossing is located inside the last step by a cubic Hermite
interpolant of theta_1 (:func:`ccl_opt.integrator.hermite_crossing`) and the latch state
by one step of the run's own integrator onto that time (one Newton correction).

By default (no ``dt_s``) the scheme (rk6) and the step are chosen for accuracy: t_deploy
and every max |dF| and max |async| within ``rtol`` (default 1e-4) by a step-halving
probe with a Richardson estimate (see :func:`simulate`). An explicit ``dt_s`` (and
``scheme``) is an expert override, run as given.

``simulate`` is split along its jobs: :func:`_integrate` (compiled chunks to the latch),
:func:`_latch`, :func:`_eval_outputs` (node outputs and their rates), :func:`_peaks`
(cubic Hermite peak refinement), :func:`_history`, :func:`_slack_intervals`,
:func:`_summary` and :func:`_auto` (the accuracy-driven step).

The linear cable law (Eq. 29) holds only while both strands stay taut, |dF_i| <= T0_i.
The simulation keeps the linear law and *flags* every interval where a strand would go
slack (``Deployment.slack_intervals`` and ``slack`` in the summary); it never hides it.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np
import pandas as pd

from ccl_opt.array import DEG, Array
from ccl_opt.compile import Build, FastCall, Prebuilt, compiled_build, compiler, prebuild
from ccl_opt.integrator import (SIMULATOR_SOURCES, _check_scheme, chunked_steppers, chunked_steppers_build, hermite_crossing, hermite_peak, hermite_peaks,
                                hermite_value, scheme_order)
from ccl_opt.model import build_model, check_cable_law

#: Default cable law of :func:`simulate` (issue 10): strands carry tension only. The
#: paper's reproductions pass ``cable_law="linear"``.
DEFAULT_CABLE_LAW = "tension_only"
#: The files that write the node outputs' expressions (:func:`node_expressions`).
OUTPUT_SOURCES = SIMULATOR_SOURCES + (__file__,)
STOP_MODES = ("latch1", "settled")

#: The former default step (kept as :func:`default_step` for callers that want it): a
#: fraction of the period of the fastest linearized mode; 1/60 of the period keeps RK4's
#: energy error below 1e-6. ``simulate`` no longer uses it.
STEPS_PER_FASTEST_PERIOD = 60.0
DT_MAX_S = 2e-3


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
    :func:`_slack_intervals`).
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
            self._frames["history"] = _history(array, tr)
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
        """The slack intervals (``SLACK_COLUMNS``, see :func:`_slack_intervals`)."""
        if "slack" not in self._frames:
            self._frames["slack"] = pd.DataFrame(self._slack_rows, columns=SLACK_COLUMNS)
        return self._frames["slack"]

    @property
    def latches(self) -> pd.DataFrame:
        """The latch rows (``LATCH_COLUMNS``, see :func:`_latch_rows`)."""
        if "latches" not in self._frames:
            self._frames["latches"] = pd.DataFrame(self._latch_rows, columns=LATCH_COLUMNS)
        return self._frames["latches"]

    def row(self) -> dict:
        """The summary values as a dict of Python scalars (what ``summary.iloc[0]`` holds)."""
        return {k: (v.item() if isinstance(v, np.generic) else v) for k, v in self._summary_row.items()}


def _mass_matrix_build(n: int, samples: int) -> Build:
    name = f"mass_matrix_map{samples}"
    return Build(name, (name,), lambda: [build_model(n).mass_matrix.map(name, "serial", samples, [1], [])],
                 SIMULATOR_SOURCES, repr(("mass_matrix_map", n, samples)))


@lru_cache(maxsize=None)
def _mass_matrix_map(n: int, samples: int) -> FastCall:
    return FastCall(compiled_build(_mass_matrix_build(n, samples))[0])


def fastest_mode_rad_s(array: Array, samples: int = 7) -> float:
    """Largest natural frequency of the linearized model along the ideal path.

    K = d^2 U/d theta^2 (hinge springs plus cables) and M(theta) of Eq. 22, sampled at
    theta = c theta_1 for several theta_1."""
    return float(_fastest_modes_rad_s([array], samples)[0])


_fastest_mode_rad_s = fastest_mode_rad_s


def _fastest_modes_rad_s(arrays: list, samples: int = 7) -> np.ndarray:
    """:func:`_fastest_mode_rad_s` of many arrays of one n, with one eigenvalue call for
    all (the Monte Carlo engine's first step; the same LAPACK call per matrix, so the same
    values as one array at a time)."""
    n = arrays[0].n
    lay = build_model(n).layout
    mm = _mass_matrix_map(n, samples)
    K = np.zeros((len(arrays), n, n))
    Ms = np.empty((len(arrays), samples, n, n))
    for b, array in enumerate(arrays):
        K[b][np.diag_indices(n)] = [h.stiffness_Nm_per_rad for h in array.hinges]
        for i, c in enumerate(array.ccls):
            g = np.zeros(n)
            g[i], g[i + 1] = c.radius_a_m, c.radius_b_m
            K[b] += 2 * c.stiffness_N_per_m * np.outer(g, g)
        th = np.outer(array.sync_ratios, np.linspace(0, array.stowed_angles_rad[0], samples))
        Ms[b] = mm(th, lay.pack(array))[0].reshape(samples, n, n)
    w2 = np.linalg.eigvals(np.linalg.solve(Ms, K[:, None])).real
    return np.sqrt(np.maximum(w2.max(axis=(1, 2)), 0.0))


def default_step(array: Array) -> float:
    """Default fixed step: 1/STEPS_PER_FASTEST_PERIOD of the fastest mode's period, capped."""
    w = _fastest_mode_rad_s(array)
    return min(DT_MAX_S, 2 * math.pi / w / STEPS_PER_FASTEST_PERIOD)


def node_expressions(n: int, cable_law: str = "linear", lock: bool = False) -> tuple:
    """(x, p, expressions): the symbolic per-node quantities of a deployment, by name: dF,
    tau_c, async_angle, E, P_nc, xdot, the time derivatives dF_dot, async_dot and P_nc_dot
    along the motion (for the cubic Hermite peak refinement and the corrected-trapezoid work
    integral), T (kinetic energy), the strand tensions T_plus, T_minus and their rates, the
    spring torque tau_s, the friction capacity F_fr and torque tau_f, the latch-stop force
    f_L and its rate (see :mod:`ccl_opt.model`). Shared by simulate's node outputs and the
    Monte Carlo study's batch engine (:mod:`ccl_opt.batch_rows`), which picks a subset."""
    model = build_model(n, cable_law, lock=lock)
    x = ca.SX.sym("x", 2 * n)
    p = ca.SX.sym("p", model.layout.size)
    dF, tau_c, asyn = model.ccl(x[:n], x[n:], p)
    T, U = model.energy(x, p)
    power = model.power_nc(x, p)
    Tp, Tm = model.strands(x, p)
    F_fr, tau_f = model.friction(x, p)
    _, _, f_L = model.latch(x, p)
    xdot = model.rhs(x, p)
    e = {"dF": dF, "tau_c": tau_c, "async_angle": asyn, "E": T + U, "P_nc": power, "xdot": xdot,
         "dF_dot": ca.jtimes(dF, x, xdot), "async_dot": ca.jtimes(asyn, x, xdot),
         "P_nc_dot": ca.jtimes(power, x, xdot), "T": T, "T_plus": Tp, "T_minus": Tm,
         "T_plus_dot": ca.jtimes(Tp, x, xdot), "T_minus_dot": ca.jtimes(Tm, x, xdot),
         "tau_s": model.spring_torque(x[:n], p), "F_fr": F_fr, "tau_f": tau_f,
         "f_L": f_L, "f_L_dot": ca.jtimes(f_L, x, xdot)}
    # common subexpressions merged (casadi.cse): the rates repeat the right-hand side's
    # nodes; the same operations on the same operands, so the same values (n = 6: 3817 ->
    # 2091 instructions)
    return x, p, dict(zip(e, ca.cse(list(e.values()))))


#: the node outputs (see :func:`_output_functions`)
OUTPUT_NAMES = ("dF", "async_angle", "E", "P_nc", "dF_dot", "async_dot", "P_nc_dot", "T", "T_plus", "T_minus",
                "T_plus_dot", "T_minus_dot", "tau_s", "F_fr", "tau_f", "f_L", "f_L_dot")


def _output_build(n: int, cable_law: str = "linear", lock: bool = False) -> Build:
    fname = f"node_outputs_n{n}" + ("" if cable_law == "linear" else "_" + cable_law) + ("_lock" if lock else "")
    names = list(OUTPUT_NAMES)

    def build() -> list:
        x, p, e = node_expressions(n, cable_law, lock)
        return [ca.Function(fname, [x, p], [e[k] for k in names], ["x", "p"], names)]

    return Build(fname, (fname,), build, OUTPUT_SOURCES, repr(("node_outputs", n, cable_law, lock)))


@lru_cache(maxsize=None)
def _output_functions(n: int, compile_c: bool, cable_law: str = "linear", lock: bool = False):
    """Per-node outputs (:func:`node_expressions`), mapped over columns: every one the
    summary, the peaks and the history read over all nodes. Not ``xdot`` (its angle rows
    are the state's rates, its accelerations are read by nobody) nor ``tau_c`` (the history's
    CCL torque comes from dF): 18 of 92 rows at n = 6, arrays of up to 10^5-10^6 nodes."""
    b = _output_build(n, cable_law, lock)
    return compiled_build(b)[0] if compile_c else b.build()[0]


def _rhs_build(n: int, cable_law: str, lock: bool = False) -> Build:
    # the model's rhs is named "rhs" for every n and law: the key tells them apart
    return Build("rhs", ("rhs",), lambda: [build_model(n, cable_law, lock=lock).rhs], SIMULATOR_SOURCES,
                 repr(("rhs", n, cable_law, lock)))


@lru_cache(maxsize=None)
def _rhs_function(n: int, compile_c: bool, cable_law: str, lock: bool = False) -> FastCall:
    if not compile_c:
        return FastCall(build_model(n, cable_law, lock=lock).rhs)
    return FastCall(compiled_build(_rhs_build(n, cable_law, lock))[0])


#: structure key -> its Prebuilt (waited for by the next simulate of that structure)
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
              _output_build(n, cable_law, lock), _rhs_build(n, cable_law, lock)]
    if dt_s is None:
        builds.append(_mass_matrix_build(n, 7))
    if lock:
        builds.append(_mass_matrix_build(n, 1))
    pending = _PREBUILT[key] = prebuild(builds, wait=wait)
    return pending


def _refined_peak(t: np.ndarray, y: np.ndarray, k: int) -> tuple[float, float]:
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


@lru_cache(maxsize=None)
def _mapped(f: ca.Function, width: int) -> ca.Function:
    """``f(x, p)`` mapped over ``width`` columns of x, with p shared (not repeated)."""
    return f.map(f"{f.name()}_map{width}", "serial", width, [1], [])


def _eval_outputs(outs: ca.Function, X: np.ndarray, p: np.ndarray, width: int) -> dict[str, np.ndarray]:
    """Node outputs over the columns of X, in mapped blocks of a fixed width (the mapped
    Function is built once per width), the rest in blocks of ``SMALL_CHUNK`` if it is at
    most half a block (the segments between lock impacts are short), else one padded
    block. Returns a dict of (rows, N) arrays keyed by the output names of
    :func:`_output_functions`, filled in place block by block (a stiff run has 10^5 nodes:
    stacking per-block copies cost as much as the evaluation)."""
    N = X.shape[1]
    F = _fast(_mapped(outs, width))
    small = min(SMALL_CHUNK, width)
    F_small = _fast(_mapped(outs, small))
    names, rows = _out_layout(outs)
    res = [np.empty((r, N)) for r in rows]
    full = N - N % width
    tail = N - full
    starts = [(s, width) for s in range(0, full, width)]
    if tail > width // 2:
        starts.append((full, width))
    else:
        starts += [(s, small) for s in range(full, N, small)]
    for s, size in starts:
        blk = X[:, s : s + size]
        m = blk.shape[1]
        f, w = (F_small, small) if size == small else (F, width)
        if m < w:
            blk = np.hstack([blk, np.repeat(blk[:, -1:], w - m, axis=1)])

        def sink(vs, s=s, m=m):
            for r, v in zip(res, vs):
                r[:, s : s + m] = v[:m].T

        f.call_into((blk, p), sink)
    return dict(zip(names, res))


@lru_cache(maxsize=None)
def _out_layout(outs: ca.Function) -> tuple[tuple, tuple]:
    """(names, rows) of a Function's outputs (looked up once: a run with many lock
    segments evaluates its outputs segment by segment)."""
    return (tuple(outs.name_out(i) for i in range(outs.n_out())), tuple(outs.size1_out(i) for i in range(outs.n_out())))


@lru_cache(maxsize=None)
def _fast(f: ca.Function) -> FastCall:
    return FastCall(f)


# -- the jobs of simulate ------------------------------------------------------------------
@dataclass
class _Trajectory:
    """Integrator nodes from release to the end (latch of hinge 1, settled, or t_max):
    times t (N,), states X (nx, N), node outputs ``out`` (see :func:`_eval_outputs`), the
    steps taken and the located transitions ``events`` (rows: kind, index, strand,
    t_s, node index of the state just past it)."""

    t: np.ndarray
    X: np.ndarray
    latched: bool
    steps: int
    dt_s: float
    scheme: str
    out: dict | None = None
    events: list = field(default_factory=list)
    k_latch1: int = -1  # node of theta_1 = 0 (the last node with stop="latch1")
    settled: bool = False
    cable_law: str = "linear"


@dataclass
class _Switching:
    """The switching functions of the run, all affine in the state: g = A x + b. Rows:
    ``end`` (s0 theta_1, the latch of hinge 1 that ends a ``latch1`` run), ``strand``
    (T0_i +- dF_i, tension-only law), ``pen`` (the penetration past theta_i = 0 of a
    hinge with a latch stop: contact and separation), ``lock`` (the same for a hinge
    with a perfect lock: the lock engages) and ``force`` (kL pen + cL dpen/dt,
    where the stop force's clamp at 0 switches, only counted while pen > 0)."""

    A: np.ndarray
    b: np.ndarray
    kind: list
    index: list
    strand: list
    pen_row: dict  # hinge -> row of its pen function


def _switching(array: Array, cable_law: str, stop: str) -> _Switching:
    n = array.n
    rows, b, kind, idx, strand = [], [], [], [], []
    s0 = math.copysign(1.0, array.stowed_angles_rad[0])
    if stop == "latch1":
        r = np.zeros(2 * n)
        r[0] = s0
        rows.append(r), b.append(0.0), kind.append("end"), idx.append(0), strand.append(0)
    if cable_law == "tension_only":
        for i, c in enumerate(array.ccls):
            rho = -c.radius_a_m / c.radius_b_m
            g = np.zeros(2 * n)
            g[i], g[i + 1] = c.stiffness_N_per_m * c.radius_b_m * rho, -c.stiffness_N_per_m * c.radius_b_m
            g[n + i], g[n + i + 1] = c.damping_Ns_per_m * c.radius_b_m * rho, -c.damping_Ns_per_m * c.radius_b_m
            for sg in (+1, -1):
                rows.append(sg * g), b.append(c.pretension_N), kind.append("strand"), idx.append(i), strand.append(sg)
    pen_row = {}
    for i, h in enumerate(array.hinges):
        if h.latch_lock:  # the lock engages where pen = -sg theta_i crosses 0 upward
            if i == 0 and stop == "latch1":
                continue  # hinge 1's latch ends a latch1 run (the "end" row)
            r = np.zeros(2 * n)
            r[i] = -math.copysign(1.0, h.stowed_angle_rad)
            rows.append(r), b.append(0.0), kind.append("lock"), idx.append(i), strand.append(0)
            continue
        if not h.has_stop:
            continue
        sg = math.copysign(1.0, h.stowed_angle_rad)
        r = np.zeros(2 * n)
        r[i] = -sg
        pen_row[i] = len(rows)
        rows.append(r), b.append(0.0), kind.append("pen"), idx.append(i), strand.append(0)
        if h.latch_damping_Nms_per_rad > 0:
            r = np.zeros(2 * n)
            r[i], r[n + i] = -sg * h.latch_stiffness_Nm_per_rad, -sg * h.latch_damping_Nms_per_rad
            rows.append(r), b.append(0.0), kind.append("force"), idx.append(i), strand.append(0)
    A = np.array(rows).reshape(len(rows), 2 * n)
    return _Switching(A, np.array(b), kind, idx, strand, pen_row)


#: Chunk used right after a located transition (transitions come in clusters: bounces
#: in a stop, a strand that flickers), so that less of a chunk is thrown away.
SMALL_CHUNK = 16
#: Settling (stop="settled"): every hinge has latched and, over a trailing window of
#: SETTLE_PERIODS periods of the slowest mode of the latched array, every |dtheta_i| stays
#: below SETTLE_RTOL times the largest latch speed.
SETTLE_RTOL = 1e-3
SETTLE_PERIODS = 2.0


def _settle_window_s(array: Array, p: np.ndarray) -> float:
    """SETTLE_PERIODS periods of the slowest mode of the array latched at theta = 0
    (hinge springs, cables and latch stops, M(0) of Eq. 22; hinges with a perfect lock
    held, so they are left out; 0 when every hinge locks)."""
    n = array.n
    K = np.diag([h.stiffness_Nm_per_rad + h.latch_stiffness_Nm_per_rad for h in array.hinges])
    for i, c in enumerate(array.ccls):
        g = np.zeros(n)
        g[i], g[i + 1] = c.radius_a_m, c.radius_b_m
        K += 2 * c.stiffness_N_per_m * np.outer(g, g)
    M = np.array(build_model(n).mass_matrix(np.zeros(n), p))
    free = [i for i, h in enumerate(array.hinges) if not h.latch_lock]  # locked hinges are held
    if not free:
        return 0.0
    M, K = M[np.ix_(free, free)], K[np.ix_(free, free)]
    w2 = np.linalg.eigvals(np.linalg.solve(M, K)).real
    return SETTLE_PERIODS * 2 * math.pi / math.sqrt(max(w2.min(), 1e-300))


def _locate(one, rhs, p, sw: _Switching, e: int, xa, xb, ta, h, bracket: bool = True):
    """Crossing of switching function e inside the step [ta, ta + h] from xa to xb: the
    time first by the cubic Hermite of g (values and rates g' = A_e xdot at both ends,
    :func:`ccl_opt.integrator.hermite_crossing`), then Newton on the step fraction with
    the run's own integrator (x(tau) = one step of length tau from xa; g' from the rhs),
    so the location has the integrator's accuracy. Returns (tau, x) of the located
    crossing and (tau-, x-), (tau+, x+): two states a hair (<= 1e-9 h) before and past
    it, on the sides of xa and xb (``bracket=False``: not searched, both None; a lock
    restarts from the located state itself)."""
    a, b0 = sw.A[e], sw.b[e]
    n = a.size // 2
    if not a[n:].any():  # a function of the angles alone: its rate is a . dtheta, no rhs call
        def rate(x):
            return a[:n] @ x[n:]
    else:
        def rate(x):
            return a @ rhs(x, p)[0].ravel()
    ga, gb = a @ xa + b0, a @ xb + b0
    da, db = rate(xa), rate(xb)
    tau = hermite_crossing(0.0, h, ga, gb, da, db)

    def at(tt):
        x = one(xa, p, tt)[0].ravel()
        return x, a @ x + b0

    x, g = at(tau)
    for _ in range(4):
        dg = rate(x)
        if dg == 0.0 or g == 0.0:
            break
        new = min(max(tau - g / dg, 0.0), h)
        if abs(new - tau) <= 1e-15 * max(h, 1.0):
            tau = new
            break
        tau = new
        x, g = at(tau)
    if not bracket:
        return tau, x, None, None
    side_a, side_b = ga > 0, gb > 0
    d = 1e-11 * h
    lo = hi = None
    for _ in range(8):
        t_lo, t_hi = max(tau - d, 0.0), min(tau + d, h)
        x_lo, g_lo = at(t_lo)
        x_hi, g_hi = at(t_hi)
        if (g_lo > 0) == side_a and (g_hi > 0) == side_b:
            lo, hi = (t_lo, x_lo), (t_hi, x_hi)
            break
        d *= 10
    if lo is None:  # fall back on the step's ends
        lo, hi = (0.0, np.asarray(xa, float)), (h, np.asarray(xb, float))
    return tau, x, lo, hi


def lock_impact(M: np.ndarray, dtheta: np.ndarray, locked) -> tuple[np.ndarray, np.ndarray, float]:
    """The plastic impact of perfect locks: the generalized velocities just after hinges
    ``locked`` (indices) are held, from those just before (positions unchanged).

    With E the columns of the identity at the locked hinges, the impulsive torques iota
    at the locks make M (dtheta+ - dtheta-) = E iota with E^T dtheta+ = 0 (Eq. 21
    integrated over the impact; the smooth torques give no impulse), so

        iota = -(E^T M^-1 E)^-1 E^T dtheta-,   dtheta+ = dtheta- + M^-1 E iota,

    the velocities with the locks held that are closest to dtheta- in the kinetic-energy
    metric (Gauss's principle of least constraint). The
    kinetic energy lost is dE = (1/2) dtheta-^T E (E^T M^-1 E)^-1 E^T dtheta- >= 0.

    Returns (dtheta+, iota per locked hinge in N*m*s, in the order of ``locked``, dE in J)."""
    L = list(locked)
    Minv_E = np.linalg.solve(M, np.eye(M.shape[0])[:, L])
    S = Minv_E[L, :]  # E^T M^-1 E
    iota = -np.linalg.solve(S, dtheta[L])
    plus = dtheta + Minv_E @ iota
    plus[L] = 0.0  # exactly held (the solve leaves ~1e-16)
    dE = float(0.5 * dtheta @ M @ dtheta - 0.5 * plus @ M @ plus)
    return plus, iota, dE


class TransitionBudgetExceeded(RuntimeError):
    """A probe run located more transitions than its budget (see :func:`_auto`)."""


def _integrate(array: Array, p: np.ndarray, scheme: str, dt_s: float, t_max_s: float, chunk_steps: int,
               compile_c: bool, cable_law: str = "linear", stop: str = "latch1", locate: bool = True,
               max_transitions: int | None = None) -> _Trajectory:
    """Fixed-step integration in compiled chunks, every transition located inside its
    step and the step restarted there (see :func:`simulate`), until the end: theta_1
    crosses 0 (``latch1``), the motion has settled (``settled``), or t_max_s.

    ``locate=False`` (for the convergence-order measurements only) steps straight over
    the transitions. ``max_transitions``: raise :class:`TransitionBudgetExceeded` once more
    transitions than that have been located (the probe's guard against a run at too
    large a step, see :func:`_auto`)."""
    n = array.n
    lock = any(h.latch_lock for h in array.hinges)  # the lock mask is compiled only where needed
    st = chunked_steppers(n, scheme, (chunk_steps, min(SMALL_CHUNK, chunk_steps), 1), compile_c, cable_law, lock)
    by_k = {s.K: _fast(s.chunk) for s in st}
    big, small, one = by_k[chunk_steps], by_k[min(SMALL_CHUNK, chunk_steps)], by_k[1]
    rhs = _rhs_function(n, compile_c, cable_law, lock)
    sw = _switching(array, cable_law, stop)
    if not locate:
        keep = [i for i, k in enumerate(sw.kind) if k == "end"]
        sw = _Switching(sw.A[keep], sw.b[keep], [sw.kind[i] for i in keep], [sw.index[i] for i in keep],
                        [sw.strand[i] for i in keep], {})
    x = np.r_[array.stowed_angles_rad, np.zeros(n)]
    p = np.array(p, dtype=float)  # the contact modes of the stops are set here, run by run
    cm = build_model(n).layout.slices["cmode"]
    lk = build_model(n).layout.slices["lock"]
    p[lk] = 0.0
    locked: list[int] = []
    for i in sw.pen_row:
        p[cm.start + i] = 0.0 if -math.copysign(1.0, array.hinges[i].stowed_angle_rad) * x[i] <= 0 else 1.0
    t = 0.0
    Ts, Xs = [np.array([0.0])], [x[:, None]]
    N = 1  # nodes so far
    steps = 0
    events = []
    quick = 0
    k_latch1 = -1
    latched = False
    settled = False
    first_contact = {}
    # settling
    window = _settle_window_s(array, p) if stop == "settled" else math.inf
    pos_x = None  # the sides of the switching functions at x, carried from chunk to chunk
    last_viol = -math.inf
    v_ref = 0.0
    while t < t_max_s * (1 - 1e-12):
        f = small if quick > 0 else big
        K = SMALL_CHUNK if quick > 0 else chunk_steps
        quick = max(quick - 1, 0)
        X = f(x, p, dt_s)[0].T
        tk = t + dt_s * np.arange(1, K + 1)
        take = int(np.searchsorted(tk, t_max_s * (1 + 1e-12), side="right"))
        take = max(min(take, K), 1)
        X, tk = X[:, :take], tk[:take]
        if not np.all(np.isfinite(X)):
            raise FloatingPointError(
                f"simulate: the state became non-finite near t = {tk[-1]:.4g} s "
                f"(step dt_s = {dt_s:g} s with scheme {scheme!r}); try a smaller dt_s"
            )
        j_ev = None
        if len(sw.kind):
            XX = np.hstack([x[:, None], X])
            G = sw.A @ XX + sw.b[:, None]
            pos = G > 0
            if pos_x is not None:  # the sides at x as the last chunk or transition left them
                pos[:, 0] = pos_x
            ch = pos[:, :-1] != pos[:, 1:]
            for e, kd in enumerate(sw.kind):
                if kd == "force":  # the clamp switches only inside the stop
                    pr = sw.pen_row[sw.index[e]]
                    ch[e] &= pos[pr, :-1] & pos[pr, 1:]
            cols = np.nonzero(ch.any(axis=0))[0]
            if cols.size:
                j_ev = int(cols[0])
        if j_ev is None:
            Ts.append(tk), Xs.append(X)
            N += take
            steps += take
            x, t = X[:, -1], tk[-1]
            pos_x = pos[:, -1].copy() if len(sw.kind) else None
        else:
            xa = x if j_ev == 0 else X[:, j_ev - 1]
            ta = t if j_ev == 0 else tk[j_ev - 1]
            xb = X[:, j_ev]
            Ts.append(tk[:j_ev]), Xs.append(X[:, :j_ev])
            N += j_ev
            steps += j_ev + 1
            cands = []
            for e in np.nonzero(ch[:, j_ev])[0]:
                cands.append((_locate(one, rhs, p, sw, int(e), xa, xb, ta, dt_s, bracket=sw.kind[e] != "lock"),
                              int(e)))
            (tau, x_at, lo, hi), e = min(cands, key=lambda c: c[0][0])
            kd, i = sw.kind[e], sw.index[e]
            if kd == "end":
                x_l = x_at.copy()
                x_l[0] = 0.0
                Ts.append(np.array([ta + tau])), Xs.append(x_l[:, None])
                N += 1
                k_latch1 = N - 1
                latched = True
                events.append(dict(kind="end", index=0, strand=0, t_s=ta + tau, node=N - 1, rising=False))
                t = ta + tau
                break
            if kd == "lock":
                t_ev = ta + tau
                x_pre = x_at.copy()
                x_pre[i] = 0.0
                M = _mass_matrix_map(n, 1)(x_pre[:n], p)[0].reshape(n, n)
                locked.append(i)
                plus, iota, dE = lock_impact(M, x_pre[n:], locked)
                x_post = np.r_[x_pre[:n], plus]
                p[lk.start + i] = 1.0
                Ts.append(np.array([t_ev, t_ev])), Xs.append(np.column_stack([x_pre, x_post]))
                N += 2
                events.append(dict(kind="lock", index=i, strand=0, t_s=t_ev, node=N - 1, rising=True,
                                   impulse_Nms=float(abs(iota[-1])), dE_J=dE,
                                   impulses_Nms={j: float(v) for j, v in zip(locked, iota)}))
                # strands that the velocity jump slackens or re-tautens (their damping term jumps)
                g0, g1 = sw.A @ x_pre + sw.b, sw.A @ x_post + sw.b
                for e2 in np.nonzero((g0 > 0) != (g1 > 0))[0]:
                    if sw.kind[e2] == "strand":
                        events.append(dict(kind="strand", index=sw.index[e2], strand=sw.strand[e2], t_s=t_ev,
                                           node=N - 1, rising=bool(g1[e2] > 0)))
                first_contact[i] = t_ev
                v_ref = max(v_ref, abs(x_pre[n + i]))
                if i == 0 and k_latch1 < 0:
                    k_latch1 = N - 2  # the node just before the impact: theta_1 = 0
                    latched = True
                x, t = x_post, t_ev
                pos_x = None
                quick = 2
                tk = np.r_[tk[:j_ev], t_ev, t_ev]
                X = np.column_stack([X[:, :j_ev], x_pre, x_post])
                if stop == "settled" and len(locked) == n:  # every hinge held: no motion is left
                    settled, tt = True, t_ev
                    break
            else:
                rising = bool(sw.A[e] @ xb + sw.b[e] > 0)
                Ts.append(np.array([ta + lo[0], ta + hi[0]])), Xs.append(np.column_stack([lo[1], hi[1]]))
                N += 2
                events.append(dict(kind=kd, index=i, strand=sw.strand[e], t_s=ta + tau, node=N - 1, rising=rising))
                if kd == "pen":
                    p[cm.start + i] = 1.0 if rising else 0.0
                if kd == "pen" and rising:
                    if i not in first_contact:
                        first_contact[i] = ta + tau
                        v_ref = max(v_ref, abs(x_at[n + i]))
                    if i == 0 and k_latch1 < 0:
                        k_latch1 = N - 2  # the node just before contact: theta_1 = 0 to rounding
                        latched = True
                x, t = hi[1], ta + hi[0]
                # the located function is past its crossing at x by construction (_locate's
                # bracket): recomputed there, its value of ~1e-11 h g' can round to the old
                # side and the same crossing would be found again at once
                pos_x = sw.A @ x + sw.b > 0
                pos_x[e] = rising
                quick = 2
                tk = np.r_[tk[:j_ev], ta + lo[0], t]
                X = np.column_stack([X[:, :j_ev], lo[1], hi[1]])
        if max_transitions is not None and len(events) > max_transitions:
            err = TransitionBudgetExceeded(f"{len(events)} transitions located by t = {t:.4g} s at dt_s = {dt_s:g} s")
            err.steps = steps
            raise err
        if stop == "settled" and len(first_contact) == n:
            # every hinge has latched: the trailing-window test on the new nodes
            vm = np.max(np.abs(X[n:]), axis=0)
            t_all = max(first_contact.values())
            thr = SETTLE_RTOL * v_ref
            for tt, v in zip(tk, vm):
                if v > thr:
                    last_viol = tt
                elif tt - window >= max(last_viol, t_all):
                    settled = True
                    break
            if settled:
                break
    T = np.concatenate(Ts)
    Xall = np.hstack(Xs)
    if settled:  # cut at the first settled node
        kcut = int(np.searchsorted(T, tt, side="right"))
        T, Xall = T[:kcut], Xall[:, :kcut]
    tr = _Trajectory(T, Xall, latched, steps, dt_s, scheme, events=events, k_latch1=k_latch1, settled=settled,
                     cable_law=cable_law)
    tr.first_contact = first_contact
    return tr


def _peaks(tr: _Trajectory) -> dict:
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


def _quantities(tr: _Trajectory, pk: dict, stop: str = "latch1") -> np.ndarray:
    """The quantities the accuracy-driven step controls: t_deploy (if latched), every
    max |dF| and every max |async|; with ``stop="settled"`` also every hinge's latch time,
    peak latch torque and lock impulse (NaN without a lock)."""
    q = list(pk["dF"]) + list(pk["async"])
    if stop == "settled":
        fc = getattr(tr, "first_contact", {})
        q += [fc.get(i, math.nan) for i in range(tr.X.shape[0] // 2)] + list(pk["fL"])
        imp = {ev["index"]: ev["impulse_Nms"] for ev in tr.events if ev["kind"] == "lock"}
        q += [imp.get(i, math.nan) for i in range(tr.X.shape[0] // 2)]
    return np.array(([tr.t[tr.k_latch1]] if tr.latched else []) + q)


def _work(t, P, dP=None) -> np.ndarray:
    """Cumulative integral of a power: the corrected trapezoidal rule with the node
    rates dP (error O(h^4)), or the plain one without."""
    h = np.diff(t)
    dW = 0.5 * h * (P[1:] + P[:-1])
    if dP is not None:
        dW = dW + h**2 / 12.0 * (dP[:-1] - dP[1:])
    return np.concatenate([[0.0], np.cumsum(dW)])


def _energy_error(tr: _Trajectory) -> float:
    """max |E(t) - E(0) - W_nc(t)| / E(0); W_nc = the work of every non-conservative force
    (dampers, RHDA, friction, strand and stop damping) by the corrected trapezoidal rule
    (node powers and their rates: error O(h^4); every kink and jump of the laws sits at
    a node pair a hair apart, so no step straddles one), and the kinetic energy lost in
    the plastic impacts of perfect locks (:func:`lock_impact`), counted from their
    post-impact node on."""
    o = tr.out
    E = o["E"].ravel()
    W = _work(tr.t, o["P_nc"].ravel(), o["P_nc_dot"].ravel())
    lost = np.zeros_like(E)
    for ev in tr.events:
        if ev["kind"] == "lock" and ev["node"] < len(E):
            lost[ev["node"]:] += ev["dE_J"]
    return float(np.max(np.abs(E - E[0] - W + lost)) / abs(E[0]))


def _ccl_torque(array: Array, tr: _Trajectory) -> np.ndarray:
    """tau_ii of every CCL at the nodes: ra (T+ - T-), written as the model writes it
    (2 ra dF to the last bit while both strands are taut)."""
    dF = tr.out["dF"]
    ra = np.array([c.radius_a_m for c in array.ccls])[:, None]
    if tr.cable_law == "linear":
        return 2 * ra * dF
    T0 = np.array([c.pretension_N for c in array.ccls])[:, None]
    return ra * (2 * dF + np.maximum(0, -(T0 + dF)) - np.maximum(0, -(T0 - dF)))


def _history(array: Array, tr: _Trajectory) -> pd.DataFrame:
    n, X, o = array.n, tr.X, tr.out
    m = n - 1
    names = (["t_s"] + [f"theta{i + 1}_deg" for i in range(n)] + [f"dtheta{i + 1}_rad_s" for i in range(n)]
             + [f"{q}_ccl{i + 1}_{u}" for i in range(m) for q, u in (("dF", "N"), ("tau", "Nm"), ("async", "deg"))]
             + ["E_J"]
             + [f"T_{s}_ccl{i + 1}_N" for i in range(m) for s in ("plus", "minus")]
             + [f"{q}{i + 1}_Nm" for i in range(n) for q in ("tau_spring", "F_fric", "tau_fric", "tau_latch")])
    ccl = np.stack([o["dF"], _ccl_torque(array, tr), o["async_angle"] / DEG], axis=1).reshape(3 * m, -1)
    strands = np.stack([o["T_plus"], o["T_minus"]], axis=1).reshape(2 * m, -1)
    hinge = np.stack([o["tau_s"], o["F_fr"], o["tau_f"], o["f_L"]], axis=1).reshape(4 * n, -1)
    data = np.vstack([tr.t[None, :], X[:n] / DEG, X[n:], ccl, o["E"].reshape(1, -1), strands, hinge])
    return pd.DataFrame(data.T, columns=names)


SLACK_COLUMNS = ["ccl", "strand", "t_start_s", "t_end_s", "max_excess_N", "max_abs_async_deg",
                 "peak_tension_after_N"]


def _slack_intervals(array: Array, tr: _Trajectory) -> list[dict]:
    """Every interval in which a strand is slack (rows with ``SLACK_COLUMNS``, by CCL and start). Tension-only law: from the located
    transitions (strand '+' carries T0 + dF, '-' T0 - dF); ``peak_tension_after_N`` is
    that strand's largest tension from its re-tautening to its next slack interval or
    the end (NaN while still slack at the end). Linear law: the intervals with
    |dF_i| > T0_i at the integrator nodes (the law is kept, the slack only flagged).
    ``max_excess_N`` = max |dF_i| - T0_i over the interval, ``max_abs_async_deg`` the
    largest |async_i| in it."""
    rows = []
    t, o = tr.t, tr.out
    end = len(t) - 1
    if tr.cable_law == "tension_only":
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


def _latch_rows(array: Array, tr: _Trajectory, pk: dict) -> list[dict]:
    """Per hinge: the latch (first contact with its stop at theta_i = 0; hinge 1 also
    without a stop, at the end of a ``latch1`` run), the latch speed |dtheta_i| there,
    the contacts with the stop (1 + rebounds), the peak stop torque and the peak strand
    tension of the CCLs at that hinge from the latch on (the latch-up load). A perfect
    lock: one contact, the latch speed just before the impact, its angular impulse
    ``latch_impulse_Nms`` (:func:`lock_impact`; NaN for a stop) and, as the peak latch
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
    :class:`ccl_opt.sizing.options.Motorization`, the static counterpart):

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
    return pd.DataFrame(_margin_rows(array, h.t_s.to_numpy(), np.array(cols[:n]), np.array(cols[n:2 * n]),
                                     np.array(cols[2 * n:]), dep.latches, spring_factor, margin_factor,
                                     friction_factor, T_D_Nm, T_L_Nm))


def _margin_rows(array: Array, t, tau_s, F_fr, theta_deg, latches, spring_factor: float = 0.8,
                 margin_factor: float = 2.0, friction_factor: float = 3.0, T_D_Nm: float = 0.0,
                 T_L_Nm: float = 0.0) -> list[dict]:
    """:func:`motorization_margin`'s rows from the node arrays (hinges x nodes): what
    simulate uses before its DataFrames exist (the same arrays as the history's columns).
    ``latches``: the latch rows (a DataFrame or :func:`_latch_rows`' dicts)."""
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


def _summary(array: Array, model, p, tr: _Trajectory, pk: dict, slack: list[dict], energy_error: float) -> dict:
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
    summ["energy_rel_error"] = energy_error  # _energy_error(tr), computed once by the caller
    summ["slack"] = bool(len(slack))
    P_f = np.sum(tr.out["tau_f"] * X[n:], axis=0)
    summ["W_friction_J"] = float(_work(t, P_f)[kl if tr.latched else -1])
    return summ


def _run(array, p, scheme, dt_s, t_max_s, chunk_steps, compile_c, cable_law="linear", stop="latch1",
         locate=True, max_transitions=None) -> _Trajectory:
    tr = _integrate(array, p, scheme, dt_s, t_max_s, chunk_steps, compile_c, cable_law, stop, locate,
                    max_transitions)
    outs = _output_functions(array.n, compile_c, cable_law, any(h.latch_lock for h in array.hinges))
    locks = [ev for ev in tr.events if ev["kind"] == "lock" and ev["node"] < tr.X.shape[1]]
    if not locks:
        tr.out = _eval_outputs(outs, tr.X, p, chunk_steps)
        return tr
    # the nodes between two lock events see the locks engaged so far (the pre-impact node
    # still the old set, the post-impact node the new one)
    lk = build_model(array.n).layout.slices["lock"]
    pj = np.array(p, dtype=float)
    parts, start = [], 0
    for ev in locks + [None]:
        stop_node = ev["node"] if ev is not None else tr.X.shape[1]
        parts.append(_eval_outputs(outs, tr.X[:, start:stop_node], pj, chunk_steps))
        if ev is not None:
            pj = pj.copy()
            pj[lk.start + ev["index"]] = 1.0
            start = stop_node
    tr.out = {k: np.hstack([q[k] for q in parts]) for k in parts[0]}
    return tr


# -- accuracy-driven step ---------------------------------------------------------------------
#: Scheme of the accuracy-driven default (explicit, order 6: the cheapest per accuracy
#: on these non-stiff-in-practice problems, see the ``simulate`` docstring).
AUTO_SCHEME = "rk6"
DEFAULT_RTOL = 1e-4
#: First trial step h0 = AUTO_STEP_RAD / w_max * (rtol / 1e-4)^(1/order), w_max the fastest
#: linearized mode (:func:`_fastest_mode_rad_s`). Calibrated so that the first probe
#: usually succeeds; the probe, not this constant, guarantees the accuracy.
AUTO_STEP_RAD = {"rk6": 0.45, "rk4": 0.15, "gl4": 0.15}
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


def _rel_diff(a: np.ndarray, b: np.ndarray) -> float:
    if a.shape != b.shape or not np.array_equal(np.isnan(a), np.isnan(b)):
        return math.inf  # a latch or lock in one run and not in the other
    keep = ~np.isnan(a)
    a, b = a[keep], b[keep]
    scale = np.maximum(np.abs(b), 1e-300)
    return float(np.max(np.abs(a - b) / scale)) if a.size else 0.0


def trial_step(w_max, scheme: str, rtol: float):
    """First trial step of the accuracy-driven step, elementwise: AUTO_STEP_RAD[scheme] /
    w_max scaled by (rtol/1e-4)^(1/order), capped at AUTO_DT_MAX_S (shared by
    :func:`_auto` and the batch engines :mod:`ccl_opt.batch`, :mod:`ccl_opt.batch_rows`)."""
    return np.minimum(AUTO_DT_MAX_S, AUTO_STEP_RAD[scheme] / w_max * (rtol / 1e-4) ** (1.0 / scheme_order(scheme)))


def refine_factor(est_fine, energy_fine, rtol: float, e_tol: float, order: int, energy_order: int):
    """The next fine step's factor f (h' = f h) of the accuracy-driven step, elementwise
    (shared by :func:`_auto` and the Monte Carlo engine :mod:`ccl_opt.batch_rows`):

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


def _signature(tr: _Trajectory) -> tuple:
    """The sequence of located transitions of a run (kind, hinge or CCL, strand, sense)."""
    return tuple((e["kind"], e["index"], e["strand"], e["rising"]) for e in tr.events)


def _auto(array, p, scheme, rtol, t_max_s, chunk_steps, compile_c, cable_law="linear", stop="latch1"):
    """Step-halving probe with a Richardson error estimate (see :func:`simulate`)."""
    order = min(scheme_order(scheme), PEAK_ORDER)
    h = float(trial_step(_fastest_mode_rad_s(array), scheme, rtol))
    e_tol = ENERGY_TOL_PER_RTOL * rtol

    probes = []  # (step, steps computed; None: diverged, the steps not known)

    def attempt(hh, max_transitions=None):
        try:
            tr = _run(array, p, scheme, hh, t_max_s, chunk_steps, compile_c, cable_law, stop,
                      max_transitions=max_transitions)
        except FloatingPointError:
            probes.append((hh, None))
            return None
        except TransitionBudgetExceeded as err:
            probes.append((hh, err.steps))
            return None
        probes.append((hh, tr.steps))
        pk = _peaks(tr)
        return tr, pk, _quantities(tr, pk, stop), _energy_error(tr)

    fine = attempt(h)
    coarse = None
    if fine is not None and fine[3] <= e_tol:  # a fine run over the energy criterion: 2h cannot be returned
        # a run at 2h through many more transitions than the run at h is no partner for it
        # (its slack intervals are the step's, not the array's): given up like a diverged run
        coarse = attempt(2 * h, TRANSITION_BUDGET_FACTOR * len(fine[0].events) + TRANSITION_BUDGET_EXTRA)
    h_coarse = 2 * h
    for _ in range(MAX_HALVINGS):
        r = h_coarse / h
        est_fine = math.inf
        if fine is not None and coarse is not None and fine[0].latched == coarse[0].latched:
            d = _rel_diff(coarse[2], fine[2])
            est_fine = d / (r**order - 1)
            est_coarse = d * r**order / (r**order - 1)
            if est_coarse <= rtol and coarse[3] <= e_tol:
                return coarse, est_coarse, probes
            if est_fine <= rtol and fine[3] <= e_tol:
                return fine, est_fine, probes
            if _signature(fine[0]) != _signature(coarse[0]):
                est_fine = math.inf  # runs through different transitions: no extrapolation from them
        f = float(refine_factor(est_fine, fine[3] if fine is not None else math.nan, rtol, e_tol, order,
                                scheme_order(scheme)))
        if fine is not None:
            coarse, h_coarse = fine, h
        h = h * f
        if coarse is not None:  # the length of a finished run (none finished yet: nothing to scale)
            _check_refined_run_size(array, h, float(coarse[0].t[-1]), rtol, probes, compile_c, cable_law)
        fine = attempt(h)
    raise RuntimeError(f"simulate: no step met rtol = {rtol:g} after {MAX_HALVINGS} refinements (last h = {h:g} s)")


#: Share of the machine's memory that a refined run of the accuracy-driven step may take
#: with the run it is compared with (its nodes: states and outputs); None: no limit.
AUTO_MEMORY_FRACTION = 0.5


def _physical_memory_bytes() -> float:
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return math.inf


def _check_refined_run_size(array, h, t_end_s, rtol, probes, compile_c, cable_law) -> None:
    """Refuse a refinement whose run would not fit in memory: each refinement makes the
    step at most 2x smaller, and runs that keep missing rtol (or keep disagreeing on their
    transitions) would otherwise go on until the machine's memory is exhausted (seen at
    n = 6, k = 1e10 N/m before a detection bug was fixed: 5.7 GB after 10 minutes)."""
    if AUTO_MEMORY_FRACTION is None:
        return
    outs = _output_functions(array.n, compile_c, cable_law, any(hg.latch_lock for hg in array.hinges))
    rows = 2 * array.n + sum(_out_layout(outs)[1])
    nodes = t_end_s / h
    need = 2 * nodes * rows * 8.0
    have = AUTO_MEMORY_FRACTION * _physical_memory_bytes()
    if need > have:
        tried = ", ".join(f"{hh:.3g} s" + ("" if k is None else f" ({k} steps)") for hh, k in probes)
        raise RuntimeError(
            f"simulate: no step met rtol = {rtol:g} at the steps tried ({tried}); the next refinement, "
            f"h = {h:.3g} s, would take about {nodes:.3g} steps and {need / 1e9:.1f} GB with the run it is "
            f"compared with, over {AUTO_MEMORY_FRACTION:.0%} of this machine's {have / AUTO_MEMORY_FRACTION / 1e9:.1f} "
            f"GB; pass dt_s (and scheme) for a fixed step, or a larger rtol")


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
        scheme: ``rk4``, ``rk6`` or ``gl4`` (see :mod:`ccl_opt.integrator`). Default
            ``rk6`` for the accuracy-driven step, ``rk4`` with an explicit ``dt_s``.
        t_max_s: give up (``latched=False``) if theta_1 has not reached 0 by then.
        chunk_steps: steps per compiled call.
        compile_c: compile to C (cached); False runs on CasADi's VM.
        rtol: relative accuracy of the accuracy-driven step (ignored with ``dt_s``).
        cable_law: ``"tension_only"`` (the default: a strand never pushes, see
            :mod:`ccl_opt.model`) or ``"linear"`` (Eq. 29 as the paper writes it, both
            strands always carrying T0 +- dF; the paper's reproductions use it so that
            their numbers stay comparable). With ``"linear"`` the slack intervals are
            only flagged at the nodes.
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
    estimate. Trial step h0 = ``AUTO_STEP_RAD[scheme]`` / w_max (w_max the fastest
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
    _check_scheme(scheme)
    check_cable_law(cable_law)
    if cable_law == "smooth":
        raise ValueError("simulate: field 'cable_law' = 'smooth' is the sizing NLP's smoothed law; expected "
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
        (tr, pk, _, e_err), est, probes = _auto(array, p, scheme, rtol, t_max_s, chunk_steps, compile_c, cable_law, stop)
        probe_steps = sum(k for _, k in probes if k is not None)
        rule = "auto"
    else:
        tr = _run(array, p, scheme, dt_s, t_max_s, chunk_steps, compile_c, cable_law, stop)
        pk, e_err = _peaks(tr), _energy_error(tr)
        est, rule, probe_steps = float("nan"), "fixed", tr.steps
    slack = _slack_intervals(array, tr)
    summ = _summary(array, model, p, tr, pk, slack, e_err)
    lrows = _latch_rows(array, tr, pk)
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
    mos = [r["mos"] for r in _margin_rows(array, tr.t, tr.out["tau_s"], tr.out["F_fr"], tr.X[:n] / DEG, lrows)]
    for i, v in enumerate(mos):
        summ[f"mos_sim_hinge{i + 1}"] = v
    summ["mos_sim_min"] = float(np.min(mos))
    summ["wall_s"] = time.perf_counter() - t_wall
    return Deployment(summ, slack, tr.latched, tr.dt_s, scheme, rule, est, _latch_rows=lrows,
                      cable_law=cable_law, stop=stop, settled=tr.settled, _history_source=(array, tr))
