"""The sizing problem's physics: it sees the friction (bearing friction mu r_bearing
(T+ + T-) at every pulley grows with the pretension, so T0 enters the problem's
deployment, and a lower pretension deploys faster), robust scenarios deploy with their
installed pretension, and it can deploy on the smooth (softplus) tension-only law, whose
error against the exact law is bounded. (The derivatives of these structures:
tests/test_sizing_derivatives.py.)"""

from dataclasses import replace

import numpy as np
import pytest

import ccl_opt
from ccl_opt.model import build_model
from ccl_opt.simulation import simulate
from ccl_opt.sizing import size_ccl
from ccl_opt.sizing.problem import Scenario
from ccl_opt.sizing.robust import scenario_of
from ccl_opt.sizing.tolerances import factor_names, perturb

from tests.helpers import sizing_problem
from tests.test_physics import with_friction

FRICTION = dict(mu=0.05, r_bear=0.01, tau_h=0.0)


@pytest.mark.parametrize("friction", [False, True])
def test_pretension_enters_the_deployment_only_with_friction(friction):
    base = ccl_opt.paper_array(3)
    arr = with_friction(base, **FRICTION) if friction else base
    prob, w = sizing_problem(arr)
    assert prob.friction == friction and prob.reduced  # the linear law: k s^2 (and T0 with friction)
    w2 = w.copy()
    w2[prob.index["T0"][0]] *= 3.0
    X1, X2 = prob.evaluate(w)["X"], prob.evaluate(w2)["X"]
    change = np.max(np.abs(X2 - X1))
    if friction:
        assert change > 1e-6  # more pretension, more bearing friction: another deployment
    else:
        assert change == 0.0


def test_sized_friction_design_is_verified_and_its_pretension_costs_deployment_time():
    arr = with_friction(ccl_opt.paper_array(3), **FRICTION)
    d = size_ccl(arr, 2.5, pulley="fixed")
    assert d.success, d.status
    assert d.stats["t_deploy_s"] > 0 and np.isfinite(d.stats["mos_sim_min"]) and d.stats["W_friction_J"] < 0
    sized = d.array
    # the same design with twice its pretension deploys more slowly (more bearing friction)
    slow = simulate(sized.with_ccls(pretension_N=[2 * c.pretension_N for c in sized.ccls])).row()
    assert slow["t_deploy_s"] > d.stats["t_deploy_s"] * (1 + 1e-4)
    assert slow["mos_sim_min"] < d.stats["mos_sim_min"]


def test_robust_scenarios_deploy_with_their_installed_pretension():
    """A scenario of robust sizing (:func:`ccl_opt.sizing.robust.scenario_of`) feels its own
    installed T0_i f_T0 (1 - loss) through the bearing friction: its deployment equals that
    of a problem on the same hardware whose design pretension is T0_i f_T0 (1 - loss)."""
    arr = with_friction(ccl_opt.paper_array(3), **FRICTION)
    prob, w = sizing_problem(arr)
    f = {c: 1.0 for c in factor_names(3)}
    f.update(f_T0_ccl1=0.8, f_T0_ccl2=1.1, f_mass_body2=1.02)
    sc = replace(scenario_of(prob, f, 0.1), plan=prob.scenarios[0].plan, steps=prob.scenarios[0].steps)
    np.testing.assert_allclose(sc.cT, [0.8 * 0.9, 1.1 * 0.9], rtol=1e-15)
    np.testing.assert_array_equal(sc.p0, build_model(3).layout.pack(perturb(arr, {**f, "f_T0_ccl1": 1.0,
                                                                               "f_T0_ccl2": 1.0})))
    prob.set_scenarios([prob.scenarios[0], sc])
    ww = np.r_[w, w[prob.tau_index[0]]]
    got = prob.evaluate(ww, 1)["X"]
    # the same hardware as a nominal problem (factors 1) with the installed pretension as its design
    twin, _ = sizing_problem(arr)
    twin.set_scenarios([Scenario(sc.p0, np.zeros(2), np.ones(2), np.ones(2), sc.plan, sc.steps)])
    wt = w.copy()
    for i, fac in enumerate((0.8, 1.1)):
        wt[prob.index["T0"][i]] *= fac * 0.9
    want = twin.evaluate(wt, 0)["X"]
    assert np.allclose(got, want, rtol=1e-12, atol=1e-14)
    nominal_T0 = twin.evaluate(w, 0)["X"]
    assert np.max(np.abs(nominal_T0 - want)) > 1e-8  # the installed pretension matters here


