"""Reference values for the CCL sizing: the best feasible sum T0 that three methods find.

Problem: ``size_ccl(array, 2.5)`` with its defaults (k in [1e3, 1e7] N/m, T0 >= 0 and
the pulley scale s in [0.5, 2] free per CCL), and with the paper's pulleys
(``pulley="fixed"``, s = 1); see ``sizing_peers.py`` for its statement. Cases: the
paper's arrays n = 3..6, free and fixed pulleys; and two held-out arrays (``HELD_OUT``,
free pulleys) with the black-box and SLSQP references only.

Methods:

1. ``multistart``: the project's own multi-start, ``size_ccl(array, 2.5, multistart=256,
   multistart_solves=16)`` (+ ``pulley="fixed"``), run on the ccl_opt this script
   imports (its git revision is recorded), in this process (wall time of the call; the
   compile cache as it is, recorded as ``compile_cache``).
2. ``blackbox``: 2,048 scrambled Sobol points (seed 0) over log10 k in [3, 5] per CCL, every
   pulley at scale 2 (fixed: 1), sum max |dF_i| on ``simulate(..., cable_law="linear")``
   subject to max |async_i| <= 2.5 deg/1.005, Nelder-Mead from the 12 best feasible points
   within log10 k in [3, 7], infeasible points rejected (objective +inf); sum T0 =
   1.005 sum max |dF_i| (``sizing_peers.blackbox_search``).
3. ``slsqp``: the fair SLSQP (compiled rhs, DOP853, FD gradients; ``sizing_peers.ScipyProblem``)
   from the 32 starts of ``sizing_peers.slsqp_starts`` (one scrambled Sobol set, seed 0, the
   same points for every array), each run capped at ``SLSQP_MAXITER`` iterations and
   ``SLSQP_BUDGET_S``; the best that verifies.

Every design is verified by ``ccl_opt.sizing.verify(array, 2.5, None)`` (simulate's
accuracy-driven step; the step is recorded); only a design whose margins are all >= 0 counts.
Per case: the best of the methods (``best``) and the quality target 1.005 x best
(``target_sum_T0_N``).

Output ``results/benchmarks/sizing_references.json``, rewritten atomically after every (case,
method) result (read-modify-write under a lock file in the temporary folder, so several
runs of this script on different cases or methods may write to it at once). Run from the
repository root::

    nice -n 10 python benchmarks/sizing_references.py [--cases n3_free n4_fixed ...]
        [--methods multistart blackbox slsqp] [--out FILE]
"""

from __future__ import annotations

import argparse
import fcntl
import hashlib
import json
import math
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from ccl_opt.array import Array, paper_array
from ccl_opt.study.output.folders import write_text_atomic
from ccl_opt.study.output.provenance import environment, json_default, loadavg


import sizing_peers as peers  # noqa: E402  (this script's folder is sys.path[0] when it is run)

MAX_ASYNC_DEG = 2.5
DEFAULT_OUT = Path(__file__).resolve().parents[1] / "results" / "benchmarks" / "sizing_references.json"
MULTISTART = dict(multistart=256, multistart_solves=16)
BLACKBOX = dict(points=2048, polish=12, seed=peers.SOBOL_SEED, box=(3.0, 5.0), bounds=(3.0, 7.0))
SLSQP_STARTS = 32
SLSQP_BUDGET_S = 900.0
SLSQP_MAXITER = 100
METHODS = ("blackbox", "slsqp", "multistart")
QUALITY_FACTOR = 1.005


def unequal_panels_array() -> Array:
    """The paper's n = 4 array with an outer panel 1.5x longer (body 4 as in
    studies/size_unequal_panels.yaml: 17.925 kg, 4.894 kg m^2, 1.89 m, mass centre 0.945 m)."""
    from ccl_opt.array import Body

    a = paper_array(4)
    bodies = list(a.bodies)
    bodies[3] = Body(mass_kg=17.925, inertia_kgm2=4.894, length_m=1.89, com_m=0.945)
    return replace(a, bodies=tuple(bodies))


