"""Benchmark: a full flexible deployment to latch, ``simulate`` against MuJoCo and scipy at equal accuracy.

Case: ``paper_array(6, cable_stiffness_N_per_m=1e5)`` released at rest from its stowed
angles and run until theta_1 = 0 (the latch), undamped, no RHDA.

1. **Reference.** Own rk6 at a very small step, confirmed by own rk4 at a tinier one:
   the deployment time and every CCL's max |dF| (the peak over the continuous
   trajectory, see "max |dF|" below).
2. **Step per contender.** On a geometric ladder dt_k = dt_0 * 2^(k/4) the chosen step is
   the largest rung such that it *and every smaller rung* has every CCL's max |dF| and
   the deployment time within 0.1 % of the reference (the "monotone" rule: node sampling
   makes the error non-monotone in dt, and a step that passes by luck between failing
   ones is not a step one would choose). The largest rung that passed at all is reported
   too. **scipy's rtol** gets the same kind of ladder: rtol_k = 1e-10 * 10^(k/2) (atol =
   1e-3 rtol, the ratio of the old fixed 1e-9/1e-12), the chosen rtol the loosest rung
   such that it and every tighter rung meet the criterion. ``simulate(array)`` picks
   its scheme and step itself (no ladder; its measured error is checked).
3. **Timing** at the chosen step: warm-up first (code generation, compilation and model
   building excluded from the wall time and reported beside it as ``compile_s``: the
   cold compile in a fresh process with an empty cache; MuJoCo: the model build), then
   ``--repeats`` runs of every contender interleaved round-robin (the load of the shared
   2-core machine drifts; interleaving spreads it over all contenders alike); median
   wall time.
   **Headline ratios** put the library call a user makes on ccl_opt's side:
   ``ccl_opt.simulate(array)`` with every default (``simulate_default``), against MuJoCo's
   rollout at its ladder step and scipy at its ladder rtol; also for one cold call
   (wall + compile on each side). The lean ``own_*`` loops below are kept as secondary
   rows, labelled *tuned* (a loop of this script, not a library API).
4. **Batch throughput**: many designs (cable stiffness and pulley scale varied) in one
   call of a CasADi ``map`` over the compiled chunk, B = 1, 16, 64, against ``simulate``
   in a loop.

Contenders (all on the same equations: the CasADi model of ``ccl_opt.model``, or
MuJoCo's independent multibody model of the same chain, ``ccl_opt.peers.mujoco``):

* ``own_rk4`` / ``own_rk6`` / ``own_gl4``: ccl_opt's compiled step chunks
  (``ccl_opt.integrator.chunked_stepper``) called through the buffer API
  (``ccl_opt.compile.FastCall``) until the latch, dF computed from the states in numpy,
  latch located as in ``simulate``. This is the engine of ``simulate`` without its
  extra outputs (history DataFrame, energy balance, slack intervals).
* ``simulate_default``: ``ccl_opt.simulate(array)`` with every default, the headline
  contender (scheme and step by its accuracy probe, probe runs in its time; its own
  max |dF|, history and energy outputs).
* ``simulate_rk4`` / ``simulate_rk6``: the library API ``ccl_opt.simulation.simulate``
  at a fixed step (the expert override), as it is (its own node-sampled max |dF|, its
  own history and energy outputs).
  ``simulate_rk6@own_dt`` is a probe, not a contender: simulate at own_rk6's step, to
  separate simulate's per-step overhead from its smaller, node-sampling-limited, step.
* ``mujoco_rk4``: MuJoCo's ``mujoco.rollout`` with the RK4 integrator, lean: one
  persistent ``Rollout`` object (single thread), ``skip_checks=True``, preallocated
  control and state buffers, big chunks, dF from qpos/qvel in numpy, the same latch and
  max |dF| and latch code as ``own_*`` (the latch state landed on by one MuJoCo RK4
  step of the right length, ``mj_step`` with a temporary ``opt.timestep``).
* ``mujoco_peer``: the library peer ``ccl_opt.peers.mujoco.simulate_to_latch`` as it is
  (builds the MjModel per call; node-sampled max |dF|).
* ``scipy_dop853``: ``scipy.integrate.solve_ivp`` DOP853 at its ladder rtol (atol 1e-3
  rtol), a terminal event at theta_1 = 0, with the fastest right-hand side we could give it: the
  model's ``rhs`` compiled to C (``ccl_opt.compile.compiled``) called through CasADi's
  buffer API in a 3-line wrapper (about 1 us per call, most of it Python). Two ways of
  getting max |dF|: ``scipy_dop853`` (the step nodes, refined by the same cubic Hermite
  as the fixed-step contenders) and ``scipy_dop853_dense`` (``dense_output=True``,
  refined on DOP853's own 7th-order interpolant). The faster one that meets 0.1 % is
  the scipy peer for the ratio. ``scipy_dop853@rtol1e-9`` (the old fixed setting) is a
  labelled probe, not the peer.

max |dF|: dF_i = k_i rb_i (rho_i theta_i - theta_{i+1}) (Eq. 29, no cable damping in this
case) is linear in the state and its rate is linear in the velocities, so on every step
a cubic Hermite interpolant of dF_i is available from the two end states alone. Every
fixed-step contender (and ``scipy_dop853``) takes the node with the largest |dF_i|,
maximizes the Hermite cubic on the two steps next to it, and includes the latch state.
The two library rows use their own, node-only, figures. The latch time comes from the
cubic Hermite of theta_1; the latch state of the lean fixed-step contenders from one
step of their own integrator from the last node onto the latch (one Newton correction
of the time), so it has the integrator's order (``simulate`` and ``mujoco_peer`` use a
cubic Hermite state there; on this case the two give the same chosen steps).

Outputs (``results/benchmarks/``, written atomically; ``--out`` to change the folder):
``simulation.json`` (everything) and ``simulation.csv`` (the contender table).

Run from the repository root with ccl_opt importable, e.g.::

    PYTHONPATH=. python benchmarks/bench_simulation.py [--quick] [--out DIR] [--repeats N]
"""

from __future__ import annotations

import argparse
import csv
import gc
import io
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from ccl_opt.study.output.folders import write_text_atomic as _atomic_write
from ccl_opt.study.output.provenance import environment, json_default, loadavg

import numpy as np

import ccl_opt
from ccl_opt.array import Array
from ccl_opt.compile import FastCall, compiled, is_compiled
from ccl_opt.integrator import chunked_stepper
from ccl_opt.simulation.hermite import hermite_crossing, hermite_peak, hermite_position_velocity
from ccl_opt.model import build_model
from ccl_opt.simulation import simulate

N_BODIES = 6
CASE_K_N_PER_M = 1e5
REL_TOL = 1e-3
LADDER_RATIO = 2.0 ** 0.25
T_MAX_S = 60.0  # the deployment takes about 25 s
TARGET_VS_MUJOCO = 5.0
AIM_VS_MUJOCO = 10.0
TARGET_VS_SCIPY = 100.0
DEFAULT_OUT = Path(__file__).resolve().parents[1] / "results" / "benchmarks"


def case_array() -> Array:
    return ccl_opt.paper_array(N_BODIES, cable_stiffness_N_per_m=CASE_K_N_PER_M)