def test_smooth_law_error_is_bounded_by_its_width():
    from ccl_opt.model import SMOOTH_WIDTH_MIN_N, SMOOTH_WIDTH_REL

    arr = ccl_opt.paper_array(2).with_ccls(pretension_N=10.0, stiffness_N_per_m=1e4)
    lay = build_model(2).layout
    p = lay.pack(arr)
    w = SMOOTH_WIDTH_REL * 10.0 + SMOOTH_WIDTH_MIN_N
    exact, smooth = build_model(2, "tension_only").strands, build_model(2, "smooth").strands
    c = arr.ccls[0]
    errs, dFs = [], np.linspace(-30.0, 30.0, 6001)
    for dF in dFs:  # theta_2 sets dF = k rb async with theta_1 = 0
        x = np.array([0.0, -dF / (c.stiffness_N_per_m * c.radius_b_m), 0.0, 0.0])
        e = np.array(exact(x, p)).ravel()
        s = np.array(smooth(x, p)).ravel()
        errs.append(s - e)
    errs = np.array(errs)
    assert np.all(errs >= -1e-12) and np.max(errs) <= w * np.log(2) * (1 + 1e-9)
    assert np.max(errs) >= 0.99 * w * np.log(2)  # the bound is reached at the kink
    far = np.abs(np.abs(dFs) - 10.0) >= 20 * w
    assert np.max(errs[far]) <= w * np.exp(-20) * 1.01


@pytest.mark.slow
def test_nlp_on_the_smooth_law_matches_the_linear_optimum(paper3_design):
    lin = paper3_design
    smo = size_ccl(ccl_opt.paper_array(3), 2.5, cable_law="smooth")
    assert lin.success and smo.success
    # a feasible design keeps both strands taut (|dF| <= T0 with the 0.5 % margin), where
    # the two laws differ by at most w exp(-0.005 T0 / w) = 7e-3 w
    assert abs(smo.sum_T0_N / lin.sum_T0_N - 1) < 1e-4


def test_bad_nlp_cable_law_names_the_field():
    with pytest.raises(ValueError, match="'cable_law'"):
        size_ccl(ccl_opt.paper_array(3), 2.5, cable_law="tension_only")
    with pytest.raises(ValueError, match="'cable_law' = 'smooth'"):
        simulate(ccl_opt.paper_array(3), cable_law="smooth")


@pytest.mark.slow
def test_allowable_load_is_checked_through_every_latch_up():
    """With latch stops at every hinge, the verification of a sized design checks the
    peak strand tension through every hinge's latch-up against allowable_load (the
    problem's deployment ends at the latch of hinge 1). Slow: the sized cables are soft
    (1.2-2.3 kN/m) and each run to the settled latch-up takes ~7 s; the test makes five
    or more (measured 121 s)."""
    from tests.test_physics import with_stops

    arr = with_stops(ccl_opt.paper_array(3), k=1000.0, c=50.0)
    d = size_ccl(arr, 2.5, allowable_load_N=500.0, pulley="fixed")
    v = d.verification
    lat = v[v.constraint.str.startswith("peak tension through latch-up")]
    assert len(lat) == 3 and (lat.limit == 500.0).all()
    ref = simulate(d.array, stop="settled").latches.set_index("hinge")
    for r in lat.itertuples():
        h = int(r.constraint.rsplit(" ", 1)[1])
        assert r.value == ref.loc[h, "peak_tension_latchup_N"] and r.ok == (r.value <= 500.0)
    # the latch-up rows take part in the verdict: a design over the limit there is not a success
    low = float(lat.value.max()) * 0.999
    d2 = size_ccl(arr, 2.5, allowable_load_N=low, pulley="fixed")
    v2 = d2.verification
    rows2 = v2[v2.constraint.str.startswith("peak tension through latch-up")]
    assert len(rows2) == 3
    assert (rows2.ok == (rows2.value <= low * (1 + 1e-9))).all()
    if not rows2.ok.all():
        assert not d2.success
