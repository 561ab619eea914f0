"""Every derivative the sizing NLP hands IPOPT, against central differences: the rows
``SizingProblem.rows(w, layout, jac=True)`` (events, the peak-window rows with their
Hermite-peak sensitivities, the design rows) for each structure of the problem: the
paper's free n = 3 problem with an allowable load and the motorization margin, cable
damping, bearing friction (the non-reduced directions k, T0, r_a, r_b), a 4-body array
whose perfect locks engage before hinge 1 (phases, impacts, overtravel rows), a robust
problem with two hardware scenarios, and the smooth cable law with slack strands; and the
objective's gradient. The step of the differences: tests/helpers.py FD_STEP."""

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

import ccl_opt
from ccl_opt.sizing import Motorization
from ccl_opt.sizing import local as L
from ccl_opt.sizing.robust import scenario_of
from ccl_opt.sizing.tolerances import Tolerances, sample_factors

from tests.helpers import FD_STEP, check_rows_jacobian, sizing_problem
from tests.test_physics import with_friction

#: agreement of every Jacobian column with its central differences, relative to the
#: column's largest entry (measured: 1e-9 .. 6e-9 on every case here)
TOL = 1e-6
#: fraction of the limit above which a node peak opens a window (local.WINDOW_ALPHA's role):
#: low, so that many windows, also of inactive peaks, are checked
ALPHA = 0.3


def _layout(prob, w):
    return prob.layout([prob.windows_at(w, j, ALPHA) for j in range(len(prob.scenarios))])


def _families(lay) -> set:
    fams = {f for b in lay["blocks"] for f in b["row_family"]}
    return fams | set(lay["design"]) - {"start"}


def _off_bounds(prob, w):
    """w with every design entry moved 0.01 off the warm start (inside the bounds)."""
    w = w.copy()
    w[: prob.nz] = np.clip(w[: prob.nz] + 0.01, prob.lbz, prob.ubz)
    return w


def test_paper_n3_free_with_allowable_load_and_motorization():
    prob, w = sizing_problem(ccl_opt.paper_array(3), allowable_load_N=500.0, motorization=Motorization())
    w = _off_bounds(prob, w)
    lay = _layout(prob, w)
    assert {"sync", "slack", "load", "motor"} <= _families(lay)
    g, J = check_rows_jacobian(prob, w, lay, TOL)
    # the rows depend on every design entry and on the phase duration
    assert np.all(np.max(np.abs(J), axis=0) > 0)
    # the objective's gradient (CasADi's, as IPOPT sees it) against central differences
    x = ca.MX.sym("w", prob.nw)
    G = np.array(ca.Function("G", [x], [ca.gradient(prob.objective_symbolic(x), x)])(w)).ravel()
    for j in range(prob.nw):
        e = np.zeros(prob.nw)
        e[j] = FD_STEP
        fd = (prob.objective(w + e) - prob.objective(w - e)) / (2 * FD_STEP)
        assert abs(G[j] - fd) <= 1e-7 * max(1.0, abs(fd)), prob.names[j] if j < prob.nz else "tau"
    assert prob.objective(w) == pytest.approx(float(prob.objective_symbolic(ca.DM(w))), rel=1e-15)


def test_cable_damping():
    prob, w = sizing_problem(ccl_opt.paper_array(3).with_ccls(damping_Ns_per_m=5.0))
    assert prob.damped and prob.reduced and prob.entries == ("kc", "cc")
    w = _off_bounds(prob, w)
    check_rows_jacobian(prob, w, _layout(prob, w), TOL)


def test_bearing_friction_reduced_directions():
    """Bearing friction with the linear law: the reduced directions k s^2 and T0 (the
    bearings carry 2 T0)."""
    arr = with_friction(ccl_opt.paper_array(3), mu=0.05, r_bear=0.01, tau_h=0.002)
    prob, w = sizing_problem(arr)
    assert prob.friction and prob.reduced and prob.entries == ("kc", "T0")
    w = _off_bounds(prob, w)
    _, J = check_rows_jacobian(prob, w, _layout(prob, w), TOL)
    # T0 enters the motion through the bearing friction: its column reaches the sync rows
    lay = _layout(prob, w)
    b = lay["blocks"][0]
    sync = [b["path_start"] + r for r, f in enumerate(b["row_family"]) if f == "sync"]
    assert np.max(np.abs(J[sync, prob.index["T0"][0]])) > 0


