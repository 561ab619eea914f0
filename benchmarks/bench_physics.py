"""Cost of the issue-10 physics: simulate() on the paper's n = 6 array with tension-only
strands, pretension-dependent friction and stop="settled", against today's default
simulate() (linear law, no friction, run to the latch of hinge 1), both at the default
accuracy (rtol 1e-4, energy 1e-6), measured in the same run.

    PYTHONPATH=. python benchmarks/bench_physics.py [--out results/benchmarks] [--repeat 3]

Prints the ratio and writes ``physics.json`` with the git revision
(:func:`ccl_opt.study.output.provenance.environment`). Target (issue 10): ratio <= 2.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import ccl_opt
from ccl_opt.simulation import simulate
from ccl_opt.sizing import paper_design
from ccl_opt.study.output.provenance import environment


def arrays():
    base = ccl_opt.paper_array(6)
    pdz = paper_design(base, 2.5)
    design = base.with_ccls(stiffness_N_per_m=list(pdz.k_N_per_m), pretension_N=list(pdz.T0_N))
    out = {}
    for name, arr in (("paper-n6-k1e5", base), ("paper-n6-design", design)):
        phys = arr.with_ccls(bearing_friction=0.003, bearing_radius_a_m=0.004, bearing_radius_b_m=0.004).with_hinges(
            friction_torque_Nm=0.002, latch_stiffness_Nm_per_rad=2000.0, latch_damping_Nms_per_rad=50.0)
        out[name] = (arr, phys)
    return out


def timed(f, repeat):
    f()  # warm: compile and caches
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        d = f()
        best = min(best, time.perf_counter() - t)
    return best, d


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results/benchmarks")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    env = environment("mujoco")
    rows = []
    for name, (arr, phys) in arrays().items():
        t0, d0 = timed(lambda: simulate(arr, cable_law="linear"), a.repeat)
        t1, d1 = timed(lambda: simulate(phys, cable_law="tension_only", stop="settled"), a.repeat)
        r0, r1 = d0.row(), d1.row()
        row = dict(case=name, today_s=t0, physics_s=t1, ratio=t1 / t0, target_ratio=2.0, met=t1 / t0 <= 2.0,
                   today_steps=int(r0["n_probe_steps"]), physics_steps=int(r1["n_probe_steps"]),
                   today_dt_s=r0["dt_s"], physics_dt_s=r1["dt_s"], physics_t_end_s=r1["t_end_s"],
                   physics_settled=bool(r1["settled"]), physics_transitions=int(r1["n_transitions"]),
                   today_energy_rel_error=r0["energy_rel_error"], physics_energy_rel_error=r1["energy_rel_error"],
                   today_t_deploy_s=r0["t_deploy_s"], physics_t_deploy_s=r1["t_deploy_s"])
        rows.append(row)
        print(f"{name}: today {t0:.3f} s ({row['today_steps']} steps), physics {t1:.3f} s "
              f"({row['physics_steps']} steps, to t = {row['physics_t_end_s']:.2f} s, settled {row['physics_settled']}, "
              f"{row['physics_transitions']} transitions): ratio {t1 / t0:.1f} (target <= 2)", flush=True)
    env["loadavg_end"] = environment()["loadavg_start"]
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "physics.json").write_text(json.dumps({"environment": env, "cases": rows}, indent=2, default=float))
    print(f"wrote {out / 'physics.json'}")


if __name__ == "__main__":
    main()
