"""Smoke test of benchmarks/bench_montecarlo.py in its --quick mode (not a timing assertion):
the script runs every section (the study path, MuJoCo's batched rollout, robust
verification on a local pool and on a LocalCluster), finds the same verification rows on
both backends, derives its ratios from the times it measured in the same run, and writes
its JSON with the revision it ran at."""

import importlib.util
import json
import sys
from pathlib import Path

import pytest

pytest.importorskip("distributed")
SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_montecarlo.py"


@pytest.mark.slow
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
    assert r["mode"] == "quick"
    sp = r["study_path"]
    assert sp["samples"] == 24 and len(sp["this"]["walls_s"]) == 1 and "base" not in sp
    assert sp["this"]["cases_per_s"] == pytest.approx(24 / sp["this"]["median_s"], rel=1e-12)
    mj = r["mujoco"]
    if mj is not None:
        assert mj["dt_s"] > 0 and all(c["latched"] == 24 for c in mj["chunks"].values())
        assert mj["rollout_s"] == min(c["rollout_s"] for c in mj["chunks"].values())
        assert r["study_path_vs_mujoco"] == pytest.approx(mj["rollout_s"] / sp["this"]["median_s"], rel=1e-12)
    rv = r["robust_verification"]
    assert rv["identical_rows"] and rv["samples"] == 128
    assert rv["dask_vs_local"] == pytest.approx(rv["dask"]["median_s"] / rv["local_pool"]["median_s"], rel=1e-12)
    env = r["environment"]
    assert env["git_revision"] is None or len(env["git_revision"]) == 40
    assert env["loadavg_end"] is None or len(env["loadavg_end"]) == 3
    assert "robust verification" in capsys.readouterr().out
