"""Benchmark: the accuracy-driven default ``simulate(array)`` against MuJoCo's rollout at
equal measured accuracy, the paper arrays n = 3..6, the compiled step's instruction
count, and the stiff-cable cases.

Case: ``paper_array(n, cable_stiffness_N_per_m=1e5)``, released at rest, run to the latch;
the headline is n = 6.

1. **Reference**: ``simulate(arr, dt_s=h_ref, scheme="rk6")`` at a small fixed step,
   confirmed by rk6 at half that step (their difference is reported).
2. **Criterion** (the same on both sides): t_deploy and every CCL's max |dF| within
   ``RTOL`` (1e-4, simulate's default rtol) of the reference. Both sides refine the peak
   the same way: the cubic Hermite of dF_i between the nodes with its exact node rate
   (:func:`ccl_opt.simulation.hermite.hermite_peak`); both locate the latch by
   :func:`ccl_opt.simulation.hermite.hermite_crossing`.
3. **ccl_opt**: default ``simulate(arr)`` -- it picks scheme and step itself (probe runs
   included in its time). Its measured error against the reference is reported.
4. **MuJoCo at its best**: ``mujoco.rollout`` with its RK4 integrator, lean (one persistent
   Rollout object, single thread, skip_checks, preallocated buffers), on a step ladder
   dt_k = dt_0 2^(k/4); its step is the largest rung such that it and every smaller rung
   meet the criterion; then its chunk of steps per rollout call K is swept
   (``MJ_CHUNKS``) at that step and the fastest K is its time (a chunk longer than needed
   costs it steps past the latch, a shorter one calls). The MJCF model comes from
   ``ccl_opt/peers/mujoco.py``; the latch state from the peer's Hermite (theta) / linear
   (dtheta) interpolation.
5. **Timing**: warm-up first, then ``repeats`` runs of each side interleaved round-robin
   (the shared 2-core machine's load drifts), median wall time. Compile time beside each:
   ccl_opt's cold compile of every C function default ``simulate`` needs (fresh process,
   empty cache), MuJoCo's MJCF -> MjModel build.
6. **Instructions** (machine-independent): the compiled step of default simulate at n = 6
   (rk6, tension-only law, fused with its node outputs) counted by ``valgrind
   --tool=callgrind`` as the difference of two runs of a script making few and many calls
   of the compiled chunk; the same for the 417b016 revision's chunk plus its separate
   node-output pass (checked out in a temporary git worktree), where available.
7. **Stiff cables**: default ``simulate`` at n=6, k=1e9 N/m (wall time, steps) and at
   k=1e10 N/m against the rigid-CCL limit (ideal motion, :mod:`ccl_opt.ideal`): t_deploy
   against :func:`ccl_opt.ideal.ideal_deploy_time`, max |dF_i| against the ideal max.

Outputs (``results/benchmarks/``, ``--out`` to change): ``default_simulate.json`` (all,
with git revision, dirty flag and the load average before and after) and
``default_simulate.csv`` (the contender table of the headline case).

Run from the repository root::

    PYTHONPATH=. python benchmarks/bench_default_simulate.py [--quick] [--out DIR]
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import ccl_opt
from ccl_opt.ideal import ideal_curve_arrays, ideal_deploy_time, max_sync_torque
from ccl_opt.simulation.hermite import hermite_crossing, hermite_peak, hermite_position_velocity
from ccl_opt.study.output.folders import write_text_atomic
from ccl_opt.study.output.provenance import environment, loadavg
from ccl_opt.simulation import simulate

RTOL = 1e-4
TARGET_VS_MUJOCO = 5.0
#: MuJoCo's steps per rollout call, swept at its chosen step (its fastest is its time)
MJ_CHUNKS = (16, 32, 64, 128, 256, 512, 1024)
#: the revision whose compiled step is counted beside this one's
BASE_REVISION = "417b016"
STIFF_TARGET_S = 1.0
T_MAX_S = 60.0
DEFAULT_OUT = Path(__file__).resolve().parents[1] / "results" / "benchmarks"


@dataclass(frozen=True)
class Config:
    mode: str
    n: int
    k: float
    ref_dt: float
    repeats: int
    mj_dt0: float
    mj_rungs: int
    stiff_n: int
    stiff_k: tuple
    cold_compile: bool
    paper_ns: tuple
    chunks: tuple
    callgrind: bool


FULL = Config("full", 6, 1e5, 1e-3, 15, 2e-3, 16, 6, (1e9, 1e10), True, (3, 4, 5, 6), MJ_CHUNKS, True)
QUICK = Config("quick", 3, 1e5, 2e-3, 2, 4e-3, 6, 3, (1e7,), False, (3,), (64, 256), False)


def _keys(n, with_async=True):
    ks = ["t_deploy_s"] + [f"max_abs_dF_ccl{i + 1}_N" for i in range(n - 1)]
    return ks + ([f"max_abs_async_ccl{i + 1}_deg" for i in range(n - 1)] if with_async else [])


def rel_errors(t, dF, ref: dict, n: int) -> dict:
    et = abs(t - ref["t_deploy_s"]) / ref["t_deploy_s"]
    ef = [abs(dF[i] - ref[f"max_abs_dF_ccl{i + 1}_N"]) / ref[f"max_abs_dF_ccl{i + 1}_N"] for i in range(n - 1)]
    return {"t_deploy": float(et), "max_dF": float(max(ef)), "max_rel": float(max([et] + ef))}


class MujocoLean:
    """mujoco.rollout RK4 to the latch; dF and its rate from (qpos, qvel), cubic Hermite peak."""

    def __init__(self, arr, K: int = 1024):
        import mujoco
        from mujoco import rollout as mj_rollout

        self.mj, self.arr, self.K, self.n = mujoco, arr, K, arr.n
        self.R = mj_rollout.Rollout(nthread=0)
        self.ra = np.array([c.radius_a_m for c in arr.ccls])
        self.rb = np.array([c.radius_b_m for c in arr.ccls])
        self.k = np.array([c.stiffness_N_per_m for c in arr.ccls])
        if any(c.damping_Ns_per_m for c in arr.ccls):
            raise ValueError("MujocoLean: the dF rate from velocities needs undamped cables")

    def set_dt(self, dt):
        from ccl_opt.peers import mujoco as mujoco_peer

        mj = self.mj
        t0 = time.perf_counter()
        self.m, self.d = mujoco_peer.build(self.arr, dt, "RK4")
        spec = mj.mjtState.mjSTATE_FULLPHYSICS.value
        s0 = np.empty(mj.mj_stateSize(self.m, spec))
        mj.mj_getState(self.m, self.d, s0, spec)
        self.s0 = s0[None, :].copy()
        self.ctrl = np.full((1, self.K, self.m.nu), self.arr.rhda.torque_Nm)
        self.out = np.empty((1, self.K, s0.size))
        self.build_s = time.perf_counter() - t0
        self.dt = dt

    def run(self):
        n, K, dt = self.n, self.K, self.dt
        state = self.s0.copy()
        blocks = [state[:, 1 : 1 + 2 * n].copy()]
        s0 = math.copysign(1.0, state[0, 1])
        steps, latched = 0, False
        while steps * dt < T_MAX_S:
            self.R.rollout([self.m], [self.d], state, self.ctrl, skip_checks=True, nstep=K, state=self.out)
            steps += K
            Q = self.out[0, :, 1 : 1 + 2 * n]
            hit = np.flatnonzero(s0 * Q[:, 0] <= 0.0)
            if hit.size:
                blocks.append(Q[: hit[0] + 1].copy())
                latched = True
                break
            blocks.append(Q.copy())
            state[0] = self.out[0, -1]
        S = np.vstack(blocks)
        t = np.arange(S.shape[0]) * dt
        if latched:
            ta, tb, xa, xb = t[-2], t[-1], S[-2], S[-1]
            tl = hermite_crossing(ta, tb, xa[0], xb[0], xa[n], xb[n])
            q, v = hermite_position_velocity(ta, tb, xa[:n], xb[:n], xa[n:], xb[n:], tl)
            S[-1] = np.r_[q, v]
            S[-1, 0] = 0.0
            t[-1] = tl
        q, v = S[:, :n], S[:, n:]
        dF = -self.k * (self.ra * q[:, :-1] + self.rb * q[:, 1:])
        dFr = -self.k * (self.ra * v[:, :-1] + self.rb * v[:, 1:])
        peaks = [hermite_peak(t, dF[:, i], dFr[:, i])[0] for i in range(n - 1)]
        return {"latched": latched, "t_deploy_s": float(t[-1]), "max_dF": peaks, "steps": int(S.shape[0] - 1)}

    def close(self):
        self.R.close()


def _median_ms(xs):
    return 1e3 * statistics.median(xs)


def cold_compile_s(n: int, k: float) -> dict:
    """Fresh process, empty compile cache: the first default simulate() (all C code it needs)."""
    code = ("import time, ccl_opt; from ccl_opt.simulation import simulate; "
            f"a = ccl_opt.paper_array({n}, cable_stiffness_N_per_m={k!r}); t = time.perf_counter(); simulate(a); "
            "t1 = time.perf_counter(); simulate(a); t2 = time.perf_counter(); print(t1 - t, t2 - t1)")
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, CCL_OPT_CACHE=tmp)
        r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=1200)
    if r.returncode:
        return {"seconds": None, "error": r.stderr[-500:]}
    first, second = map(float, r.stdout.split())
    return {"seconds": first - second, "first_call_s": first, "second_call_s": second,
            "note": "first call minus second call in a fresh process with an empty cache"}


def compare(arr, cfg: Config, log=print, mujoco_ok: bool = True) -> dict:
    """Steps 1-5 of the module docstring for one array: the reference, default simulate,
    MuJoCo's step ladder, its chunk sweep at that step, and the interleaved timing."""
    n = arr.n
    log(f"n = {n}: reference ...")
    ref = simulate(arr, dt_s=cfg.ref_dt, scheme="rk6", t_max_s=T_MAX_S).row()
    ref2 = simulate(arr, dt_s=cfg.ref_dt / 2, scheme="rk6", t_max_s=T_MAX_S).row()
    conf = max(abs(ref[k] - ref2[k]) / abs(ref2[k]) for k in _keys(n))
    out = {"reference": {"scheme": "rk6", "dt_s": cfg.ref_dt, "t_deploy_s": ref2["t_deploy_s"],
                         "max_abs_dF_N": [ref2[f"max_abs_dF_ccl{i + 1}_N"] for i in range(n - 1)],
                         "confirm_dt_s": cfg.ref_dt / 2, "confirm_max_rel": conf}}
    ref = ref2
    t0 = time.perf_counter()
    d = simulate(arr)  # warm-up: loads/compiles its C functions
    warm_s = time.perf_counter() - t0
    r = d.row()
    e_sim = rel_errors(r["t_deploy_s"], [r[f"max_abs_dF_ccl{i + 1}_N"] for i in range(n - 1)], ref, n)
    e_async = max(abs(r[k] - ref[k]) / abs(ref[k]) for k in _keys(n) if "async" in k)
    sim = {"scheme": r["scheme"], "dt_s": r["dt_s"], "steps": int(r["n_steps"]), "steps_computed": int(r["n_probe_steps"]),
           "est_rel_error": r["est_rel_error"], "errors": e_sim, "async_max_rel": e_async,
           "meets": bool(e_sim["max_rel"] <= RTOL), "first_call_in_process_s": warm_s}
    log(f"  default simulate: {r['scheme']} dt {r['dt_s']:.5f} s, {sim['steps']} steps ({sim['steps_computed']} with "
        f"probes), est {r['est_rel_error']:.2e}, achieved {e_sim['max_rel']:.2e}")
    mj, leans = None, {}
    if mujoco_ok:
        log("  MuJoCo step ladder ...")
        lean = MujocoLean(arr)
        rungs, chosen = [], None
        for j in range(cfg.mj_rungs):
            dt = cfg.mj_dt0 * 2 ** (j / 4)
            lean.set_dt(dt)
            m = lean.run()
            e = rel_errors(m["t_deploy_s"], m["max_dF"], ref, n) if m["latched"] else {"max_rel": math.inf}
            ok = e["max_rel"] <= RTOL
            rungs.append({"dt_s": dt, "steps": m["steps"], "max_rel": e["max_rel"], "pass": ok})
            log(f"    dt {dt:.5f}: err {e['max_rel']:.2e} {'ok' if ok else 'FAIL'}")
            if not ok:
                break
            chosen = (dt, e, m["steps"])
        lean.close()
        mj = {"rungs": rungs, "dt_s": chosen[0] if chosen else None, "errors": chosen[1] if chosen else None,
              "steps": chosen[2] if chosen else None}
        if chosen:
            for K in cfg.chunks:
                lk = leans[K] = MujocoLean(arr, K)
                lk.set_dt(chosen[0])
                lk.run()  # warm
            mj["build_s"] = leans[cfg.chunks[0]].build_s
    log("  timing ...")
    ts_sim, ts_mj = [], {K: [] for K in leans}
    for _ in range(cfg.repeats):
        t0 = time.perf_counter()
        simulate(arr)
        ts_sim.append(time.perf_counter() - t0)
        for K, lk in leans.items():
            t0 = time.perf_counter()
            lk.run()
            ts_mj[K].append(time.perf_counter() - t0)
    for lk in leans.values():
        lk.close()
    sim["wall_ms"] = _median_ms(ts_sim)
    sim["wall_min_ms"] = 1e3 * min(ts_sim)
    rows = [dict(contender="simulate_default", scheme=sim["scheme"], dt_s=sim["dt_s"], steps=sim["steps"],
                 steps_computed=sim["steps_computed"], wall_ms=sim["wall_ms"], wall_min_ms=sim["wall_min_ms"],
                 repeats=cfg.repeats, max_dF_err=e_sim["max_dF"], t_deploy_err=e_sim["t_deploy"], meets=sim["meets"])]
    ratio = None
    if leans:
        mj["chunks"] = {str(K): {"wall_ms": _median_ms(v), "wall_min_ms": 1e3 * min(v)} for K, v in ts_mj.items()}
        best = min(leans, key=lambda K: statistics.median(ts_mj[K]))
        mj.update(best_chunk=best, wall_ms=_median_ms(ts_mj[best]), wall_min_ms=1e3 * min(ts_mj[best]))
        rows.append(dict(contender="mujoco_rollout_rk4", scheme="RK4", dt_s=mj["dt_s"], steps=mj["steps"],
                         steps_computed=int(math.ceil(mj["steps"] / best) * best), wall_ms=mj["wall_ms"],
                         wall_min_ms=mj["wall_min_ms"], repeats=cfg.repeats, max_dF_err=mj["errors"]["max_dF"],
                         t_deploy_err=mj["errors"]["t_deploy"], meets=True, chunk=best))
        ratio = mj["wall_ms"] / sim["wall_ms"]
        log(f"  simulate {sim['wall_ms']:.2f} ms, MuJoCo {mj['wall_ms']:.2f} ms (K = {best}): {ratio:.2f}x")
    out.update(simulate=sim, mujoco=mj, table=rows,
               ratio_vs_mujoco={"median": ratio, "min": (mj["wall_min_ms"] / sim["wall_min_ms"]) if leans else None,
                                "target": TARGET_VS_MUJOCO, "met": bool(ratio is not None and ratio >= TARGET_VS_MUJOCO)})
    return out


