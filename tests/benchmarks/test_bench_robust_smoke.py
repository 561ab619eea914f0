"""Smoke test of benchmarks/bench_robust.py --quick (n = 3; not a timing assertion): the
script sizes the robust design, reports the stage shares that add up to its wall time,
and derives both lever ratios from the times it measured."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_robust.py"


@pytest.mark.slow
def test_bench_robust_quick(tmp_path):
    # in its own process, so that the robust sizing's pool and threads stay out of pytest's
    p = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--out", str(tmp_path)], capture_output=True,
                       text=True, timeout=900, cwd=SCRIPT.parents[1])
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    assert "n = 3:" in p.stdout and "ensemble engine" in p.stdout
    r = json.loads((tmp_path / "robust.json").read_text())
    assert r["mode"] == "quick" and set(r["cases"]) == {"3"}
    c = r["cases"]["3"]
    assert c["accepted"] and c["share_of_paper"] == pytest.approx(c["sum_T0_N"] / c["paper_rule_sum_T0_N"], rel=1e-12)
    assert sum(c["shares"].values()) == pytest.approx(1.0, abs=1e-9)
    mc = c["montecarlo_256"]
    assert mc["ratio_ensemble_vs_simulate"] == pytest.approx(mc["simulate_s"] / mc["ensemble_s"], rel=1e-12)
    env = r["environment"]
    assert env["git_revision"] is None or len(env["git_revision"]) == 40
