"""Robust sizing by scenario refinement on the one sizing problem (ccl_opt.sizing.robust):
bad inputs, tolerances=None unchanged, the scenario map reproduces the nominal and the
perturbed hardware's deployment, a small robust n = 3 design meeting its target on an
independent Monte Carlo, the robust global search choosing the lightest of its starts
(slow), and the global search against a dense stiffness grid (slow). (The Jacobian of the
scenario rows: tests/test_sizing_derivatives.py.)"""

import numpy as np
import pandas as pd
import pytest
from scipy.stats import binom

import ccl_opt
from ccl_opt.simulation import simulate
from ccl_opt.sizing import local as L
from ccl_opt.sizing import size_ccl
from ccl_opt.sizing.problem import SizingProblem, nominal_scenario
from ccl_opt.sizing.robust import scenario_of
from ccl_opt.sizing.tolerances import (Tolerances, clopper_pearson, cp_upper, factor_names, perturb, sample_factors,
                                       samples_for_failures)

from tests.helpers import sizing_problem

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
    """tolerances=None is the nominal sizing, bit for bit (one local solve here, for speed)."""
    arr = ccl_opt.paper_array(3)
    a = size_ccl(arr, search="local")
    b = size_ccl(arr, search="local", tolerances=None)
    assert a.success and a.robustness is None and b.robustness is None and a.local_optima is None
    np.testing.assert_array_equal(a.table[["k_N_per_m", "T0_N", "pulley_scale"]].to_numpy(),
                                  b.table[["k_N_per_m", "T0_N", "pulley_scale"]].to_numpy())
    assert a.stats["objective"] == b.stats["objective"]
    # a robust-only option without tolerances is an error, not silently ignored
    with pytest.raises(ValueError, match=r"'pretension_loss'.*need 'tolerances'"):
        size_ccl(arr, pulley="fixed", tolerances=None, pretension_loss=0.3)


def test_scenario_map_reproduces_the_nominal_and_the_perturbed_array():
    """In a problem with the nominal scenario and two hardware samples
    (:func:`ccl_opt.sizing.robust.scenario_of`): scenario 0 deploys as the nominal-only
    problem, bit for bit; scenario j as the nominal problem built on the perturbed array
    (its masses, inertias, springs) with k_i f_k,ij, at its own deployment time."""
    prob, w = sizing_problem(ccl_opt.paper_array(3), pulley="fixed")
    alone = {k: prob.evaluate(w, 0)[k].copy() for k in ("async", "dF", "X")}
    f = sample_factors(TOL, 3, 2, 11).to_dict("records")
    prob.set_scenarios([prob.scenarios[0]] + [scenario_of(prob, fi, loss=0.1) for fi in f])
    w = np.r_[w, 1.0, 1.0]
    for j in (1, 2):
        w = L.plan_scenario(prob, w, j)
    nominal = prob.evaluate(w, 0)
    for k, v in alone.items():
        assert nominal[k].tobytes() == v.tobytes(), k
    for j in (1, 2):
        fj = f[j - 1]
        pa = perturb(prob.array, fj)
        sc = prob.scenarios[j]
        twin = SizingProblem(pa, prob.opt, prob.refs, [nominal_scenario(pa, sc.plan, sc.steps)])
        z2 = w[: prob.nz].copy()
        for i, jk in enumerate(prob.index["k"]):
            z2[jk] += np.log10(fj[f"f_k_ccl{i + 1}"])
        got, want = prob.evaluate(w, j), twin.evaluate(np.r_[z2, w[prob.tau_index[j]]], 0)
        for k in ("async", "dF", "X"):
            np.testing.assert_allclose(got[k], want[k], rtol=1e-12, atol=1e-12 * np.max(np.abs(want[k])))
        assert abs(got["events"][0]) < 1e-9  # its own latch at its own deployment time
        assert np.max(np.abs(got["async"][:, -1] - nominal["async"][:, -1])) > 1e-6  # another deployment


