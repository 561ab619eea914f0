"""Smoke test of benchmarks/bench_robust.py --quick (n = 3; not a timing assertion): the
script sizes the robust design, reports the stage shares that add up to its wall time,
and derives both lever ratios from the times it measured."""

import importlib.util
import json
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_robust.py"


@pytest.mark.slow
def test_bench_robust_quick(tmp_path):
    spec = importlib.util.spec_from_file_location("_bench_robust", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    try:
        spec.loader.exec_module(mod)
        assert mod.main(["--quick", "--out", str(tmp_path)]) == 0
    finally:
        sys.modules.pop(spec.name, None)
    r = json.loads((tmp_path / "robust.json").read_text())
    assert r["mode"] == "quick" and set(r["cases"]) == {"3"}
    c = r["cases"]["3"]
    assert c["accepted"] and c["share_of_paper"] == pytest.approx(c["sum_T0_N"] / c["paper_rule_sum_T0_N"], rel=1e-12)
    assert sum(c["shares"].values()) == pytest.approx(1.0, abs=1e-9)
    j = c["jacobian_s"]
    assert j["ratio"] == pytest.approx(j["threads_1"] / j["threads_2"], rel=1e-12)
    mc = c["montecarlo_256"]
    assert mc["ratio_batch_vs_simulate"] == pytest.approx(mc["simulate_s"] / mc["batch_s"], rel=1e-12)
    env = r["environment"]
    assert env["git_revision"] is None or len(env["git_revision"]) == 40
