"""Benchmark: the project's Monte Carlos against their peers, every ratio from times
measured in the same run.

1. **The montecarlo study path**: the 1,000 samples of ``studies/montecarlo_paper_n4.yaml``
   (the paper's design at n = 4, Eq. 50 k at 2.5 deg and T0 = ideal max |dF|, with its
   tolerances and seed), the study's own tasks on ``run_tasks`` with 2 workers, a fresh
   local pool per run (its start inside the time), warm compile cache. The same script
   runs this revision and ``BASE_REVISION`` (checked out beside HEAD in a temporary git
   worktree), each in its own process, rounds interleaved (the machine's load drifts);
   the medians give ``study_path_vs_base``. Their rows are compared (flags identical,
   largest relative difference of the values).
2. **MuJoCo's batched rollout** of the same 1,000 perturbed arrays (one MJCF model each,
   ``ccl_opt/peers/mujoco.py``, the linear cable law: MuJoCo's tendons push as well as
   pull) with ``mujoco.rollout`` on 2 threads, in chunks of K steps per call (K swept, its
   fastest taken), at MuJoCo's largest step that meets 1e-4 on the nominal array (t_deploy
   and every max |dF| against an rk6 reference, peaks refined by the cubic Hermite of dF
   with its exact rate, the latch by the cubic Hermite of theta_1, as ccl_opt's): the
   rollout and its peak and latch work are timed, the 1,000 model builds reported apart.
   ``study_path_vs_mujoco`` divides its time by the study path's.
3. **Robust verification on Dask**: the verification Monte Carlo of the n = 6 robust
   design of ``results/robust_sizing`` (its k, T0 and radii from
   ``design_nlp_robust_n6.csv``; 6,279 samples, its verification seed) by
   ``monte_carlo(..., executor=...)`` on a fresh local pool of 2 workers and on a
   2-worker ``distributed.LocalCluster`` (started before, its start reported apart),
   interleaved: ``dask_vs_local`` (target <= 1.2) and the rows (identical), and the
   failure count against the committed one.

The machine's load average is recorded before and after. Output:
``results/benchmarks/montecarlo.json`` (``--out`` to change the folder; written
atomically) and a printed table. ``--quick``: 24 study samples, no base revision, 24
MuJoCo samples, 128 verification samples; no file unless ``--out``.

Run from the repository root::

    python benchmarks/bench_montecarlo.py [--quick] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from ccl_opt.study.output.folders import write_text_atomic
from ccl_opt.study.output.provenance import environment, loadavg

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "studies" / "montecarlo_paper_n4.yaml"
DESIGN_N6 = ROOT / "results" / "robust_sizing" / "design_nlp_robust_n6.csv"
SUMMARY = ROOT / "results" / "robust_sizing" / "summary.csv"
DEFAULT_OUT = ROOT / "results" / "benchmarks"
BASE_REVISION = "417b016"
RTOL = 1e-4
TARGETS = {"study_path_vs_base": 2.0, "study_path_vs_mujoco": 10.0, "dask_vs_local_max": 1.2}
MJ_CHUNKS = (64, 128, 256, 1024)

#: the study path of the checkout on sys.path: python - STUDY SAMPLES RUNS ROWS_CSV -> JSON of wall times
STUDY_PATH_SCRIPT = """
import json, sys, time
def main():
    from ccl_opt.study.schema.loader import load_study
    from ccl_opt.study.execution.runners import mc_plan
    from ccl_opt.study.execution.parallel import run_tasks
    study = load_study(sys.argv[1]).model_copy(update={"samples": int(sys.argv[2])})
    tasks = mc_plan(study)["tasks"][1:]
    res, _ = run_tasks(tasks, workers=2, force_pool=True, progress=False)  # warm: forkserver, caches
    walls = []
    for _ in range(int(sys.argv[3])):
        t0 = time.perf_counter()
        res, info = run_tasks(tasks, workers=2, force_pool=True, progress=False)
        walls.append(time.perf_counter() - t0)
    import pandas as pd
    pd.DataFrame([r["row"] for r in res]).to_csv(sys.argv[4], index=False)
    print(json.dumps({"walls": walls, "backend": info["backend"], "chunks": info["chunks"]}))
if __name__ == "__main__":
    main()