def unequal_masses_array() -> Array:
    """The paper's n = 5 array with panels of different masses (geometry kept, inertia
    scaled with the mass): 9, 14, 11 and 16 kg against the paper's 11.95 kg."""
    from ccl_opt.array import PAPER_PANEL

    a = paper_array(5)
    bodies = [a.bodies[0]] + [replace(PAPER_PANEL, mass_kg=mk, inertia_kgm2=PAPER_PANEL.inertia_kgm2 * mk / PAPER_PANEL.mass_kg)
                              for mk in (9.0, 14.0, 11.0, 16.0)]
    return replace(a, bodies=tuple(bodies))


def cases() -> dict:
    out = {}
    for n in (3, 4, 5, 6):
        for pulley in ("free", "fixed"):
            out[f"n{n}_{pulley}"] = dict(group="paper", array=f"paper_array({n})", build=lambda n=n: paper_array(n),
                                         n=n, pulley=pulley, methods=METHODS)
    out["unequal_panels_n4_free"] = dict(group="held_out", array="unequal_panels_array()", build=unequal_panels_array,
                                         n=4, pulley="free", methods=("blackbox", "slsqp"))
    out["unequal_masses_n5_free"] = dict(group="held_out", array="unequal_masses_array()", build=unequal_masses_array,
                                         n=5, pulley="free", methods=("blackbox", "slsqp"))
    return out


# -- the three methods ---------------------------------------------------------------------------------------
def run_multistart(array: Array, pulley: str, log=print) -> dict:
    from ccl_opt.sizing import size_ccl

    kw = dict(MULTISTART, **({"pulley": "fixed"} if pulley == "fixed" else {}))
    cache = Path(os.environ.get("CCL_OPT_CACHE", Path.home() / ".cache" / "ccl_opt"))
    t0 = time.perf_counter()
    d = size_ccl(array, MAX_ASYNC_DEG, **kw)
    wall = time.perf_counter() - t0
    table = d.table[["ccl", "k_N_per_m", "T0_N", "radius_a_m", "radius_b_m", "pulley_scale"]].to_dict(orient="records")
    lo = d.local_optima
    return {"call": f"size_ccl(array, 2.5, {', '.join(f'{k}={v!r}' for k, v in kw.items())})", "wall_s": wall,
            "status": d.status, "design_success": bool(d.success), "sum_T0_N": float(d.table.T0_N.sum()),
            "table": table, "verification": peers.verification(d.array, MAX_ASYNC_DEG),
            "iterations": d.stats.get("iterations"), "multistart_points": d.stats.get("multistart_points"),
            "local_optima": (lo[["objective", "sum_T0_N", "status", "feasible", "start"]].to_dict(orient="records")
                             if lo is not None else None),
            "compile_cache": f"{cache} (as found; shared, keyed by source hashes)"}


def run_blackbox(array: Array, pulley: str, log=print) -> dict:
    r = peers.blackbox_search(array, MAX_ASYNC_DEG, pulley=pulley, log=log, **BLACKBOX)
    r["settings"] = dict(BLACKBOX, evaluator='simulate(array, cable_law="linear") (accuracy-driven step)',
                         objective="sum max |dF_i|", constraint=f"max |async_i| <= {MAX_ASYNC_DEG} deg / 1.005",
                         pulley_scale=r["pulley_scale"], infeasible="rejected (objective +inf)",
                         polisher="scipy Nelder-Mead, default tolerances, bounds log10 k in [3, 7]",
                         sum_T0="1.005 sum max |dF_i|")
    return r


def run_slsqp(array: Array, pulley: str, log=print) -> dict:
    prob = peers.ScipyProblem(array, MAX_ASYNC_DEG, pulley=pulley)
    r = peers.slsqp_multistart(prob, SLSQP_STARTS, SLSQP_BUDGET_S, SLSQP_MAXITER, log=log)
    r["settings"] = {"method": "scipy SLSQP, forward-difference gradients", **peers.SLSQP_OPTIONS,
                     "integrator": "solve_ivp DOP853", "rtol": peers.RTOL, "atol": peers.ATOL,
                     "rhs": "build_model(n).rhs compiled to C, CasADi buffer API", "rhs_is_compiled": prob.rhs_compiled,
                     "x": "[log10(k/k_ref), T0/T_ref" + (", s]" if prob.free_s else "] (s = 1)"),
                     "k_ref_N_per_m": prob.k_ref, "T_ref_N": prob.T_ref,
                     "starts": (f"{SLSQP_STARTS} scrambled Sobol points, seed {peers.SOBOL_SEED}, dimension "
                                f"{2 * peers.MAX_CCLS}: CCL i log10 k = 3 + 2 u_i, s = 0.5 + 1.5 u_(5+i); "
                                "T0_i = 1.005 max |dF_i| at that (k, s)"),
                     "start_unit_points": peers.sobol_unit(SLSQP_STARTS), "budget_per_start_s": SLSQP_BUDGET_S,
                     "maxiter_per_start": SLSQP_MAXITER}
    return r


