"""The sizing problem through size_ccl: optimality against a grid search on the problem's own
transcription, the global search against the warm start and single local solves, failure
reporting, the free / shared / EA / fixed modes, the motorization margin, verification in
the simulator and in MuJoCo. (Derivatives: tests/test_sizing_derivatives.py; the search
itself: tests/test_sizing_search.py.)"""

import math

import numpy as np
import pytest

import ccl_opt
from ccl_opt.array import DEG
from ccl_opt.peers import mujoco as mujoco_peer
from ccl_opt.sizing import Motorization, paper_design, size_ccl
from ccl_opt.sizing.options import SizingOptions
from ccl_opt.sizing.problem import SizingProblem, nominal_scenario
from ccl_opt.sizing.search import score
from ccl_opt.sizing.start import references

#: IPOPT statuses of a solved problem
SOLVED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: the best point of a grid search may beat the NLP's optimum by at most this (relative):
#: every grid point is evaluated on its own grid (the NLP's rule, 40 steps per period of
#: its fastest mode), the NLP's optimum on its own; the two grids differ by the rounding
#: of the step count to a multiple of the chunk, and doubling the grid moves an optimum
#: by far less (tests/test_sizing_search.py measures it)
GRID_GAP = 1e-4


def test_n2_optimum_beats_dense_grid_search(paper2_design):
    """Two free design variables (k, pulley scale; T0 is the epigraph of max |dF|): on a
    dense grid, each point scored on the sizing problem's own transcription (its latch
    time by secant steps, T0 = max |dF| over the tightened slack limit, the cubic Hermite
    peaks between nodes, :func:`ccl_opt.sizing.search.score`), no point that meets the
    asynchronous limit has a lower objective than the NLP's optimum (to GRID_GAP).
    Measured: best grid point 0.37233, NLP 0.37196 (0.1 % better)."""
    d = paper2_design
    assert d.status == "Solve_Succeeded" and d.success
    arr = ccl_opt.paper_array(2)
    opt = SizingOptions()
    refs, _ = references(arr, opt)
    prob = SizingProblem(arr, opt, refs, [nominal_scenario(arr)])
    assert prob.names == ["log10 k/k_ref, CCL-1", "T0/T_ref, CCL-1", "pulley scale, CCL-1"]
    best = math.inf
    for lk in np.linspace(prob.lbz[0], prob.ubz[0], 61):
        for s in np.linspace(prob.lbz[2], prob.ubz[2], 6):
            _, f, ratio = score(prob, np.array([lk, 1.0, s]))
            if ratio <= 1.0:
                best = min(best, f)
    assert np.isfinite(best)
    f_nlp = d.stats["objective"]
    print(f"NLP objective {f_nlp:.6f}, best feasible grid point {best:.6f}, gap {(f_nlp - best) / best:+.3%}")
    assert f_nlp <= best * (1 + GRID_GAP)


@pytest.mark.slow  # two global searches (7 s)
def test_global_search_does_not_depend_on_the_warm_start(paper3_design):
    """n = 3. The default global search samples the stiffness box, so the paper's warm start
    and a cold start (the middle of the box) give the same design bit for bit. A single
    local solve (search="local") lands in its start's basin: from either start it is no
    better than the global design (measured: global 7.590 N; local from the paper's start
    15.43 N, from the cold start 18.03 N)."""
    arr = ccl_opt.paper_array(3)
    warm = paper3_design
    cold = size_ccl(arr, 2.5, warm_start="cold")
    assert warm.success and cold.success
    assert cold.stats["objective"] == warm.stats["objective"]
    np.testing.assert_array_equal(cold.table[["k_N_per_m", "T0_N", "pulley_scale"]].to_numpy(),
                                  warm.table[["k_N_per_m", "T0_N", "pulley_scale"]].to_numpy())
    lw = size_ccl(arr, 2.5, search="local")
    lc = size_ccl(arr, 2.5, search="local", warm_start="cold")
    print(f"global {warm.sum_T0_N:.4f} N; local from the paper {lw.sum_T0_N:.4f} N ({lw.status}), "
          f"from cold {lc.sum_T0_N:.4f} N ({lc.status})")
    assert lw.local_optima is None and lc.local_optima is None  # one solve, no search
    for loc in (lw, lc):
        assert loc.status in SOLVED
        assert warm.stats["objective"] <= loc.stats["objective"] * (1 + 1e-9)