"""


def _run_study_path(root: Path, samples: int, runs: int, rows_csv: Path) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        script = Path(tmp) / "study_path.py"
        script.write_text(STUDY_PATH_SCRIPT)
        r = subprocess.run([sys.executable, str(script), str(STUDY), str(samples), str(runs), str(rows_csv)],
                           capture_output=True, text=True, cwd=str(root), env=dict(os.environ, PYTHONPATH=str(root)),
                           timeout=3600)
    if r.returncode:
        raise RuntimeError(f"the study path at {root} failed: {r.stderr[-800:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def _row_differences(a: pd.DataFrame, b: pd.DataFrame) -> dict:
    """Flags identical? Largest relative difference of the numeric columns both have."""
    flags = [c for c in b.columns if c in a.columns and b[c].dtype == bool]
    num = [c for c in b.columns if c in a.columns and c not in flags and pd.api.types.is_numeric_dtype(b[c])]
    rel = {}
    for c in num:
        x, y = a[c].to_numpy(float), b[c].to_numpy(float)
        same = (x == y) | (np.isnan(x) & np.isnan(y))
        with np.errstate(divide="ignore", invalid="ignore"):
            d = np.where(same, 0.0, np.abs(x - y) / np.maximum(np.abs(y), 1e-300))
        rel[c] = float(np.max(d)) if d.size else 0.0
    worst = max(((k, v) for k, v in rel.items() if k not in ("dt_s", "n_steps", "energy_rel_error")),
                key=lambda kv: kv[1], default=("", 0.0))
    return {"identical_flags": bool(all((a[c] == b[c]).all() for c in flags)), "largest_rel_diff": worst,
            "dt_s_rel_diff": rel.get("dt_s"), "n_steps_rel_diff": rel.get("n_steps"),
            "energy_rel_error_abs_diff": float(np.nanmax(np.abs(a["energy_rel_error"] - b["energy_rel_error"])))
            if "energy_rel_error" in a and "energy_rel_error" in b else None}


def study_path(samples: int, rounds: int, runs: int, base: bool, log=print) -> dict:
    """Section 1 of the module docstring."""
    out: dict = {"samples": samples, "workers": 2, "rounds": rounds, "runs_per_round": runs}
    with tempfile.TemporaryDirectory() as tmp:
        wt = Path(tmp) / "base"
        if base:
            base = subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(wt), BASE_REVISION],
                                  capture_output=True).returncode == 0
        try:
            walls: dict = {"this": [], "base": []}
            for k in range(rounds):
                for who in (("base", "this") if base else ("this",)):
                    root = wt if who == "base" else ROOT
                    log(f"study path ({who}), round {k + 1} ...")
                    r = _run_study_path(root, samples, runs, Path(tmp) / f"rows_{who}.csv")
                    walls[who] += r["walls"]
            out["this"] = {"walls_s": walls["this"], "median_s": statistics.median(walls["this"]),
                           "cases_per_s": samples / statistics.median(walls["this"])}
            if base:
                out["base"] = {"revision": BASE_REVISION, "walls_s": walls["base"],
                               "median_s": statistics.median(walls["base"]),
                               "cases_per_s": samples / statistics.median(walls["base"])}
                out["study_path_vs_base"] = out["base"]["median_s"] / out["this"]["median_s"]
                out["rows_vs_base"] = _row_differences(pd.read_csv(Path(tmp) / "rows_this.csv"),
                                                       pd.read_csv(Path(tmp) / "rows_base.csv"))
        finally:
            if base:
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(wt)], capture_output=True)
    return out


# -- MuJoCo, batched ---------------------------------------------------------------------------
def _mujoco_state(m, d, mujoco):
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS.value
    s = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, s, spec)
    return s


def mujoco_batch(arrays, dt: float, K: int, nthread: int = 2) -> tuple[dict, float]:
    """Every array of ``arrays`` rolled out by MuJoCo (RK4, ``dt``) in chunks of K steps on
    ``nthread`` threads until its theta_1 crosses 0; the latch by the cubic Hermite of
    theta_1, every max |dF_i| by the cubic Hermite of dF_i with its exact rate. Returns
    ({t_deploy_s, max_abs_dF_N (B, m)}, the models' build time)."""
    import mujoco
    from mujoco import rollout as mj_rollout

    from ccl_opt.peers import mujoco as peer
    from ccl_opt.simulation.hermite import hermite_basis, hermite_crossing_vec, hermite_step_max

    t0 = time.perf_counter()
    built = [peer.build(a, dt, "RK4") for a in arrays]
    build_s = time.perf_counter() - t0
    n, B = arrays[0].n, len(arrays)
    m_ = n - 1
    ra = np.array([[c.radius_a_m for c in a.ccls] for a in arrays])
    rb = np.array([[c.radius_b_m for c in a.ccls] for a in arrays])
    kc = np.array([[c.stiffness_N_per_m for c in a.ccls] for a in arrays])
    tau_A = np.array([a.rhda.torque_Nm for a in arrays])
    states = np.array([_mujoco_state(m, d, mujoco) for m, d in built])
    x = states[:, 1:1 + 2 * n]
    s0 = np.sign(x[:, 0])

    def dF_of(X, rows):  # X (b, k, 2n) of the arrays ``rows``: dF and its rate (undamped cables)
        q, v = X[..., :n], X[..., n:]
        k_, a_, b_ = kc[rows][:, None, :], ra[rows][:, None, :], rb[rows][:, None, :]
        return -k_ * (a_ * q[..., :-1] + b_ * q[..., 1:]), -k_ * (a_ * v[..., :-1] + b_ * v[..., 1:])

    allr = np.arange(B)
    y0, _ = dF_of(x[:, None], allr)
    peak = np.abs(y0[:, 0])
    t_lat = np.full(B, np.nan)
    live = np.ones(B, bool)
    steps = 0
    datas = [built[t][1] for t in range(min(nthread, B))] if nthread > 0 else [built[0][1]]
    with mj_rollout.Rollout(nthread=nthread) as R:
        while live.any() and steps * dt < 600.0:
            idx = np.nonzero(live)[0]
            ctrl = np.repeat(tau_A[idx, None, None], K, axis=1)
            out = np.empty((idx.size, K, states.shape[1]))
            R.rollout([built[j][0] for j in idx], datas, states[idx], ctrl, nstep=K, skip_checks=True, state=out)
            X = out[:, :, 1:1 + 2 * n]  # (b, K, 2n)
            XX = np.concatenate([x[idx, None], X], axis=1)
            th1 = XX[:, :, 0] * s0[idx, None]
            cross = th1[:, 1:] <= 0
            first = np.where(cross.any(axis=1), np.argmax(cross, axis=1), K)
            Y, D = dF_of(XX, idx)  # (b, K+1, m)
            ok = np.arange(K)[None, :, None] < first[:, None, None]
            v, _ = hermite_step_max(dt, Y[:, :-1], Y[:, 1:], D[:, :-1], D[:, 1:])
            peak[idx] = np.maximum(peak[idx], np.max(np.where(ok, v, 0.0), axis=1))
            c = np.nonzero(first < K)[0]
            if c.size:
                j = idx[c]
                f = first[c]
                xa, xb = XX[c, f], XX[c, f + 1]
                tau = hermite_crossing_vec(np.full(c.size, dt), s0[j] * xa[:, 0], s0[j] * xb[:, 0],
                                           s0[j] * xa[:, n], s0[j] * xb[:, n])
                s = tau / dt
                # the latch state by the Hermite of theta (positions), linear in the rates (the peer's rule)
                h00, h10, h01, h11 = hermite_basis(s)
                q = (h00[:, None] * xa[:, :n] + h10[:, None] * dt * xa[:, n:] + h01[:, None] * xb[:, :n]
                     + h11[:, None] * dt * xb[:, n:])
                vL = (1 - s)[:, None] * xa[:, n:] + s[:, None] * xb[:, n:]
                xL = np.concatenate([q, vL], axis=1)
                xL[:, 0] = 0.0
                ya, da = (w[:, 0] for w in dF_of(xa[:, None], j))
                yl, dl = (w[:, 0] for w in dF_of(xL[:, None], j))
                vv, _ = hermite_step_max(tau[:, None], ya, yl, da, dl)
                peak[j] = np.maximum(peak[j], vv)
                t_lat[j] = (steps + f) * dt + tau
                live[j] = False
            x[idx] = X[:, -1]
            states[idx] = out[:, -1]
            steps += K
    return {"t_deploy_s": t_lat, "max_abs_dF_N": peak}, build_s


def mujoco_step(nominal, log=print) -> dict:
    """MuJoCo's largest step meeting RTOL on the nominal array (ladder from 2 ms, 2^(1/4)
    rungs), against simulate at rk6 1 ms (linear law, confirmed at 0.5 ms)."""
    from ccl_opt.simulation import simulate

    n = nominal.n
    keys = ["t_deploy_s"] + [f"max_abs_dF_ccl{i + 1}_N" for i in range(n - 1)]
    ref = simulate(nominal, dt_s=5e-4, scheme="rk6", cable_law="linear").row()
    ladder, chosen = [], None
    for j in range(20):
        dt = 2e-3 * 2 ** (j / 4)
        r, _ = mujoco_batch([nominal], dt, 4096, 1)
        got = [r["t_deploy_s"][0]] + list(r["max_abs_dF_N"][0])
        err = max(abs(g - ref[k]) / abs(ref[k]) for g, k in zip(got, keys)) if np.isfinite(got[0]) else math.inf
        ladder.append({"dt_s": dt, "max_rel": float(err), "pass": bool(err <= RTOL)})
        if err > RTOL:
            break
        chosen = dt
    log(f"  MuJoCo's step at {RTOL:g}: {chosen} s")
    return {"dt_s": chosen, "ladder": ladder}


def mujoco_section(samples: int, log=print) -> dict:
    """Section 2 of the module docstring."""
    from ccl_opt.study.execution.runners import mc_plan
    from ccl_opt.study.schema.loader import load_study

    study = load_study(STUDY).model_copy(update={"samples": samples})
    plan = mc_plan(study)
    arrays = [t.arg["array"] for t in plan["tasks"][1:]]
    log("MuJoCo step ladder (nominal array) ...")
    st = mujoco_step(plan["nominal"], log)
    out = {"samples": samples, "threads": 2, **st, "chunks": {}}
    for K in MJ_CHUNKS:
        mujoco_batch(arrays[:8], st["dt_s"], K)  # warm
        t0 = time.perf_counter()
        res, build_s = mujoco_batch(arrays, st["dt_s"], K)
        wall = time.perf_counter() - t0 - build_s
        out["chunks"][str(K)] = {"rollout_s": wall, "models_build_s": build_s,
                                 "latched": int(np.isfinite(res["t_deploy_s"]).sum())}
        log(f"  MuJoCo batched, K = {K}: {wall:.2f} s (+ {build_s:.2f} s building the models)")
    best = min(out["chunks"], key=lambda k: out["chunks"][k]["rollout_s"])
    out.update(best_chunk=int(best), rollout_s=out["chunks"][best]["rollout_s"])
    return out


# -- robust verification on Dask ------------------------------------------------------------------
def robust_design_n6():
    import ccl_opt

    d = pd.read_csv(DESIGN_N6)
    return ccl_opt.paper_array(6).with_ccls(stiffness_N_per_m=d.k_N_per_m.values, pretension_N=d.T0_N.values,
                                            radius_a_m=d.radius_a_m.values, radius_b_m=d.radius_b_m.values)


def dask_section(samples: int, rounds: int, log=print) -> dict:
    """Section 3 of the module docstring."""
    import distributed

    from ccl_opt.executor import Executor
    from ccl_opt.sizing.tolerances import Tolerances, monte_carlo

    arr = robust_design_n6()
    tol = Tolerances(mass=0.03, inertia=0.05, spring=0.10, cable_stiffness=0.10, pretension=0.10)
    seed = 20250101
    out: dict = {"design": str(DESIGN_N6.relative_to(ROOT)), "samples": samples, "seed": seed, "workers": 2}
    t0 = time.perf_counter()
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None, silence_logs=40) as cl:
        out["cluster_start_s"] = time.perf_counter() - t0
        with Executor(cl.scheduler_address) as ex:  # warm the workers' caches
            monte_carlo(arr, tol, 64, seed, 2.5, executor=ex)
        with Executor(workers=2, force_pool=True) as ex:
            monte_carlo(arr, tol, 64, seed, 2.5, executor=ex)
        walls: dict = {"local": [], "dask": []}
        rows = {}
        for k in range(rounds):
            for who in ("local", "dask"):
                log(f"verification Monte Carlo ({who}), round {k + 1} ...")
                t0 = time.perf_counter()
                with (Executor(workers=2, force_pool=True) if who == "local" else Executor(cl.scheduler_address)) as ex:
                    mc = monte_carlo(arr, tol, samples, seed, 2.5, executor=ex)
                walls[who].append(time.perf_counter() - t0)
                rows[who] = mc
    out["local_pool"] = {"walls_s": walls["local"], "median_s": statistics.median(walls["local"])}
    out["dask"] = {"walls_s": walls["dask"], "median_s": statistics.median(walls["dask"])}
    out["dask_vs_local"] = out["dask"]["median_s"] / out["local_pool"]["median_s"]
    out["identical_rows"] = bool(rows["local"].samples.equals(rows["dask"].samples))
    p = rows["local"].probabilities["P_any"]
    out["failures"] = p["count"]
    out["ensemble_share"] = float((rows["local"].samples.engine == "ensemble").mean())
    if samples == 6279 and SUMMARY.exists():
        s = pd.read_csv(SUMMARY)
        r = s[(s.n == 6) & (s.method == "nlp_robust")]
        if len(r):
            out["committed_failures"] = int(r.mc_failures.iloc[0])
    return out