#: the script whose callgrind count, many calls minus few calls, is the compiled step's
_COUNT_SCRIPT = """
import sys, numpy as np, ccl_opt
from ccl_opt.model import build_model
calls = int(sys.argv[1])
a = ccl_opt.paper_array(6, cable_stiffness_N_per_m=1e5)
p = build_model(6).layout.pack(a)
x = np.r_[a.stowed_angles_rad, np.zeros(6)]
try:  # this revision: the fused chunk (steps and their node outputs)
    from ccl_opt.simulation.kernels import fused_chunks
    f = fused_chunks(6, "rk6", (128, 16), True, "tension_only", False)[0]
    run = lambda: f(x, p, 0.0264)
except ImportError:  # an earlier revision: the chunk, then the node outputs of its nodes
    from ccl_opt.compile import FastCall
    from ccl_opt.integrator import chunked_steppers
    from ccl_opt import simulation as S
    st = chunked_steppers(6, "rk6", (128, 16, 1), True, "tension_only", False)
    c = FastCall(st[0].chunk)
    outs = S._output_functions(6, True, "tension_only", False)
    def run():
        X = c(x, p, 0.0264)[0].T
        S._eval_outputs(outs, X, p, 128)
for _ in range(5):
    run()
for _ in range(calls):
    run()
"""