def locked_array():
    """The paper's n = 4 array with a perfect lock at every hinge and a yoke 20 times
    heavier (a yoke carrying the deployment mechanism): with the cables a factor 10^0.5
    softer than the paper's Eq. 50, the panel hinges 3, 2 and 4 lock before hinge 1."""
    base = ccl_opt.paper_array(4).with_hinges(latch_lock=True)
    y = base.bodies[0]
    return replace(base, bodies=(replace(y, mass_kg=20 * y.mass_kg, inertia_kgm2=20 * y.inertia_kgm2),)
                   + base.bodies[1:])


def test_locks_before_hinge_1_events_and_overtravel_rows():
    prob, w = sizing_problem(locked_array(), dk=-0.5)
    plan = prob.scenarios[0].plan
    assert len(plan) >= 2 and plan[-1] == 0, plan  # lock events before the latch of hinge 1
    assert prob.structures[0].lock and prob.structures[0].n_tau == len(plan)
    assert np.max(np.abs(prob.event_residuals(w, 0))) < 1e-9  # plan_scenario's phase durations meet every event
    lay = _layout(prob, w)
    assert lay["blocks"][0]["n_events"] == len(plan)
    assert {"sync", "slack", "overtravel"} <= _families(lay)
    _, J = check_rows_jacobian(prob, w, lay, TOL)
    # every event row depends on the durations of its own phase and of the phases before it
    b = lay["blocks"][0]
    for k in range(len(plan)):
        cols = prob.tau_index[0][: k + 1]
        assert np.all(J[b["start"] + k, cols] != 0), k


def test_robust_problem_with_two_scenarios():
    """The nominal scenario and two hardware samples (:func:`ccl_opt.sizing.robust.scenario_of`,
    10 % pretension loss), the scenario rows tightened by a 5 % search margin."""
    tol = Tolerances(mass=0.03, inertia=0.05, spring=0.1, cable_stiffness=0.1, pretension=0.1)
    prob, w = sizing_problem(ccl_opt.paper_array(3), margin=0.05, allowable_load_N=500.0)
    f = sample_factors(tol, 3, 2, 11).to_dict("records")
    scs = [scenario_of(prob, fi, 0.1) for fi in f]
    for sc, fi in zip(scs, f):
        np.testing.assert_array_equal(sc.fT, [fi["f_T0_ccl1"], fi["f_T0_ccl2"]])
        np.testing.assert_allclose(sc.cT, sc.fT * 0.9, rtol=1e-15)  # installed: f_T0 (1 - loss)
    prob.set_scenarios([prob.scenarios[0]] + scs)
    w = np.r_[w, 1.0, 1.0]
    for j in (1, 2):
        w = L.plan_scenario(prob, w, j)
    w = _off_bounds(prob, w)
    lay = _layout(prob, w)
    assert len(lay["blocks"]) == 3
    g, J = check_rows_jacobian(prob, w, lay, TOL)
    # each scenario's block depends on its own phase duration only
    for b in lay["blocks"]:
        rows = slice(b["start"], b["end"])
        for jj, ix in enumerate(prob.tau_index):
            assert (np.max(np.abs(J[rows, ix])) > 0) == (jj == b["scenario"])
    # the slack rows use the installed pretension: the same hardware with another f_T0 moves
    # only the slack rows, by exactly shrink T0 (cT - cT') / T_ref
    sc1 = prob.scenarios[1]
    prob.set_scenarios([prob.scenarios[0], replace(sc1, cT=sc1.cT * 0.5), prob.scenarios[2]])
    g2, _ = prob.rows(w, lay, jac=False)
    shrink = 1.0 / ((1 + prob.opt.discretization_margin) * (1 + prob.margin))
    T0 = prob.design(w)["T0"]
    b = lay["blocks"][1]
    for r, (wi, fam) in enumerate(zip(b["row_window"], b["row_family"])):
        row = b["path_start"] + r
        if fam == "slack":
            c = int(b["windows"][wi, 0]) - prob.m
            assert g2[row] - g[row] == pytest.approx(shrink * T0[c] * sc1.cT[c] * 0.5 / prob.ref[1], rel=1e-12)
        else:
            assert g2[row] == g[row]


def test_smooth_cable_law_with_slack_strands():
    prob, w = sizing_problem(ccl_opt.paper_array(3), cable_law="smooth")
    assert not prob.reduced
    w = _off_bounds(prob, w)
    for j in prob.index["T0"]:  # T0 low enough that strands go slack: the softplus acts
        w[j] *= 0.2
    # the softplus's width (1e-3 T0) is a length scale of the rows, so the O(h^4) truncation
    # needs a smaller step: measured worst column 2.5e-5 at h = 1e-4, 2.3e-7 at 3e-5 (the h^4
    # of truncation), 2.6e-8 at 1e-5, 1.9e-7 at 1e-6 (round-off)
    check_rows_jacobian(prob, w, _layout(prob, w), TOL, step=1e-5)