@pytest.mark.parametrize("search", ["global", "local"])
def test_failed_solve_reports_status_and_last_iterate(search):
    d = size_ccl(ccl_opt.paper_array(2), 2.5, ipopt={"max_iter": 2}, search=search)
    assert d.status == "Maximum_Iterations_Exceeded" and not d.success
    assert len(d.table) == 1 and (d.table.binding == "unsolved").all()
    assert list(d.active.columns) == ["constraint", "ccl", "scenario", "t_s", "scaled_violation"]
    assert d.failure is not None and "Maximum_Iterations_Exceeded" in d.failure and "Try:" in d.failure
    assert d.array.ccls[0].stiffness_N_per_m > 0  # the last iterate, as an array
    assert np.isfinite(d.stats["objective"])


def test_infeasible_problem_is_reported_not_raised():
    """A 0.01 deg limit needs k far above a 2e3 N/m ceiling: the sampled stage (its stiffest
    corner included) sees no design near the limit and says so, naming the least angle,
    without starting a local solve."""
    d = size_ccl(ccl_opt.paper_array(2), 0.01, stiffness_bounds_N_per_m=(1e3, 2e3), pulley="fixed")
    assert not d.success
    assert d.status not in SOLVED
    assert len(d.active) >= 1 and (d.active.scaled_violation > 0).all()
    assert d.active.constraint.str.startswith("async angle <= limit").any()
    assert d.stats["search_infeasible_ratio"] > 1.5 and d.stats["iterations"] == 0
    assert "no start of the global search meets max_async_deg = 0.01 deg" in d.failure
    assert "raise max_async_deg, or widen stiffness_bounds_N_per_m" in d.failure


def test_bad_options_name_the_field():
    arr = ccl_opt.paper_array(2)
    with pytest.raises(ValueError, match="max_async_deg"):
        size_ccl(arr, -1.0)
    with pytest.raises(ValueError, match="stiffness_bounds_N_per_m"):
        size_ccl(arr, 2.5, stiffness_bounds_N_per_m=(1e5, 1e4))
    with pytest.raises(ValueError, match="'pulley'"):
        size_ccl(arr, 2.5, pulley="loose")
    with pytest.raises(ValueError, match="max_radius_m"):
        size_ccl(arr, 2.5, max_radius_m=0.01)
    with pytest.raises(ValueError, match="unknown option 'stifness'; did you mean 'stiffness'"):
        size_ccl(arr, 2.5, stifness="free")


def test_verification_margins_and_mujoco_resimulation(paper2_design):
    """The optimum meets both constraints in the fine re-simulation and in MuJoCo."""
    d = paper2_design
    v = d.verification
    assert v.ok.all() and (v.margin >= 0).all()
    assert set(v.constraint) == {"max |async| (deg)", "max |dF| <= T0 (N)"}
    m = mujoco_peer.simulate_to_latch(d.array, d.stats["dt_nlp_s"] / 4)
    assert m["latched"]
    T0 = np.array([c.pretension_N for c in d.array.ccls])
    assert np.all(m["max_abs_dF_N"] <= T0)
    q = m["qpos"]
    asyn = -(d.array.ccls[0].radius_a_m / d.array.ccls[0].radius_b_m) * q[:, 0] - q[:, 1]
    assert np.max(np.abs(asyn)) / DEG <= 2.5


@pytest.mark.slow  # three sizings (13 s)
def test_shared_stiffness_and_EA_and_fixed_modes(paper3_design):
    arr = ccl_opt.paper_array(3)
    shared = size_ccl(arr, 2.5, stiffness="shared")
    assert shared.success
    assert shared.table.k_N_per_m.nunique() == 1
    ea = size_ccl(arr, 2.5, stiffness="shared", derive_k_from_EA=True)
    assert ea.success
    k = ea.table.k_N_per_m.values
    lengths = np.array([b.length_m for b in arr.bodies[:2]])
    np.testing.assert_allclose(k * lengths, (k * lengths)[0], rtol=1e-12)  # k_i = EA / l_i
    fixed = size_ccl(arr.with_ccls(stiffness_N_per_m=[3e4, 3e4]), 2.5, stiffness="fixed", pulley="fixed")
    assert fixed.success and fixed.local_optima is None  # nothing to search: one local solve
    np.testing.assert_allclose(fixed.table.k_N_per_m, [3e4, 3e4])
    np.testing.assert_allclose(fixed.table.radius_a_m, [0.05, 0.025])
    # neither the shared nor the EA optimum can beat the free one (both restrict it)
    free = paper3_design
    assert free.sum_T0_N <= shared.sum_T0_N * (1 + 1e-6)
    assert free.sum_T0_N <= ea.sum_T0_N * (1 + 1e-6)