#: flags of the counted code: valgrind knows no AVX-512, and the count of the code for any
#: x86-64 is the machine-independent figure (an earlier revision keeps its own flags)
COUNT_CFLAGS = "-O3 -ffp-contract=off"


def _callgrind_ir(root: Path, calls: int, cache: str | None) -> int | None:
    """Instructions of a run of _COUNT_SCRIPT with ``calls`` chunk calls, in the checkout
    ``root`` (``cache``: a compile cache of COUNT_CFLAGS, filled first without valgrind)."""
    import re
    import shutil

    if shutil.which("valgrind") is None:
        return None
    env = dict(os.environ, PYTHONPATH=str(root))
    if cache is not None:
        env.update(CCL_OPT_CACHE=cache, CCL_OPT_CFLAGS=COUNT_CFLAGS)
    with tempfile.TemporaryDirectory() as tmp:
        script = Path(tmp) / "count.py"
        script.write_text(_COUNT_SCRIPT)
        subprocess.run([sys.executable, str(script), "0"], capture_output=True, cwd=str(root), env=env, timeout=1800)
        r = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={tmp}/cg.out", sys.executable,
                            str(script), str(calls)], capture_output=True, text=True, cwd=str(root), env=env,
                           timeout=3600)
    m = re.search(r"Collected : (\d+)", r.stderr)
    return int(m.group(1)) if m and r.returncode == 0 else None


