"""The run-time estimate ``ccl-opt validate`` prints for size studies: calibrated from
the committed results (the JSON is what its script computes from them), and its range
holds the measured wall of every committed size study it covers. size_unequal_panels and
tolerance_prices_n4 are not among the calibration's sources (independent checks); the two
locked wings are (their lock factors come from them: a check that the estimate reproduces
its own calibration)."""

import importlib.util
import json
from pathlib import Path

import pytest

from ccl_opt.cli import main
from ccl_opt.study.estimate import COSTS_FILE, describe, size_estimate, study_estimate
from ccl_opt.study.schema.loader import load_study

ROOT = Path(__file__).resolve().parents[1]


def _calibration():
    path = ROOT / "benchmarks" / "estimate_calibration.py"
    spec = importlib.util.spec_from_file_location("estimate_calibration", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_costs_are_what_the_script_computes_from_the_committed_results():
    want = json.loads(json.dumps(_calibration().costs()))
    have = json.loads(COSTS_FILE.read_text(encoding="utf-8"))
    assert have.keys() == want.keys()
    for k in ("nominal_s", "robust_core_s", "mc_sample_s"):
        assert have[k] == pytest.approx(want[k], rel=1e-12), k
    for k in ("locks_factor", "robust_locks_factor", "mc_locks_factor"):
        assert have[k] == pytest.approx(want[k], rel=1e-12), k


@pytest.mark.parametrize("name", ["size_locked_wing", "robust_locked_wing", "size_unequal_panels",
                                  "tolerance_prices_n4"])
def test_the_range_holds_the_committed_run(name):
    st = load_study(ROOT / "studies" / f"{name}.yaml")
    wall = json.loads((ROOT / "results" / name / "meta.json").read_text())["wall_time_s"]
    e = study_estimate(st)
    assert e["low_s"] <= wall <= e["high_s"], (name, wall, e, describe(st))


def test_the_estimate_grows_with_the_failure_target_and_halves_with_twice_the_workers():
    import ccl_opt

    arr = ccl_opt.paper_array(4)
    a = size_estimate(arr, robust=True, verification_samples=6279, workers=2)
    b = size_estimate(arr, robust=True, verification_samples=62790, workers=2)
    c = size_estimate(arr, robust=True, verification_samples=6279, workers=4)
    assert b["parts"]["verification Monte Carlo"] == pytest.approx(10 * a["parts"]["verification Monte Carlo"])
    assert c["mid_s"] == pytest.approx(a["mid_s"] / 2)
    assert size_estimate(arr, robust=False, verification_samples=None, workers=2)["mid_s"] < a["mid_s"]


def test_validate_prints_the_estimate_of_a_size_study_only(capsys):
    assert main(["validate", str(ROOT / "studies" / "size_locked_wing.yaml")]) == 0
    out = capsys.readouterr().out
    assert "estimated run time" in out and "with hinge locks" in out and "nominal sizing" in out
    assert main(["validate", str(ROOT / "studies" / "unequal_panels.yaml")]) == 0
    assert "estimated run time" not in capsys.readouterr().out
