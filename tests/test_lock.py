"""The perfect-lock latch: every hinge locks at theta_i = 0 with a plastic
impact (:func:`ccl_opt.simulation.lock_impact`) and is held (the model's lock mask).

Checked against the impact's own conservation laws, an independent reference (MuJoCo's
dynamics, the impact solved as a KKT system, scipy DOP853 with the locks as events:
``ccl_opt.peers.slack_reference``), the energy balance with the impact losses, and the
convergence order through the lock events."""

import math

import numpy as np
import pytest

import ccl_opt
from ccl_opt.simulation import loop, outputs
from ccl_opt.array import Hinge
from ccl_opt.model import build_model
from ccl_opt.simulation import lock_impact, simulate
from tests.test_physics import paper_design_array

FRICTION = dict(bearing_friction=0.003, bearing_radius_a_m=0.004, bearing_radius_b_m=0.004)


def locked(arr):
    return arr.with_hinges(latch_lock=True)


def test_impact_keeps_free_momentum_holds_the_locks_and_loses_energy():
    rng = np.random.default_rng(3)
    for n in (2, 4, 6):
        A = rng.normal(size=(n, n))
        M = A @ A.T + n * np.eye(n)
        v = rng.normal(size=n)
        for L in ([0], [n - 1], list(range(0, n, 2))):
            plus, iota, dE = lock_impact(M, v, L)
            free = [i for i in range(n) if i not in L]
            assert np.all(plus[L] == 0.0)
            # impulses only at the locks: the free rows of M dtheta are unchanged
            np.testing.assert_allclose((M @ (plus - v))[free], 0.0, atol=1e-12 * np.abs(M @ v).max())
            np.testing.assert_allclose((M @ (plus - v))[L], iota, rtol=1e-10, atol=1e-12)
            T0, T1 = 0.5 * v @ M @ v, 0.5 * plus @ M @ plus
            assert dE == pytest.approx(T0 - T1, rel=1e-12) and dE > 0
            # Gauss: of the velocities with the locks held, the closest to dtheta- in the M metric
            for _ in range(5):
                w = plus + rng.normal(size=n) * 1e-3
                w[L] = 0.0
                assert (w - v) @ M @ (w - v) > (plus - v) @ M @ (plus - v)
    # locking a hinge at rest changes nothing
    M = np.diag([1.0, 2.0, 3.0])
    plus, iota, dE = lock_impact(M, np.array([0.0, 1.0, -1.0]), [0])
    np.testing.assert_array_equal(plus, [0.0, 1.0, -1.0])
    np.testing.assert_array_equal(iota, [0.0])
    assert dE == 0.0


def _compare(arr, rtol):
    from ccl_opt.peers import slack_reference

    d = simulate(arr, stop="settled")
    ref = slack_reference.deploy(arr, locks=True)
    L = d.latches.set_index("hinge").sort_index()
    assert list(L.index) == list(range(1, arr.n + 1)) and (L.contacts == 1).all()
    np.testing.assert_allclose(L.t_latch_s, ref.t_lock_s, rtol=rtol)
    np.testing.assert_allclose(L.latch_impulse_Nms, ref.impulse_Nms, rtol=rtol)
    np.testing.assert_allclose(L.latch_speed_rad_s, ref.lock_speed_rad_s, rtol=rtol)
    r = d.row()
    T = np.array([r[f"max_tension_ccl{i + 1}_N"] for i in range(arr.n - 1)])
    np.testing.assert_allclose(T, ref.max_tension_N, rtol=rtol)
    assert d.settled and r["t_end_s"] == pytest.approx(np.nanmax(ref.t_lock_s), rel=rtol)
    return d, ref


def test_paper_n3_locks_match_the_independent_reference():
    """At simulate's default accuracy (rtol 1e-4) every lock time, impulse, latch speed
    and max strand tension is within rtol of the reference (measured: 6e-8, 2.5e-6,
    2.5e-6, 2.2e-6)."""
    _compare(locked(ccl_opt.paper_array(3)), 1e-4)


@pytest.mark.slow
def test_paper_n6_design_locks_through_slack_match_the_independent_reference():
    """The paper's n = 6 design: two strands go slack, then all six hinges lock (hinge 1
    last); within 1e-4 (measured: lock times 2e-8, impulses 1.4e-6, tensions 1.2e-5)."""
    d, ref = _compare(locked(paper_design_array(6)), 1e-4)
    got = sorted((int(c), s) for c, s in zip(d.slack_intervals.ccl, d.slack_intervals.strand))
    assert got == sorted((c, s) for c, s, _, _ in ref.slack_intervals) == [(3, "-"), (5, "-")]


