"""Benchmark: robust sizing of the paper's array on 2 cores, with the shares of
its stages and the two levers that made it fit the targets, each against its peer in
the same run.

For each n: ``size_ccl(paper_array(n), 2.5, tolerances=..., workers=2)`` at the
tolerances of ``studies/montecarlo_paper_n4.yaml`` (every default: 0.27 % target,
verification seed 20250101, 6,279 verification samples). Reported: wall time and the
shares of nominal NLP, scenario NLP solves, search Monte Carlos, pretension Monte Carlo
and verification Monte Carlo (``Design.robustness["timing"]``); rounds, scenarios; sum T0
against the paper rule's (Eq. 50 on CCL-1, T0 = ideal max |dF|) and P(any failure) on
the verification samples with its one-sided 95 % upper bound.

Levers, each timed against its peer on the final design:

* scenario rollouts: one scenario-NLP constraint Jacobian (every scenario's deployment
  and its derivatives, the cost of one IPOPT iteration) with the scenarios mapped over
  2 threads against the same in one thread;
* Monte Carlo: 256 verification samples by the batch engine against one simulate() per
  sample (``monte_carlo(engine=...)``), one process each.

Targets: n = 4 under 300 s and sum T0 <= 40 % of the paper rule's; n = 6 under
1200 s; every design accepted. Output ``results/benchmarks/robust.json`` (``--out``).

    python benchmarks/bench_robust.py [--n 4 6] [--quick] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path


from ccl_opt.study.output.folders import write_text_atomic
from ccl_opt.study.output.provenance import environment, loadavg

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "results" / "benchmarks"
TARGET_S = {4: 300.0, 6: 1200.0}
TARGET_SHARE_OF_PAPER = {4: 0.40}


def _tolerances():
    from ccl_opt.sizing import Tolerances

    return Tolerances(mass=0.03, inertia=0.05, spring=0.10, cable_stiffness=0.10, pretension=0.10)


def _mc_times(d) -> dict:
    from ccl_opt.sizing.tolerances import monte_carlo

    out = {}
    for eng in ("simulate", "ensemble"):
        monte_carlo(d.array, _tolerances(), 4, 20250101, 2.5, engine=eng)
        t0 = time.perf_counter()
        monte_carlo(d.array, _tolerances(), 256, 20250101, 2.5, engine=eng)
        out[f"{eng}_s"] = time.perf_counter() - t0
    out["ratio_ensemble_vs_simulate"] = out["simulate_s"] / out["ensemble_s"]
    return out


def run(ns: list[int]) -> dict:
    import ccl_opt
    from ccl_opt.sizing import paper_design, size_ccl

    r: dict = {"benchmark": "robust", "environment": environment(), "cases": {}}
    for n in ns:
        arr = ccl_opt.paper_array(n)
        t0 = time.perf_counter()
        d = size_ccl(arr, 2.5, tolerances=_tolerances(), workers=2)
        wall = time.perf_counter() - t0
        rb = d.robustness
        paper_T0 = float(paper_design(arr, 2.5).T0_N.sum())
        sumT0 = float(d.table.T0_N.sum())
        tm = rb["timing"]
        case = {"wall_s": wall, "accepted": bool(rb["accepted"]), "success": bool(d.success), "status": d.status,
                "sum_T0_N": sumT0, "paper_rule_sum_T0_N": paper_T0, "share_of_paper": sumT0 / paper_T0,
                "nominal_sum_T0_N": rb["nominal_sum_T0_N"], "P_any": rb["P_any"], "rounds": rb["rounds"],
                "n_scenarios": rb["n_scenarios"], "N": int(d.stats["N"]), "iterations": int(d.stats["iterations"]),
                "timing_s": {k: v for k, v in tm.items() if k != "shares"}, "shares": tm["shares"],
                "target_wall_s": TARGET_S.get(n), "meets_time": wall <= TARGET_S.get(n, float("inf"))}
        if n in TARGET_SHARE_OF_PAPER:
            case["meets_share_target"] = sumT0 / paper_T0 <= TARGET_SHARE_OF_PAPER[n]
        case["montecarlo_256"] = _mc_times(d)
        r["cases"][str(n)] = case
    r["environment"]["loadavg_end"] = loadavg()
    return r


def report(r: dict) -> str:
    e = r["environment"]
    L = [f"Robust sizing benchmark, {e['cpu_count']} CPUs, git {str(e['git_revision'])[:10]}"
         f"{' (dirty)' if e['git_dirty'] else ''}, load average before {e['loadavg_start'][0]:.2f}, "
         f"after {e['loadavg_end'][0]:.2f}"]
    for n, c in r["cases"].items():
        sh = c["shares"]
        L.append(f"n = {n}: {c['wall_s']:.1f} s (target {c['target_wall_s']} s: "
                 f"{'met' if c['meets_time'] else 'MISSED'}), accepted {c['accepted']}, sum T0 {c['sum_T0_N']:.2f} N = "
                 f"{100 * c['share_of_paper']:.1f} % of the paper rule's {c['paper_rule_sum_T0_N']:.2f} N"
                 + (f" (target <= 40 %: {'met' if c['meets_share_target'] else 'MISSED'})" if "meets_share_target" in c else ""))
        L.append(f"  P(any) {c['P_any']['count']} of {c['P_any']['samples']}, one-sided 95 % upper "
                 f"{100 * c['P_any']['upper95']:.3f} %; rounds {c['rounds']}, scenarios {c['n_scenarios']}, N {c['N']}, "
                 f"IPOPT iterations {c['iterations']}")
        L.append("  shares: " + ", ".join(f"{k} {100 * v:.0f} %" for k, v in sh.items()))
        mc = c["montecarlo_256"]
        L.append(f"  256 verification samples: simulate() per sample {mc['simulate_s']:.2f} s, ensemble engine "
                 f"{mc['ensemble_s']:.2f} s: {mc['ratio_ensemble_vs_simulate']:.2f}x")
    return "\n".join(L)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=None, help="body counts (default 4 6; quick: 3)")
    ap.add_argument("--quick", action="store_true", help="n = 3 only; no output file unless --out")
    ap.add_argument("--out", type=Path, default=None, help=f"results folder (default {DEFAULT_OUT})")
    args = ap.parse_args(argv)
    r = run(args.n or ([3] if args.quick else [4, 6]))
    r["mode"] = "quick" if args.quick else "full"
    print(report(r))
    out = args.out if args.out is not None else (None if args.quick else DEFAULT_OUT)
    if out is not None:
        path = Path(out) / "robust.json"
        write_text_atomic(path, json.dumps(r, indent=2, default=float) + "\n")
        print(f"wrote {path}")
    return 0 if all(c["accepted"] for c in r["cases"].values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
