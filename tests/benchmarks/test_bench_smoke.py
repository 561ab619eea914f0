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


@pytest.mark.slow
def test_bench_simulation_quick(tmp_path, capsys):
    pytest.importorskip("mujoco")
    pytest.importorskip("scipy")
    from pytest import approx

    mod = _load("bench_simulation")
    assert mod.main(["--quick", "--out", str(tmp_path)]) == 0
    r = json.loads((tmp_path / "simulation.json").read_text())
    assert r["mode"] == "quick"
    rows = {row["contender"]: row for row in r["table"]}
    assert {"simulate_default", "own_rk4", "own_rk6", "mujoco_rk4", "scipy_dop853", "simulate_rk4",
            "scipy_dop853@rtol1e-9"} <= set(rows)
    for row in r["table"]:
        assert row["wall_ms"] > 0 and row["steps"] > 0 and row["role"]
    assert r["reference"]["confirm"]["max_rel"] < 1e-3
    # provenance
    env = r["environment"]
    for k in ("git_revision", "git_dirty", "cpu_count", "loadavg_start", "loadavg_end"):
        assert env.get(k) is not None, k
    # the scipy rtol chosen meets the criterion, and so does every tighter rung (monotone rule)
    for name in ("scipy_dop853", "scipy_dop853_dense"):
        lad = r["ladders"][name]
        chosen = lad["rtol_chosen"]
        assert chosen is not None, name
        tighter = [g for g in lad["rungs"] if g["rtol"] <= chosen * (1 + 1e-12)]
        assert tighter and all(g["pass"] and g["max_rel"] <= mod.REL_TOL for g in tighter)
        looser = [g for g in lad["rungs"] if g["rtol"] > chosen * (1 + 1e-12)]
        assert not looser or not looser[0]["pass"]  # the rung after the chosen one failed (or none was tried)
        row = rows[name]
        assert row["rtol"] == approx(chosen, rel=1e-12) and row["meets_0p1pct"]
        assert max(row["max_dF_err_pct"], row["t_deploy_err_pct"]) <= 100 * mod.REL_TOL
    # the headline ratios are the library call's: quotients of the reported median walls
    h = r["ratios"]["headline"]
    sim = rows["simulate_default"]
    assert h["ccl_opt"] == "simulate_default" and sim["meets_0p1pct"]
    assert h["vs_mujoco_rollout"] == approx(rows["mujoco_rk4"]["wall_ms"] / sim["wall_ms"], rel=1e-12)
    sp = rows[h["scipy_contender"]]
    assert h["scipy_rtol"] == approx(sp["rtol"], rel=1e-12)
    assert sp["wall_ms"] == min(rows[n]["wall_ms"] for n in ("scipy_dop853", "scipy_dop853_dense")
                                if rows[n]["meets_0p1pct"])
    assert h["vs_scipy"] == approx(sp["wall_ms"] / sim["wall_ms"], rel=1e-12)
    assert h["met_vs_scipy"] == (h["vs_scipy"] >= h["target_vs_scipy"])
    assert h["met_vs_mujoco"] == (h["vs_mujoco_rollout"] >= h["target_vs_mujoco"])
    # compile time beside the headline times (cold, fresh process), and the one-cold-call ratio from them
    assert sim["compile_s"] > 0 and sp["compile_s"] > 0 and rows["mujoco_rk4"]["compile_s"] > 0
    assert h["vs_scipy_cold_one_call"] == approx(
        (sp["wall_ms"] / 1e3 + sp["compile_s"]) / (sim["wall_ms"] / 1e3 + sim["compile_s"]), rel=1e-12)
    tu = r["ratios"]["tuned_lean_loop"]
    assert tu["ccl_opt"] == r["own_best"] and tu["ccl_opt"].startswith("own_") and "tuned" in tu["label"]
    assert tu["vs_mujoco_rollout"] == approx(rows["mujoco_rk4"]["wall_ms"] / rows[tu["ccl_opt"]]["wall_ms"], rel=1e-12)
    assert r["batch"]["rows"] and all(row["designs_per_s"] > 0 for row in r["batch"]["rows"])
    csv_text = (tmp_path / "simulation.csv").read_text()
    assert csv_text.splitlines()[0].startswith("contender,role,dt_s,rtol")
    out = capsys.readouterr().out
    assert "HEADLINE" in out and "vs MuJoCo rollout" in out and "tuned" in out


@pytest.mark.slow  # a benchmark's run (15 s, cold)
def test_bench_physics_quick():
    """The physics benchmark's quick mode: the lock model on the paper's n = 6 array against
    the default call; its ratio is the ratio of the times it reports, and the
    full-physics run went through every hinge's lock (settled, six contacts) at the
    default accuracy."""
    rows = _load("bench_physics").main(["--quick"])
    assert [(r["case"], r["latch"]) for r in rows] == [("paper-n6-k1e5", "lock")]
    r = rows[0]
    assert r["ratio"] == pytest.approx(r["physics_s"] / r["default_s"], rel=1e-12)
    assert r["met"] == (r["ratio"] <= 2.0) and r["repeat"] == 1
    assert r["physics_settled"] and r["physics_last_latch_s"] == pytest.approx(r["physics_t_end_s"], rel=1e-12)
    assert r["physics_est_rel_error"] <= 1e-4 and r["physics_energy_rel_error"] <= 1e-6
    assert r["physics_max_latch_impulse_Nms"] > 0
