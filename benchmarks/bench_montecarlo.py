"""Benchmark: a 1,000-case Monte Carlo of the paper's n = 4 array, flexible simulation
(issue 5, Performance).

Cases: the 1,000 samples of ``studies/montecarlo_paper_n4.yaml`` (the paper's design, Eq.
50 k at 2.5 deg and T0 = ideal max |dF|, with its tolerances and seed), the study's own
tasks (``cases.deployment_case``: a worker runs its chunk through the batch engine
:mod:`ccl_opt.batch_rows`, slack samples by simulate), summary row only. The same task
list is run by :func:`ccl_opt.study.execution.parallel.run_tasks` on:

* ``serial``: this process alone, compiled Functions already built (the per-case cost);
* ``per_case_serial``, ``per_case_local_pool_1/2``: the same cases as one
  ``simulate()`` per case (``cases.simulate_case``, the study path before the batch
  engine), measured in the same run: the ratio is ``study_path_speedup`` and the rows'
  largest relative difference per column ``batched_vs_per_case``;
* ``local_pool_1`` / ``local_pool_2``: the local process pool with 1 and 2 worker
  processes (a fresh pool per run: process start, imports and the once-per-process
  Function build are inside the wall time, as in a study);
* ``dask_1`` / ``dask_2``: a ``distributed.LocalCluster`` on loopback with 1 and 2
  worker processes (1 thread each), Dask's default settings. The cluster's start is
  reported apart; the timed run is the first one on the fresh workers (``cold``: imports
  and builds inside), then a second one (``warm``);
* ``dask_1_noprofile`` / ``dask_2_noprofile``: the same with the workers' statistical
  profiler off (``distributed.worker.profile.enabled: False``). The profiler samples
  the task thread's stack every 10 ms; whether that costs this Python-heavy per-case
  loop anything measurable is what the pair of runs shows (it varied from run to run
  on the 2-core machine).

Reported: wall time, cases per second, and the 1 -> 2 worker speedup and efficiency
(speedup / 2; the issue's target: >= 0.8, i.e. within 80 % of linear). Every mode's rows
are checked to be identical to the serial run's. The machine's load average is recorded
before and after: other work on the machine slows the 2-worker runs most.

Output: ``results/benchmarks/montecarlo.json`` (``--out`` to change the folder; written
atomically) and a printed table. ``--quick``: 24 cases, no file unless ``--out``.

Run from the repository root::

    python benchmarks/bench_montecarlo.py [--quick] [--out DIR] [--samples N]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

from ccl_opt.study.output.folders import write_text_atomic as _atomic_write
from ccl_opt.study.output.provenance import environment, loadavg

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "studies" / "montecarlo_paper_n4.yaml"
DEFAULT_OUT = ROOT / "results" / "benchmarks"
#: the study path's cases/s at the revision issue 11 was filed at (see docs/performance.md)
BASELINE = DEFAULT_OUT / "montecarlo_at_issue11_filing.json"
TARGET_EFFICIENCY = 0.8
#: extra fresh 2-worker pools of the study path and its per-case peer (medians reported)
REPEATS = 4


def _plan(samples: int):
    from ccl_opt.study.schema.loader import load_study
    from ccl_opt.study.execution.runners import mc_plan

    study = load_study(STUDY).model_copy(update={"samples": samples})
    plan = mc_plan(study)
    return plan["tasks"][1:]  # the samples (the nominal is not a Monte Carlo case)


def _per_case(tasks):
    """The same cases as one simulate() per case (the study path before the batch engine)."""
    from ccl_opt.study.execution.cases import simulate_case
    from ccl_opt.study.execution.parallel import Task

    return [Task(simulate_case, t.arg) for t in tasks]


def _max_rel_diff(a: pd.DataFrame, b: pd.DataFrame) -> dict:
    """Per numeric column, max |a - b| / |b| (0 where equal, NaN = NaN); bool/str columns: 0 or 1
    (any row different)."""
    import numpy as np

    out = {}
    for c in b.columns:
        x, y = a[c], b[c]
        if not (pd.api.types.is_numeric_dtype(x) and pd.api.types.is_numeric_dtype(y)) or x.dtype == bool:
            out[c] = float((x.astype(str) != y.astype(str)).any())
            continue
        x, y = x.to_numpy(float), y.to_numpy(float)
        same = (x == y) | (np.isnan(x) & np.isnan(y))
        with np.errstate(divide="ignore", invalid="ignore"):
            d = np.where(same, 0.0, np.abs(x - y) / np.maximum(np.abs(y), 1e-300))
        out[c] = float(np.max(d)) if d.size else 0.0
    return out


def _rows(results) -> pd.DataFrame:
    from ccl_opt.study.execution.parallel import TaskFailure

    bad = [r for r in results if isinstance(r, TaskFailure)]
    if bad:
        raise RuntimeError(f"{len(bad)} cases failed, first: {bad[0].line()}")
    return pd.DataFrame([r["row"] for r in results])


def _timed(tasks, **kw) -> tuple[dict, pd.DataFrame]:
    from ccl_opt.study.execution.parallel import run_tasks

    t0 = time.perf_counter()
    res, info = run_tasks(tasks, progress=False, **kw)
    wall = time.perf_counter() - t0
    return {"wall_s": wall, "cases_per_s": len(tasks) / wall, "backend": info["backend"], "chunks": info["chunks"],
            "chunk_size": info.get("chunk_size"),
            "processes": [{k: p[k] for k in ("pid", "cases", "builds", "busy_s")} for p in info["processes"]]}, _rows(res)


def run(samples: int) -> dict:
    import dask
    import distributed

    from ccl_opt.study.execution.cases import simulate_case

    from ccl_opt.study.execution.parallel import run_tasks

    tasks = _plan(samples)
    r: dict = {"benchmark": "montecarlo", "cases": len(tasks), "study": str(STUDY.relative_to(ROOT)),
               "environment": environment(), "modes": {}}
    simulate_case(tasks[0].arg)  # build the compiled Functions in this process first
    run_tasks(tasks[:40], workers=1, progress=False)
    t0 = time.perf_counter()
    ref = _rows(run_tasks(tasks, workers=1, progress=False)[0])
    wall = time.perf_counter() - t0
    r["modes"]["serial"] = {"wall_s": wall, "cases_per_s": len(tasks) / wall, "backend": "this process, warm",
                            "ms_per_case": 1e3 * wall / len(tasks)}
    # the study path before the batch engine: one simulate() per case, measured in this run
    old = _per_case(tasks)
    t0 = time.perf_counter()
    ref_old = _rows([t.fn(t.arg) for t in old])
    wall = time.perf_counter() - t0
    r["modes"]["per_case_serial"] = {"wall_s": wall, "cases_per_s": len(tasks) / wall,
                                     "backend": "this process, warm", "ms_per_case": 1e3 * wall / len(tasks)}
    for w in (1, 2):
        m, rows = _timed(old, workers=w, force_pool=True)
        r["modes"][f"per_case_local_pool_{w}"] = m
    diff = _max_rel_diff(ref, ref_old)
    r["batched_vs_per_case"] = {
        "max_rel_diff_per_column": diff,
        "largest": max(((k, v) for k, v in diff.items() if k not in ("dt_s", "n_steps")), key=lambda kv: kv[1]),
        "cases_by_simulate": int(ref["slack"].sum()),
        "note": "batched rows (ccl_opt.batch_rows, simulate's step rule per sample) against one simulate() per case; "
                "slack samples are run by simulate in both"}
    identical = {}
    for w in (1, 2):
        m, rows = _timed(tasks, workers=w, force_pool=True)
        r["modes"][f"local_pool_{w}"] = m
        identical[f"local_pool_{w}"] = rows.equals(ref)
    # the 2-worker timings of this 2-vCPU machine drift by +-20 % from run to run (the host's
    # load): REPEATS more fresh pools of the study path and of its per-case peer, interleaved
    rep: dict = {"local_pool_2": [r["modes"]["local_pool_2"]["cases_per_s"]],
                 "per_case_local_pool_2": [r["modes"]["per_case_local_pool_2"]["cases_per_s"]]}
    for _ in range(REPEATS):
        for name, tl in (("per_case_local_pool_2", old), ("local_pool_2", tasks)):
            m, rows = _timed(tl, workers=2, force_pool=True)
            rep[name].append(m["cases_per_s"])
            if name == "local_pool_2":
                identical.setdefault("local_pool_2_repeats", True)
                identical["local_pool_2_repeats"] &= bool(rows.equals(ref))
    if BASELINE.exists():  # the study path where issue 11 was filed, measured on this machine (not this run)
        b = json.loads(BASELINE.read_text())
        bm = b.get("repeats_2_workers", {}).get("median_cases_per_s", {}).get("local_pool_2")
        r["baseline"] = {"file": str(BASELINE.relative_to(ROOT)), "revision": b["environment"]["git_revision"],
                         "cases_per_s": bm if bm is not None else b["modes"]["local_pool_2"]["cases_per_s"],
                         "label": f"the study path at {b['environment']['git_revision'][:7]}, where issue 11 was "
                                  f"filed ({BASELINE.name}, its own benchmark on this machine, not this run)"}
    r["repeats_2_workers"] = {"cases_per_s": rep, "median_cases_per_s": {k: statistics.median(v) for k, v in rep.items()},
                              "note": f"the first run of each mode above plus {REPEATS} more fresh 2-worker pools, "
                                      "interleaved; the medians are the numbers to quote"}
    for suffix, cfg in (("", {}), ("_noprofile", {"distributed.worker.profile.enabled": False})):
        for w in (1, 2):
            t0 = time.perf_counter()
            with dask.config.set(cfg), distributed.LocalCluster(
                    n_workers=w, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None,
                    silence_logs=40) as cl:
                start = time.perf_counter() - t0
                cold, rows = _timed(tasks, scheduler=cl.scheduler_address)
                identical[f"dask_{w}{suffix}"] = rows.equals(ref)
                warm, rows2 = _timed(tasks, scheduler=cl.scheduler_address)
                identical[f"dask_{w}{suffix}_warm"] = rows2.equals(ref)
            r["modes"][f"dask_{w}{suffix}"] = dict(cold, cluster_start_s=start, warm=warm, dask_config=cfg)
    r["identical_rows"] = identical
    r["api"] = api_modes(samples)
    r["notes"] = ("dask_*: a LocalCluster with Dask's default worker settings; dask_*_noprofile: the same with the "
                  "worker's statistical profiler off (distributed.worker.profile.enabled: False). busy_s per process "
                  "is the time inside ccl_opt's chunks, so wall_s - busy_s is the backend's overhead.")
    r["study_path_speedup"] = {f"{w}_workers": r["modes"][f"per_case_local_pool_{w}"]["wall_s"]
                               / r["modes"][f"local_pool_{w}"]["wall_s"] for w in (1, 2)}
    r["study_path_speedup"]["target"] = ">= 3x the cases/s of the per-case path, 2 workers"
    sc = {}
    for name, a, b in (("local_pool", r["modes"]["local_pool_1"], r["modes"]["local_pool_2"]),
                       ("dask_cold", r["modes"]["dask_1"], r["modes"]["dask_2"]),
                       ("dask_warm", r["modes"]["dask_1"]["warm"], r["modes"]["dask_2"]["warm"]),
                       ("dask_noprofile_cold", r["modes"]["dask_1_noprofile"], r["modes"]["dask_2_noprofile"]),
                       ("dask_noprofile_warm", r["modes"]["dask_1_noprofile"]["warm"], r["modes"]["dask_2_noprofile"]["warm"])):
        sp = a["wall_s"] / b["wall_s"]
        sc[name] = {"speedup_1_to_2": sp, "efficiency": sp / 2, "meets_target": sp / 2 >= TARGET_EFFICIENCY}
    r["scaling"] = sc
    r["target"] = f"efficiency (speedup 1 -> 2 workers / 2) >= {TARGET_EFFICIENCY}"
    r["environment"]["loadavg_end"] = loadavg()
    return r


def api_modes(samples: int) -> dict:
    """``ccl_opt.sizing.tolerances.monte_carlo`` (the API robust sizing and a user call)
    on the same design, tolerances and seed as the study: engine ``simulate`` (one
    simulate() per sample, today's rows) against engine ``batch`` (ccl_opt.batch), each on
    this process and on a fresh 2-worker local pool, in the same run. Rows: the failure
    flags must be identical, and the largest relative difference of t_deploy, max |dF|
    and max |async| is reported (both engines are within 1e-4 of the converged values)."""
    import numpy as np

    from ccl_opt.study.schema.loader import load_study
    from ccl_opt.sizing.tolerances import monte_carlo

    study = load_study(STUDY)
    arr, _ = study.nominal()
    tol = study.tolerance_model()
    lim = float(study.max_async) / (np.pi / 180)
    out: dict = {"samples": samples, "design": "the study's nominal array", "seed": study.seed, "modes": {}}
    monte_carlo(arr, tol, 4, study.seed, lim)  # builds in this process
    monte_carlo(arr, tol, 4, study.seed, lim, engine="simulate")
    res = {}
    for eng in ("simulate", "ensemble"):
        for w in (1, 2):
            t0 = time.perf_counter()
            mc = monte_carlo(arr, tol, samples, study.seed, lim, workers=w, engine=eng)
            wall = time.perf_counter() - t0
            out["modes"][f"{eng}_{w}"] = {"wall_s": wall, "cases_per_s": samples / wall,
                                          "backend": "this process, warm" if w == 1 else "fresh local pool, 2 workers"}
            res[eng] = mc.samples
    a, b = res["simulate"], res["ensemble"]
    flags = [c for c in a.columns if a[c].dtype == bool]
    num = [c for c in a.columns if c.startswith(("max_abs", "t_deploy"))]
    out["identical_flags"] = bool(all((a[c] == b[c]).all() for c in flags))
    out["max_rel_diff"] = float(max(np.nanmax(np.abs(b[c] / a[c] - 1)) for c in num))
    out["batch_share_of_rows"] = float((b["engine"] == "ensemble").mean())
    for w in (1, 2):
        out[f"ratio_batch_vs_simulate_{w}"] = out["modes"][f"simulate_{w}"]["wall_s"] / out["modes"][f"ensemble_{w}"]["wall_s"]
    return out


def report(r: dict) -> str:
    L = [f"Monte Carlo benchmark: {r['cases']} cases of {r['study']} (paper n = 4, flexible simulation), "
         f"{r['environment']['cpu_count']} CPUs, git {str(r['environment']['git_revision'])[:10]}{' (dirty)' if r['environment']['git_dirty'] else ''}, load average before {r['environment']['loadavg_start'][0]:.2f}, "
         f"after {r['environment']['loadavg_end'][0]:.2f}",
         f"{'mode':<26}{'wall (s)':>10}{'cases/s':>10}",
         "-" * 46]
    for name, m in r["modes"].items():
        L.append(f"{name:<26}{m['wall_s']:>10.2f}{m['cases_per_s']:>10.1f}")
        if "warm" in m:
            L.append(f"{name + ' (warm)':<26}{m['warm']['wall_s']:>10.2f}{m['warm']['cases_per_s']:>10.1f}")
            L.append(f"{'  cluster start':<26}{m['cluster_start_s']:>10.2f}")
    L.append(f"serial cost per case: {r['modes']['serial']['ms_per_case']:.2f} ms batched, "
             f"{r['modes']['per_case_serial']['ms_per_case']:.2f} ms one simulate() per case")
    sp = r["study_path_speedup"]
    L.append(f"study path, batched vs one simulate() per case: {sp['1_workers']:.2f}x on 1 worker, "
             f"{sp['2_workers']:.2f}x on 2 (target >= 3x on 2)")
    rp = r.get("repeats_2_workers")
    if rp:
        med = rp["median_cases_per_s"]
        L.append(f"2 workers, {len(rp['cases_per_s']['local_pool_2'])} fresh pools each: study path "
                 + ", ".join(f"{v:.1f}" for v in rp["cases_per_s"]["local_pool_2"])
                 + f" (median {med['local_pool_2']:.1f}); one simulate() per case "
                 + ", ".join(f"{v:.1f}" for v in rp["cases_per_s"]["per_case_local_pool_2"])
                 + f" (median {med['per_case_local_pool_2']:.1f}): {med['local_pool_2'] / med['per_case_local_pool_2']:.2f}x")
        base = r.get("baseline")
        if base:
            L.append(f"against {base['label']}: {base['cases_per_s']:.1f} cases/s on 2 workers -> "
                     f"{med['local_pool_2'] / base['cases_per_s']:.2f}x (issue 11's target: >= 3x)")
    bd = r["batched_vs_per_case"]
    L.append(f"batched vs per-case rows: largest relative difference {bd['largest'][1]:.2e} ({bd['largest'][0]}); "
             f"dt_s {bd['max_rel_diff_per_column'].get('dt_s', 0):.2e}, n_steps {bd['max_rel_diff_per_column'].get('n_steps', 0):.2e}")
    for name, s in r["scaling"].items():
        L.append(f"scaling {name:<20}: speedup 1 -> 2 workers {s['speedup_1_to_2']:.2f}, efficiency "
                 f"{100 * s['efficiency']:.0f} % (target >= {100 * TARGET_EFFICIENCY:.0f} %: "
                 f"{'met' if s['meets_target'] else 'MISSED'})")
    a = r.get("api")
    if a:
        L.append(f"monte_carlo() API, {a['samples']} samples of {a['design']}:")
        for name, m in a["modes"].items():
            L.append(f"  {name:<24}{m['wall_s']:>10.2f}{m['cases_per_s']:>10.1f}  ({m['backend']})")
        L.append(f"  batch vs simulate engine: {a['ratio_batch_vs_simulate_1']:.2f}x on 1 worker, "
                 f"{a['ratio_batch_vs_simulate_2']:.2f}x on 2; flags identical {a['identical_flags']}, largest "
                 f"relative difference of the values {a['max_rel_diff']:.2e}; rows by the batch engine "
                 f"{100 * a['batch_share_of_rows']:.1f} %")
    L.append(r["notes"])
    L.append("rows identical to the serial run: " + ", ".join(f"{k} {v}" for k, v in r["identical_rows"].items()))
    return "\n".join(L)




def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="24 cases; no output file unless --out")
    ap.add_argument("--samples", type=int, default=None, help="number of cases (default 1000, quick 24)")
    ap.add_argument("--out", type=Path, default=None, help=f"results folder (default {DEFAULT_OUT})")
    args = ap.parse_args(argv)
    r = run(args.samples or (24 if args.quick else 1000))
    r["mode"] = "quick" if args.quick else "full"
    print(report(r))
    out = args.out if args.out is not None else (None if args.quick else DEFAULT_OUT)
    if out is not None:
        path = Path(out) / "montecarlo.json"
        _atomic_write(path, json.dumps(r, indent=2) + "\n")
        print(f"wrote {path}")
    return 0 if all(r["identical_rows"].values()) and r["api"]["identical_flags"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
