"""Robust sizing by scenario refinement and the multi-start (ccl_opt.sizing.robust): bad inputs,
tolerances=None unchanged, the scenario map reproduces the nominal trajectory, the
Jacobian of the scenario constraint rows against finite differences, a small robust n = 3
design meeting its target on an independent Monte Carlo, and the multi-start against a
dense stiffness grid (slow)."""

import casadi as ca
import numpy as np
import pytest
from scipy.stats import binom

import ccl_opt
from ccl_opt.sizing.robust import _Robust
from ccl_opt.simulation import simulate
from ccl_opt.sizing import size_ccl
from ccl_opt.sizing.nlp import SizingOptions, _Problem, _refs, _warm_start
from ccl_opt.sizing.tolerances import (Tolerances, clopper_pearson, cp_upper, factor_names, sample_factors,
                                       samples_for_failures)

TOL = Tolerances(mass=0.03, inertia=0.05, spring=0.1, cable_stiffness=0.1, pretension=0.1)


@pytest.mark.parametrize("kw,msg", [
    (dict(max_failure_probability=0.0), "max_failure_probability' = 0.0; expected 0 < value < 1"),
    (dict(max_failure_probability=1.0), "max_failure_probability' = 1.0; expected 0 < value < 1"),
    (dict(pretension_loss=1.0), "pretension_loss' = 1.0; expected 0 <= value < 1"),
    (dict(pretension_loss=-0.1), "pretension_loss' = -0.1; expected 0 <= value < 1"),
    (dict(verification_samples=500), "verification_samples' = 500; expected an integer >= 1109"),
    (dict(verification_seed=3, scenario_seed=3), "verification_seed' = 3 is one of the seeds used during the solve"),
    (dict(tolerances="3 %"), "tolerances' = '3 %'; expected a ccl_opt.sizing.tolerances.Tolerances"),
])
def test_bad_robust_inputs(kw, msg):
    arr = ccl_opt.paper_array(3)
    with pytest.raises(ValueError, match=msg):
        size_ccl(arr, **{"tolerances": TOL, **kw})


def test_tolerance_out_of_range_is_named():
    with pytest.raises(ValueError, match=r"tolerances.cable_stiffness = 0.5: expected tolerance \* 3 < 1"):
        Tolerances(cable_stiffness=0.5)


def test_tolerances_none_is_the_nominal_design():
    arr = ccl_opt.paper_array(3)
    a = size_ccl(arr, pulley="fixed")
    b = size_ccl(arr, pulley="fixed", tolerances=None)
    assert a.robustness is None and b.robustness is None and a.local_optima is None
    np.testing.assert_array_equal(a.table[["k_N_per_m", "T0_N"]].to_numpy(), b.table[["k_N_per_m", "T0_N"]].to_numpy())
    # a robust-only option without tolerances is an error, not silently ignored
    with pytest.raises(ValueError, match=r"'pretension_loss'.*need 'tolerances'"):
        size_ccl(arr, pulley="fixed", tolerances=None, pretension_loss=0.3)


def _robust_problem(n=3, scenarios=3, **kw):
    arr = ccl_opt.paper_array(n)
    opt = SizingOptions(**kw)
    refs, _, ws = _refs(arr, opt)
    prob = _Problem(arr, opt, 300, dict(refs))
    z0 = _warm_start(prob, ws, opt)
    f = sample_factors(TOL, n, scenarios, 11).to_dict("records")
    rob = _Robust(prob, f, loss=0.1, margin=0.05)
    w0 = np.r_[z0, np.linspace(0.97, 1.03, scenarios)]
    return prob, rob, z0, w0, f