def instructions(log=print) -> dict:
    """Step 6 of the module docstring: instructions per step, this revision and BASE_REVISION."""
    root = Path(__file__).resolve().parents[1]
    few, many = 10, 210
    out = {"method": f"callgrind Ir of {many} minus {few} calls of a 128-step chunk of paper_array(6, k = 1e5) "
                     "(rk6, tension-only law, h = 0.0264 s) and its node outputs, divided by the steps; this "
                     f"revision's C compiled with {COUNT_CFLAGS} (any x86-64)",
           "steps": (many - few) * 128}
    log("instructions (callgrind) ...")
    with tempfile.TemporaryDirectory() as cache:
        a, b = _callgrind_ir(root, few, cache), _callgrind_ir(root, many, cache)
    if a is None or b is None:
        return {**out, "error": "valgrind not available or failed"}
    out["this_revision_per_step"] = (b - a) / out["steps"]
    with tempfile.TemporaryDirectory() as tmp:
        wt = Path(tmp) / "base"
        made = subprocess.run(["git", "-C", str(root), "worktree", "add", "--detach", str(wt), BASE_REVISION],
                              capture_output=True).returncode == 0
        try:
            if made:
                a0, b0 = _callgrind_ir(wt, few, None), _callgrind_ir(wt, many, None)
                if a0 is not None and b0 is not None:
                    out["base_revision"] = BASE_REVISION
                    out["base_revision_flags"] = "its own (-O2)"
                    out["base_revision_per_step"] = (b0 - a0) / out["steps"]
                    out["ratio_base_over_this"] = out["base_revision_per_step"] / out["this_revision_per_step"]
        finally:
            subprocess.run(["git", "-C", str(root), "worktree", "remove", "--force", str(wt)], capture_output=True)
    log(f"  {out['this_revision_per_step']:.0f} instructions per step"
        + (f" ({BASE_REVISION}: {out['base_revision_per_step']:.0f})" if "base_revision_per_step" in out else ""))
    return out