def run(cfg: dict, log=print) -> dict:
    r: dict = {"benchmark": "montecarlo", "mode": cfg["mode"], "environment": environment("mujoco"),
               "targets": TARGETS}
    r["study_path"] = study_path(cfg["samples"], cfg["rounds"], cfg["runs"], cfg["base"], log)
    try:
        import mujoco  # noqa: F401
        r["mujoco"] = mujoco_section(cfg["mj_samples"], log)
        r["study_path_vs_mujoco"] = (r["mujoco"]["rollout_s"] / r["study_path"]["this"]["median_s"]
                                     * cfg["samples"] / cfg["mj_samples"])
    except ImportError:  # pragma: no cover
        r["mujoco"] = None
    r["robust_verification"] = dask_section(cfg["verification_samples"], cfg["rounds"], log)
    r["environment"]["loadavg_end"] = loadavg()
    return r


def report(r: dict) -> str:
    env = r["environment"]
    sp = r["study_path"]
    L = [f"Monte Carlo benchmark ({r['mode']}), {env['cpu_count']} CPUs, git {str(env['git_revision'])[:10]}"
         f"{' (dirty)' if env['git_dirty'] else ''}, load average before {env['loadavg_start']}, after "
         f"{env['loadavg_end']}",
         f"study path, {sp['samples']} samples of {STUDY.name}, 2 workers (fresh pool per run): this revision "
         f"median {sp['this']['median_s']:.2f} s ({sp['this']['cases_per_s']:.0f} cases/s), runs "
         + ", ".join(f"{w:.2f}" for w in sp["this"]["walls_s"])]
    if "base" in sp:
        L.append(f"  {BASE_REVISION}: median {sp['base']['median_s']:.2f} s, runs "
                 + ", ".join(f"{w:.2f}" for w in sp["base"]["walls_s"])
                 + f" -> {sp['study_path_vs_base']:.2f}x (target >= {TARGETS['study_path_vs_base']:g}x)")
        rv = sp["rows_vs_base"]
        L.append(f"  rows against {BASE_REVISION}'s: flags identical {rv['identical_flags']}, largest relative "
                 f"difference {rv['largest_rel_diff'][1]:.2e} ({rv['largest_rel_diff'][0]})")
    mj = r.get("mujoco")
    if mj:
        L.append(f"MuJoCo batched rollout ({mj['samples']} samples, 2 threads, dt {mj['dt_s']:.5f} s, best K = "
                 f"{mj['best_chunk']}): {mj['rollout_s']:.2f} s -> study path {r['study_path_vs_mujoco']:.1f}x "
                 f"faster per sample (target >= {TARGETS['study_path_vs_mujoco']:g}x)")
    rv = r["robust_verification"]
    L.append(f"robust verification, {rv['samples']} samples of the n = 6 robust design: local pool "
             f"{rv['local_pool']['median_s']:.2f} s, Dask LocalCluster {rv['dask']['median_s']:.2f} s -> "
             f"{rv['dask_vs_local']:.2f}x (target <= {TARGETS['dask_vs_local_max']:g}); rows identical "
             f"{rv['identical_rows']}; failures {rv['failures']}"
             + (f" (committed: {rv['committed_failures']})" if "committed_failures" in rv else "")
             + f"; rows by the ensemble engine {100 * rv['ensemble_share']:.1f} %")
    return "\n".join(L)


def _json_default(o):
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small counts, no base revision; no file unless --out")
    ap.add_argument("--out", type=Path, default=None, help=f"results folder (default {DEFAULT_OUT})")
    args = ap.parse_args(argv)
    cfg = (dict(mode="quick", samples=24, rounds=1, runs=1, base=False, mj_samples=24, verification_samples=128)
           if args.quick else
           dict(mode="full", samples=1000, rounds=2, runs=2, base=True, mj_samples=1000, verification_samples=6279))
    r = run(cfg)
    print(report(r))
    out = args.out if args.out is not None else (None if args.quick else DEFAULT_OUT)
    if out is not None:
        path = Path(out) / "montecarlo.json"
        write_text_atomic(path, json.dumps(r, indent=2, default=_json_default) + "\n")
        print(f"wrote {path}")
    return 0 if r["robust_verification"]["identical_rows"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
