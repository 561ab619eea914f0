"""The sizing NLP: optimality against a grid search, warm versus cold start, derivatives
against finite differences, failure reporting, verification in the simulator and in MuJoCo."""

import math

import numpy as np
import pytest

import ccl_opt
from ccl_opt.peers import mujoco as mujoco_peer
from ccl_opt.array import DEG
from ccl_opt.sizing import size_ccl
from ccl_opt.sizing.nlp import SizingOptions, _Problem, _refs, _warm_start, paper_design


@pytest.fixture(scope="module")
def n2_design():
    return size_ccl(ccl_opt.paper_array(2), 2.5, pretension="free", stiffness="free", pulley="free")


def test_n2_optimum_beats_dense_grid_search(n2_design):
    """Two free design variables (k, pulley scale; T0 is the epigraph of max |dF|): on a
    dense grid, evaluated with the same discretization as the NLP, no feasible design has
    a lower objective than the NLP's, within the node-sampling resolution of a peak,
    1 - cos(w h/2) (w the fastest mode, h the NLP step): the max over nodes of an
    oscillating tension is rough at that scale, which makes tiny local minima."""
    d = n2_design
    assert d.status == "Solve_Succeeded" and d.success
    arr = ccl_opt.paper_array(2)
    opt = SizingOptions()
    refs, _, ws = _refs(arr, opt)
    prob = _Problem(arr, opt, d.stats["N"], dict(refs))
    shrink = 1 / (1 + opt.discretization_margin)

    def evaluate(logk, s):
        # the latch time for this design: Newton on theta_1(T_f) = 0 with the NLP's grid
        z = np.array([logk, 1.0, s, 1.0])
        for _ in range(30):
            ev = prob.evaluate_all(z)
            h = 1e-6
            zp = z.copy(); zp[3] += h
            d_latch = (prob.evaluate_all(zp)["latch"] - ev["latch"]) / h
            step = -ev["latch"] / d_latch
            z[3] += step
            if abs(step) < 1e-12:
                break
        ev = prob.evaluate_all(z)
        feasible = np.max(np.abs(ev["async"])) <= 2.5 * DEG * shrink * (1 + 1e-9)
        T0 = np.max(np.abs(ev["dF"])) / shrink
        f = T0 / prob.ref[1] + opt.stiffness_weight * logk
        return feasible, f, T0

    logks = np.linspace(prob.lbz[0], prob.ubz[0], 61)
    scales = np.linspace(prob.lbz[2], prob.ubz[2], 16)
    f_nlp = d.stats["objective"]
    best = np.inf
    for lk in logks:
        for s in scales:
            feas, f, _ = evaluate(lk, s)
            if feas:
                best = min(best, f)
    assert np.isfinite(best)
    from ccl_opt.simulation import fastest_mode_rad_s
    tol = 1 - math.cos(fastest_mode_rad_s(d.array) * d.stats["dt_nlp_s"] / 2)
    print(f"NLP objective {f_nlp:.6f}, best feasible grid point {best:.6f}, "
          f"gap {(f_nlp - best) / best:+.3%}, sampling resolution {tol:.3%}")
    assert f_nlp <= best * (1 + tol)


def test_warm_and_cold_start():
    """n = 3. With the start scan (default) the paper's warm start and a cold start (middle
    of the box) reach the same optimum. IPOPT alone (no scan) lands in different local
    optima: the paper's start reaches the better one. (Its iteration count is not asserted:
    it depends on the node subsets; with the peaks' neighbourhoods of PEAK_NEIGHBOURS = 2 it
    took 96 iterations to 0.2254 against the cold start's 60 to 0.2414; without them 36 to
    0.1349 against 90 to 0.1902.)"""
    arr = ccl_opt.paper_array(3)
    warm = size_ccl(arr, 2.5)
    cold = size_ccl(arr, 2.5, warm_start="cold")
    assert warm.success and cold.success
    assert cold.stats["objective"] == pytest.approx(warm.stats["objective"], rel=1e-6)
    np.testing.assert_allclose(cold.table.T0_N, warm.table.T0_N, rtol=1e-5)
    w0 = size_ccl(arr, 2.5, start_scan=0)
    c0 = size_ccl(arr, 2.5, warm_start="cold", start_scan=0)
    print(f"with scan: warm {warm.stats['iterations']} it, cold {cold.stats['iterations']} it, "
          f"objective {warm.stats['objective']:.6f}; without scan: warm {w0.stats['iterations']} it "
          f"-> {w0.stats['objective']:.6f}, cold {c0.stats['iterations']} it -> {c0.stats['objective']:.6f}")
    assert w0.success and c0.success
    assert w0.stats["objective"] <= c0.stats["objective"]
    assert warm.stats["objective"] <= w0.stats["objective"] * (1 + 1e-9)