def run(cfg: Config, log=print) -> dict:
    t_start = time.perf_counter()
    out = {"mode": cfg.mode, "rtol": RTOL, "environment": environment("mujoco")}
    try:
        import mujoco  # noqa: F401
        have_mj = True
    except ImportError:  # pragma: no cover
        have_mj = False
    out["case"] = {"array": f"paper_array({cfg.n}, cable_stiffness_N_per_m={cfg.k:g})",
                   "criterion": f"t_deploy and every max |dF| within {RTOL:g} of the reference (cubic Hermite "
                                "peak refinement with exact node rates on both sides); MuJoCo at its largest "
                                "passing step and its fastest chunk of steps per call"}
    per_n = {}
    for n in dict.fromkeys(cfg.paper_ns + (cfg.n,)):
        per_n[n] = compare(ccl_opt.paper_array(n, cable_stiffness_N_per_m=cfg.k), cfg, log, have_mj)
    head = per_n[cfg.n]
    out.update(reference=head["reference"], simulate=head["simulate"], mujoco=head["mujoco"], table=head["table"],
               ratio_vs_mujoco=head["ratio_vs_mujoco"])
    out["paper_arrays"] = {str(n): {"simulate_ms": r["simulate"]["wall_ms"],
                                    "mujoco_ms": r["mujoco"]["wall_ms"] if r["mujoco"] else None,
                                    "mujoco_dt_s": r["mujoco"]["dt_s"] if r["mujoco"] else None,
                                    "mujoco_best_chunk": r["mujoco"].get("best_chunk") if r["mujoco"] else None,
                                    "simulate_steps_computed": r["simulate"]["steps_computed"],
                                    "simulate_meets": r["simulate"]["meets"], "ratio": r["ratio_vs_mujoco"]["median"]}
                           for n, r in per_n.items()}
    sim, mj = out["simulate"], out["mujoco"]
    warm_s = sim["first_call_in_process_s"]
    if cfg.callgrind:
        out["instructions"] = instructions(log)

    # compile
    comp = {"simulate_first_call_in_process_s": warm_s, "mujoco_mjcf_build_s": mj.get("build_s") if mj else None}
    if cfg.cold_compile:
        log("cold compile (fresh process, empty cache) ...")
        comp["simulate_cold_compile"] = cold_compile_s(cfg.n, cfg.k)
    out["compile"] = comp

    # stiff cables
    log("stiff cables ...")
    sa0 = ccl_opt.paper_array(cfg.stiff_n, cable_stiffness_N_per_m=1e5)
    t_rigid = ideal_deploy_time(sa0)
    mx = max_sync_torque(sa0)
    dF_rigid = [abs(mx.tau_max_Nm.iloc[i]) / (2 * c.radius_a_m) for i, c in enumerate(sa0.ccls)]
    F0 = ideal_curve_arrays(sa0, np.array([sa0.stowed_angles_rad[0]]))["dF"][:, 0]
    stiff = []
    for k in cfg.stiff_k:
        a = ccl_opt.paper_array(cfg.stiff_n, cable_stiffness_N_per_m=k)
        t0 = time.perf_counter()
        ds = simulate(a)
        wall = time.perf_counter() - t0
        rs = ds.row()
        dFk = [rs[f"max_abs_dF_ccl{i + 1}_N"] for i in range(cfg.stiff_n - 1)]
        row = {"n": cfg.stiff_n, "k_N_per_m": k, "wall_s": wall, "scheme": rs["scheme"], "dt_s": rs["dt_s"],
               "steps": int(rs["n_steps"]), "steps_computed": int(rs["n_probe_steps"]),
               "est_rel_error": rs["est_rel_error"], "t_deploy_s": rs["t_deploy_s"], "max_abs_dF_N": dFk,
               "rigid_t_deploy_s": t_rigid, "rigid_max_abs_dF_N": dF_rigid,
               "rel_diff_t_vs_rigid": abs(rs["t_deploy_s"] - t_rigid) / t_rigid,
               "rel_diff_dF_vs_rigid": [abs(x - y) / y for x, y in zip(dFk, dF_rigid)],
               "rigid_dF_at_release_N": [float(x) for x in F0], "slack": bool(rs["slack"]),
               "n_transitions": int(rs["n_transitions"]), "under_target_s": bool(wall < STIFF_TARGET_S)}
        stiff.append(row)
        log(f"  n={cfg.stiff_n} k={k:g}: {wall:.3f} s, {row['steps']} steps ({row['steps_computed']} computed), "
            f"t vs rigid {row['rel_diff_t_vs_rigid']:.2e}, max dF vs rigid up to {max(row['rel_diff_dF_vs_rigid']):.2e}")
    out["stiff"] = {"rows": stiff, "note": (
        "rigid limit = the ideal constrained motion (Eqs. 30-45). t_deploy tends to it as k grows; max |dF| does "
        "not here: under simulate's default tension-only law this array (T0 = 100 N per CCL, below the rigid "
        "max |dF_1|) goes slack (the rows' slack and n_transitions) and the re-tautening sets the peaks. Even on the "
        "linear law the flexible peaks approach the rigid ones slowly (paper_table45's convergence rates, CCL-1: "
        "error ~ k^-0.1 to k^-0.6 undamped, 1.8-4.6 % at k = 1e10; k^-0.5 to k^-1 at a fixed cable damping ratio, "
        "0.03-1.6 %), far from rtol, so no automatic switch to the rigid limit is made.")}
    out["total_wall_s"] = time.perf_counter() - t_start
    out["environment"]["loadavg_end"] = loadavg()
    return out


