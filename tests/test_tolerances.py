"""The one tolerance model (ccl_opt.sizing.tolerances): sampling identical to the montecarlo
study's historical draws, perturbation with pretension loss, Clopper-Pearson bounds and
zero-failure sample counts, validation messages, and a small Monte Carlo of a design."""

import numpy as np
import pandas as pd
import pytest

from ccl_opt.array import paper_array
from ccl_opt.study.schema.loader import validate_study
from ccl_opt.study.execution.runners import mc_factors
from ccl_opt.sizing.tolerances import (Tolerances, clopper_pearson, cp_upper, factor_names, monte_carlo, perturb,
                                sample_factors, samples_needed)

TOL = Tolerances(mass=0.03, inertia=0.05, spring=0.1, cable_stiffness=0.1, pretension=0.1)


def _old_mc_factors(tol, distribution, c, samples, seed, n):
    """The study's sampler as committed before the tolerance model existed (reference)."""
    from scipy.special import ndtr, ndtri

    names = factor_names(n)
    m = n - 1
    u = np.random.default_rng(seed).random((samples, len(names)))
    if distribution == "normal":
        lo, hi = ndtr(-c), ndtr(c)
        z = ndtri(lo + u * (hi - lo))
    else:
        z = 2.0 * u - 1.0
    t = tol
    v = np.array([t["mass"]] * n + [t["inertia"]] * n + [t["spring"]] * n + [t["cable_stiffness"]] * m + [t["pretension"]] * m)
    return pd.DataFrame(1.0 + v * z, columns=names)


@pytest.mark.parametrize("distribution,c", [("normal", 3.0), ("uniform", 3.0), ("normal", 2.0)])
def test_sampling_reproduces_the_study_draws_bit_for_bit(distribution, c):
    t = dict(mass=0.03, inertia=0.05, spring=0.1, cable_stiffness=0.1, pretension=0.1)
    new = sample_factors(Tolerances(**t, distribution=distribution, truncate_sigma=c), 4, 300, 20240601)
    old = _old_mc_factors(t, distribution, c, 300, 20240601, 4)
    pd.testing.assert_frame_equal(new, old, check_exact=True)
    study = validate_study({"name": "mc", "kind": "montecarlo", "array": {"paper": {"n": 4}}, "samples": 300,
                            "seed": 20240601, "distribution": distribution, "truncate_sigma": c,
                            "tolerances": {k: f"{100 * v:g} %" for k, v in t.items()}})
    pd.testing.assert_frame_equal(mc_factors(study, 4), old, check_exact=True)


def test_perturb_applies_factors_and_loss():
    nom = paper_array(3, cable_stiffness_N_per_m=5e3, pretension_N=20.0)
    f = {c: 1.0 for c in factor_names(3)}
    f.update(f_mass_body2=1.1, f_inertia_body3=0.9, f_spring_hinge1=1.2, f_k_ccl2=0.8, f_T0_ccl1=1.05)
    a = perturb(nom, f, pretension_loss=0.2)
    assert a.bodies[1].mass_kg == pytest.approx(1.1 * nom.bodies[1].mass_kg)
    assert a.bodies[2].inertia_kgm2 == pytest.approx(0.9 * nom.bodies[2].inertia_kgm2)
    assert a.hinges[0].stiffness_Nm_per_rad == pytest.approx(1.2 * nom.hinges[0].stiffness_Nm_per_rad)
    assert a.hinges[0].residual_torque_Nm == pytest.approx(1.2 * nom.hinges[0].residual_torque_Nm)
    assert a.ccls[1].stiffness_N_per_m == pytest.approx(0.8 * 5e3)
    assert a.ccls[0].pretension_N == pytest.approx(20.0 * 1.05 * 0.8)
    assert a.ccls[1].pretension_N == pytest.approx(20.0 * 0.8)
    assert perturb(nom, f).ccls[0].pretension_N == 20.0 * 1.05


def test_clopper_pearson_and_samples_needed():
    assert cp_upper(0, 1110) <= 0.0027 < cp_upper(0, 1100)
    assert samples_needed(0.0027) == 1109
    assert cp_upper(0, 1109) <= 0.0027 < cp_upper(0, 1108)
    assert cp_upper(0, 59) <= 0.05 < cp_upper(0, 58)  # the classic "59 samples" rule
    # the one-sided 95 % bound is the upper end of the two-sided 90 % interval
    assert cp_upper(3, 200) == pytest.approx(clopper_pearson(3, 200, 0.90)[1], rel=1e-12)
    lo, hi = clopper_pearson(0, 1000)
    assert lo == 0 and hi == pytest.approx(1 - 0.025 ** (1 / 1000), rel=1e-9)