def test_scenario_map_reproduces_the_nominal_and_the_perturbed_array():
    """Scenario 0 is the nominal trajectory; scenario j equals the nominal problem built on
    the perturbed array with k_i f_k,ij (its own T_f)."""
    prob, rob, z0, w0, f = _robust_problem(pulley="fixed")
    np.testing.assert_allclose(rob.evaluate(w0, 0)["dF"], prob.evaluate_all(z0)["dF"], rtol=1e-12, atol=1e-12)
    from ccl_opt.sizing.tolerances import perturb

    j = 2
    pa = perturb(prob.array, f[j - 1])
    p2 = _Problem(pa, prob.opt, prob.N, dict(prob.refs))
    z2 = z0.copy()
    for i, jk in enumerate(prob.index["k"]):
        z2[jk] += np.log10(f[j - 1][f"f_k_ccl{i + 1}"])
    z2[prob.index["Tf"]] = w0[rob.nz + j - 1]
    np.testing.assert_allclose(rob.evaluate(w0, j)["async"], p2.evaluate_all(z2)["async"], rtol=1e-9, atol=1e-12)


def test_scenario_constraint_jacobian_matches_finite_differences():
    """Every row of the scenario NLP (per scenario: latch, sync, slack+-, load+-, with the
    installed pretension T0 f_T0 (1 - loss)): CasADi's Jacobian against central differences."""
    prob, rob, z0, w0, _ = _robust_problem(allowable_load_N=500.0)
    subsets = [np.arange(5, 301, 9)] * rob.S
    ws = ca.MX.sym("w", rob.nw)
    g, lbg, ubg, lay, f = rob.constraints(ws, subsets)
    gf = ca.Function("g", [ws], [g])
    J = np.array(ca.Function("J", [ws], [ca.jacobian(g, ws)])(w0))
    assert J.shape == (rob.S * (1 + 5 * 2 * len(subsets[0])), rob.nw) == (lbg.size, rob.nw)
    w1 = w0 + 0.01
    J = np.array(ca.Function("J", [ws], [ca.jacobian(g, ws)])(w1))
    for j in range(rob.nw):
        h = 1e-6
        e = np.zeros(rob.nw); e[j] = h
        fd = (np.array(gf(w1 + e)) - np.array(gf(w1 - e))).ravel() / (2 * h)
        scale = max(np.max(np.abs(fd)), 1e-8)
        assert np.max(np.abs(J[:, j] - fd)) / scale < 1e-6, j
    # the slack rows use the installed pretension: at dF = 0 they read -shrink T0 f_T0 (1-loss)/Tref
    T0 = rob.T0(w1)
    shrink, _ = rob._limits()
    L = lay[1]
    row0 = L["start"] + 1 + L["block"]  # first slack+ row of scenario 1, CCL-1
    gv = np.array(gf(w1)).ravel()
    ev = rob.evaluate(w1, 1)
    dF = ev["dF"][0, subsets[1][0] - 1]
    assert gv[row0] == pytest.approx((dF - shrink * T0[0] * rob.cT[1][0]) / prob.ref[1], rel=1e-9)
    assert rob.cT[1][0] == pytest.approx(rob.fT[1][0] * 0.9)


def test_robust_n3_meets_its_target_on_an_independent_monte_carlo():
    """n = 3, p_max = 5 %: the nominal design fails nearly every sample; the robust one
    passes the verification MC (seed never used in the solve; by default enough samples
    to accept up to 10 failures at the target, 336 at 5 %)."""
    arr = ccl_opt.paper_array(3)
    d = size_ccl(arr, tolerances=TOL, max_failure_probability=0.05, scenario_seed=4, search_margin=0.05, scenario_samples=200,
                 verification_seed=99, pretension_samples=400)
    r = d.robustness
    nv = samples_for_failures(0.05, 10)
    assert r["samples"] == nv and r["seed"] == 99 and r["allowed_failures"] >= 10
    assert r["P_any"]["upper95"] == cp_upper(r["P_any"]["count"], nv) <= 0.05
    # independently of cp_upper: at the bound, P(at most count failures) is 1 - level
    assert binom.cdf(r["P_any"]["count"], nv, r["P_any"]["upper95"]) == pytest.approx(0.05, rel=1e-9)
    assert r["accepted"] and d.success and r["n_scenarios"] >= 1
    assert r["round_history"].search_failures.iloc[0] > 50  # the nominal design fails on the search MC
    assert d.table.T0_N.sum() > r["nominal_sum_T0_N"]
    assert set(r["timing"]["shares"]) == {"nominal", "solve", "scenario_mc", "pretension_mc", "final_mc", "other"}
    # the verification rows are the independent seed's samples
    fac = sample_factors(TOL, 3, nv, 99)
    np.testing.assert_array_equal(r["verification_mc"][factor_names(3)].to_numpy(), fac.to_numpy())