def report(r: dict) -> str:
    s = r["simulate"]
    L = [f"{r['case']['array']}; criterion: {r['case']['criterion']}",
         f"reference rk6 dt {r['reference']['confirm_dt_s']:g} s (vs dt {r['reference']['dt_s']:g}: "
         f"{r['reference']['confirm_max_rel']:.1e})", "",
         f"{'contender':<22}{'scheme':>7}{'dt s':>10}{'steps':>7}{'computed':>9}{'wall ms':>9}{'min ms':>8}"
         f"{'dF err':>10}{'t err':>10}"]
    for row in r["table"]:
        L.append(f"{row['contender']:<22}{row['scheme']:>7}{row['dt_s']:>10.5f}{row['steps']:>7d}"
                 f"{row['steps_computed']:>9d}{row['wall_ms']:>9.2f}{row['wall_min_ms']:>8.2f}"
                 f"{row['max_dF_err']:>10.2e}{row['t_deploy_err']:>10.2e}")
    L.append(f"default simulate: est. error {s['est_rel_error']:.2e}, achieved {s['errors']['max_rel']:.2e} "
             f"(max|async| {s['async_max_rel']:.2e}) -> {'meets' if s['meets'] else 'DOES NOT MEET'} rtol {r['rtol']:g}")
    ra = r["ratio_vs_mujoco"]
    if ra["median"] is not None:
        mj = r["mujoco"]
        L.append(f"vs MuJoCo rollout at its best step ({mj['dt_s']:.5f} s) and best chunk (K = {mj['best_chunk']}; "
                 + ", ".join(f"K {k}: {v['wall_ms']:.1f} ms" for k, v in mj["chunks"].items())
                 + f"): {ra['median']:.2f}x faster (median; {ra['min']:.2f}x on minima); target >= "
                 f"{ra['target']:g}x: {'MET' if ra['met'] else 'NOT MET'}")
    for n, p in r.get("paper_arrays", {}).items():
        L.append(f"  paper n = {n}: simulate {p['simulate_ms']:.2f} ms, MuJoCo {p['mujoco_ms']:.2f} ms "
                 f"(dt {p['mujoco_dt_s']:.5f} s, K = {p['mujoco_best_chunk']}): {p['ratio']:.2f}x")
    ins = r.get("instructions")
    if ins and "this_revision_per_step" in ins:
        L.append(f"compiled step (callgrind, machine-independent): {ins['this_revision_per_step']:.0f} instructions "
                 "per step with its node outputs"
                 + (f"; {ins['base_revision']}: {ins['base_revision_per_step']:.0f} (chunk and output pass), "
                    f"{ins['ratio_base_over_this']:.2f}x" if "base_revision_per_step" in ins else ""))
    c = r["compile"]
    L.append(f"compile/setup: simulate first call in process {c['simulate_first_call_in_process_s'] * 1e3:.1f} ms"
             + (f", cold compile {c['simulate_cold_compile'].get('seconds')} s" if "simulate_cold_compile" in c else "")
             + (f"; MuJoCo MJCF build {c['mujoco_mjcf_build_s'] * 1e3:.2f} ms" if c.get("mujoco_mjcf_build_s") else ""))
    L.append("")
    for row in r["stiff"]["rows"]:
        L.append(f"stiff n={row['n']} k={row['k_N_per_m']:g}: {row['wall_s']:.3f} s ({'<' if row['under_target_s'] else '>='}"
                 f" {STIFF_TARGET_S:g} s), {row['scheme']} dt {row['dt_s']:.3g} s, {row['steps']} steps "
                 f"({row['steps_computed']} computed); vs rigid: t_deploy {row['rel_diff_t_vs_rigid']:.2e}, max|dF| "
                 + ", ".join(f"{x:.2e}" for x in row["rel_diff_dF_vs_rigid"]))
    L.append(r["stiff"]["note"])
    env = r["environment"]
    L.append(f"git {env['git_revision']} dirty={env['git_dirty']}; load {env['loadavg_start']} -> {env['loadavg_end']}; "
             f"total {r['total_wall_s']:.1f} s")
    return "\n".join(L)