@pytest.mark.slow
def test_robust_n3_meets_its_target_on_an_independent_monte_carlo():
    """n = 3, p_max = 5 %: the robust design, heavier than the nominal optimum, passes the
    verification MC (seed never used in the solve; by default enough samples
    to accept up to 10 failures at the target, 336 at 5 %). From the best nominal optimum
    only (robust_starts=1; the robust global search: the slow test below)."""
    arr = ccl_opt.paper_array(3)
    seen = []
    d = size_ccl(arr, tolerances=TOL, max_failure_probability=0.05, scenario_seed=4, search_margin=0.05,
                 scenario_samples=200, verification_seed=99, pretension_samples=400, robust_starts=1,
                 progress=seen.append)
    r = d.robustness
    nv = samples_for_failures(0.05, 10)
    # every robust stage is announced, in order, the verification last
    stages = [e["stage"] for e in seen if e.get("kind") == "stage" and e["stage"].startswith("robust: ")]
    for name in ("robust: first scenarios", "robust: sampled stage", "robust: re-ranking",
                 "robust: start 1 of 1, round 0 of at most", "robust: verification"):
        assert any(x.startswith(name) for x in stages), (name, stages)
    assert stages[-1] == "robust: verification" and stages.index("robust: first scenarios") == 0
    assert r["samples"] == nv and r["seed"] == 99 and r["allowed_failures"] >= 10
    assert r["P_any"]["upper95"] == cp_upper(r["P_any"]["count"], nv) <= 0.05
    # independently of cp_upper: at the bound, P(at most count failures) is 1 - level
    assert binom.cdf(r["P_any"]["count"], nv, r["P_any"]["upper95"]) == pytest.approx(0.05, rel=1e-9)
    assert r["accepted"] and d.success
    # the robust search's start is the nominal optimum its small Monte Carlo ranks best (not
    # necessarily the lightest); a round with no scenario is one whose start, with the
    # pretension stage's T0, already meets the search target on the search Monte Carlo
    h = r["round_history"]
    if r["n_scenarios"] == 0:
        assert r["rounds"] == 0 and h.search_upper95.iloc[0] <= h.search_target.iloc[0]
    assert d.table.T0_N.sum() > r["nominal_sum_T0_N"]
    assert set(r["timing"]["shares"]) == {"nominal", "robust_scan", "robust_rerank", "solve", "scenario_mc", "pretension_mc", "final_mc",
                                             "other"}
    assert len(r.starts) == 1 and r.starts.chosen.all()
    # the verification rows are the independent seed's samples
    fac = sample_factors(TOL, 3, nv, 99)
    np.testing.assert_array_equal(r["verification_mc"][factor_names(3)].to_numpy(), fac.to_numpy())


@pytest.mark.slow
def test_robust_global_search_takes_the_lightest_of_its_starts():
    """With robust_starts=3 the scenario rounds start from the three best
    distinct nominal optima and the lightest design is the one verified (measured: 21.21,
    19.66, 21.09 N; the second is chosen and accepted). No start is given up: each is
    within GIVE_UP_RATIO of the best finished one."""
    arr = ccl_opt.paper_array(3)
    d = size_ccl(arr, tolerances=TOL, max_failure_probability=0.05, scenario_seed=4, search_margin=0.05,
                 scenario_samples=200, verification_seed=99, pretension_samples=400, robust_starts=3)
    st = d.robustness.starts
    assert len(st) == 3 and st.chosen.sum() == 1
    assert st.sum_T0_N[st.chosen].iloc[0] == st.sum_T0_N.min() == pytest.approx(d.sum_T0_N, rel=1e-12)
    assert st.usable.all() and not st.given_up.any()
    assert d.robustness.accepted and d.success


class _MemoryStore:
    """A checkpoint store in memory (what ``RobustOptions.checkpoint`` hands out)."""

    def __init__(self):
        self.done = {}

    def save(self, items):
        self.done.update(dict(items))


