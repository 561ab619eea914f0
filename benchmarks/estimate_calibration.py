"""Calibrate the run-time estimate that ``ccl-opt validate`` prints for size studies
(:mod:`ccl_opt.study.estimate`) from the committed results' own measured timings, and
write ``ccl_opt/study/estimate_costs.json``.

Every number comes from a results folder's summary.csv / meta.json (2 cores):

* ``nominal_s``: the nominal global sizing of the paper arrays (``nlp`` rows of
  results/robust_sizing and results/paper_sizing: the geometric mean of the two runs), by
  number of CCLs;
* ``robust_core_s``: what robust sizing adds before its verification (search and
  pretension Monte Carlos, the sampled stage, the re-ranking, the scenario rounds): the
  robust design's wall minus its verification Monte Carlo, by number of CCLs
  (results/robust_sizing);
* ``mc_sample_s``: one verification sample (results/robust_sizing: the final Monte
  Carlo's seconds over its samples), by number of CCLs;
* ``locks_factor``: the locked wing's nominal wall (results/size_locked_wing, 4 CCLs,
  perfect locks and bearing friction) over the paper array's with as many CCLs;
* ``robust_locks_factor``, ``mc_locks_factor``: the same for the robust stages and for one
  verification sample (results/robust_locked_wing against the paper array's).

    python benchmarks/estimate_calibration.py
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "ccl_opt" / "study" / "estimate_costs.json"


def costs() -> dict:
    """The calibration, computed from the committed results."""
    rs = pd.read_csv(ROOT / "results" / "robust_sizing" / "summary.csv")
    ps = pd.read_csv(ROOT / "results" / "paper_sizing" / "summary.csv")
    lw = pd.read_csv(ROOT / "results" / "size_locked_wing" / "summary.csv")
    rl = pd.read_csv(ROOT / "results" / "robust_locked_wing" / "summary.csv").iloc[0]
    nominal, core, sample = {}, {}, {}
    for n in sorted(set(rs.n)):
        m = int(n) - 1
        a = float(rs[(rs.n == n) & (rs.method == "nlp")].size_wall_s.iloc[0])
        b = float(ps[(ps.n == n) & (ps.method == "nlp")].size_wall_s.iloc[0])
        nominal[m] = math.sqrt(a * b)
        r = rs[(rs.n == n) & (rs.method == "nlp_robust")].iloc[0]
        core[m] = float(r.robust_wall_s - r.robust_final_mc_s)
        sample[m] = float(r.robust_final_mc_s / r.verification_samples)
    m_lw = sum(1 for c in lw.columns if c.startswith("k_ccl"))
    return {
        "workers": 2,
        "nominal_s": nominal,
        "robust_core_s": core,
        "mc_sample_s": sample,
        "locks_factor": float(lw.size_wall_s.iloc[0]) / nominal[m_lw],
        "robust_locks_factor": float(rl.robust_wall_s - rl.robust_nominal_s - rl.robust_final_mc_s) / core[m_lw],
        "mc_locks_factor": float(rl.robust_final_mc_s / rl.verification_samples) / sample[m_lw],
        "sources": ["results/robust_sizing/summary.csv", "results/paper_sizing/summary.csv",
                    "results/size_locked_wing/summary.csv", "results/robust_locked_wing/summary.csv"],
    }


def main() -> dict:
    c = json.loads(json.dumps(costs()))  # the keys as JSON has them
    OUT.write_text(json.dumps(c, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    return c


if __name__ == "__main__":
    print(json.dumps(main(), indent=1))
