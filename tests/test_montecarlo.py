"""Monte Carlo: seeded factors (deterministic, the same sample i for any sample count,
truncated as documented), their application to the array, statistics and exact
binomial intervals, a zero-tolerance study reproducing the nominal design, identical
rows whatever the number of local workers, and the written files."""

import json

import numpy as np
import pandas as pd
import pytest

def builds_per_process(n: int) -> int:
    """Compiled Functions a fresh process builds for flexible simulations of n bodies
    (model, step function, chunked steppers, outputs ...: whatever the simulator and the
    ensemble engine of the Monte Carlos, ccl_opt.simulation.ensemble, need), measured in a subprocess.
    A worker that runs many cases must build no more."""
    import subprocess
    import sys

    code = ("import ccl_opt; from ccl_opt.executor import cache_builds; "
            f"a = ccl_opt.paper_array({n}, cable_stiffness_N_per_m=3e4, pretension_N=1.0); "
            "ccl_opt.simulate(a); ccl_opt.simulate(a.with_ccls(pretension_N=500.0)); "
            "from ccl_opt.simulation.ensemble import simulate_rows; simulate_rows([a.with_ccls(pretension_N=500.0)] * 2); "
            "print(cache_builds())")
    return int(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                              cwd=str(__import__("pathlib").Path(__file__).resolve().parents[1])).stdout.split()[-1])

from ccl_opt import study as studies
from ccl_opt.array import paper_array
from ccl_opt.study.schema.loader import validate_study
from ccl_opt.study.execution.runners import clopper_pearson, factor_names, mc_factors, mc_plan, mc_statistics, perturb

TOL = {"mass": "3 %", "inertia": "5 %", "spring": "10 %", "cable_stiffness": "10 %", "pretension": "10 %"}


def mc(samples=20, tol=TOL, **kw):
    d = {"name": "mc", "kind": "montecarlo",
         "array": {"paper": {"n": 3}, "cable": {"stiffness": {"eq50": "2.5 deg"}, "pretension": "ideal"}},
         "samples": samples, "seed": 7, "tolerances": tol, "history_rows": 100, **kw}
    return validate_study(d)


def test_factors_are_seeded_and_prefix_stable():
    a = mc_factors(mc(50), 3)
    b = mc_factors(mc(50), 3)
    c = mc_factors(mc(200), 3)
    assert list(a.columns) == factor_names(3) == (
        ["f_mass_body1", "f_mass_body2", "f_mass_body3", "f_inertia_body1", "f_inertia_body2", "f_inertia_body3",
         "f_spring_hinge1", "f_spring_hinge2", "f_spring_hinge3", "f_k_ccl1", "f_k_ccl2", "f_T0_ccl1", "f_T0_ccl2"])
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    pd.testing.assert_frame_equal(a, c.iloc[:50], check_exact=True)
    other = mc_factors(validate_study({**mc(50).model_dump(mode="json"), "seed": 8}), 3)
    assert not np.allclose(a.to_numpy(), other.to_numpy())


def test_factor_distributions():
    f = mc_factors(mc(20000, tol={"mass": "10 %", "spring": 0.2}), 3)
    z = (f.f_mass_body2 - 1) / 0.1
    assert abs(z.mean()) < 0.03 and z.std() == pytest.approx(0.9866, abs=0.02)  # N(0,1) truncated at 3: sd 0.9866
    assert z.abs().max() <= 3.0
    assert ((f.f_spring_hinge1 - 1) / 0.2).abs().max() <= 3.0
    assert (f.f_k_ccl1 == 1.0).all()  # tolerance 0: nominal
    u = mc_factors(mc(5000, tol={"pretension": "10 %"}, distribution="uniform"), 3)
    assert u.f_T0_ccl2.min() >= 0.9 and u.f_T0_ccl2.max() <= 1.1 and u.f_T0_ccl2.std() == pytest.approx(0.1 / 3**0.5, rel=0.05)


def test_perturb_applies_each_factor():
    nom = paper_array(3)
    f = {c: 1.0 for c in factor_names(3)}
    f.update(f_mass_body2=1.1, f_inertia_body3=0.9, f_spring_hinge1=1.2, f_k_ccl2=0.8, f_T0_ccl1=1.05)
    arr = perturb(nom, f)
    assert arr.bodies[1].mass_kg == pytest.approx(nom.bodies[1].mass_kg * 1.1)
    assert arr.bodies[1].inertia_kgm2 == nom.bodies[1].inertia_kgm2
    assert arr.bodies[2].inertia_kgm2 == pytest.approx(nom.bodies[2].inertia_kgm2 * 0.9)
    h, h0 = arr.hinges[0], nom.hinges[0]
    assert h.stiffness_Nm_per_rad == pytest.approx(1.2 * h0.stiffness_Nm_per_rad)
    assert h.residual_torque_Nm == pytest.approx(1.2 * h0.residual_torque_Nm) and h.stowed_angle_rad == h0.stowed_angle_rad
    assert arr.ccls[1].stiffness_N_per_m == pytest.approx(0.8 * nom.ccls[1].stiffness_N_per_m)
    assert arr.ccls[0].pretension_N == pytest.approx(1.05 * nom.ccls[0].pretension_N)
    assert arr.ccls[0].radius_a_m == nom.ccls[0].radius_a_m