@pytest.mark.slow
def test_a_start_given_up_is_not_used_and_a_resumed_run_gives_it_up_again(monkeypatch):
    """A start whose converged solve needs more than its ``give_up_above`` stops there
    (status ABOVE_BEST_START): no pretension stage, never chosen, the other starts' designs
    unchanged. Forced here on the first start (the only one of this problem with a scenario
    solve, see the test above); a run resumed from the same checkpoint gives it up again
    without solving anything."""
    from ccl_opt.sizing import robust

    real = robust._rounds

    def forced(*a, **kw):
        if kw.get("label", "").startswith("start 1 "):
            kw["give_up_above"] = 1e-9
        return real(*a, **kw)

    monkeypatch.setattr(robust, "_rounds", forced)
    stores: dict = {}
    kw = dict(tolerances=TOL, max_failure_probability=0.05, scenario_seed=4, search_margin=0.05, scenario_samples=200,
              verification_seed=99, pretension_samples=400, robust_starts=3,
              checkpoint=lambda name: stores.setdefault(name, _MemoryStore()))
    d = size_ccl(ccl_opt.paper_array(3), **kw)
    st = d.robustness.starts
    assert st.given_up.tolist() == [True, False, False] and st.usable.tolist() == [False, True, True]
    assert st.status.iloc[0] == robust.ABOVE_BEST_START and not st.chosen.iloc[0]
    assert d.sum_T0_N == pytest.approx(st.sum_T0_N.iloc[1:].min(), rel=1e-12) and d.robustness.accepted
    assert d.robustness.timing["solve_s"] > 0
    again = size_ccl(ccl_opt.paper_array(3), **kw)
    pd.testing.assert_frame_equal(again.robustness.starts, st)
    assert again.robustness.timing["solve_s"] == 0 and again.sum_T0_N == d.sum_T0_N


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


@pytest.mark.slow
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
    assert d.failure is not None and "not accept" in d.failure


@pytest.mark.slow
def test_global_search_no_worse_than_a_dense_stiffness_grid():
    """n = 3, pulleys fixed at 2x the paper's: a 41 x 41 log grid of (k1, k2) in 1e3..1e5,
    each point simulated with T0_i = max|dF_i| and feasible if max|async| <= 2.5 deg; the
    default global search (same bounds) must be no worse than the grid's best. With
    T0_i = max|dF_i| the strands are taut, so the grid runs on the linear law (exact then).
    Measured: grid best 9.18 N at k = (1585, 3162); the search 8.93 N at (1905, 2895), simulated
    sum max|dF| 8.89 N. (The free-pulley default finds 7.59 N at (1184, 2319) with both pulleys
    at 2x, a design inside this restricted box: tests/test_sizing_search.py.)"""
    arr = ccl_opt.paper_array(3).scaled_pulleys(2.0)
    ks = np.logspace(3, 5, 41)
    best = np.inf
    for k1 in ks:
        for k2 in ks:
            s = simulate(arr.with_ccls(stiffness_N_per_m=[k1, k2]), cable_law="linear").row()
            if max(s["max_abs_async_ccl1_deg"], s["max_abs_async_ccl2_deg"]) <= 2.5:
                best = min(best, s["max_abs_dF_ccl1_N"] + s["max_abs_dF_ccl2_N"])
    d = size_ccl(arr, pulley="fixed", stiffness_bounds_N_per_m=(1e3, 1e5))
    assert d.success
    sim = sum(d.verification.query("constraint == 'max |dF| <= T0 (N)'").value)
    # the NLP keeps a 0.5 % discretization margin on async; its simulated sum max|dF| may
    # not exceed the grid's best
    assert sim <= best * 1.001, (sim, best)
    assert len(d.local_optima) >= 1 and d.local_optima.objective.is_monotonic_increasing
