"""Smoke test of benchmarks/bench_montecarlo.py in its --quick mode (not a timing assertion):
the script runs every mode (serial, local pool and a LocalCluster with 1 and 2 workers),
finds identical rows everywhere, derives its ratios from the times it measured, and
writes its JSON with the revision it ran at."""

import importlib.util
import json
import sys
from pathlib import Path

import pytest

pytest.importorskip("distributed")
SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_montecarlo.py"


def test_bench_montecarlo_quick(tmp_path, capsys):
    spec = importlib.util.spec_from_file_location("_bench_montecarlo", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    try:
        spec.loader.exec_module(mod)
        assert mod.main(["--quick", "--out", str(tmp_path)]) == 0
    finally:
        sys.modules.pop(spec.name, None)
    r = json.loads((tmp_path / "montecarlo.json").read_text())
    assert r["mode"] == "quick" and r["cases"] == 24
    assert set(r["modes"]) == {"serial", "local_pool_1", "local_pool_2", "dask_1", "dask_2", "dask_1_noprofile",
                               "dask_2_noprofile", "per_case_serial", "per_case_local_pool_1",
                               "per_case_local_pool_2"}
    assert all(r["identical_rows"].values())
    # the study path, batched against one simulate() per case, measured in the same run
    for w in (1, 2):
        assert r["study_path_speedup"][f"{w}_workers"] == pytest.approx(
            r["modes"][f"per_case_local_pool_{w}"]["wall_s"] / r["modes"][f"local_pool_{w}"]["wall_s"], rel=1e-12)
    bv = r["batched_vs_per_case"]
    _, largest = bv["largest"]
    assert 0 <= largest <= 1e-6  # rows equal to rounding (energy_rel_error: 1e-12 absolute)
    assert bv["max_rel_diff_per_column"]["n_steps"] == 0.0 and bv["max_rel_diff_per_column"]["dt_s"] <= 1e-10
    modes = r["modes"]
    for name, m in modes.items():
        assert m["wall_s"] > 0 and m["cases_per_s"] == pytest.approx(r["cases"] / m["wall_s"], rel=1e-9), name
    pairs = {"local_pool": (modes["local_pool_1"], modes["local_pool_2"]),
             "dask_cold": (modes["dask_1"], modes["dask_2"]),
             "dask_warm": (modes["dask_1"]["warm"], modes["dask_2"]["warm"]),
             "dask_noprofile_cold": (modes["dask_1_noprofile"], modes["dask_2_noprofile"]),
             "dask_noprofile_warm": (modes["dask_1_noprofile"]["warm"], modes["dask_2_noprofile"]["warm"])}
    assert set(r["scaling"]) == set(pairs)
    for name, (one, two) in pairs.items():
        sc = r["scaling"][name]
        assert sc["speedup_1_to_2"] == pytest.approx(one["wall_s"] / two["wall_s"], rel=1e-12), name
        assert sc["efficiency"] == pytest.approx(sc["speedup_1_to_2"] / 2, rel=1e-12), name
        assert sc["meets_target"] == (sc["efficiency"] >= mod.TARGET_EFFICIENCY), name
    a = r["api"]
    assert set(a["modes"]) == {"simulate_1", "simulate_2", "ensemble_1", "ensemble_2"} and a["samples"] == 24
    assert a["identical_flags"] and 0 <= a["max_rel_diff"] <= 2e-4
    for w in (1, 2):
        assert a[f"ratio_batch_vs_simulate_{w}"] == pytest.approx(
            a["modes"][f"simulate_{w}"]["wall_s"] / a["modes"][f"ensemble_{w}"]["wall_s"], rel=1e-12)
    env = r["environment"]
    assert env["git_revision"] is None or len(env["git_revision"]) == 40
    assert isinstance(env["git_dirty"], (bool, type(None))) and env["cpu_count"] >= 1
    out = capsys.readouterr().out
    assert "cases/s" in out and "efficiency" in out