@pytest.mark.parametrize("level", [0.95, 0.90])
def test_cp_upper_is_the_binomial_bound(level):
    """The one-sided Clopper-Pearson bound, checked against the binomial distribution
    itself (not against cp_upper): P(X <= k | n, p_upper) = 1 - level, for several k and n;
    the two-sided interval's ends likewise leave (1 - level) / 2 in each tail."""
    for n in (12, 59, 336, 1110, 6279):
        for k in (0, 1, 2, 8, 11):
            if k >= n:
                continue
            u = cp_upper(k, n, level)
            assert 0.0 < u < 1.0 and u > k / n
            assert binom.cdf(k, n, u) == pytest.approx(1.0 - level, rel=1e-9), (k, n)
            lo, hi = clopper_pearson(k, n, level)
            assert binom.cdf(k, n, hi) == pytest.approx((1.0 - level) / 2, rel=1e-9), (k, n)
            if k > 0:
                assert binom.sf(k - 1, n, lo) == pytest.approx((1.0 - level) / 2, rel=1e-9), (k, n)
            else:
                assert lo == 0.0
        assert cp_upper(n, n, level) == 1.0


def test_infeasible_robust_problem_reports_instead_of_raising():
    """Stiffness capped far below what the async limit needs under tolerances: no raise;
    status, the design, its failure probability and the failing family by CCL."""
    arr = ccl_opt.paper_array(3)
    d = size_ccl(arr, pulley="fixed", stiffness_bounds_N_per_m=(1e3, 1.5e3), tolerances=TOL,
                 max_failure_probability=0.05, max_rounds=2)
    r = d.robustness
    assert not d.success and not r["accepted"]
    assert r["P_any"]["count"] > 0 and "CCL-" in r["most_frequent_failure"]
    assert set(r["failing_by_ccl"].columns) == {"ccl", "slack", "async"}
    assert isinstance(r["ipopt_status"], str)


@pytest.mark.slow
def test_multistart_no_worse_than_a_dense_stiffness_grid():
    """n = 3, pulleys fixed at 2x the paper's: a 41 x 41 log grid of (k1, k2) in 1e3..1e5,
    each point simulated with T0_i = max|dF_i| and feasible if max|async| <= 2.5 deg; the
    multi-start NLP (same bounds) must be no worse than the grid's best, and fast. With
    T0_i = max|dF_i| the strands are taut, so the grid runs on the linear law (exact then).
    Measured: grid best 9.18 N at k = (1585, 3162); multi-start 7.59 N at (1185, 2319)."""
    import time

    arr = ccl_opt.paper_array(3).scaled_pulleys(2.0)
    ks = np.logspace(3, 5, 41)
    best = np.inf
    for k1 in ks:
        for k2 in ks:
            s = simulate(arr.with_ccls(stiffness_N_per_m=[k1, k2]), cable_law="linear").row()
            if max(s["max_abs_async_ccl1_deg"], s["max_abs_async_ccl2_deg"]) <= 2.5:
                best = min(best, s["max_abs_dF_ccl1_N"] + s["max_abs_dF_ccl2_N"])
    t0 = time.perf_counter()
    d = size_ccl(arr, pulley="fixed", stiffness_bounds_N_per_m=(1e3, 1e5), multistart=128, multistart_solves=16)
    wall = time.perf_counter() - t0
    assert d.success and wall < 30
    sim = sum(d.verification.query("constraint == 'max |dF| <= T0 (N)'").value)
    # the NLP keeps a 0.5 % discretization margin on async; its simulated sum max|dF| may
    # not exceed the grid's best
    assert sim <= best * 1.001, (sim, best)
    assert len(d.local_optima) >= 1 and d.local_optima.objective.is_monotonic_increasing
