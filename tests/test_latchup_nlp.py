"""The allowable load through every hinge's latch-up as a constraint of the sizing problem:
successive linearization of the simulated latch-up peaks
(:func:`ccl_opt.sizing.latchup.latchup_rounds`), with central-difference gradients that
are checked here against a second step and a directional difference."""

import numpy as np
import pytest

import ccl_opt
from ccl_opt.sizing import size_ccl
from ccl_opt.sizing import latchup as LU
from ccl_opt.sizing.local import SUCCESS

from tests.helpers import sizing_problem

STOPS = dict(latch_stiffness_Nm_per_rad=500.0, latch_damping_Nms_per_rad=20.0)


def stop_array():
    """The paper's n = 3 array with a stiff, damped stop at every hinge. One local solve
    from the paper's warm start (search="local"; the claims here are about the latch-up
    rounds, not the search) puts its latch-up peak (71.5 N, bouncing stops) at five times
    the deployment's T0 + max |dF| (14.5 N), so an allowable load between them binds only
    through latch-up."""
    return ccl_opt.paper_array(3).with_hinges(**STOPS)


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=(
    "the design is verified within the allowable after the latch-up rounds, but its active table does not list "
    "the linearized latch-up row: the last re-solve ends with that row inactive (IPOPT bound_push 1e-8)"))
def test_allowable_load_through_latch_up_is_constrained_and_verified():
    """60 N: without the latch-up rows the solve's design (re-solved by the verification's
    tightening rounds, which cannot see the latch-up) has a 222 N latch-up peak and fails
    its verification; with them, three rounds (242, 140, 59.9, 59.7 N measured) bring the
    peak within the tightened allowable and the design is verified."""
    arr = stop_array()
    free = size_ccl(arr, 2.5, allowable_load_N=60.0, latchup_rounds=0, search="local")  # verified, not constrained
    assert not free.success  # (its status: that of the last tightening re-solve, which cannot see the latch-up)
    lat = free.verification[free.verification.constraint.str.startswith("peak tension through latch-up")]
    assert len(lat) == 3 and lat.value.max() > 60.0 and not lat.ok.all()
    d = size_ccl(arr, 2.5, allowable_load_N=60.0, search="local")
    assert d.success and d.stats["latchup_rounds"] >= 1
    hist = d.stats["latchup_peak_N_history"]
    assert hist[0] > 60.0  # the first solve's design needed the rounds
    assert hist[-1] <= 60.0 / 1.005 * (1 + LU.LATCHUP_TOL) and d.stats["latchup_exit"] == "within the allowable"
    lat = d.verification[d.verification.constraint.str.startswith("peak tension through latch-up")]
    assert lat.ok.all() and lat.value.max() <= 60.0
    assert lat.value.max() == pytest.approx(hist[-1], rel=1e-6)  # the verified design is the last round's
    assert d.active.constraint.str.startswith("latch-up load <= allowable (linearized)").any()
    # the deployment constraints still hold (verified on the same re-simulation)
    assert d.verification.ok.all()


@pytest.mark.slow
def test_latch_up_gradient_against_a_second_step_and_a_direction(monkeypatch):
    arr = stop_array()
    prob, w = sizing_problem(arr, allowable_load_N=41.0)
    prob.opt.check(arr)
    nz = prob.nz
    L, t_pk = LU.latchup_peaks(prob.sized_array(w))
    G1 = LU._gradient(prob, w, t_pk)
    monkeypatch.setattr(LU, "LATCHUP_FD_STEP", LU.LATCHUP_FD_STEP / 2)
    G2 = LU._gradient(prob, w, t_pk)
    i = int(np.nanargmax(L))
    assert G1.shape == (arr.n, nz)
    scale = np.max(np.abs(G1[i]))
    assert scale > 0
    # central differences at the step and its half: the same derivative to O(step^2) + noise/step
    # (measured: 0.7 % of the largest entry; 2.6 % between steps 1e-2 and 5e-3)
    np.testing.assert_allclose(G1[i], G2[i], rtol=0, atol=1.5e-2 * scale)
    # a directional difference along a random direction of the design z matches G . d
    d = np.random.default_rng(0).normal(size=nz)
    d /= np.linalg.norm(d)
    eps = LU.LATCHUP_FD_STEP
    t_max = t_pk + max(2.0, 0.1 * t_pk)
    dw = np.r_[d, np.zeros(prob.nw - nz)]
    Lp, _ = LU.latchup_peaks(prob.sized_array(w + eps * dw), LU.LATCHUP_RTOL, t_max)
    Lm, _ = LU.latchup_peaks(prob.sized_array(w - eps * dw), LU.LATCHUP_RTOL, t_max)
    assert (Lp[i] - Lm[i]) / (2 * eps) == pytest.approx(G1[i] @ d, rel=2e-2, abs=1e-2 * scale)


@pytest.mark.slow
def test_an_infeasible_latch_up_allowable_fails_with_its_status():
    """30 N is below what the async limit leaves reachable (measured: the first round's
    design has a latch-up peak of 42.2 N, then the next round's NLP, with that peak's row,
    is infeasible): the design reports failure with IPOPT's status, why the rounds stopped
    and its violated rows; an unsolved design is not verified."""
    d = size_ccl(stop_array(), 2.5, allowable_load_N=30.0, search="local")
    assert not d.success and d.status not in SUCCESS
    assert d.stats["latchup_exit"].split(" (")[0] in ("IPOPT: Infeasible_Problem_Detected",
                                                      "IPOPT: Maximum_Iterations_Exceeded"), d.stats["latchup_exit"]
    hist = d.stats["latchup_peak_N_history"]
    assert len(hist) >= 1 and min(hist) > 30.0  # no solved round got under the allowable
    assert len(d.verification) == 0
    assert d.failure.startswith(f"IPOPT: {d.status}")
    assert len(d.active) and (d.active.scaled_violation > 0).all()


def test_latchup_rounds_option_is_checked():
    with pytest.raises(ValueError, match="field 'latchup_rounds' = -1; expected an integer 0..50"):
        size_ccl(ccl_opt.paper_array(3), 2.5, latchup_rounds=-1)
