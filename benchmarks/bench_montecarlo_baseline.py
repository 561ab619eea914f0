"""The Monte Carlo study path at the revision issue 11 was filed at, measured on this machine:
the baseline of issue 11's target ("at least 3x today's cases/s on the same machine").

Checks out ``REVISION`` (f3fc423) into a temporary detached worktree, runs *its own*
``benchmarks/bench_montecarlo.py`` (1,000 cases of ``studies/montecarlo_paper_n4.yaml``)
``--runs`` times in fresh processes, one after another, and writes
``results/benchmarks/montecarlo_at_issue11_filing.json``: the last run's full output, plus
``repeats_2_workers`` with every run's 2-worker local-pool cases/s and their median (the
number ``bench_montecarlo.py`` compares against). The 2-worker timings of this 2-vCPU
machine drift by about 20 % from run to run, hence the repeats; run it close in time to
``bench_montecarlo.py``, on a quiet machine.

Run from the repository root (needs git and a C compiler; about 2 minutes per run)::

    python benchmarks/bench_montecarlo_baseline.py [--runs 3]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REVISION = "f3fc423242a1d7731e4a3c787c2d339735383b91"
OUT = ROOT / "results" / "benchmarks" / "montecarlo_at_issue11_filing.json"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    from ccl_opt.study.output.folders import write_text_atomic

    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        wt = Path(tmp) / "filing"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(wt), REVISION], check=True,
                       capture_output=True)
        try:
            for k in range(args.runs):
                out = Path(tmp) / f"run{k}"
                subprocess.run([sys.executable, "benchmarks/bench_montecarlo.py", "--out", str(out)], cwd=wt,
                               check=True, env=dict(os.environ, PYTHONPATH=str(wt)))
                runs.append(json.loads((out / "montecarlo.json").read_text()))
                print(f"run {k + 1}: local_pool_2 {runs[-1]['modes']['local_pool_2']['cases_per_s']:.1f} cases/s")
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(wt)], capture_output=True)
    res = dict(runs[-1])
    v = [r["modes"]["local_pool_2"]["cases_per_s"] for r in runs]
    s = [r["modes"]["serial"]["cases_per_s"] for r in runs]
    res["repeats_2_workers"] = {"cases_per_s": {"local_pool_2": v}, "median_cases_per_s": {"local_pool_2": statistics.median(v)},
                                "serial_cases_per_s": s, "median_serial_cases_per_s": statistics.median(s),
                                "loadavg_start": [r["environment"]["loadavg_start"] for r in runs],
                                "note": f"{args.runs} runs of the benchmark of {REVISION[:7]} (its own script), one "
                                        "after another, by benchmarks/bench_montecarlo_baseline.py"}
    write_text_atomic(OUT, json.dumps(res, indent=1))
    print(f"median {statistics.median(v):.1f} cases/s on 2 workers, {statistics.median(s):.1f} serial; wrote {OUT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
