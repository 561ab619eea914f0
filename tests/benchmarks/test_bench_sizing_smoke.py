"""Smoke test of benchmarks/bench_sizing.py (not a timing assertion): its ``--quick`` mode
(n = 2) runs end to end, prints its table and targets and writes JSON and CSV with the
expected keys; every peer is the one it claims (the baseline revision imported from its own
checkout, the SLSQP on the compiled rhs from the local solve's start, compile times
measured); every ratio is the quotient of the times the file reports; and the target
verdicts are computed from the measured values (checked on made-up values too).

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
    assert {"environment", "config", "cases", "quality", "targets", "total_wall_s", "baseline"} <= set(r)
    (case,) = r["cases"]
    assert case["n"] == 2
    # HEAD's default: cold compiled into its own, empty cache; warm found it filled
    hd = case["head_default"]
    cold, warm = hd["cold"], hd["warm"]
    for c in (cold, warm):
        assert {"wall_s", "import_s", "status", "success", "sum_T0_N", "table", "verify_default_step", "verifies"} <= set(c)
    assert cold["cache_was_empty"] is True and cold["cache_files"] > 0 and warm["cache_was_empty"] is False
    # the baseline revision: its own checkout, not HEAD's code
    bl = case["baseline_default"]
    assert r["baseline"]["revision"].startswith(mod.BASELINE_REVISION) and bl["revision"] == r["baseline"]["revision"]
    assert Path(bl["warm"]["ccl_opt_file"]).parents[1] != Path(warm["ccl_opt_file"]).parents[1]
    # HEAD's local solve: measured from the given start, or skipped with a note naming the interface
    loc = case["head_local"]
    assert loc["start"] == mod.paper_start_rows(2)
    if "note" in loc:
        assert "search='local'" in loc["note"] and "unsupported" in loc["warm"]
    else:
        assert loc["warm"]["wall_s"] > 0 and loc["start_recorded_equals_given"] is True
    # the fair SLSQP: compiled rhs, from that start, its compile time measured and added for its cold time
    sl = case["slsqp_local"]
    assert sl["rhs_is_compiled"] is True and sl["budget_s"] == 5.0
    rc = sl["rhs_cold_compile"]
    assert rc["compiled"] is True and rc["seconds"] > 0
    assert sl["wall_cold_s"] == approx(sl["wall_s"] + rc["seconds"], rel=1e-12)
    assert sl["start"].startswith("paper_design")
    m = len(loc["start"])
    assert [sl["k_ref_N_per_m"] * 10 ** v for v in sl["x0"][:m]] == approx([s["k_N_per_m"] for s in loc["start"]])
    assert [sl["T_ref_N"] * v for v in sl["x0"][m:2 * m]] == approx([s["T0_N"] for s in loc["start"]])
    assert sl["x0"][2 * m:] == approx([s["pulley_scale"] for s in loc["start"]])
    assert sl["table"][0]["k_N_per_m"] > 0 and "ok" in sl["verify_default_step"]
    ms, bb = case["slsqp_multistart"], case["blackbox"]
    assert ms["points"] == 2 and len(ms["runs"]) == 2 and bb["points"] == 64 and len(bb["polished"]) == 2
    assert bb["simulate_cold_compile"]["seconds"] > 0
    # every ratio is the quotient of the reported times
    ra = case["ratios"]
    assert ra["blackbox"]["warm"] == approx(bb["wall_s"] / warm["wall_s"], rel=1e-12)
    assert ra["blackbox"]["cold"] == approx((bb["wall_s"] + bb["simulate_cold_compile"]["seconds"]) / cold["wall_s"], rel=1e-12)
    assert ra["slsqp_multistart"]["warm"] == approx(ms["wall_s"] / warm["wall_s"], rel=1e-12)
    assert ra["slsqp_multistart"]["cold"] == approx((ms["wall_s"] + rc["seconds"]) / cold["wall_s"], rel=1e-12)
    assert ra["baseline_default"]["warm"] == approx(bl["warm"]["wall_s"] / warm["wall_s"], rel=1e-12)
    assert ra["baseline_default"]["cold"] is None  # quick: no cold baseline run
    # the quick run measures no target, and says why
    assert [t["name"] for t in r["targets"]] == ["quality", "local speed", "global speed"]
    assert all(t["pass"] is None and t["reason"] for t in r["targets"])
    rows = list(csv.DictReader((tmp_path / "sizing.csv").open()))
    assert [row["method"] for row in rows] == ["head_default", "head_local", "baseline_default", "slsqp_same_start",
                                               "slsqp_multistart", "blackbox"]
    assert set(mod.CSV_COLUMNS) == set(rows[0])
    assert float(rows[0]["compile_s"]) == approx(cold["wall_s"] - warm["wall_s"], rel=1e-9)
    assert float(rows[5]["ratio_warm"]) == approx(float(rows[5]["wall_warm_s"]) / float(rows[0]["wall_warm_s"]), rel=1e-9)
    env = r["environment"]
    for k in ("git_revision", "git_dirty", "cpu_count", "loadavg_start", "loadavg_end"):
        assert env.get(k) is not None, k
    out = capsys.readouterr().out
    assert "Headline" in out and "Targets (computed from this run)" in out and "NOT MEASURED" in out


def test_quality_verdict_is_computed():
    mod = _load()
    cands = {"references:multistart": 7.59, "references:blackbox": 8.93, "this run:blackbox": 8.93}
    v = mod.quality_verdict(7.62, True, cands)
    assert v["best_of_three"] == {"source": "references:multistart", "sum_T0_N": 7.59}
    assert v["target_sum_T0_N"] == approx(1.005 * 7.59) and v["pass"] is True
    assert mod.quality_verdict(7.63, True, cands)["pass"] is False  # above 1.005 x 7.59 = 7.628
    assert mod.quality_verdict(7.0, False, cands)["pass"] is False  # an unverified design never passes
    assert mod.quality_verdict(7.0, True, {})["pass"] is None  # no reference: not measured
    assert mod.quality_verdict(None, None, cands)["pass"] is None


def _case(n, local_ratio, baseline_cold_ratio, note=None):
    return {"n": n, "head_local": {"note": note},
            "ratios": {"slsqp_local_over_head_local_warm": local_ratio, "slsqp_local_is_lower_bound": False,
                       "baseline_default": {"cold": baseline_cold_ratio, "warm": None}},
            "baseline_default": {}}


def test_targets_follow_the_measured_values():
    mod = _load()
    q = [{"n": 3, "pulley": "free", "pass": True, "references_complete": True},
         {"n": 3, "pulley": "fixed", "pass": True, "references_complete": True}]
    r = {"mode": "full", "quality": q, "cases": [_case(3, 3.2, 0.9), _case(6, 3.1, 1.05)]}
    t = {x["name"]: x for x in mod.targets(r)}
    assert t["quality"]["pass"] is True and t["local speed"]["pass"] is True and t["global speed"]["pass"] is True
    r["cases"][1] = _case(6, 2.9, 0.99)
    q[1]["pass"] = False
    t = {x["name"]: x for x in mod.targets(r)}
    assert t["quality"]["pass"] is False and t["local speed"]["pass"] is False and t["global speed"]["pass"] is False
    # a local solve HEAD cannot make is not measured, never passed
    r["cases"] = [_case(3, None, None, note="no search='local'"), _case(6, None, None, note="no search='local'")]
    t = {x["name"]: x for x in mod.targets(r)}
    assert t["local speed"]["pass"] is None and "search='local'" in t["local speed"]["reason"]
    assert t["global speed"]["pass"] is None
    q[0]["pass"] = None
    assert {x["name"]: x for x in mod.targets(r)}["quality"]["pass"] is None


def test_recorded_starts_are_read_in_their_order():
    mod = _load()
    rows = [dict(start=s, ccl=c, k_N_per_m=1e3 * (s + 1) + c, T0_N=1.0 + c, pulley_scale=2.0)
            for s in (10, 2) for c in (2, 1)]
    got = mod.global_starts({"stats": {"starts": rows}})
    assert [[r["k_N_per_m"] for r in st] for st in got] == [[11001.0, 11002.0], [3001.0, 3002.0]]
    assert mod.global_starts({"stats": {}}) is None
    assert mod.global_starts({"stats": {"starts": [{"k_N_per_m": 1.0}]}}) is None  # columns missing
    assert mod.global_starts({"error": "exit 1"}) is None
    start = [{"k_N_per_m": 2e3, "T0_N": 3.0, "pulley_scale": 1.5, "ccl": 1}]
    assert mod.start_rows(start) == [{"k_N_per_m": 2e3, "T0_N": 3.0, "pulley_scale": 1.5}]
