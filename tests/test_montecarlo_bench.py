"""Smoke test of studies/bench_montecarlo.py in its --quick mode (not a timing assertion):
the script runs every mode (serial, local pool and a LocalCluster with 1 and 2 workers),
finds identical rows everywhere, and writes its JSON."""

import importlib.util
import json
import sys
from pathlib import Path

import pytest

pytest.importorskip("distributed")
SCRIPT = Path(__file__).resolve().parents[1] / "studies" / "bench_montecarlo.py"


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
                               "dask_2_noprofile"}
    assert all(r["identical_rows"].values())
    for name in ("local_pool", "dask_cold", "dask_warm", "dask_noprofile_cold", "dask_noprofile_warm"):
        assert r["scaling"][name]["speedup_1_to_2"] > 0
    out = capsys.readouterr().out
    assert "cases/s" in out and "efficiency" in out