def test_paper_design_is_eq49_plus_eq50():
    arr = ccl_opt.paper_array(3)
    pd_ = paper_design(arr, 2.5)
    mx = ccl_opt.max_sync_torque(arr)
    k = ccl_opt.eq50_stiffness(mx.tau_max_Nm[0], 0.05, 0.025, 2.5)
    np.testing.assert_allclose(pd_.k_N_per_m, k)
    np.testing.assert_allclose(pd_.T0_N, np.abs(mx.tau_max_Nm) / (2 * np.array([0.05, 0.025])))


def test_damped_array_uses_the_full_cable_force():
    """With cable damping the NLP's tension change includes the damping force, as the
    simulator does: its peak agrees with the fine re-simulation to the sampling margin."""
    arr = ccl_opt.paper_array(2).with_ccls(damping_Ns_per_m=200.0)
    d = size_ccl(arr, 2.5)
    assert d.success
    resim = d.verification.set_index("constraint").loc["max |dF| <= T0 (N)", "value"]
    assert d.table.max_abs_dF_N[0] == pytest.approx(resim, rel=5e-3)


def test_motorization_margin_constraint():
    """ECSS motorization margin with pretension-dependent pulley friction: met by the
    optimum (verified per hinge), and reported, not raised, when it cannot be met."""
    arr = ccl_opt.paper_array(3)
    mot = Motorization(friction_coefficient=0.1, bearing_radius_m=0.004)
    d = size_ccl(arr, 2.5, motorization=mot)
    assert d.success
    rows = d.verification[d.verification.constraint.str.startswith("motorization")]
    assert len(rows) == 3 and (rows.margin >= 0).all()
    # the margin by hand at hinge 2 (CCL-1 and CCL-2 pulleys): 0.8*0.081 / (2*3*0.1*0.004*2*(T0_1+T0_2)) - 1
    T0 = d.table.T0_N.values
    expect = 0.8 * 0.081 / (2 * 3 * 0.1 * 0.004 * 2 * (T0[0] + T0[1])) - 1
    assert rows.margin.iloc[1] == pytest.approx(expect, rel=1e-9)
    # a friction so high that no pretension meets both the slack and the motorization
    # limits (one local solve: the claim is about the report): the last iterate holds the
    # motorization margin at its limit while a strand's slack row is violated
    bad_mot = Motorization(friction_coefficient=0.5, bearing_radius_m=0.02)
    bad = size_ccl(arr, 2.5, motorization=bad_mot, search="local")
    assert not bad.success and bad.status not in SOLVED
    assert bad.failure is not None
    assert np.min(bad_mot.margins(bad.array)) <= 1e-6
    slack = bad.active[bad.active.constraint.str.startswith("slack")]
    assert len(slack) and slack.scaled_violation.max() > 1e-3, bad.active
    with pytest.raises(ValueError, match=r"motorization.friction_coefficient"):
        size_ccl(arr, 2.5, motorization=Motorization(friction_coefficient=-0.1))


def test_a_solved_local_optimum_meets_its_rows(paper2_design):
    """The polished local solves of the search meet every row at every node and at the
    Hermite peaks between nodes (``feasible``); a quick search-stage solve (its grid not
    refined, SEARCH_NODE_ROUNDS node rounds) that IPOPT reports solved may not, and its
    ``feasible`` says so. The design is the best feasible optimum."""
    opt = paper2_design.local_optima
    solved = opt[opt.status.isin(SOLVED)]
    assert solved.feasible.sum() >= 2, opt
    best = solved[solved.feasible].iloc[0]
    assert best.objective == paper2_design.stats["objective"]
    assert not (opt.feasible & ~opt.status.isin(SOLVED)).any()