CSV_COLUMNS = ["contender", "scheme", "dt_s", "steps", "steps_computed", "wall_ms", "wall_min_ms", "repeats",
               "max_dF_err", "t_deploy_err", "meets", "chunk"]


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)


def write(r: dict, out: Path) -> list[Path]:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, extrasaction="ignore")
    w.writeheader()
    for row in r["table"]:
        w.writerow({k: (f"{v:.12g}" if isinstance(v, float) else v) for k, v in row.items()})
    paths = [out / "default_simulate.json", out / "default_simulate.csv"]
    write_text_atomic(paths[0], json.dumps(r, indent=2, default=_json_default) + "\n")
    write_text_atomic(paths[1], buf.getvalue())
    return paths


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smoke mode (n=3, few rungs, 2 repeats, k=1e7 as the stiff "
                                                         "case); writes nothing unless --out is given")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--repeats", type=int, default=None)
    a = ap.parse_args(argv)
    cfg = QUICK if a.quick else FULL
    if a.repeats:
        from dataclasses import replace
        cfg = replace(cfg, repeats=a.repeats)
    r = run(cfg)
    print()
    print(report(r))
    out = a.out if a.out is not None else (None if a.quick else DEFAULT_OUT)
    if out is not None:
        for p in write(r, out):
            print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
