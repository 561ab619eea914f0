"""The accuracy-driven default of ``simulate``: with no ``dt_s`` the chosen
scheme and step must give t_deploy and every max |dF| and max |async| within rtol of a
much finer reference run (rk6 at 1/8 of the chosen step: its error is ~4096 times smaller
than the chosen run's for any order >= 4)."""

import math

import numpy as np
import pytest

import ccl_opt
from ccl_opt.array import Array
from ccl_opt.simulation import simulate
from ccl_opt.sizing import paper_design

from tests.test_simulation import unequal_array
from tests.test_mujoco_peer import unequal_array as unequal_damped_array


def _keys(n):
    return (["t_deploy_s"] + [f"max_abs_dF_ccl{i + 1}_N" for i in range(n - 1)]
            + [f"max_abs_async_ccl{i + 1}_deg" for i in range(n - 1)])


def achieved_error(arr: Array, d) -> float:
    r = d.row()
    ref = simulate(arr, dt_s=d.dt_s / 8, scheme="rk6").row()
    return max(abs(r[k] - ref[k]) / abs(ref[k]) for k in _keys(arr.n))


def paper_slack_design(n: int) -> Array:
    """paper_sizing's paper design (Eq. 50 on CCL-1, T0_i = ideal max |dF_i|): goes slack."""
    base = ccl_opt.paper_array(n)
    pdz = paper_design(base, 2.5)
    return base.with_ccls(stiffness_N_per_m=list(pdz.k_N_per_m), pretension_N=list(pdz.T0_N))


def damped_unequal() -> Array:
    """Hinge, cable and RHDA damping plus an RHDA torque (test_mujoco_peer's array)."""
    return unequal_damped_array(damped=True, rhda=True)


def two_peak_sample() -> Array:
    """Sample 17 of seed 1 at montecarlo_paper_n4's tolerances, paper n = 3: its max |dF_1|
    has two nearly equal peaks, the larger between the nodes (the largest-node rule of
    the peak refinement missed it by 1e-3 before every step was searched)."""
    from ccl_opt.sizing.tolerances import Tolerances, perturb, sample_factors

    tol = Tolerances(mass=0.03, inertia=0.05, spring=0.10, cable_stiffness=0.10, pretension=0.10)
    return perturb(ccl_opt.paper_array(3), sample_factors(tol, 3, 20, 1).to_dict("records")[17])


CASES = {
    "mc-sample-two-peaks-n3": two_peak_sample,
    "paper-n3": lambda: ccl_opt.paper_array(3, cable_stiffness_N_per_m=1e5),
    "paper-n6": lambda: ccl_opt.paper_array(6, cable_stiffness_N_per_m=1e5),
    "unequal-n4": unequal_array,
    "paper-n3-k1e7": lambda: ccl_opt.paper_array(3, cable_stiffness_N_per_m=1e7),
    "damped-unequal-n4": damped_unequal,
    "paper-design-n6-slack": lambda: paper_slack_design(6),
    # stiff: the run at 2h is far outside the asymptotic range (its error 140-520x that of
    # the run at h, where q = 4 assumes 16x); the refinement must still meet rtol
    "paper-n3-k1e9": lambda: ccl_opt.paper_array(3, cable_stiffness_N_per_m=1e9),
}


@pytest.mark.parametrize("name", list(CASES))
def test_default_achieves_rtol(name):
    arr = CASES[name]()
    d = simulate(arr)
    r = d.row()
    assert d.latched and d.step_rule == "auto" and r["step_rule"] == "auto"
    assert r["scheme"] == d.scheme == "rk6" and r["dt_s"] == d.dt_s and r["rtol"] == 1e-4
    assert 0 <= r["est_rel_error"] <= 1e-4 and r["n_probe_steps"] > r["n_steps"]
    err = achieved_error(arr, d)
    assert err <= 1e-4, (name, err, r["est_rel_error"], d.dt_s)
    if name == "paper-design-n6-slack":
        assert r["slack"]  # a strand goes slack (tension-only law, the default) and it is flagged
    if name == "damped-unequal-n4":
        assert not arr.conservative
    assert r["energy_rel_error"] <= 1e-6


@pytest.mark.parametrize("rtol", [1e-3, 1e-6])
def test_rtol_is_honoured_and_moves_the_step(rtol):
    arr = CASES["paper-n3"]()
    d = simulate(arr, rtol=rtol)
    d4 = simulate(arr)
    assert achieved_error(arr, d) <= rtol
    assert d.row()["est_rel_error"] <= rtol
    if rtol < 1e-4:
        assert d.dt_s < d4.dt_s


def test_explicit_step_and_scheme_are_expert_overrides():
    arr = CASES["paper-n3"]()
    d = simulate(arr, dt_s=0.004)
    assert d.scheme == "rk4" and d.dt_s == 0.004 and d.step_rule == "fixed"
    assert math.isnan(d.row()["est_rel_error"]) and d.row()["n_steps"] == d.row()["n_probe_steps"]
    g = simulate(arr, scheme="rk4")  # a scheme without a step: the accuracy-driven step for it
    assert g.scheme == "rk4" and g.step_rule == "auto"
    assert achieved_error(arr, g) <= 1e-4


def test_bad_rtol_rejected():
    with pytest.raises(ValueError, match="rtol"):
        simulate(CASES["paper-n3"](), rtol=0.0)