def test_every_constraint_jacobian_matches_finite_differences():
    """The NLP's constraint vector g(z) (latch, sync, slack+, slack-, load+, load-) for
    n = 3 with every option on: CasADi's Jacobian against central differences."""
    import casadi as ca

    arr = ccl_opt.paper_array(3)
    opt = SizingOptions(allowable_load_N=500.0)
    refs, _, ws = _refs(arr, opt)
    prob = _Problem(arr, opt, 300, dict(refs))
    z0 = _warm_start(prob, ws, opt) + 0.01
    S = np.arange(5, 301, 7)
    _, lbg, ubg, lay = prob.solver_for(S)
    g = lay["g_fun"]
    zs = ca.MX.sym("z", z0.size)
    J = np.array(ca.Function("J", [zs], [ca.jacobian(g(zs, prob.Pvec()), zs)])(z0))
    assert J.shape == (1 + 5 * 2 * len(S), z0.size)
    for j in range(z0.size):
        h = 1e-6
        e = np.zeros(z0.size); e[j] = h
        fd = (np.array(g(z0 + e, prob.Pvec())) - np.array(g(z0 - e, prob.Pvec()))).ravel() / (2 * h)
        scale = max(np.max(np.abs(fd)), 1e-8)
        assert np.max(np.abs(J[:, j] - fd)) / scale < 1e-6, prob.names[j]
    # objective gradient too
    f = lay["f_fun"]
    G = np.array(ca.Function("G", [zs], [ca.gradient(f(zs, prob.Pvec()), zs)])(z0)).ravel()
    for j in range(z0.size):
        e = np.zeros(z0.size); e[j] = 1e-6
        fd = float(f(z0 + e, prob.Pvec()) - f(z0 - e, prob.Pvec())) / 2e-6
        assert abs(G[j] - fd) <= 1e-6 * max(1.0, abs(fd))


def test_failed_solve_reports_status_and_last_iterate():
    d = size_ccl(ccl_opt.paper_array(2), 2.5, ipopt={"max_iter": 2})
    assert d.status == "Maximum_Iterations_Exceeded" and not d.success
    assert len(d.table) == 1 and (d.table.binding == "unsolved").all()
    assert list(d.active.columns) == ["constraint", "ccl", "t_s", "scaled_violation"]
    assert d.array.ccls[0].stiffness_N_per_m > 0  # the last iterate, as an array


def test_infeasible_problem_is_reported_not_raised():
    # a 0.01 deg limit needs k far above a 2e3 N/m catalogue ceiling
    d = size_ccl(ccl_opt.paper_array(2), 0.01, stiffness_bounds_N_per_m=(1e3, 2e3), pulley="fixed")
    assert not d.success
    assert d.status not in ("Solve_Succeeded",)
    assert len(d.active) >= 1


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
    with pytest.raises(TypeError):
        size_ccl(arr, 2.5, stifness="free")


def test_verification_margins_and_mujoco_resimulation(n2_design):
    """The optimum meets both constraints in the fine re-simulation and in MuJoCo."""
    d = n2_design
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


def test_shared_stiffness_and_EA_and_fixed_modes():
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
    np.testing.assert_allclose(fixed.table.k_N_per_m, [3e4, 3e4])
    np.testing.assert_allclose(fixed.table.radius_a_m, [0.05, 0.025])
    # the shared optimum cannot beat the free one (it is a restriction of it)
    free = size_ccl(arr, 2.5)
    assert free.table.T0_N.sum() <= shared.table.T0_N.sum() * (1 + 1e-6)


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
    from ccl_opt.sizing.nlp import Motorization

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
    # a friction so high that no pretension meets both the slack and the motorization limits
    bad = size_ccl(arr, 2.5, motorization=Motorization(friction_coefficient=0.5, bearing_radius_m=0.02))
    assert not bad.success and bad.status not in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    assert bad.active.constraint.str.startswith("motorization").any(), bad.active
    with pytest.raises(ValueError, match=r"motorization.friction_coefficient"):
        size_ccl(arr, 2.5, motorization=Motorization(friction_coefficient=-0.1))
