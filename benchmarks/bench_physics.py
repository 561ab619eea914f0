"""Cost of the flight physics: simulate() on the paper's n = 6 array with pretension-
dependent bearing friction, hinge friction and stop="settled" (through the latch-up of
every hinge), against the default call ``simulate(array)`` on the same array without
friction or latch model (its default cable law, tension-only strands, run to the latch
of hinge 1), both at the default accuracy (rtol 1e-4, energy 1e-6), measured in the same
run. Both sides use the tension-only law: the ratio is the cost of friction, the
latch-up and running to settling.

Two latch models, each its own row: ``stop`` (a stiff, damped stop at every hinge, 2000
N*m/rad and 50 N*m*s/rad, run until the motion has settled) and ``lock`` (a perfect lock
at every hinge: plastic impact, then held; the run ends when every hinge is held).

    PYTHONPATH=. python benchmarks/bench_physics.py [--out results/benchmarks] [--repeat 5] [--quick]

Both sides are timed round-robin (one call of each in turn, ``--repeat`` times, medians):
timed one after the other, the default's median after a stop model's 2 s runs read 8.3,
10.8 and 13.4 ms in three runs for the same call.

Prints the ratios and writes ``physics.json`` with the git revision
(:func:`ccl_opt.study.output.provenance.environment`) and the default call's settings
(read from ``simulate``'s signature). Target: ratio <= 2. ``--quick`` (smoke test): the
k = 1e5 array, the lock model only, one repeat, no file.
"""

from __future__ import annotations

import argparse
import inspect
import json
import statistics
import time
from pathlib import Path

import ccl_opt
from ccl_opt.simulation import simulate
from ccl_opt.sizing import paper_design
from ccl_opt.study.output.provenance import environment

FRICTION = dict(bearing_friction=0.003, bearing_radius_a_m=0.004, bearing_radius_b_m=0.004)
LATCHES = {"stop": dict(friction_torque_Nm=0.002, latch_stiffness_Nm_per_rad=2000.0, latch_damping_Nms_per_rad=50.0),
           "lock": dict(friction_torque_Nm=0.002, latch_lock=True)}


def arrays(quick: bool = False):
    base = ccl_opt.paper_array(6)
    out = {}
    cases = [("paper-n6-k1e5", base)]
    if not quick:
        pdz = paper_design(base, 2.5)
        cases.append(("paper-n6-design", base.with_ccls(stiffness_N_per_m=list(pdz.k_N_per_m),
                                                        pretension_N=list(pdz.T0_N))))
    for name, arr in cases:
        for latch, kw in LATCHES.items():
            if quick and latch != "lock":
                continue
            out[(name, latch)] = (arr, arr.with_ccls(**FRICTION).with_hinges(**kw))
    return out


def timed_pair(f0, f1, repeat):
    """(median, min, last result) of each of two calls, after one warm call each, timed
    round-robin ``repeat`` times (f0, f1, f0, f1, ...): the machine's drift (and the
    memory left by a long run of the other side) falls on both sides alike."""
    f0(), f1()  # warm: compile and caches
    ts0, ts1 = [], []
    for _ in range(repeat):
        t = time.perf_counter()
        d0 = f0()
        ts0.append(time.perf_counter() - t)
        t = time.perf_counter()
        d1 = f1()
        ts1.append(time.perf_counter() - t)
    return (statistics.median(ts0), min(ts0), d0), (statistics.median(ts1), min(ts1), d1)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results/benchmarks")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args(argv)
    repeat = 1 if a.quick else a.repeat
    env = environment("mujoco")
    sig = inspect.signature(simulate).parameters
    default_call = {"call": "simulate(array)", "cable_law": sig["cable_law"].default, "stop": sig["stop"].default,
                    "rtol": sig["rtol"].default}
    physics_call = {"call": 'simulate(array with friction and latch model, stop="settled")',
                    "cable_law": sig["cable_law"].default, "stop": "settled", "rtol": sig["rtol"].default}
    rows = []
    for (name, latch), (arr, phys) in arrays(a.quick).items():
        (t0, t0min, d0), (t1, t1min, d1) = timed_pair(lambda: simulate(arr), lambda: simulate(phys, stop="settled"),
                                                      repeat)
        r0, r1 = d0.row(), d1.row()
        assert r0["cable_law"] == r1["cable_law"] == default_call["cable_law"], (r0["cable_law"], r1["cable_law"])
        row = dict(case=name, latch=latch, default_s=t0, physics_s=t1, default_min_s=t0min, physics_min_s=t1min,
                   ratio=t1 / t0, ratio_min=t1min / t0min, target_ratio=2.0, met=t1 / t0 <= 2.0, repeat=repeat,
                   default_steps=int(r0["n_probe_steps"]), physics_steps=int(r1["n_probe_steps"]),
                   default_dt_s=r0["dt_s"], physics_dt_s=r1["dt_s"], physics_t_end_s=r1["t_end_s"],
                   default_slack=bool(r0["slack"]),
                   physics_settled=bool(r1["settled"]), physics_transitions=int(r1["n_transitions"]),
                   default_energy_rel_error=r0["energy_rel_error"], physics_energy_rel_error=r1["energy_rel_error"],
                   default_est_rel_error=r0["est_rel_error"], physics_est_rel_error=r1["est_rel_error"],
                   default_t_deploy_s=r0["t_deploy_s"], physics_t_deploy_s=r1["t_deploy_s"],
                   physics_last_latch_s=float(d1.latches.t_latch_s.max()),
                   physics_max_latch_impulse_Nms=float(d1.latches.latch_impulse_Nms.max()),
                   physics_max_peak_tension_latchup_N=float(d1.latches.peak_tension_latchup_N.max()))
        rows.append(row)
        print(f"{name} [{latch}]: default {t0 * 1e3:.1f} ms ({row['default_steps']} steps), physics {t1 * 1e3:.1f} ms "
              f"({row['physics_steps']} steps, to t = {row['physics_t_end_s']:.2f} s, settled {row['physics_settled']}, "
              f"{row['physics_transitions']} transitions): ratio {t1 / t0:.2f} median, {t1min / t0min:.2f} min "
              f"(target <= 2)", flush=True)
    env["loadavg_end"] = environment()["loadavg_start"]
    if a.quick:
        print(json.dumps(rows, default=float))
        return rows
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    doc = {"environment": env, "default": default_call, "physics": physics_call, "cases": rows}
    (out / "physics.json").write_text(json.dumps(doc, indent=2, default=float))
    print(f"wrote {out / 'physics.json'}")
    return rows


if __name__ == "__main__":
    main()