@pytest.mark.parametrize("kw,msg", [
    (dict(mass=0.4), "tolerances.mass = 0.4: expected tolerance * 3 < 1"),
    (dict(pretension=1.2, distribution="uniform"), "tolerances.pretension = 1.2: expected tolerance * 1 < 1"),
    (dict(spring=-0.1), "tolerances.spring = -0.1: expected a finite fraction >= 0"),
    (dict(distribution="lognormal"), "tolerances.distribution = 'lognormal'"),
    (dict(truncate_sigma=0), "tolerances.truncate_sigma = 0: expected 0 < value <= 10"),
])
def test_bad_tolerances(kw, msg):
    with pytest.raises(ValueError, match=msg.replace("(", r"\(").replace("*", r"\*")):
        Tolerances(**kw)


def test_bad_inputs_of_helpers():
    with pytest.raises(ValueError, match="pretension_loss' = 1.0; expected 0 <= value < 1"):
        perturb(paper_array(3), {c: 1.0 for c in factor_names(3)}, pretension_loss=1.0)
    with pytest.raises(ValueError, match="max_failure_probability' = 0; expected 0 < value < 1"):
        samples_needed(0)


def test_monte_carlo_rows_and_probabilities():
    """A design with huge pretension never goes slack; with its T0 below max|dF| every
    sample does; the installed pretension includes the loss; the failure flags are the
    same under the tension-only and the linear cable law."""
    arr = paper_array(3, cable_stiffness_N_per_m=2e4, pretension_N=200.0)
    mc = monte_carlo(arr, TOL, 12, 5, 2.5, pretension_loss=0.25)
    s = mc.samples
    assert list(s.columns[1:14]) == factor_names(3)
    assert np.allclose(s["T0_installed_ccl1_N"], 200.0 * s["f_T0_ccl1"] * 0.75)
    assert mc.probabilities["P_slack"]["count"] == 0 and mc.probabilities["P_slack"]["upper95"] == cp_upper(0, 12)
    low = arr.with_ccls(pretension_N=1.0)
    mc2 = monte_carlo(low, TOL, 12, 5, 2.5)
    assert mc2.probabilities["P_slack"]["count"] == 12 and mc2.probabilities["P_any"]["p"] == 1.0
    # on the linear law the dynamics do not depend on T0; the tension-only law's differ once slack
    lin = monte_carlo(low, TOL, 12, 5, 2.5, cable_law="linear")
    assert np.allclose(mc.samples["max_abs_dF_ccl2_N"], lin.samples["max_abs_dF_ccl2_N"], rtol=1e-9)
    assert not np.allclose(lin.samples["max_abs_dF_ccl2_N"], mc2.samples["max_abs_dF_ccl2_N"], rtol=1e-3)
    # the failure flags do not depend on the law (slack at the same first crossing): at a
    # pretension where some samples go slack and others do not, and where the dynamics
    # after the first slack differ between the laws
    mid = arr.with_ccls(pretension_N=19.0)
    t_mid = monte_carlo(mid, TOL, 12, 5, 2.5).samples
    l_mid = monte_carlo(mid, TOL, 12, 5, 2.5, cable_law="linear").samples
    assert 0 < t_mid["slack"].sum() < 12 and 0 < t_mid["any_failure"].sum() < 12
    assert not np.allclose(t_mid["max_abs_dF_ccl2_N"], l_mid["max_abs_dF_ccl2_N"], rtol=1e-3)
    for c in ("slack_ccl1", "slack_ccl2", "slack", "any_failure"):
        assert (t_mid[c] == l_mid[c]).all(), c
    taut = ~t_mid["slack"]  # no slack: the same motion, so the same async flags
    assert (t_mid.loc[taut, "async"] == l_mid.loc[taut, "async"]).all()
    # a map callable gives the same rows
    mc3 = monte_carlo(low, TOL, 12, 5, 2.5, map=map)
    pd.testing.assert_frame_equal(mc2.samples, mc3.samples)
