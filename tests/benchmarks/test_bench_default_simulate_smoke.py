"""Smoke test of benchmarks/bench_default_simulate.py in its --quick mode (not a timing
assertion): it runs, meets its own accuracy criterion on both sides and writes its files."""

import importlib.util
import json
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_default_simulate.py"


@pytest.mark.slow
def test_bench_default_simulate_quick(tmp_path, capsys):
    pytest.importorskip("mujoco")
    spec = importlib.util.spec_from_file_location("_bench_default_simulate", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    try:
        spec.loader.exec_module(mod)
        assert mod.main(["--quick", "--out", str(tmp_path)]) == 0
    finally:
        sys.modules.pop(spec.name, None)
    r = json.loads((tmp_path / "default_simulate.json").read_text())
    assert r["mode"] == "quick" and "git_revision" in r["environment"] and "git_dirty" in r["environment"]
    assert r["simulate"]["meets"] and r["simulate"]["errors"]["max_rel"] <= r["rtol"]
    assert r["mujoco"]["dt_s"] > 0 and r["mujoco"]["errors"]["max_rel"] <= r["rtol"]
    assert r["ratio_vs_mujoco"]["median"] > 0
    assert r["stiff"]["rows"] and r["stiff"]["rows"][0]["rel_diff_t_vs_rigid"] < 1e-3
    assert (tmp_path / "default_simulate.csv").read_text().splitlines()[0].startswith("contender,scheme")
    assert "vs MuJoCo rollout" in capsys.readouterr().out