RUNNERS = {"multistart": run_multistart, "blackbox": run_blackbox, "slsqp": run_slsqp}


# -- the JSON ---------------------------------------------------------------------------------------------------
def summarize(case: dict) -> None:
    """The case's best verified method and its quality target, from its method results."""
    ok = {k: v for k, v in case["methods"].items()
          if v.get("sum_T0_N") is not None and v.get("verification", {}).get("ok")}
    if ok:
        name = min(ok, key=lambda k: ok[k]["sum_T0_N"])
        case["best"] = {"method": name, "sum_T0_N": ok[name]["sum_T0_N"]}
        case["target_sum_T0_N"] = QUALITY_FACTOR * ok[name]["sum_T0_N"]
    case["complete"] = set(case["methods"]) >= set(case["methods_planned"])


def record(out: Path, key: str, spec: dict, method: str, result: dict) -> None:
    """Add one (case, method) result to the JSON: read, update, write atomically, under a lock."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tag = hashlib.sha1(str(out.resolve()).encode()).hexdigest()[:12]
    lock_path = Path(tempfile.gettempdir()) / f"sizing_references_{tag}.lock"
    with open(lock_path, "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        doc = json.loads(out.read_text()) if out.exists() else {}
        doc.setdefault("description", __doc__.split("\n\n")[0].strip())
        doc["script"] = "benchmarks/sizing_references.py"
        doc["max_async_deg"] = MAX_ASYNC_DEG
        doc["quality_factor"] = QUALITY_FACTOR
        doc["settings"] = {"multistart": MULTISTART, "blackbox": BLACKBOX, "slsqp_starts": SLSQP_STARTS,
                           "slsqp_budget_per_start_s": SLSQP_BUDGET_S, "slsqp_maxiter_per_start": SLSQP_MAXITER, "slsqp_options": peers.SLSQP_OPTIONS,
                           "verification": "ccl_opt.sizing.verify(array, 2.5, None): simulate's accuracy-driven "
                                           "step (dt_s=None); a design counts only if every margin is >= 0"}
        group = doc.setdefault(spec["group"], {})
        case = group.setdefault(key, {})
        case.update(array=spec["array"], n=spec["n"], pulley=spec["pulley"], methods_planned=list(spec["methods"]))
        case.setdefault("methods", {})[method] = result
        summarize(case)
        runs = doc.setdefault("runs", [])
        runs.append({"case": key, "method": method, "git_revision": result["environment"]["git_revision"],
                     "git_dirty": result["environment"]["git_dirty"], "wall_s": result.get("wall_s")})
        write_text_atomic(out, json.dumps(peers.plain(doc), indent=1, default=json_default, allow_nan=False) + "\n")


def main(argv=None) -> int:
    specs = cases()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=list(specs), choices=list(specs))
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = ap.parse_args(argv)
    for method in args.methods:  # method-major: the fast methods' numbers come first
        for key in args.cases:
            spec = specs[key]
            if method not in spec["methods"]:
                continue
            print(f"{key} ({spec['array']}, pulleys {spec['pulley']}): {method} ...", flush=True)
            env = environment()
            t0 = time.perf_counter()
            r = RUNNERS[method](spec["build"](), spec["pulley"], log=lambda s: print(s, flush=True))
            r["process_wall_s"] = time.perf_counter() - t0
            env["loadavg_end"] = loadavg()
            r["environment"] = env
            ver = r.get("verification", {})
            print(f"  {key} {method}: sum T0 {r.get('sum_T0_N')} N, verifies {ver.get('ok')} "
                  f"(dt {ver.get('dt_s')} s), {r['wall_s']:.1f} s", flush=True)
            record(args.out, key, spec, method, r)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