@pytest.mark.slow
def test_stiff_n6_k1e9_meets_rtol_and_the_rigid_deployment_time():
    """n = 6 at k = 1e9 N/m on the default path: latched, the estimate within rtol, and the
    deployment time that of the rigid-CCL limit (Eqs. 30-40) to 1e-6 (measured 1.1e-7).
    Its speed (target 1 s) is a benchmark's (bench_default_simulate), not a test's."""
    from ccl_opt.ideal import ideal_deploy_time

    arr = ccl_opt.paper_array(6, cable_stiffness_N_per_m=1e9)
    d = simulate(arr)
    assert d.latched and d.row()["est_rel_error"] <= 1e-4
    # the probe: h, then 2h given up on its transition budget (spurious slack at 2h), then h/2
    tr, _, _, probes = _probes(arr)
    (h0, n0), (h1, n1), (h2, _) = probes
    assert h1 == 2 * h0 and n1 < n0 / 2 and h2 == pytest.approx(h0 / 2) and tr.dt_s == d.dt_s
    t_rigid = ideal_deploy_time(arr)
    assert abs(d.row()["t_deploy_s"] - t_rigid) / t_rigid < 1e-6


def _probes(arr: Array):
    from ccl_opt.model import build_model
    from ccl_opt.simulation.step_control import auto

    p = build_model(arr.n, "tension_only").layout.pack(arr)
    (tr, _, _, energy), est, probes = auto(arr, p, "rk6", 1e-4, 600.0, 128, True, "tension_only")
    return tr, energy, est, probes


def test_refine_factor():
    from ccl_opt.simulation import REFINE_MAX, REFINE_MIN, refine_factor

    rtol, e_tol = 1e-4, 1e-6
    # from the Richardson estimate alone: 0.9 (rtol / est)^(1/4)
    assert refine_factor(rtol * (0.9 / 0.6) ** 4, 0.0, rtol, e_tol, 4, 6) == pytest.approx(0.6)
    # from the energy error alone (no usable coarse run): 0.9 (e_tol / E)^(1/6)
    assert refine_factor(math.inf, e_tol * (0.9 / 0.7) ** 6, rtol, e_tol, 4, 6) == pytest.approx(0.7)
    # both: the smaller
    assert refine_factor(rtol * (0.9 / 0.6) ** 4, e_tol * (0.9 / 0.7) ** 6, rtol, e_tol, 4, 6) == pytest.approx(0.6)
    # neither: a halving; the clip at at most a halving and at least 1/4 less
    assert refine_factor(math.nan, e_tol / 2, rtol, e_tol, 4, 6) == 0.5
    assert refine_factor(1e3 * rtol, 0.0, rtol, e_tol, 4, 6) == REFINE_MIN == 0.5
    assert refine_factor(1.01 * rtol, 0.0, rtol, e_tol, 4, 6) == REFINE_MAX == 0.75
    # elementwise, as the Monte Carlo engine calls it
    v = refine_factor(np.array([rtol * (0.9 / 0.6) ** 4, math.inf, math.nan]),
                      np.array([0.0, e_tol * (0.9 / 0.7) ** 6, 0.0]), rtol, e_tol, 4, 6)
    assert v == pytest.approx([0.6, 0.7, 0.5])


def test_a_first_run_over_the_energy_criterion_skips_the_run_at_2h():
    """The paper design at n = 4: its run at the trial step h misses the energy criterion
    (1e-2 rtol), so no run at 2h (it could not be returned) and the next step comes from
    the energy error; the returned run still meets rtol."""
    arr = paper_slack_design(4)
    tr, energy, est, probes = _probes(arr)
    h0 = probes[0][0]
    assert simulate(arr, dt_s=h0, scheme="rk6").row()["energy_rel_error"] > 1e-6
    assert len(probes) == 2 and probes[1][0] < h0  # h, then f h: no 2h in between
    assert tr.dt_s == probes[1][0] and energy <= 1e-6 and est <= 1e-4
    d = simulate(arr)
    assert d.row()["n_probe_steps"] == probes[0][1] + d.row()["n_steps"]
    assert achieved_error(arr, d) <= 1e-4


def test_a_failed_pair_is_refined_by_at_most_a_halving():
    """Stiff cables (paper n = 3 at k = 1e9 N/m): the pair (h, 2h) fails and its
    extrapolation asks for f = 0.27; the refinement takes 0.5 (REFINE_MIN), and the pair
    (h/2, h) meets rtol (the achieved error is test_default_achieves_rtol's)."""
    arr = CASES["paper-n3-k1e9"]()
    tr, energy, est, probes = _probes(arr)
    h0 = probes[0][0]
    assert [h for h, _ in probes] == pytest.approx([h0, 2 * h0, h0 / 2])
    assert tr.dt_s == pytest.approx(h0 / 2) and est <= 1e-4


def test_a_run_over_its_transition_budget_is_given_up():
    """The probe's guard (the event loop's max_transitions): the paper design at
    n = 6 goes slack under the tension-only law; a budget of one transition stops the
    run at the second, with the steps taken so far."""
    from ccl_opt.model import build_model
    from ccl_opt.simulation.loop import TransitionBudgetExceeded
    from ccl_opt.simulation.loop import run as _run

    arr = paper_slack_design(6)
    p = build_model(6, "tension_only").layout.pack(arr)
    full = _run(arr, p, "rk6", 0.02, 600.0, 128, True, "tension_only")
    assert len(full.events) >= 3
    with pytest.raises(TransitionBudgetExceeded) as e:
        _run(arr, p, "rk6", 0.02, 600.0, 128, True, "tension_only", max_transitions=1)
    assert 0 < e.value.steps < full.steps