def test_nominal_is_resolved_once_then_perturbed():
    plan = mc_plan(mc(5))
    nom = plan["nominal"]
    assert "Eq. 50" in plan["notes"]["stiffness"]
    assert plan["tasks"][0].arg["array"] == nom
    a1 = plan["tasks"][1].arg["array"]
    assert a1 == perturb(nom, plan["factors"].iloc[0].to_dict())


def test_clopper_pearson():
    lo, hi = clopper_pearson(0, 1000)
    assert lo == 0.0 and hi == pytest.approx(1 - 0.025 ** (1 / 1000), rel=1e-9)  # 0.00368
    lo, hi = clopper_pearson(1000, 1000)
    assert hi == 1.0 and lo == pytest.approx(0.025 ** (1 / 1000), rel=1e-9)
    lo, hi = clopper_pearson(50, 100)
    assert lo == pytest.approx(0.3983, abs=1e-4) and hi == pytest.approx(0.6017, abs=1e-4)


def test_statistics_and_probabilities():
    df = pd.DataFrame({"slack": [True, False, False, False], "async_broken": [False, True, False, False],
                       "latched": [True, True, True, False], "max_tension_N": [1.0, 2.0, 3.0, 4.0],
                       "error": ["", "", "", ""]})
    stats, probs, flat = mc_statistics(df, has_load=False)
    p = probs.set_index("event").probability
    assert p["slack"] == 0.25 and p["async_broken"] == 0.25 and p["not_latched"] == 0.25 and p["any_failure"] == 0.75
    s = stats.set_index("metric").loc["max_tension_N"]
    assert s["mean"] == 2.5 and s["p50"] == 2.5 and s["max"] == 4.0
    assert flat["p_slack"] == 0.25 and flat["max_tension_N_mean"] == 2.5


def test_zero_tolerance_reproduces_the_nominal(tmp_path):
    out = studies.execute(mc(4, tol={}), tmp_path / "z", workers=1)
    s = pd.read_csv(out.path / "summary.csv")
    nom = pd.read_csv(out.path / "nominal.csv").iloc[0]
    for col in ("max_abs_dF_N", "max_abs_async_deg", "t_deploy_s", "max_tension_N"):
        assert (s[col] == nom[col]).all()


def test_run_files_and_identity_across_workers(tmp_path):
    one = studies.execute(mc(24), tmp_path / "one", workers=1)
    two = studies.execute(mc(24), tmp_path / "two", workers=2)
    a, b = pd.read_csv(one.path / "summary.csv"), pd.read_csv(two.path / "summary.csv")
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    assert len(a) == 24 and list(a["sample"]) == list(range(1, 25))
    for f in ("nominal.csv", "statistics.csv", "probabilities.csv", "nominal_history.csv", "worst.csv",
              "worst_history.csv", "histograms.png", "nominal_history.png", "worst_history.png", "array.resolved.yaml"):
        assert (one.path / f).is_file(), f
    probs = pd.read_csv(one.path / "probabilities.csv").set_index("event")
    assert probs.loc["slack", "count"] == int(a.slack.sum())
    assert probs.loc["async_broken", "count"] == int((a.max_abs_async_deg > 2.5).sum())
    meta = json.loads((two.path / "meta.json").read_text())
    assert meta["execution"]["backend"] == "process-pool" and meta["execution"]["workers"] == 2
    assert meta["sampling"]["seed"] == 7 and meta["summary"]["samples"] == 24
    # every worker process built the compiled Functions once, as many as one simulation needs
    assert all(p["builds"] <= builds_per_process(3) for p in meta["execution"]["processes"])
    w = pd.read_csv(one.path / "worst.csv").iloc[0]
    assert w.max_abs_async_deg == pytest.approx(a.max_abs_async_deg.iloc[int(w["sample"]) - 1], rel=1e-12)


def test_failure_probability_criterion(tmp_path):
    out = studies.execute(mc(10, max_failure_probability=0.0, max_async="0.01 deg", history_rows=0), tmp_path / "f",
                          workers=1)
    assert not out.passed and "probability of a failure 1" in out.failures[0]
