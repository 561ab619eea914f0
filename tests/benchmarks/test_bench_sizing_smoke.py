"""Smoke test of benchmarks/bench_sizing.py (not a timing assertion): its ``--quick`` mode
(n = 2, a 5 s SLSQP budget) runs end to end, prints its table and writes JSON and CSV with
the expected keys.

The script lives under ``benchmarks/`` (not a package); it is loaded from its file path with
importlib, without touching sys.path.
"""

import csv
import importlib.util
import json
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_sizing.py"


def _load():
    spec = importlib.util.spec_from_file_location("_bench_sizing", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # the documented importlib recipe: dataclasses look their module up
    try:
        spec.loader.exec_module(mod)
    except BaseException:
        sys.modules.pop(spec.name, None)
        raise
    return mod


def test_bench_sizing_quick(tmp_path, capsys):
    pytest.importorskip("scipy")
    mod = _load()
    assert mod.main(["--quick", "--out", str(tmp_path)]) == 0
    r = json.loads((tmp_path / "sizing.json").read_text())
    assert r["benchmark"] == "sizing" and r["mode"] == "quick"
    assert {"environment", "config", "cases", "total_wall_s"} <= set(r)
    (case,) = r["cases"]
    assert case["n"] == 2
    cc, sl, comp = case["ccl_opt"], case["slsqp"], case["comparison"]
    for k in ("cold", "warm", "wall_cold_s", "wall_warm_s", "status", "success", "iterations", "s_per_iteration_solve",
              "objective", "sum_T0_N", "table", "own_verification", "verify_default_step", "pass_target"):
        assert k in cc, k
    # the cold run compiled into its own, fresh cache
    assert cc["cold"]["cache_files"]
    for k in ("wall_s", "budget_s", "stopped_by_budget", "converged", "iterations", "s_per_iteration", "simulations",
              "rhs_calls", "objective", "sum_T0_N", "table", "verify_default_step", "history", "settings"):
        assert k in sl, k
    assert sl["settings"]["method"] == "SLSQP" and sl["budget_s"] == 5.0
    for k in ("time_ratio_slsqp_over_ccl_cold", "time_ratio_slsqp_over_ccl_warm", "objective_ratio_slsqp_over_ccl",
              "per_ccl", "same_design", "segment", "segment_feasible"):
        assert k in comp, k
    assert {"nlp_grid_rel_err_dF", "scipy_rel_err_dF"} <= set(case["accuracy"])
    rows = list(csv.DictReader((tmp_path / "sizing.csv").open()))
    assert [row["method"] for row in rows] == ["ccl_opt", "scipy_slsqp"]
    assert set(mod.CSV_COLUMNS) == set(rows[0])
    out = capsys.readouterr().out
    assert "ccl_opt (IPOPT)" in out and "scipy SLSQP" in out and "SLSQP time / ccl_opt time" in out
