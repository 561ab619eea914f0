"""The sizing NLP's physics: it sees the friction (bearing friction
mu r_bearing (T+ + T-) at every pulley grows with the pretension, so T0 enters the NLP's
deployment, its derivatives match central differences, and a lower pretension deploys
faster), and it can deploy on the smooth (softplus) tension-only law, whose error
against the exact law is bounded and whose derivatives match central differences."""

import numpy as np

import ccl_opt
from ccl_opt.simulation import simulate
from ccl_opt.sizing import size_ccl
from ccl_opt.sizing.nlp import SizingOptions, _Problem, _refs, _warm_start

from tests.helpers import check_trajectory_jacobian
from tests.test_physics import with_friction


def _problem(arr, N=300):
    opt = SizingOptions()
    refs, _, ws = _refs(arr, opt)
    prob = _Problem(arr, opt, N, dict(refs))
    return prob, _warm_start(prob, ws, opt) + 0.01


def test_pretension_enters_the_nlp_deployment_only_with_friction():
    base = ccl_opt.paper_array(3)
    for arr, enters in ((base, False), (with_friction(base, mu=0.05, r_bear=0.01, tau_h=0.0), True)):
        prob, z = _problem(arr)
        assert prob.friction == enters
        jT = prob.index["T0"][0]
        z2 = z.copy()
        z2[jT] *= 3.0
        y1, y2 = (np.array(prob.traj(zz, prob.p0, prob.ref)).ravel() for zz in (z, z2))
        change = np.max(np.abs(y2 - y1))
        if enters:
            assert change > 1e-6  # more pretension, more bearing friction: another deployment
        else:
            assert change == 0.0


def test_friction_trajectory_jacobian_matches_finite_differences():
    arr = with_friction(ccl_opt.paper_array(3), mu=0.05, r_bear=0.01, tau_h=0.002)
    prob, z0 = _problem(arr)
    # Richardson-extrapolated central differences (error O(h^4)): the smoothed Coulomb law
    # is steep near the release from rest, where plain central differences at h = 1e-5
    # carry ~1e-6 of truncation error
    J = check_trajectory_jacobian(prob, z0, 1e-6)
    assert np.max(np.abs(J[:, prob.index["T0"][0]])) > 0  # the T0 column is not structurally zero


def test_sized_friction_design_is_verified_and_its_pretension_costs_deployment_time():
    arr = with_friction(ccl_opt.paper_array(3), mu=0.05, r_bear=0.01, tau_h=0.0)
    d = size_ccl(arr, 2.5, pulley="fixed")
    assert d.success, d.status
    assert d.stats["t_deploy_s"] > 0 and np.isfinite(d.stats["mos_sim_min"]) and d.stats["W_friction_J"] < 0
    sized = d.array
    # the same design with twice its pretension deploys more slowly (more bearing friction)
    slow = simulate(sized.with_ccls(pretension_N=[2 * c.pretension_N for c in sized.ccls])).row()
    assert slow["t_deploy_s"] > d.stats["t_deploy_s"] * (1 + 1e-4)
    assert slow["mos_sim_min"] < d.stats["mos_sim_min"]


def test_robust_scenarios_deploy_with_their_installed_pretension():
    """A scenario of robust sizing feels its own installed T0_i f_T0 (1 - loss) through
    the bearing friction: its rollout equals the nominal structure's at that T0."""
    from ccl_opt.model import build_model
    from ccl_opt.sizing.robust import _Robust
    from ccl_opt.sizing.tolerances import factor_names, perturb

    arr = with_friction(ccl_opt.paper_array(3), mu=0.05, r_bear=0.01, tau_h=0.0)
    prob, z = _problem(arr)
    f = {c: 1.0 for c in factor_names(3)}
    f.update(f_T0_ccl1=0.8, f_T0_ccl2=1.1)
    rob = _Robust(prob, [f], loss=0.1)
    w = np.r_[z, z[prob.index["Tf"]]]
    got = np.array(rob.traj(rob.A[1] @ w + rob.b[1], rob.p0[1], prob.ref)).ravel()
    zz = z.copy()
    for i, fac in enumerate((0.8, 1.1)):
        zz[prob.index["T0"][i]] *= fac * 0.9
    p0 = build_model(3).layout.pack(perturb(arr, f))
    want = np.array(prob.traj(zz, p0, prob.ref)).ravel()
    assert np.allclose(got, want, rtol=1e-12, atol=1e-14)
    nominal = np.array(prob.traj(z, p0, prob.ref)).ravel()
    assert np.max(np.abs(nominal - want)) > 1e-8  # the installed pretension matters here


def test_smooth_law_error_is_bounded_by_its_width():
    from ccl_opt.model import SMOOTH_WIDTH_MIN_N, SMOOTH_WIDTH_REL, build_model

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


def test_nlp_on_the_smooth_law_matches_the_linear_optimum_and_its_derivatives():
    arr = ccl_opt.paper_array(3)
    lin = size_ccl(arr, 2.5)
    smo = size_ccl(arr, 2.5, cable_law="smooth")
    assert lin.success and smo.success
    # a feasible design keeps both strands taut (|dF| <= T0 with the 0.5 % margin), where
    # the two laws differ by at most w exp(-0.005 T0 / w) = 7e-3 w
    assert abs(smo.table.T0_N.sum() / lin.table.T0_N.sum() - 1) < 1e-4
    opt = SizingOptions(cable_law="smooth")
    refs, _, ws = _refs(arr, opt)
    prob = _Problem(arr, opt, 300, dict(refs))
    z0 = _warm_start(prob, ws, opt) + 0.01
    # T0 low enough that strands go slack in this deployment: the smooth law acts
    for j in prob.index["T0"]:
        z0[j] *= 0.2
    J = check_trajectory_jacobian(prob, z0, 1e-6)
    assert np.max(np.abs(J[:, prob.index["T0"][0]])) > 0


def test_bad_nlp_cable_law_names_the_field():
    import pytest

    with pytest.raises(ValueError, match="'cable_law'"):
        size_ccl(ccl_opt.paper_array(3), 2.5, cable_law="tension_only")
    with pytest.raises(ValueError, match="'cable_law' = 'smooth'"):
        simulate(ccl_opt.paper_array(3), cable_law="smooth")


def test_allowable_load_is_checked_through_every_latch_up():
    """With latch stops at every hinge, the verification of a sized design checks the
    peak strand tension through every hinge's latch-up against allowable_load (the NLP's
    deployment ends at the latch of hinge 1)."""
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
