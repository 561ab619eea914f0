"""Smoke test of benchmarks/bench_sizing.py (not a timing assertion): its ``--quick`` mode
(n = 2, a 5 s SLSQP budget) runs end to end, prints its table and writes JSON and CSV with
the expected keys; the SLSQP peer is the fair one it claims (compiled rhs, size_ccl's
start-scan point as its start, its compile time measured), every ratio is the quotient of
the times the file reports, and the provenance is recorded.

The script lives under ``benchmarks/`` (not a package); it is loaded from its file path with
importlib, without touching sys.path.
"""

import csv
import importlib.util
import json
import sys
from pathlib import Path

import pytest
from pytest import approx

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


@pytest.mark.skip(reason="benchmark script being rewritten for the new sizing API")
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
    # provenance
    env = r["environment"]
    for k in ("git_revision", "git_dirty", "cpu_count", "loadavg_start", "loadavg_end"):
        assert env.get(k) is not None, k
    assert len(env["loadavg_start"]) == 3
    # the fair peer: compiled rhs, the same start as size_ccl's IPOPT, its compile time measured
    assert sl["settings"]["rhs_kind"] == "compiled" and sl["settings"]["rhs_is_compiled"] is True
    scan = case["start_scan"]
    assert scan is not None and scan["scan_s"] > 0 and comp["fair_start"] is True
    assert sl["settings"]["start"].startswith("size_ccl's start-scan point")
    assert sl["x0"] == approx(scan["x"], rel=0, abs=1e-12)
    rc = sl["rhs_cold_compile"]
    assert rc["compiled"] is True and rc["seconds"] > 0
    assert sl["wall_cold_s"] == approx(sl["wall_s"] + rc["seconds"], rel=1e-12)
    # every ratio is the quotient of the reported times; the target flags follow the ratios
    cw, ck = cc["wall_warm_s"], cc["wall_cold_s"]
    assert comp["time_ratio_slsqp_over_ccl_warm"] == approx(sl["wall_s"] / cw, rel=1e-12)
    assert comp["time_ratio_slsqp_over_ccl_cold"] == approx((sl["wall_s"] + rc["seconds"]) / ck, rel=1e-12)
    assert comp["time_ratio_slsqp_plus_scan_over_ccl_warm"] == approx((sl["wall_s"] + scan["scan_s"]) / cw, rel=1e-12)
    assert comp["met_warm_target"] == (comp["time_ratio_slsqp_over_ccl_warm"] >= mod.TARGET_WARM_RATIO)
    assert comp["met_cold_target"] == (comp["time_ratio_slsqp_over_ccl_cold"] > mod.TARGET_COLD_RATIO)
    assert comp["time_ratio_is_lower_bound"] == (not sl["converged"])
    # the secondary runs are labelled and start from the paper's design
    var = case["slsqp_variants"]
    assert set(var) == set(mod.VARIANTS)
    for name, s3 in var.items():
        kw, _ = mod.VARIANTS[name]
        assert s3["settings"]["rhs_kind"] == kw["rhs"]
        assert s3["settings"]["ftol"] == kw.get("slsqp", {}).get("ftol", r["config"]["slsqp"]["ftol"])
        if kw["start"] == "paper":
            assert s3["settings"]["start"] == "paper_design"
            assert s3["x0"] != approx(sl["x0"], rel=0, abs=1e-9)  # really another start
        else:
            assert s3["x0"] == approx(sl["x0"], rel=0, abs=1e-12)
    rows = list(csv.DictReader((tmp_path / "sizing.csv").open()))
    assert [row["method"] for row in rows][:2] == ["ccl_opt", "scipy_slsqp"]
    assert all(row["method"].startswith("scipy_slsqp_secondary:") for row in rows[2:]) and len(rows) == 2 + len(var)
    assert set(mod.CSV_COLUMNS) == set(rows[0])
    ccl_row, sl_row = rows[0], rows[1]
    assert float(ccl_row["compile_s"]) == approx(ck - cw, rel=1e-9)
    assert float(sl_row["compile_s"]) == approx(rc["seconds"], rel=1e-9)
    assert float(sl_row["ratio_warm"]) == approx(float(sl_row["wall_warm_s"]) / float(ccl_row["wall_warm_s"]), rel=1e-9)
    assert float(sl_row["ratio_cold"]) == approx(float(sl_row["wall_cold_s"]) / float(ccl_row["wall_cold_s"]), rel=1e-9)
    out = capsys.readouterr().out
    assert "ccl_opt (IPOPT)" in out and "scipy SLSQP" in out and "SLSQP time / ccl_opt time" in out
    assert "secondary SLSQP" in out and "rhs cold compile" in out