def test_locked_hinges_are_held_and_the_run_ends_at_the_last_lock():
    arr = locked(ccl_opt.paper_array(4)).with_ccls(**FRICTION)
    d = simulate(arr, stop="settled")
    h, L = d.history, d.latches.set_index("hinge")
    for i in range(1, 5):
        after = h.t_s > L.t_latch_s[i]
        assert after.any() or L.t_latch_s[i] == h.t_s.iloc[-1]
        assert (h.loc[after, f"theta{i}_deg"] == 0.0).all() and (h.loc[after, f"dtheta{i}_rad_s"] == 0.0).all()
        # the lock holds: its torque is reported, and it is the spring's residual torque when all are held
        assert L.peak_latch_torque_Nm[i] > 0 and L.latch_impulse_Nms[i] > 0
    last = h.iloc[-1]
    assert d.settled and last.t_s == L.t_latch_s.max()
    # at rest with every hinge held, each lock balances the hinge's static torques (spring,
    # stretched cables): f_L = sign(theta_i(0)) lambda_i = -sign(theta_i(0)) tau_i
    model = build_model(4, "tension_only")
    x = np.r_[[math.radians(last[f"theta{i}_deg"]) for i in range(1, 5)], np.zeros(4)]
    tau = np.array(model.hinge_torque(x, model.layout.pack(arr))[0]).ravel()
    for i, hg in enumerate(arr.hinges):
        assert last[f"tau_latch{i + 1}_Nm"] == pytest.approx(-math.copysign(1, hg.stowed_angle_rad) * tau[i],
                                                            rel=1e-9, abs=1e-12)
    r = d.row()
    for i in range(1, 5):
        assert r[f"latch_impulse_hinge{i}_Nms"] == L.latch_impulse_Nms[i]
        assert r[f"t_latch_hinge{i}_s"] == L.t_latch_s[i]
    # the deployment time is hinge 1's lock, as with stop="latch1"
    assert r["t_deploy_s"] == L.t_latch_s[1]


def test_energy_balance_with_friction_slack_and_lock_impacts():
    """E(t) - E(0) = W_nc(t) - (kinetic energy lost in the impacts), to 1e-6 relative at
    the default step, with friction, the tension-only law and six locks (measured 1e-7)."""
    arr = locked(paper_design_array(6)).with_ccls(**FRICTION).with_hinges(friction_torque_Nm=0.002)
    d = simulate(arr, stop="settled")
    r = d.row()
    assert d.settled and r["slack"] and r["W_friction_J"] < 0
    assert r["energy_rel_error"] <= 1e-6
    # the impact losses are real: without them the balance is off by their sum
    p = build_model(6, "tension_only").layout.pack(arr)
    tr = loop.run(arr, p, "rk6", r["dt_s"], 120.0, 128, True, "tension_only", "settled")
    lost = sum(ev["dE_J"] for ev in tr.events if ev["kind"] == "lock")
    E0 = abs(float(tr.out["E"].ravel()[0]))
    assert lost / E0 > 1e-3 and outputs.energy_error(tr) <= 1e-6
    for ev in tr.events:
        if ev["kind"] == "lock":
            ev["dE_J"] = 0.0
    assert outputs.energy_error(tr) > 0.5 * lost / E0


def test_convergence_order_through_the_locks():
    """Fixed-step rk4 through three lock events (tension-only law, bearing friction):
    the lock times and impulses and the energy balance converge at order >= 3.5
    (measured 3.8-3.9 over the last two halvings)."""
    arr = locked(ccl_opt.paper_array(3)).with_ccls(**FRICTION)
    p = build_model(3, "tension_only").layout.pack(arr)

    def q(h):
        tr = loop.run(arr, p, "rk4", h, 60.0, 128, True, "tension_only", "settled")
        imp = {ev["index"]: ev["impulse_Nms"] for ev in tr.events if ev["kind"] == "lock"}
        return np.array([tr.first_contact[i] for i in range(3)] + [imp[i] for i in range(3)]), outputs.energy_error(tr)

    ref, _ = q(0.0005)
    errs, energy = [], []
    for h in (0.01, 0.005, 0.0025):
        v, e = q(h)
        errs.append(np.max(np.abs(v / ref - 1)))
        energy.append(e)
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    e_orders = np.log2(np.array(energy[:-1]) / np.array(energy[1:]))
    assert np.all(orders >= 3.5), orders
    assert np.all(e_orders >= 3.5), e_orders


def test_latch1_run_holds_hinges_that_lock_before_hinge1():
    """stop="latch1" keeps the paper's end (theta_1 = 0); a hinge that locks earlier is
    held from then on, instead of swinging through its deployed angle."""
    arr = ccl_opt.paper_array(3)
    free = simulate(arr)
    held = simulate(locked(arr))
    h = held.history
    L = held.latches.set_index("hinge")
    assert 2 in L.index and L.t_latch_s[2] < held.row()["t_deploy_s"]  # hinge 2 locks first (paper n = 3)
    assert (h.loc[h.t_s > L.t_latch_s[2], "theta2_deg"] == 0.0).all()
    assert free.history.theta2_deg.iloc[-1] * math.copysign(1, arr.hinges[1].stowed_angle_rad) < 0  # overshoot
    assert held.row()["t_deploy_s"] > free.row()["t_deploy_s"]


def test_ensemble_hands_back_arrays_whose_hinges_lock_before_hinge1():
    from ccl_opt.simulation.ensemble import simulate_rows

    reasons = []
    assert simulate_rows([locked(ccl_opt.paper_array(3))] * 2, reasons=reasons) == [None, None]
    assert all("lock" in r for r in reasons)


def test_lock_input_errors_name_the_field():
    with pytest.raises(ValueError, match="hinge 2: field 'latch_lock' = True excludes a latch stop"):
        ccl_opt.paper_array(3).with_hinges(latch_stiffness_Nm_per_rad=[0, 500, 0], latch_lock=[False, True, False])
    with pytest.raises(ValueError, match="field 'latch_lock' = 'yes'; expected True or False"):
        Hinge(1.0, 0.1, 1.0, latch_lock="yes").validated("hinge 1")
    with pytest.raises(ValueError, match="hinge 1 has field 'latch_stiffness_Nm_per_rad' = 0.0 and 'latch_lock'"):
        simulate(ccl_opt.paper_array(3), stop="settled")
