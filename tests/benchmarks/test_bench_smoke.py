"""Smoke test of the benchmark scripts (not a timing assertion): each script's ``main``
runs in its ``--quick`` mode and writes its outputs, so the scripts do not rot.

The scripts live under ``benchmarks/`` (not a package); they are loaded from their file
paths with importlib, without touching sys.path.
"""

import importlib.util
import json
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"


def _load(name: str):
    path = BENCHMARKS / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"_bench_{name}", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # the documented importlib recipe: dataclasses look their module up
    try:
        spec.loader.exec_module(mod)
    except BaseException:
        sys.modules.pop(spec.name, None)
        raise
    return mod


def test_bench_ideal_quick(tmp_path, capsys):
    mod = _load("bench_ideal")
    assert mod.main(["--quick", "--out", str(tmp_path)]) == 0
    r = json.loads((tmp_path / "ideal.json").read_text())
    assert r["mode"] == "quick"
    for k in ("ideal_sync_torques", "ideal_curve_arrays", "numpy_vectorized", "numpy_per_angle"):
        assert r["timings"][k]["median_ms"] > 0
    # the peer computes the same curve (a correctness check, not a timing one)
    assert r["checks"]["numpy_vs_ccl_opt_max_rel_dF"] < 1e-9
    out = capsys.readouterr().out
    assert "target" in out and "ideal_sync_torques" in out


def test_bench_simulation_quick(tmp_path, capsys):
    pytest.importorskip("mujoco")
    pytest.importorskip("scipy")
    mod = _load("bench_simulation")
    assert mod.main(["--quick", "--out", str(tmp_path)]) == 0
    r = json.loads((tmp_path / "simulation.json").read_text())
    assert r["mode"] == "quick"
    names = {row["contender"] for row in r["table"]}
    assert {"own_rk4", "own_rk6", "mujoco_rk4", "scipy_dop853", "simulate_rk4"} <= names
    for row in r["table"]:
        assert row["wall_ms"] > 0 and row["steps"] > 0
    assert r["reference"]["confirm"]["max_rel"] < 1e-3
    assert r["batch"]["rows"] and all(row["designs_per_s"] > 0 for row in r["batch"]["rows"])
    csv_text = (tmp_path / "simulation.csv").read_text()
    assert csv_text.splitlines()[0].startswith("contender,dt_s")
    assert "vs MuJoCo rollout" in capsys.readouterr().out


def test_bench_physics_quick():
    """The physics benchmark's quick mode: the lock model on the paper's n = 6 array; its
    ratio is the ratio of the times it reports, and the full-physics run went through
    every hinge's lock (settled, six contacts) at the default accuracy."""
    rows = _load("bench_physics").main(["--quick"])
    assert [(r["case"], r["latch"]) for r in rows] == [("paper-n6-k1e5", "lock")]
    r = rows[0]
    assert r["ratio"] == pytest.approx(r["physics_s"] / r["today_s"], rel=1e-12)
    assert r["met"] == (r["ratio"] <= 2.0) and r["repeat"] == 1
    assert r["physics_settled"] and r["physics_last_latch_s"] == pytest.approx(r["physics_t_end_s"], rel=1e-12)
    assert r["physics_est_rel_error"] <= 1e-4 and r["physics_energy_rel_error"] <= 1e-6
    assert r["physics_max_latch_impulse_Nms"] > 0