# -- post-processing shared by every contender ----------------------------------------------
class CablePost:
    """dF at the nodes, the latch, and max |dF| refined by cubic Hermite (module docstring)."""

    def __init__(self, arr: Array):
        self.n = arr.n
        ra = np.array([c.radius_a_m for c in arr.ccls])
        self.rb = np.array([c.radius_b_m for c in arr.ccls])
        self.kc = np.array([c.stiffness_N_per_m for c in arr.ccls])
        self.cc = np.array([c.damping_Ns_per_m for c in arr.ccls])
        self.rho = -ra / self.rb
        if np.any(self.cc != 0):
            raise ValueError("CablePost: the Hermite slopes assume no cable damping")

    def dF(self, S: np.ndarray) -> np.ndarray:
        """(N, n-1) tension changes at the state rows S (N, 2n)."""
        n = self.n
        q, v = S[:, :n], S[:, n:]
        return self.kc * self.rb * (self.rho * q[:, :-1] - q[:, 1:]) + self.cc * self.rb * (
            self.rho * v[:, :-1] - v[:, 1:])

    def dF_rate(self, S: np.ndarray) -> np.ndarray:
        n = self.n
        v = S[:, n:]
        return self.kc * self.rb * (self.rho * v[:, :-1] - v[:, 1:])

    def latch(self, t: np.ndarray, S: np.ndarray, step_to=None):
        """Rows up to the first with theta_1 past 0 -> (times, states) up to and including the
        latch state.

        The crossing time comes from the cubic Hermite interpolant of theta_1 (values and
        rates at both ends of the step). The latch state then comes either from cubic
        Hermite interpolation (``step_to`` None: theta with the rates, dtheta linear, as in
        ``mujoco_peer.simulate_to_latch``) or, with ``step_to(x, h)`` (one step of the
        contender's own integrator of length h), by stepping from the last node before the
        latch onto it, with one Newton correction of the time on theta_1 -- the latch
        state then has the integrator's own order of accuracy."""
        n = self.n
        ta, tb = t[-2], t[-1]
        xa, xb = S[-2], S[-1]
        if xb[0] == 0.0:
            return t, S
        tl = hermite_crossing(ta, tb, xa[0], xb[0], xa[n], xb[n])
        if step_to is None:
            xl = np.concatenate(hermite_position_velocity(ta, tb, xa[:n], xb[:n], xa[n:], xb[n:], tl))
        else:
            xl = step_to(xa, tl - ta)
            if xl[n] != 0.0:
                tl = min(max(tl - xl[0] / xl[n], ta), tb)
                xl = step_to(xa, tl - ta)
        xl = xl.copy()
        xl[0] = 0.0
        return np.r_[t[:-1], tl], np.vstack([S[:-1], xl[None, :]])

    def peak(self, t: np.ndarray, S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(refined max |dF_i|, node max |dF_i|) over the rows (the latch row included):
        the cubic Hermite of dF_i with its exact rates, searched over *every* step whose
        rigorous bound can beat the largest node (:func:`ccl_opt.integrator.hermite_peak`,
        the library's own search), the same for every contender. (Searching only beside
        the node maximum, as this benchmark did before, missed peaks between the nodes of
        an adaptive solver's long steps.)"""
        F = self.dF(S)
        A = np.abs(F)
        node = A.max(axis=0)
        R = self.dF_rate(S)
        ref = np.array([hermite_peak(t, F[:, i], R[:, i])[0] for i in range(F.shape[1])])
        return ref, node


@dataclass
class Run:
    """One deployment: what every contender returns."""

    latched: bool
    t_deploy_s: float
    max_dF_N: np.ndarray  # the figure the contender is judged on
    steps_to_latch: int  # integrator steps up to the latch
    steps_computed: int  # steps actually computed (fixed-step chunks overshoot the latch)
    max_dF_node_N: np.ndarray | None = None
    extra: dict = field(default_factory=dict)


def _finish(post: CablePost, t: np.ndarray, S: np.ndarray, latched: bool, steps_computed: int,
            step_to=None) -> Run:
    if latched:
        t, S = post.latch(t, S, step_to)
    ref, node = post.peak(t, S)
    return Run(latched, float(t[-1]) if latched else float("nan"), ref, int(S.shape[0] - 1), steps_computed, node)


# -- contenders --------------------------------------------------------------------------------
class OwnLean:
    """ccl_opt's compiled chunk of K steps, called until the latch."""

    kind = "fixed"

    def __init__(self, arr: Array, scheme: str, K: int = 512, land: bool = True):
        self.arr, self.scheme, self.K, self.land = arr, scheme, K, land
        self.name = f"own_{scheme}" + ("" if land else "_hermite_latch")
        t0 = time.perf_counter()
        st = chunked_stepper(arr.n, scheme, K)
        self.compiled = is_compiled(st.chunk)
        self.call = FastCall(st.chunk)
        self.one = FastCall(chunked_stepper(arr.n, scheme, 1).chunk) if land else None
        self.setup_s = time.perf_counter() - t0
        self.p = build_model(arr.n).layout.pack(arr)
        self.x0 = np.r_[arr.stowed_angles_rad, np.zeros(arr.n)]
        self.post = CablePost(arr)
        self.dt = None

    def set_dt(self, dt: float) -> None:
        self.dt = dt

    def run(self, t_max: float = T_MAX_S) -> Run:
        dt, K = self.dt, self.K
        x = self.x0
        s0 = math.copysign(1.0, x[0])
        blocks = [x[None, :]]
        steps = 0
        latched = False
        max_steps = int(math.ceil(t_max / dt))
        while steps < max_steps:
            X = self.call(x, self.p, dt)[0]  # (K, nx)
            steps += K
            if not np.isfinite(X[-1]).all():
                raise FloatingPointError(f"{self.name}: non-finite state at dt = {dt:g}")
            hit = np.flatnonzero(s0 * X[:, 0] <= 0.0)
            if hit.size:
                blocks.append(X[: hit[0] + 1])
                latched = True
                break
            blocks.append(X)
            x = X[-1]
        S = np.vstack(blocks)
        return _finish(self.post, np.arange(S.shape[0]) * dt, S, latched, steps, self._step_to if self.land else None)

    def _step_to(self, x, h):
        return self.one(x, self.p, h)[0][0]


class MujocoLean:
    """mujoco.rollout RK4, lean (module docstring)."""

    kind = "fixed"

    def __init__(self, arr: Array, K: int = 512):
        import mujoco
        from mujoco import rollout as mj_rollout

        self.mujoco = mujoco
        self.arr, self.K = arr, K
        self.name = "mujoco_rk4"
        self.n = arr.n
        self.R = mj_rollout.Rollout(nthread=0)
        self.post = CablePost(arr)
        self.dt = None
        self.setup_s = 0.0

    def set_dt(self, dt: float) -> None:
        from ccl_opt.peers import mujoco as mujoco_peer

        mj = self.mujoco
        t0 = time.perf_counter()
        self.m, self.d = mujoco_peer.build(self.arr, dt, "RK4")
        spec = mj.mjtState.mjSTATE_FULLPHYSICS.value
        s0 = np.empty(mj.mj_stateSize(self.m, spec))
        mj.mj_getState(self.m, self.d, s0, spec)
        self.s0 = s0[None, :].copy()
        self.ctrl = np.full((1, self.K, self.m.nu), self.arr.rhda.torque_Nm)
        self.out = np.empty((1, self.K, s0.size))
        self.setup_s = time.perf_counter() - t0
        self.dt = dt

    def run(self, t_max: float = T_MAX_S) -> Run:
        n, K, dt = self.n, self.K, self.dt
        state = self.s0.copy()
        blocks = [state[:, 1 : 1 + 2 * n].copy()]
        s0 = math.copysign(1.0, state[0, 1])
        steps = 0
        latched = False
        max_steps = int(math.ceil(t_max / dt))
        while steps < max_steps:
            self.R.rollout([self.m], [self.d], state, self.ctrl, skip_checks=True, nstep=K, state=self.out)
            steps += K
            Q = self.out[0, :, 1 : 1 + 2 * n]
            if not np.isfinite(Q[-1]).all():
                raise FloatingPointError(f"mujoco_rk4: non-finite state at dt = {dt:g}")
            hit = np.flatnonzero(s0 * Q[:, 0] <= 0.0)
            if hit.size:
                blocks.append(Q[: hit[0] + 1].copy())
                latched = True
                break
            blocks.append(Q.copy())
            state[0] = self.out[0, -1]
        S = np.vstack(blocks)
        return _finish(self.post, np.arange(S.shape[0]) * dt, S, latched, steps, self._step_to)

    def _step_to(self, x, h):
        """One MuJoCo RK4 step of length h from the state x = (qpos, qvel)."""
        mj, m, d, n = self.mujoco, self.m, self.d, self.n
        st = self.s0[0].copy()
        st[1 : 1 + 2 * n] = x
        mj.mj_setState(m, d, st, mj.mjtState.mjSTATE_FULLPHYSICS.value)
        d.ctrl[:] = self.arr.rhda.torque_Nm
        dt = m.opt.timestep
        m.opt.timestep = h
        try:
            mj.mj_step(m, d)
        finally:
            m.opt.timestep = dt
        return np.r_[d.qpos, d.qvel]

    def close(self):
        self.R.close()


class MujocoPeerLib:
    """ccl_opt.peers.mujoco.simulate_to_latch as it is (node max |dF|)."""

    kind = "fixed"

    def __init__(self, arr: Array, K: int = 2048):
        self.arr, self.K = arr, K
        self.name = "mujoco_peer"
        self.dt = None
        self.setup_s = 0.0

    def set_dt(self, dt: float) -> None:
        self.dt = dt

    def run(self, t_max: float = T_MAX_S) -> Run:
        from ccl_opt.peers import mujoco as mujoco_peer

        r = mujoco_peer.simulate_to_latch(self.arr, self.dt, t_max_s=t_max, chunk_steps=self.K)
        return Run(bool(r["latched"]), float(r["t_latch_s"]), np.asarray(r["max_abs_dF_N"], dtype=float),
                   int(len(r["t"]) - 1), int(r["n_steps"]), None)


class SimulateLib:
    """ccl_opt.simulation.simulate as it is (node max |dF|, full history and energy)."""

    kind = "fixed"

    def __init__(self, arr: Array, scheme: str, K: int = 512):
        self.arr, self.scheme, self.K = arr, scheme, K
        self.name = f"simulate_{scheme}"
        self.dt = None
        self.setup_s = 0.0

    def set_dt(self, dt: float) -> None:
        self.dt = dt

    def run(self, t_max: float = T_MAX_S) -> Run:
        d = simulate(self.arr, self.dt, self.scheme, t_max_s=t_max, chunk_steps=self.K)
        r = d.row()
        m = self.arr.n - 1
        steps = int(r["n_steps"])
        return Run(bool(r["latched"]), float(r["t_deploy_s"]),
                   np.array([r[f"max_abs_dF_ccl{i + 1}_N"] for i in range(m)]), steps,
                   int(math.ceil(steps / self.K) * self.K), None)


class SimulateDefault:
    """``ccl_opt.simulate(array)`` with every default: the call a user makes (the library
    picks scheme and step by its accuracy probe; the probe runs are in its time)."""

    kind = "library_default"

    def __init__(self, arr: Array):
        self.arr = arr
        self.name = "simulate_default"
        self.dt = None
        self.K = None
        self.setup_s = None  # the first call of the process, measured in _ladders

    def set_dt(self, dt) -> None:  # the library chooses its step
        pass

    def run(self, t_max: float = T_MAX_S) -> Run:
        d = simulate(self.arr, t_max_s=t_max)
        r = d.row()
        m = self.arr.n - 1
        self.dt = float(r["dt_s"])
        self.scheme = r["scheme"]
        return Run(bool(r["latched"]), float(r["t_deploy_s"]),
                   np.array([r[f"max_abs_dF_ccl{i + 1}_N"] for i in range(m)]), int(r["n_steps"]),
                   int(r["n_probe_steps"]), None, {"scheme": r["scheme"], "est_rel_error": r.get("est_rel_error")})


class ScipyDOP853:
    """solve_ivp DOP853 on the compiled CasADi rhs, at rtol (atol = ATOL_OVER_RTOL * rtol)."""

    kind = "adaptive"
    ATOL_OVER_RTOL = 1e-3  # the old fixed setting: rtol 1e-9, atol 1e-12

    def __init__(self, arr: Array, dense: bool, rtol: float = 1e-9, name: str | None = None):
        from scipy.integrate import solve_ivp

        self.solve_ivp = solve_ivp
        self.dense = dense
        self.name = name or ("scipy_dop853_dense" if dense else "scipy_dop853")
        self.set_rtol(rtol)
        n = arr.n
        self.n = n
        t0 = time.perf_counter()
        rhs = compiled(build_model(n).rhs)
        self.compiled = is_compiled(rhs)
        buf, ev = rhs.buffer()
        xin = np.zeros(2 * n)
        pin = build_model(n).layout.pack(arr)
        out = np.zeros(2 * n)
        buf.set_arg(0, memoryview(xin))
        buf.set_arg(1, memoryview(pin))
        buf.set_res(0, memoryview(out))
        self._keep = (buf, xin, pin, out)

        def fun(t, y):
            xin[:] = y
            ev()
            return out.copy()

        self.fun = fun
        self.setup_s = time.perf_counter() - t0
        s0 = math.copysign(1.0, arr.stowed_angles_rad[0])

        def latch(t, y):
            return y[0]

        latch.terminal = True
        latch.direction = -s0
        self.event = latch
        self.x0 = np.r_[arr.stowed_angles_rad, np.zeros(n)]
        self.post = CablePost(arr)
        self.dt = None

    def set_dt(self, dt) -> None:  # adaptive: no step to set
        self.dt = None

    def set_rtol(self, rtol: float) -> None:
        self.rtol = float(rtol)
        self.atol = self.ATOL_OVER_RTOL * self.rtol

    def run(self, t_max: float = T_MAX_S) -> Run:
        sol = self.solve_ivp(self.fun, (0.0, t_max), self.x0, method="DOP853", rtol=self.rtol, atol=self.atol,
                             events=self.event, dense_output=self.dense)
        latched = sol.status == 1
        t, S = sol.t, sol.y.T  # the step nodes; with a terminal event the last one is the event
        nsteps = int(t.size - 1)
        if not self.dense:
            ref, node = self.post.peak(t, S)
        else:
            F = self.post.dF(S)
            A = np.abs(F)
            kk = np.argmax(A, axis=0)
            node = A[kk, np.arange(A.shape[1])]
            ref = node.copy()
            for i, k in enumerate(kk):
                lo, hi = t[max(k - 1, 0)], t[min(k + 1, t.size - 1)]
                if hi > lo:
                    tt = np.linspace(lo, hi, 129)
                    ref[i] = max(ref[i], float(np.max(np.abs(self.post.dF(sol.sol(tt).T)[:, i]))))
        return Run(latched, float(sol.t_events[0][0]) if latched else float("nan"), ref, nsteps, nsteps, node,
                   {"nfev": int(sol.nfev)})


# -- reference, ladder, timing -------------------------------------------------------------------
def rel_errors(run: Run, ref: Run) -> dict:
    e_dF = np.abs(run.max_dF_N - ref.max_dF_N) / np.abs(ref.max_dF_N)
    e_t = abs(run.t_deploy_s - ref.t_deploy_s) / ref.t_deploy_s if run.latched else float("inf")
    return {"dF_rel": [float(x) for x in e_dF], "max_dF_rel": float(np.max(e_dF)), "t_rel": float(e_t),
            "max_rel": float(max(np.max(e_dF), e_t)),
            "node_max_dF_rel": (float(np.max(np.abs(run.max_dF_node_N - ref.max_dF_N) / np.abs(ref.max_dF_N)))
                                if run.max_dF_node_N is not None else None)}


def _climb(contender, ref: Run, values, apply, key: str, extra, fmt, log) -> tuple[list, object, object]:
    """Run ``contender`` at each setting of ``values`` (``apply(v)`` sets it), from the
    safest to the most aggressive, until two rungs in a row fail or one raises. Returns
    the rungs, the chosen setting (the last of the unbroken run of passing rungs from the
    first: the monotone rule) and the most aggressive passing one."""
    rungs = []
    fails_in_row = 0
    for v in values:
        apply(v)
        try:
            r = contender.run()
            e = rel_errors(r, ref)
            ok = bool(r.latched and e["max_rel"] <= REL_TOL)
            rung = {key: v, **extra(), "pass": ok, "steps": r.steps_to_latch, **extra(r), **e}
        except (FloatingPointError, ValueError, RuntimeError) as exc:
            ok = False
            rung = {key: v, "pass": False, "error": str(exc)[:200], "max_rel": float("inf")}
        rungs.append(rung)
        log(fmt(v, rung, ok))
        fails_in_row = 0 if ok else fails_in_row + 1
        if fails_in_row >= 2 or "error" in rung:
            break
    chosen = None
    for rung in rungs:
        if not rung["pass"]:
            break
        chosen = rung[key]
    passing = [r[key] for r in rungs if r["pass"]]
    return rungs, chosen, (passing[-1] if passing else None)


def ladder(contender, ref: Run, dt0: float, max_rungs: int, log) -> dict:
    """The fixed-step contenders' ladder: dt_k = dt0 * LADDER_RATIO^k, from small to large."""
    rungs, chosen, largest = _climb(
        contender, ref, [dt0 * LADDER_RATIO**k for k in range(max_rungs)], contender.set_dt, "dt_s",
        lambda r=None: {},
        lambda dt, rung, ok: f"  {contender.name:<20} dt {dt:9.5f} s  max rel err {rung['max_rel']:.3e}  "
                             f"{'pass' if ok else 'FAIL'}", log)
    return {"rungs": rungs, "dt_chosen_s": chosen, "dt_largest_pass_s": largest}


def rtol_ladder(contender, ref: Run, rtol0: float, ratio: float, max_rungs: int, log) -> dict:
    """The adaptive contenders' ladder: rtol_k = rtol0 * ratio^k, from tight to loose; the
    chosen rtol is the loosest rung such that it and every tighter rung meet the criterion
    (the monotone rule of the step ladder)."""
    def extra(r=None):
        return {"atol": contender.atol} if r is None else {"nfev": r.extra.get("nfev")}

    def fmt(rtol, rung, ok):
        return (f"  {contender.name:<20} rtol {rtol:9.2e}  max rel err {rung['max_rel']:.3e}  {'pass' if ok else 'FAIL'}"
                + (f"  ({rung['steps']} steps, {rung['nfev']} rhs calls)" if "steps" in rung else ""))

    rungs, chosen, largest = _climb(contender, ref, [rtol0 * ratio**k for k in range(max_rungs)],
                                    contender.set_rtol, "rtol", extra, fmt, log)
    return {"rungs": rungs, "rtol_chosen": chosen, "rtol_largest_pass": largest,
            "rtol0": rtol0, "ratio": ratio, "atol_over_rtol": contender.ATOL_OVER_RTOL, "dt_chosen_s": None}


def time_round_robin(contenders: list, repeats: int, warmup: int = 1) -> dict[str, list[float]]:
    for c in contenders:
        for _ in range(warmup):
            c.run()
    times = {c.name: [] for c in contenders}
    gc.collect()
    for _ in range(repeats):
        for c in contenders:
            t0 = time.perf_counter()
            c.run()
            times[c.name].append(time.perf_counter() - t0)
    return times


def cold_compile_s(scheme: str, K: int, timeout: float = 900.0) -> dict:
    """Compile the chunk in a fresh process with an empty cache (the true cold cost)."""
    root = Path(ccl_opt.__file__).resolve().parents[1]
    code = ("import time; from ccl_opt.integrator import chunked_stepper; from ccl_opt.compile import is_compiled; "
            f"t=time.perf_counter(); s=chunked_stepper({N_BODIES}, {scheme!r}, {K}); "
            f"s1=chunked_stepper({N_BODIES}, {scheme!r}, 1); "
            "print(time.perf_counter()-t, is_compiled(s.chunk))")
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, CCL_OPT_CACHE=cache, PYTHONPATH=str(root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        try:
            p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=timeout)
            wall, ok = p.stdout.split()
            return {"scheme": scheme, "K": K, "seconds": float(wall), "compiled": ok == "True",
                    "what": f"chunked_stepper({N_BODIES}, {scheme!r}, {K}) and its 1-step twin (latch landing)"}
        except (subprocess.SubprocessError, ValueError, OSError) as exc:
            return {"scheme": scheme, "K": K, "seconds": None, "error": str(exc)[:200]}


def _fresh_process(code: str, timeout: float = 900.0) -> list[str]:
    root = Path(ccl_opt.__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, CCL_OPT_CACHE=cache, PYTHONPATH=str(root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        env.pop("CCL_OPT_NO_COMPILE", None)
        p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=timeout)
        if p.returncode:
            raise RuntimeError(p.stderr[-300:])
        return p.stdout.split()


def cold_compile_simulate_s(call: str) -> dict:
    """A library simulate() call in a fresh process with an empty cache: first call minus
    second call (the C code it generates and compiles), e.g. ``call = "simulate(a)"``."""
    code = ("import time, ccl_opt; from ccl_opt.simulation import simulate; "
            f"a = ccl_opt.paper_array({N_BODIES}, cable_stiffness_N_per_m={CASE_K_N_PER_M!r}); "
            f"t0 = time.perf_counter(); {call}; t1 = time.perf_counter(); {call}; t2 = time.perf_counter(); "
            "print(t1 - t0, t2 - t1)")
    try:
        first, second = map(float, _fresh_process(code))
    except (subprocess.SubprocessError, ValueError, OSError, RuntimeError) as exc:
        return {"call": call, "seconds": None, "error": str(exc)[:200]}
    return {"call": call, "seconds": first - second, "first_call_s": first, "second_call_s": second,
            "what": "fresh process, empty cache: first call minus second call"}


def cold_compile_rhs_s() -> dict:
    """The scipy peer's compile: build_model + compiled(rhs) in a fresh process, empty cache."""
    code = ("import time; from ccl_opt.model import build_model; from ccl_opt.compile import compiled, is_compiled; "
            f"t0 = time.perf_counter(); f = compiled(build_model({N_BODIES}).rhs); "
            "print(time.perf_counter() - t0, is_compiled(f))")
    try:
        wall, ok = _fresh_process(code)
    except (subprocess.SubprocessError, ValueError, OSError, RuntimeError) as exc:
        return {"seconds": None, "error": str(exc)[:200]}
    return {"seconds": float(wall), "compiled": ok == "True",
            "what": "fresh process, empty cache: build_model(6) + C generation and compilation of its rhs"}


# -- batch throughput ------------------------------------------------------------------------------
def batch_designs(n_k: int, n_s: int) -> list[tuple[float, float, Array]]:
    base = case_array()
    out = []
    for k in np.geomspace(5e4, 2e5, n_k):
        for s in np.geomspace(0.8, 1.25, n_s):
            out.append((float(k), float(s), base.with_ccls(stiffness_N_per_m=float(k)).scaled_pulleys(float(s))))
    return out


class BatchRunner:
    """B designs per call of the chunk mapped over columns (``chunked_stepper(...).batch(B)``
    for ``serial``; ``chunk.map(B, 'thread', 2)`` for ``thread2``)."""

    def __init__(self, scheme: str, K: int, B: int, mode: str):
        st = chunked_stepper(N_BODIES, scheme, K)
        f = st.batch(B) if mode == "serial" else st.chunk.map(B, "thread", 2)
        self.call = FastCall(f)
        self.one = FastCall(chunked_stepper(N_BODIES, scheme, 1).chunk)  # latch landing, per design
        self.K, self.B = K, B

    def run(self, designs: list[Array], dt: float, post_all: bool = True):
        B, K = self.B, self.K
        lay = build_model(N_BODIES).layout
        X0 = np.column_stack([np.r_[a.stowed_angles_rad, np.zeros(N_BODIES)] for a in designs])
        P = np.column_stack([lay.pack(a) for a in designs])
        H = np.full((1, B), dt)
        s0 = np.sign(X0[0])
        blocks = [[X0[:, b][None, :]] for b in range(B)]
        done = np.zeros(B, bool)
        x = X0
        steps = 0
        max_steps = int(math.ceil(T_MAX_S / dt))
        while not done.all() and steps < max_steps:
            X = self.call(x, P, H)[0].reshape(B, K, 2 * N_BODIES)
            steps += K
            for b in np.flatnonzero(~done):
                hit = np.flatnonzero(s0[b] * X[b, :, 0] <= 0.0)
                if hit.size:
                    blocks[b].append(X[b, : hit[0] + 1])
                    done[b] = True
                else:
                    blocks[b].append(X[b])
            x = X[:, -1, :].T
        t_int = time.perf_counter()
        runs = []
        if post_all:
            for b, a in enumerate(designs):
                S = np.vstack(blocks[b])
                pb = P[:, b]
                runs.append(_finish(CablePost(a), np.arange(S.shape[0]) * dt, S, bool(done[b]), steps,
                                    lambda x, h, pb=pb: self.one(x, pb, h)[0][0]))
        return runs, t_int


def batch_benchmark(scheme: str, K: int, dt: float, designs, Bs, repeats: int, log) -> dict:
    arrs = [d[2] for d in designs]
    ND = len(arrs)
    res = {"scheme": scheme, "K": K, "dt_s": dt, "n_designs": ND, "rows": []}
    # loops: the library API and the lean single-design path
    lean = OwnLean(arrs[0], scheme, K)
    lean.set_dt(dt)

    def lean_loop():
        out = []
        for a in arrs:
            lean.p = build_model(N_BODIES).layout.pack(a)
            lean.post = CablePost(a)
            out.append(lean.run())
        return out

    def sim_loop():
        return [simulate(a, dt, scheme, t_max_s=T_MAX_S, chunk_steps=K) for a in arrs]

    single = lean_loop()
    sim_loop()
    runners = {}
    for B in Bs:
        for mode in ("serial", "thread2"):
            if ND % B:
                continue
            t0 = time.perf_counter()
            runners[(B, mode)] = BatchRunner(scheme, K, B, mode)
            setup = time.perf_counter() - t0
            # agreement with the single-design runs
            dev = 0.0
            for s in range(0, ND, B):
                runs, _ = runners[(B, mode)].run(arrs[s : s + B], dt)
                for j, r in enumerate(runs):
                    o = single[s + j]
                    dev = max(dev, float(np.max(np.abs(r.max_dF_N - o.max_dF_N) / o.max_dF_N)),
                              abs(r.t_deploy_s - o.t_deploy_s) / o.t_deploy_s)
            res["rows"].append({"variant": f"map_{mode}", "B": B, "setup_s": setup, "max_rel_dev_vs_single": dev})
    calls = {}
    for (B, mode), rn in runners.items():
        def f(rn=rn, B=B):
            t_int = 0.0
            for s in range(0, ND, B):
                t0 = time.perf_counter()
                _, t1 = rn.run(arrs[s : s + B], dt)
                t_int += t1 - t0
            return t_int
        calls[(B, mode)] = f
    calls["loop_simulate"] = sim_loop
    calls["loop_own_lean"] = lean_loop
    walls = {k: [] for k in calls}
    cpus = {k: [] for k in calls}
    ints = {k: [] for k in calls}
    gc.collect()
    for _ in range(repeats):
        for k, f in calls.items():
            t0, c0 = time.perf_counter(), time.process_time()
            ti = f()
            walls[k].append(time.perf_counter() - t0)
            cpus[k].append(time.process_time() - c0)
            if isinstance(ti, float):
                ints[k].append(ti)
    for row in res["rows"]:
        k = (row["B"], row["variant"].split("_", 1)[1])
        w = statistics.median(walls[k])
        wi = statistics.median(ints[k])
        row.update(wall_s=w, designs_per_s=ND / w, integration_only_s=wi, designs_per_s_integration_only=ND / wi,
                   cpu_over_wall=sum(cpus[k]) / sum(walls[k]))
    for name in ("loop_simulate", "loop_own_lean"):
        w = statistics.median(walls[name])
        res["rows"].append({"variant": name, "B": 1, "wall_s": w, "designs_per_s": ND / w,
                            "cpu_over_wall": sum(cpus[name]) / sum(walls[name])})
    base = ND / statistics.median(walls["loop_simulate"])
    for row in res["rows"]:
        row["x_vs_loop_simulate"] = row["designs_per_s"] / base
    res["steps_per_design"] = int(single[0].steps_to_latch)
    log(f"  batch done ({len(res['rows'])} rows)")
    return res


# -- the whole benchmark ------------------------------------------------------------------------------
@dataclass
class Config:
    quick: bool
    ref_rk6_dt: float
    ref_rk4_dt: float
    dt0: float
    max_rungs: int
    repeats: int
    chunk_sweep: tuple
    gl4: bool
    cold_compile: bool
    batch_grid: tuple
    batch_Bs: tuple
    batch_repeats: int
    batch_accuracy: bool
    ref_batch_dt: float = 2.5e-4
    rtol0: float = 1e-10  # scipy's rtol ladder: rtol0 * rtol_ratio^k, tight to loose
    rtol_ratio: float = 10.0 ** 0.5
    max_rtol_rungs: int = 16
    #: cold compiles (fresh process, empty cache) of the headline contenders only (quick mode)
    cold_compile_headline: bool = True


FULL = Config(False, 1e-4, 5e-5, 1e-3, 40, 15, (64, 128, 256, 512, 1024, 2048), True, True, (8, 8),
              (1, 16, 64), 7, True)
QUICK = Config(True, 2e-3, 1e-3, 8e-3, 3, 1, (), False, False, (2, 2), (1, 4), 1, False,
               rtol0=1e-8, rtol_ratio=10.0, max_rtol_rungs=3)


def _reference(arr, cfg: Config, out: dict, log):
    """1. The converged reference: rk6 at a tiny step, confirmed by rk4 at another."""
    log("reference ...")
    r6 = OwnLean(arr, "rk6", 2048)
    r6.set_dt(cfg.ref_rk6_dt)
    ref = r6.run()
    r4 = OwnLean(arr, "rk4", 2048)
    r4.set_dt(cfg.ref_rk4_dt)
    ref4 = r4.run()
    conf = rel_errors(ref4, ref)
    out["reference"] = {"scheme": "rk6", "dt_s": cfg.ref_rk6_dt, "t_deploy_s": ref.t_deploy_s,
                        "max_abs_dF_N": [float(x) for x in ref.max_dF_N],
                        "max_abs_dF_node_N": [float(x) for x in ref.max_dF_node_N],
                        "steps": ref.steps_to_latch,
                        "confirm": {"scheme": "rk4", "dt_s": cfg.ref_rk4_dt, "t_deploy_s": ref4.t_deploy_s,
                                    "max_abs_dF_N": [float(x) for x in ref4.max_dF_N], **conf}}
    log(f"  rk6 dt {cfg.ref_rk6_dt:g}: t_deploy {ref.t_deploy_s:.9f} s, max|dF| "
        + ", ".join(f"{x:.6f}" for x in ref.max_dF_N) + " N")
    log(f"  rk4 dt {cfg.ref_rk4_dt:g}: largest relative difference {conf['max_rel']:.2e}")

    return ref


def _ladders(arr, ref, cfg: Config, out: dict, log):
    """2. Every contender's largest step meeting the criterion (its step ladder)."""
    contenders = [OwnLean(arr, "rk4"), OwnLean(arr, "rk6")]
    if cfg.gl4:
        t0 = time.perf_counter()
        contenders.append(OwnLean(arr, "gl4", 256))
        log(f"  gl4 chunk ready in {time.perf_counter() - t0:.1f} s")
    t0 = time.perf_counter()
    sim_default = SimulateDefault(arr)
    r0 = sim_default.run()  # the first call of this process: loads (or compiles) its C functions
    sim_default.setup_s = time.perf_counter() - t0
    contenders += [sim_default, SimulateLib(arr, "rk4"), SimulateLib(arr, "rk6"), MujocoLean(arr, 512),
                   MujocoPeerLib(arr), ScipyDOP853(arr, dense=False), ScipyDOP853(arr, dense=True)]
    # the old, fixed scipy setting: a labelled probe, not the scipy peer
    old_scipy = ScipyDOP853(arr, dense=False, rtol=1e-9, name="scipy_dop853@rtol1e-9")
    log("step ladders (fixed-step contenders), rtol ladders (scipy) ...")
    ladders = {}
    for c in contenders:
        if c.kind == "library_default":
            r = r0
            e = rel_errors(r, ref)
            ladders[c.name] = {"rungs": [], "dt_chosen_s": None, "pass": bool(r.latched and e["max_rel"] <= REL_TOL),
                               "errors": e, "steps": r.steps_to_latch, "dt_s": c.dt, "scheme": r.extra["scheme"],
                               "note": "simulate(array) picks scheme and step itself: no ladder"}
            log(f"  {c.name:<20} {r.extra['scheme']} dt {c.dt:.5f} s (its own choice)  max rel err {e['max_rel']:.3e}  "
                f"{'pass' if ladders[c.name]['pass'] else 'FAIL'}")
        elif c.kind == "adaptive":
            ladders[c.name] = rtol_ladder(c, ref, cfg.rtol0, cfg.rtol_ratio, cfg.max_rtol_rungs, log)
        else:
            ladders[c.name] = ladder(c, ref, cfg.dt0, cfg.max_rungs, log)
    out["ladders"] = ladders

    timed = []
    for c in contenders:
        L = ladders[c.name]
        if c.kind == "library_default":
            timed.append(c)
        elif c.kind == "adaptive":
            c.set_rtol(L["rtol_chosen"] if L["rtol_chosen"] is not None else cfg.rtol0)
            timed.append(c)
        elif L["dt_chosen_s"] is not None:
            c.set_dt(L["dt_chosen_s"])
            timed.append(c)
    timed.append(old_scipy)

    return contenders, ladders, timed


def _chunk_sweep(arr, timed: list, ladders: dict, cfg: Config, out: dict, log) -> dict:
    """The chunk size per lean contender (the same sizes offered to own and MuJoCo), and
    the library-overhead probe."""
    sweep = {}
    if cfg.chunk_sweep:
        log("chunk-size sweep ...")
        for c in list(timed):
            if c.name not in ("own_rk4", "own_rk6", "mujoco_rk4"):
                continue
            variants = []
            for K in cfg.chunk_sweep:
                v = OwnLean(arr, c.scheme, K) if c.name.startswith("own") else MujocoLean(arr, K)
                v.set_dt(c.dt)
                variants.append(v)
            for v in variants:  # warm-up
                v.run()
            tk = {v.K: [] for v in variants}
            for _ in range(7):  # round-robin over the chunk sizes
                for v in variants:
                    t0 = time.perf_counter()
                    v.run()
                    tk[v.K].append(time.perf_counter() - t0)
            med = {K: statistics.median(ts) * 1e3 for K, ts in tk.items()}
            bestK = min(med, key=med.get)
            sweep[c.name] = {"median_ms_by_K": med, "best_K": bestK}
            log(f"  {c.name:<12} " + "  ".join(f"K={K}: {ms:.2f} ms" for K, ms in med.items()) + f"  -> K={bestK}")
            best = next(v for v in variants if v.K == bestK)
            timed[timed.index(c)] = best
    out["chunk_sweep"] = sweep
    # overhead probe (evidence, not a contender): the library's simulate() at own_rk6's step,
    # to separate simulate's per-step overhead from its smaller (node-sampling-limited) step
    if ladders["own_rk6"]["dt_chosen_s"] is not None:
        probe = SimulateLib(arr, "rk6")
        probe.name = "simulate_rk6@own_dt"
        probe.set_dt(ladders["own_rk6"]["dt_chosen_s"])
        timed.append(probe)

    return sweep


def _timing(timed: list, ref, cfg: Config, out: dict, log):
    """3. Round-robin timing of the contenders at their chosen steps, and the ratios."""
    log("timing ...")
    times = time_round_robin(timed, cfg.repeats, warmup=1)
    rows = []
    for c in timed:
        r = c.run()
        e = rel_errors(r, ref)
        ts = np.array(times[c.name])
        med = float(np.median(ts))
        row = {"contender": c.name, "dt_s": getattr(c, "dt", None), "K": getattr(c, "K", None),
               "steps": r.steps_to_latch, "steps_computed": r.steps_computed, "wall_ms": med * 1e3,
               "wall_min_ms": float(ts.min()) * 1e3, "repeats": int(ts.size), "max_dF_err_pct": e["max_dF_rel"] * 100,
               "t_deploy_err_pct": e["t_rel"] * 100, "meets_0p1pct": bool(r.latched and e["max_rel"] <= REL_TOL),
               "us_per_step": med * 1e6 / max(r.steps_computed, 1), "setup_s": getattr(c, "setup_s", None)}
        if hasattr(c, "rtol"):
            row["rtol"], row["atol"] = c.rtol, c.atol
        if c.name == "simulate_default":
            row["scheme"] = r.extra["scheme"]
        if "nfev" in r.extra:
            row["nfev"] = r.extra["nfev"]
            row["us_per_rhs_call"] = med * 1e6 / r.extra["nfev"]
        rows.append(row)
    out["table"] = rows
    own_rows = [r for r in rows if r["contender"].startswith("own_") and r["meets_0p1pct"]]
    best = min(own_rows, key=lambda r: r["wall_ms"]) if own_rows else None
    out["own_best"] = best["contender"] if best else None
    return best


ROLES = {
    "simulate_default": "HEADLINE: ccl_opt.simulate(array), every default (library API)",
    "own_rk4": "tuned: lean loop of this script over the compiled chunk (not a library API)",
    "own_rk6": "tuned: lean loop of this script over the compiled chunk (not a library API)",
    "own_gl4": "tuned: lean loop of this script over the compiled chunk (not a library API)",
    "simulate_rk4": "library simulate() at a fixed step (expert override), its ladder step",
    "simulate_rk6": "library simulate() at a fixed step (expert override), its ladder step",
    "simulate_rk6@own_dt": "probe: simulate() at own_rk6's step",
    "mujoco_rk4": "peer: MuJoCo rollout RK4, lean, its ladder step",
    "mujoco_peer": "ccl_opt.peers.mujoco wrapper (model built per call), its ladder step",
    "scipy_dop853": "peer: solve_ivp DOP853 on the compiled rhs, its ladder rtol",
    "scipy_dop853_dense": "peer: solve_ivp DOP853 on the compiled rhs, dense output, its ladder rtol",
    "scipy_dop853@rtol1e-9": "probe: the old fixed scipy setting (rtol 1e-9)",
}


def _compile_costs(timed: list, cfg: Config, out: dict, log) -> None:
    """Compile time beside every time: each contender's cold compile (fresh process, empty
    cache) of the C code it needs; MuJoCo: the MJCF -> MjModel build (no cache)."""
    comp = {"in_process_setup_s": {c.name: getattr(c, "setup_s", None) for c in timed}}
    cold: dict[str, dict] = {}
    full = cfg.cold_compile
    if full or cfg.cold_compile_headline:
        log("cold compiles (fresh process, empty cache) ...")
        cold["simulate_default"] = cold_compile_simulate_s(f"simulate(a, t_max_s={T_MAX_S!r})")
        rhs = cold_compile_rhs_s()
        for c in timed:
            if c.name.startswith("scipy_"):
                cold[c.name] = rhs
    if full:
        for c in timed:
            if c.name.startswith("own_"):
                cold[c.name] = cold_compile_s(c.scheme, c.K)
            elif c.name.startswith("simulate_rk"):
                cold[c.name] = cold_compile_simulate_s(
                    f"simulate(a, {c.dt!r}, {c.scheme!r}, t_max_s={T_MAX_S!r}, chunk_steps={c.K})")
    for c in timed:
        if c.name == "mujoco_rk4":
            cold[c.name] = {"seconds": c.setup_s, "what": "MJCF -> MjModel build at the chosen step (in process; no cache)"}
        elif c.name == "mujoco_peer":
            cold[c.name] = {"seconds": 0.0, "what": "builds its MjModel inside every call (in the wall time)"}
    for k, v in cold.items():
        log(f"  {k}: {v.get('seconds')} s")
    comp["cold_compile"] = cold
    comp["note"] = ("cold_compile: fresh process with an empty CCL_OPT_CACHE (own chunks: the chunk and its 1-step "
                    "twin; simulate(): first call minus second call; scipy: build_model + compiled(rhs)); in-process "
                    "setup loads the compiled code from the on-disk cache (or compiles it if absent)")
    for row in out["table"]:
        row["compile_s"] = cold.get(row["contender"], {}).get("seconds")
        row["role"] = ROLES.get(row["contender"], "")
    out["compile"] = comp


def _ratios(out: dict) -> None:
    """The headline ratios (library API on ccl_opt's side) and the tuned (lean loop) ones."""
    rows = {r["contender"]: r for r in out["table"]}
    ok = {k: r for k, r in rows.items() if r["meets_0p1pct"]}

    def best_of(names):
        cand = [ok[n] for n in names if n in ok]
        return min(cand, key=lambda r: r["wall_ms"]) if cand else None

    def ratio(peer, base, cold=False):
        if peer is None or base is None:
            return None
        if not cold:
            return peer["wall_ms"] / base["wall_ms"]
        if peer.get("compile_s") is None or base.get("compile_s") is None:
            return None
        return (peer["wall_ms"] / 1e3 + peer["compile_s"]) / (base["wall_ms"] / 1e3 + base["compile_s"])

    mj = ok.get("mujoco_rk4")
    sp = best_of(["scipy_dop853", "scipy_dop853_dense"])
    sim = ok.get("simulate_default")
    head = {
        "ccl_opt": "simulate_default", "ccl_opt_meets_0p1pct": bool(sim is not None),
        "mujoco_contender": "mujoco_rk4" if mj else None, "scipy_contender": sp["contender"] if sp else None,
        "scipy_rtol": sp["rtol"] if sp else None,
        "vs_mujoco_rollout": ratio(mj, sim), "vs_scipy": ratio(sp, sim),
        "vs_mujoco_rollout_cold_one_call": ratio(mj, sim, cold=True), "vs_scipy_cold_one_call": ratio(sp, sim, cold=True),
        "target_vs_mujoco": TARGET_VS_MUJOCO, "aim_vs_mujoco": AIM_VS_MUJOCO, "target_vs_scipy": TARGET_VS_SCIPY,
        "definition": "peer median wall / simulate(array) median wall, each peer at its best setting meeting 0.1 %; "
                      "cold_one_call: (wall + cold compile) of one call on each side",
    }
    head["met_vs_mujoco"] = bool(head["vs_mujoco_rollout"] is not None and head["vs_mujoco_rollout"] >= TARGET_VS_MUJOCO)
    head["met_aim_vs_mujoco"] = bool(head["vs_mujoco_rollout"] is not None and head["vs_mujoco_rollout"] >= AIM_VS_MUJOCO)
    head["met_vs_scipy"] = bool(head["vs_scipy"] is not None and head["vs_scipy"] >= TARGET_VS_SCIPY)
    own = ok.get(out["own_best"]) if out.get("own_best") else None
    tuned = {"ccl_opt": out.get("own_best"), "label": "tuned: a lean loop of this benchmark script, not a library API",
             "vs_mujoco_rollout": ratio(mj, own), "vs_scipy": ratio(sp, own),
             "vs_mujoco_rollout_cold_one_call": ratio(mj, own, cold=True), "vs_scipy_cold_one_call": ratio(sp, own, cold=True)}
    for r in out["table"]:
        r["x_vs_simulate_default"] = r["wall_ms"] / sim["wall_ms"] if sim else None
        r["x_vs_own_best"] = r["wall_ms"] / own["wall_ms"] if own else None
    sim_fixed = best_of(["simulate_rk4", "simulate_rk6"])
    out["ratios"] = {"headline": head, "tuned_lean_loop": tuned,
                     "library_simulate_fixed_step_best": sim_fixed["contender"] if sim_fixed else None,
                     "library_simulate_fixed_step_vs_mujoco_rollout": ratio(mj, sim_fixed),
                     "library_simulate_fixed_step_vs_scipy": ratio(sp, sim_fixed),
                     "old_scipy_rtol1e-9_vs_simulate_default": ratio(rows.get("scipy_dop853@rtol1e-9"), sim)}


def _batch(best, ladders: dict, sweep: dict, cfg: Config, out: dict, log) -> None:
    """4. Batch throughput of many designs through CasADi's map."""
    log("batch throughput ...")
    scheme = best["contender"].split("_", 1)[1] if best else "rk6"
    dt_case = ladders[f"own_{scheme}"]["dt_chosen_s"]
    designs = batch_designs(*cfg.batch_grid)
    K_b = sweep.get(f"own_{scheme}", {}).get("best_K", 512)
    # one step for all designs. Full mode: the ladder's chosen step for the stiffest design
    # (largest sqrt(k) * pulley scale), then every design checked against its own fine
    # reference, one rung down while any fails. Quick mode: the case's step scaled by the
    # largest frequency ratio (cable modes: omega ~ sqrt(k) * pulley scale), unchecked.
    w = [math.sqrt(k / CASE_K_N_PER_M) * s for k, s, _ in designs]
    stiff = designs[int(np.argmax(w))]
    acc = None
    if cfg.batch_accuracy:
        log(f"  batch step: ladder for the stiffest design (k {stiff[0]:g} N/m, scale {stiff[1]:.3g}) ...")
        refs = []
        for k, sc, a in designs:
            f = OwnLean(a, "rk6", 2048)
            f.set_dt(cfg.ref_batch_dt)
            refs.append(f.run())
        lad = ladder(OwnLean(stiff[2], scheme, K_b), refs[int(np.argmax(w))], cfg.dt0, cfg.max_rungs, lambda m: None)
        dt_b = lad["dt_chosen_s"]
        rule = (f"ladder's chosen step for the stiffest design (k {stiff[0]:g} N/m, pulley scale {stiff[1]:.3g}), "
                "every design then checked against its own rk6 reference at dt "
                f"{cfg.ref_batch_dt:g} s")
        for _ in range(6):
            acc = []
            for (k, sc, a), rf in zip(designs, refs):
                tst = OwnLean(a, scheme, K_b)
                tst.set_dt(dt_b)
                e = rel_errors(tst.run(), rf)
                acc.append({"k_N_per_m": k, "pulley_scale": sc, "max_rel": e["max_rel"],
                            "meets_0p1pct": bool(e["max_rel"] <= REL_TOL)})
            if all(a_["meets_0p1pct"] for a_ in acc):
                break
            dt_b /= LADDER_RATIO
            rule += "; one rung down"
        log(f"  batch step {dt_b:.5f} s: {sum(a_['meets_0p1pct'] for a_ in acc)}/{len(acc)} designs within 0.1 %")
    else:
        dt_b = dt_case / max(max(w), 1.0)
        rule = f"dt of own_{scheme} for the case / max(sqrt(k/1e5) * scale) = {dt_case:g} / {max(w):.4g} (unchecked)"
    b = batch_benchmark(scheme, K_b, dt_b, designs, cfg.batch_Bs, cfg.batch_repeats, log)
    b["designs"] = {"k_N_per_m": sorted({d[0] for d in designs}), "pulley_scale": sorted({d[1] for d in designs})}
    b["dt_rule"] = rule
    if acc is not None:
        b["accuracy_check"] = {"n_designs": len(acc), "n_meet_0p1pct": int(sum(a_["meets_0p1pct"] for a_ in acc)),
                               "worst_max_rel": float(max(a_["max_rel"] for a_ in acc)), "per_design": acc}
    b["note"] = (f"os.cpu_count() = {os.cpu_count()}: 'thread2' asks CasADi's map for 2 threads; cpu/wall (process "
                 "CPU time over wall time) near 1 means it ran on one core")
    out["batch"] = b


def run(cfg: Config, log=print) -> dict:
    arr = case_array()
    t_start = time.perf_counter()
    out: dict = {"benchmark": "deployment_to_latch", "mode": "quick" if cfg.quick else "full",
                 "case": {"array": f"paper_array({N_BODIES}, cable_stiffness_N_per_m={CASE_K_N_PER_M:g})",
                          "criterion": f"every CCL's max |dF| and the deployment time within {REL_TOL:.1%} "
                                       "of the reference",
                          "ladder_ratio": LADDER_RATIO, "ladder_dt0_s": cfg.dt0, "t_max_s": T_MAX_S},
                 "environment": environment('mujoco')}
    ref = _reference(arr, cfg, out, log)
    contenders, ladders, timed = _ladders(arr, ref, cfg, out, log)
    sweep = _chunk_sweep(arr, timed, ladders, cfg, out, log)
    best = _timing(timed, ref, cfg, out, log)
    _compile_costs(timed, cfg, out, log)
    _ratios(out)
    _batch(best, ladders, sweep, cfg, out, log)
    out["total_wall_s"] = time.perf_counter() - t_start
    out["environment"]["loadavg_end"] = loadavg()
    return out


# -- report -------------------------------------------------------------------------------------------
def _f(x, fmt):
    if x is None:
        width = "".join(ch for ch in fmt.split(".")[0] if ch.isdigit())
        return "-".rjust(int(width)) if width else "-"
    return format(x, fmt)


def report(r: dict) -> str:
    ref = r["reference"]
    L = [f"Deployment to latch, {r['case']['array']}; criterion: {r['case']['criterion']}",
         f"reference: rk6 dt {ref['dt_s']:g} s: t_deploy {ref['t_deploy_s']:.9f} s, max|dF| per CCL "
         + ", ".join(f"{x:.6f}" for x in ref["max_abs_dF_N"]) + " N",
         f"  confirmed by rk4 dt {ref['confirm']['dt_s']:g} s: largest relative difference "
         f"{ref['confirm']['max_rel']:.2e}",
         "",
         "step ladders (dt0 {0:g} s, ratio 2^(1/4)); chosen = largest rung with every smaller rung passing:".format(
             r["case"]["ladder_dt0_s"])]
    for name, lad in r["ladders"].items():
        if "rtol_chosen" in lad:
            first_fail = next((x for x in lad["rungs"] if not x["pass"]), None)
            L.append(f"  {name:<20} rtol ladder (rtol0 {lad['rtol0']:g}, ratio {lad['ratio']:.4g}, atol = "
                     f"{lad['atol_over_rtol']:g} rtol): chosen rtol {_f(lad['rtol_chosen'], '.3g')}, largest passing "
                     f"{_f(lad['rtol_largest_pass'], '.3g')}, first failure "
                     + (f"{first_fail['rtol']:.3g} (err {first_fail['max_rel']:.2e})" if first_fail else "-"))
        elif lad.get("rungs"):
            L.append(f"  {name:<20} chosen {_f(lad['dt_chosen_s'], '.5f')} s, largest passing rung "
                     f"{_f(lad['dt_largest_pass_s'], '.5f')} s, first failure "
                     + next((f"{x['dt_s']:.5f} s (err {x['max_rel']:.2e})" for x in lad["rungs"] if not x["pass"]), "-"))
        else:
            L.append(f"  {name:<20} {lad.get('scheme', '')} dt {_f(lad.get('dt_s'), '.5f')} s, its own choice: max rel err "
                     f"{lad['errors']['max_rel']:.2e} ({'meets' if lad['pass'] else 'DOES NOT MEET'} 0.1 %)")
    if r["chunk_sweep"]:
        L.append("")
        L.append("chunk-size sweep at the chosen step (median ms):")
        for name, s in r["chunk_sweep"].items():
            L.append(f"  {name:<12} " + "  ".join(f"K={K}: {ms:.2f}" for K, ms in s["median_ms_by_K"].items())
                     + f"  -> K={s['best_K']}")
    L += ["", f"{'contender':<22}{'dt s':>9}{'rtol':>9}{'K':>6}{'steps':>8}{'wall ms':>10}{'min ms':>9}{'compile s':>10}"
              f"{'us/step':>9}{'dF err %':>10}{'t err %':>10}{'ok':>4}{'x simulate()':>13}{'x own best':>11}  role"]
    for row in r["table"]:
        L.append(f"{row['contender']:<22}{_f(row['dt_s'], '9.5f')}{_f(row.get('rtol'), '9.2e')}{_f(row['K'], '6d')}"
                 f"{row['steps']:>8d}{row['wall_ms']:>10.3f}{row['wall_min_ms']:>9.3f}{_f(row.get('compile_s'), '10.3f')}"
                 f"{row['us_per_step']:>9.3f}{row['max_dF_err_pct']:>10.2e}{row['t_deploy_err_pct']:>10.2e}"
                 f"{'y' if row['meets_0p1pct'] else 'N':>4}{_f(row.get('x_vs_simulate_default'), '13.2f')}"
                 f"{_f(row['x_vs_own_best'], '11.2f')}  {row.get('role', '')}")
    L.append("  (wall: median of the round-robin repeats; compile s: cold compile in a fresh process with an empty "
             "cache, MuJoCo: its model build; '-' = not measured in this mode)")
    for row in r["table"]:
        if "nfev" in row:
            L.append(f"  {row['contender']}: {row['nfev']} rhs calls, {row['us_per_rhs_call']:.2f} us per rhs call "
                     f"(all of solve_ivp's time / rhs calls)")
    ra = r["ratios"]
    h, tu = ra["headline"], ra["tuned_lean_loop"]
    L += ["", "HEADLINE (ccl_opt side = simulate(array) with every default, the library call; each peer at its best "
              "setting meeting 0.1 %):"]
    if h["vs_mujoco_rollout"] is not None:
        L.append(f"  vs MuJoCo rollout ({h['mujoco_contender']}): {h['vs_mujoco_rollout']:.2f}x; target >= "
                 f"{h['target_vs_mujoco']:g}x: {'MET' if h['met_vs_mujoco'] else 'NOT MET'}; aim {h['aim_vs_mujoco']:g}x: "
                 f"{'MET' if h['met_aim_vs_mujoco'] else 'NOT MET'}; one cold call incl. compile: "
                 f"{_f(h['vs_mujoco_rollout_cold_one_call'], '.3g')}x")
    else:
        L.append("  vs MuJoCo rollout: NOT AVAILABLE (simulate() or MuJoCo missed 0.1 %)")
    if h["vs_scipy"] is not None:
        L.append(f"  vs scipy ({h['scipy_contender']}, rtol {h['scipy_rtol']:.3g} from its ladder): {h['vs_scipy']:.2f}x; "
                 f"target >= {h['target_vs_scipy']:g}x: {'MET' if h['met_vs_scipy'] else 'NOT MET'}; one cold call incl. "
                 f"compile: {_f(h['vs_scipy_cold_one_call'], '.3g')}x")
    else:
        L.append("  vs scipy: NOT AVAILABLE (simulate() or every scipy run missed 0.1 %)")
    L.append(f"  old scipy setting (rtol 1e-9) / simulate(): {_f(ra['old_scipy_rtol1e-9_vs_simulate_default'], '.2f')}x (probe)")
    L.append(f"tuned ({tu['label']}; {tu['ccl_opt']}): {_f(tu['vs_mujoco_rollout'], '.2f')}x vs MuJoCo rollout, "
             f"{_f(tu['vs_scipy'], '.2f')}x vs scipy; one cold call incl. compile: "
             f"{_f(tu['vs_mujoco_rollout_cold_one_call'], '.3g')}x, {_f(tu['vs_scipy_cold_one_call'], '.3g')}x")
    if ra["library_simulate_fixed_step_best"]:
        L.append(f"library simulate() at a fixed step ({ra['library_simulate_fixed_step_best']}, node-sampled max|dF|): "
                 f"{_f(ra['library_simulate_fixed_step_vs_mujoco_rollout'], '.2f')}x vs MuJoCo rollout, "
                 f"{_f(ra['library_simulate_fixed_step_vs_scipy'], '.2f')}x vs scipy")
    comp = r["compile"]
    L += ["", "setup (excluded from the timings), in process: "
          + ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in comp["in_process_setup_s"].items() if v is not None)]
    for k, c in comp.get("cold_compile", {}).items():
        L.append(f"  cold compile {k}: {_f(c.get('seconds'), '.3f')} s ({c.get('what', c.get('error', ''))})")
    b = r["batch"]
    L += ["", f"batch throughput: {b['n_designs']} designs (k in {b['designs']['k_N_per_m'][0]:g}..{b['designs']['k_N_per_m'][-1]:g} N/m, "
          f"pulley scale {b['designs']['pulley_scale'][0]:.3g}..{b['designs']['pulley_scale'][-1]:.3g}), {b['scheme']} "
          f"dt {b['dt_s']:.5f} s ({b['dt_rule']}), K={b['K']}, {b['steps_per_design']} steps per design; {b['note']}",
          f"{'variant':<16}{'B':>4}{'wall ms':>10}{'designs/s':>11}{'(integration only)':>20}{'x loop simulate':>17}"
          f"{'cpu/wall':>10}{'dev':>10}"]
    for row in b["rows"]:
        L.append(f"{row['variant']:<16}{row['B']:>4d}{row['wall_s'] * 1e3:>10.1f}{row['designs_per_s']:>11.1f}"
                 f"{_f(row.get('designs_per_s_integration_only'), '20.1f')}{row['x_vs_loop_simulate']:>17.2f}"
                 f"{row['cpu_over_wall']:>10.2f}{_f(row.get('max_rel_dev_vs_single'), '10.1e')}")
    if b.get("accuracy_check"):
        a = b["accuracy_check"]
        L.append(f"  accuracy at the batch step: {a['n_meet_0p1pct']}/{a['n_designs']} designs within 0.1 % of their "
                 f"own reference (worst {a['worst_max_rel']:.2e})")
    env = r["environment"]
    L += ["", f"machine: {env['cpu_count']} CPUs, load average at start {env['loadavg_start']}, at end "
          f"{env.get('loadavg_end')}; total {r['total_wall_s']:.1f} s"]
    return "\n".join(L)


CSV_COLUMNS = ["contender", "role", "dt_s", "rtol", "K", "steps", "steps_computed", "wall_ms", "wall_min_ms", "repeats",
               "compile_s", "us_per_step", "max_dF_err_pct", "t_deploy_err_pct", "meets_0p1pct", "x_vs_simulate_default",
               "x_vs_own_best", "nfev", "us_per_rhs_call", "setup_s"]




def write(r: dict, out: Path) -> list[Path]:
    out = Path(out)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, extrasaction="ignore")
    w.writeheader()
    for row in r["table"]:
        w.writerow({k: ("" if row.get(k) is None else (f"{row[k]:.12g}" if isinstance(row.get(k), float) else row[k]))
                    for k in CSV_COLUMNS})
    paths = [out / "simulation.json", out / "simulation.csv"]
    _atomic_write(paths[0], json.dumps(r, indent=2, default=json_default) + "\n")
    _atomic_write(paths[1], buf.getvalue())
    return paths


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="smoke mode: coarse reference, 3 ladder rungs, 1 repeat, no gl4, tiny batch; "
                         "writes nothing unless --out is given")
    ap.add_argument("--out", type=Path, default=None, help=f"results folder (default {DEFAULT_OUT})")
    ap.add_argument("--repeats", type=int, default=None, help="timed repeats per contender")
    args = ap.parse_args(argv)
    cfg = QUICK if args.quick else FULL
    if args.repeats:
        from dataclasses import replace
        cfg = replace(cfg, repeats=args.repeats)
    r = run(cfg)
    print()
    print(report(r))
    out = args.out if args.out is not None else (None if args.quick else DEFAULT_OUT)
    if out is not None:
        for p in write(r, out):
            print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
