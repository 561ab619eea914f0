"""Flight physics: tension-only strands, pretension-dependent friction, latch-up of every
hinge. Cross-checks against the independent slack reference (peers/slack_reference.py)
and MuJoCo, energy balance with friction and latches, measured orders through the
transitions, smoothing error of the Coulomb laws, bad inputs."""

import math

import numpy as np
import pytest

from ccl_opt.array import Array, paper_array
from ccl_opt.model import build_model
from ccl_opt.simulation import loop, outputs
from ccl_opt.simulation import motorization_margin, simulate
from ccl_opt.sizing import paper_design


def paper_design_array(n: int) -> Array:
    base = paper_array(n)
    pdz = paper_design(base, 2.5)
    return base.with_ccls(stiffness_N_per_m=list(pdz.k_N_per_m), pretension_N=list(pdz.T0_N))


def with_friction(arr: Array, mu=0.005, r_bear=0.005, tau_h=0.005) -> Array:
    return arr.with_ccls(bearing_friction=mu, bearing_radius_a_m=r_bear, bearing_radius_b_m=r_bear).with_hinges(
        friction_torque_Nm=tau_h)


def with_stops(arr: Array, k=1000.0, c=50.0) -> Array:
    return arr.with_hinges(latch_stiffness_Nm_per_rad=k, latch_damping_Nms_per_rad=c)


def _q(arr, h, law, stop, locate=True):
    p = build_model(arr.n, law).layout.pack(arr)
    tr = loop.run(arr, p, "rk6", h, 120.0, 128, True, law, stop, locate)
    pk = outputs.peaks(tr)
    return tr, pk


# -- tension-only strands -------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("law", ["tension_only", "linear"])
def test_paper_n6_design_matches_slack_reference(law):
    """Deployment time and every max strand tension within 0.1 % of the independent
    reference (MuJoCo dynamics, own cable law, DOP853 with every transition an event)."""
    from ccl_opt.peers import slack_reference

    arr = paper_design_array(6)
    ref = slack_reference.deploy(arr, law=law)
    d = simulate(arr, cable_law=law)
    r = d.row()
    assert r["t_deploy_s"] == pytest.approx(ref.t_latch_s, rel=1e-3)
    assert abs(r["t_deploy_s"] / ref.t_latch_s - 1) < 1e-6  # measured 8.8e-9
    T = np.array([r[f"max_tension_ccl{i + 1}_N"] for i in range(5)])
    np.testing.assert_allclose(T, ref.max_tension_N, rtol=1e-3)
    np.testing.assert_allclose(T, ref.max_tension_N, rtol=1e-4)  # measured 1.4e-5
    if law == "tension_only":
        got = sorted((int(c), s) for c, s in zip(d.slack_intervals.ccl, d.slack_intervals.strand))
        assert got == sorted((c, s) for c, s, _, _ in ref.slack_intervals) == [(3, "-"), (5, "-")]
        for (c, s, t0, t1) in ref.slack_intervals:
            row = d.slack_intervals[(d.slack_intervals.ccl == c) & (d.slack_intervals.strand == s)].iloc[0]
            assert row.t_start_s == pytest.approx(t0, abs=1e-5) and row.t_end_s == pytest.approx(t1, abs=1e-5)


def test_tension_only_slack_intervals_and_strands():
    arr = paper_design_array(6)
    d = simulate(arr)  # the default law is tension-only
    assert d.cable_law == "tension_only" and d.row()["cable_law"] == "tension_only"
    h = d.history
    sl = d.slack_intervals
    assert list(sl.ccl) == [3, 5] and list(sl.strand) == ["-", "-"]
    assert (sl.max_excess_N > 0).all() and (sl.t_end_s > sl.t_start_s).all()
    # strand tensions never below zero, and the slack strand carries nothing inside its interval
    for i in range(5):
        assert h[f"T_plus_ccl{i + 1}_N"].min() >= 0 and h[f"T_minus_ccl{i + 1}_N"].min() >= 0
    iv = sl.iloc[0]
    inside = (h.t_s > iv.t_start_s + 1e-6) & (h.t_s < iv.t_end_s - 1e-6)
    assert inside.any() and (h.loc[inside, "T_minus_ccl3_N"] == 0).all()
    # the CCL torque is ra (T+ - T-): with a slack strand, ra T+ = ra (T0 + |dF|)
    np.testing.assert_allclose(h.loc[inside, "tau_ccl3_Nm"], 0.025 * h.loc[inside, "T_plus_ccl3_N"], rtol=1e-12)
    assert d.row()["energy_rel_error"] < 1e-6
    lin = simulate(arr, cable_law="linear")
    assert lin.row()["t_deploy_s"] != d.row()["t_deploy_s"]


def test_order_kept_through_slack_transitions():
    """rk6 with every transition located keeps order ~6 through the slack and re-taut
    kinks; stepping straight over them does not (measured, printed)."""
    arr = paper_design_array(6)
    hs = [0.02, 0.01, 0.005]
    tr_r, _ = _q(arr, 0.02 / 32, "tension_only", "latch1")
    ref = tr_r.t[tr_r.k_latch1]
    err = []
    for h in hs:
        tr, _ = _q(arr, h, "tension_only", "latch1")
        assert any(e["kind"] == "strand" for e in tr.events)
        err.append(abs(tr.t[tr.k_latch1] - ref))
    orders = [math.log2(err[i] / err[i + 1]) for i in range(2)]
    print("t_deploy errors", err, "orders", orders)
    assert min(orders) > 5.0, (err, orders)


# -- friction -----------------------------------------------------------------------------------
def test_friction_energy_balance_and_pretension_dependence():
    arr = with_friction(paper_array(4))
    d = simulate(arr)
    r = d.row()
    assert d.latched and r["energy_rel_error"] < 1e-6 and r["W_friction_J"] < 0
    # bearing friction grows with the pretension: capacity at hinge 2 = tau_h + mu r (2 T0) (both CCLs, taut)
    h = d.history
    np.testing.assert_allclose(h.F_fric2_Nm.iloc[1], 0.005 + 0.005 * 0.005 * 2 * 100.0 * 2, rtol=1e-12)
    hi = simulate(with_friction(paper_array(4, pretension_N=400.0)))
    assert hi.row()["t_deploy_s"] > r["t_deploy_s"]
    assert hi.row()["mos_sim_min"] < r["mos_sim_min"]
    free = simulate(paper_array(4))
    assert free.row()["t_deploy_s"] < r["t_deploy_s"] and free.row()["mos_sim_min"] == math.inf


def test_friction_smoothing_error_goes_to_zero_with_the_width():
    """The smoothed Coulomb law tends to the exact one as its width w_s -> 0: the
    deployment time converges, the differences shrink about linearly in w_s."""
    base = with_friction(paper_array(3), mu=0.01, tau_h=0.01)
    from dataclasses import replace

    ws = [1e-2, 1e-3, 1e-4, 1e-5]
    t = [simulate(replace(base, friction_width_rad_s=w)).row()["t_deploy_s"] for w in ws]
    d = [abs(t[i] - t[-1]) for i in range(3)]
    print("t_deploy vs width", t, d)
    assert d[0] > d[1] > d[2]
    assert d[1] < 0.3 * d[0] and d[2] < 0.3 * d[1]


def test_simulated_motorization_margin():
    arr = with_friction(paper_array(4))
    d = simulate(arr)
    mm = motorization_margin(d, arr)
    assert list(mm.hinge) == [1, 2, 3, 4]
    # at the minimum: MoS = 0.8 drive / (2 * 3 * F) - 1, and the drive is the spring torque
    k = mm.iloc[1]
    assert k.mos == pytest.approx(0.8 * k.drive_Nm / k.resist_Nm - 1, rel=1e-12)
    assert d.row()["mos_sim_hinge2"] == pytest.approx(k.mos)
    # taut strands load the bearings with 2 T0: the simulated margin equals the static one
    # (spring torque smallest at theta = 0: 0.081 N*m)
    F2 = 0.005 + 0.005 * 0.005 * 200 * 2
    assert k.mos == pytest.approx(0.8 * 0.081 / (6 * F2) - 1, rel=1e-3)


# -- latch-up ---------------------------------------------------------------------------------
def test_settled_latch_up_energy_and_report():
    arr = with_friction(with_stops(paper_array(3), k=500.0, c=20.0))
    d = simulate(arr, stop="settled")
    r = d.row()
    assert d.settled and r["settled"] and r["stop"] == "settled"
    assert r["energy_rel_error"] < 1e-6
    lat = d.latches
    assert list(lat.hinge) == [1, 2, 3]
    assert (lat.latch_speed_rad_s > 0).all() and (lat.peak_latch_torque_Nm > 0).all()
    assert (lat.contacts >= 1).all()
    # latch1 ends where the settled run first touches hinge 1's stop
    d1 = simulate(arr)
    assert d1.row()["t_deploy_s"] == pytest.approx(r["t_latch_hinge1_s"], rel=1e-4)
    assert r["t_end_s"] > r["t_deploy_s"]
    # the Kelvin-Voigt stop force at contact is c * latch speed (it jumps there)
    lat1 = lat.iloc[0]
    assert lat1.peak_latch_torque_Nm >= 20.0 * lat1.latch_speed_rad_s * (1 - 1e-6)


def test_order_kept_through_latches():
    arr = with_stops(paper_array(3), k=500.0, c=20.0)
    hs = [4e-3, 2e-3, 1e-3]
    ref_tr, ref_pk = _q(arr, 1e-3 / 8, "tension_only", "settled")
    ref = np.array(ref_pk["fL"])
    err = []
    for h in hs:
        tr, pk = _q(arr, h, "tension_only", "settled")
        err.append(np.max(np.abs(np.array(pk["fL"]) - ref) / ref))
    orders = [math.log2(err[i] / err[i + 1]) for i in range(2)]
    print("peak latch torque errors", err, "orders", orders)
    assert min(orders) > 3.5, (err, orders)


def test_settled_needs_a_stop_at_every_hinge():
    with pytest.raises(ValueError, match="hinge 1 has field 'latch_stiffness_Nm_per_rad'"):
        simulate(paper_array(3), stop="settled")
    with pytest.raises(ValueError, match="field 'stop'"):
        simulate(paper_array(3), stop="forever")
    with pytest.raises(ValueError, match="field 'cable_law'"):
        simulate(paper_array(3), cable_law="rubber")


# -- bad inputs ---------------------------------------------------------------------------------
@pytest.mark.parametrize("field, value, msg", [
    ("bearing_friction", -0.1, "CCL-1: field 'bearing_friction' = -0.1 must be >= 0"),
    ("bearing_friction", 1.5, "CCL-1: field 'bearing_friction' = 1.5; expected 0 <= mu <= 1"),
    ("bearing_radius_a_m", 0.06, "CCL-1: field 'bearing_radius_a_m' = 0.06 is larger than its pulley"),
    ("bearing_radius_b_m", -1e-3, "CCL-1: field 'bearing_radius_b_m' = -0.001 must be >= 0"),
    ("bearing_radius_b_m", 0.03, "CCL-1: field 'bearing_radius_b_m' = 0.03 is larger than its pulley"),
])
def test_bad_ccl_friction_fields(field, value, msg):
    arr = paper_array(3)
    with pytest.raises(ValueError, match=msg.replace("(", r"\(")):
        arr.with_ccls(**{field: [value, 0.0]})


@pytest.mark.parametrize("field, value, msg", [
    ("friction_torque_Nm", -0.01, "hinge 1: field 'friction_torque_Nm' = -0.01 must be >= 0"),
    ("latch_stiffness_Nm_per_rad", -5.0, "hinge 1: field 'latch_stiffness_Nm_per_rad' = -5.0 must be >= 0"),
    ("latch_damping_Nms_per_rad", -1.0, "hinge 1: field 'latch_damping_Nms_per_rad' = -1.0 must be >= 0"),
    ("latch_damping_Nms_per_rad", 3.0, "hinge 1: field 'latch_damping_Nms_per_rad' = 3.0 needs a latch stop"),
    ("friction_torque_Nm", float("nan"), "hinge 1: field 'friction_torque_Nm' = nan must be a finite number"),
])
def test_bad_hinge_fields(field, value, msg):
    arr = paper_array(3)
    with pytest.raises(ValueError, match=msg):
        arr.with_hinges(**{field: [value, 0.0, 0.0]})


@pytest.mark.parametrize("w", [0.0, -1e-3, 2.0, float("inf")])
def test_bad_friction_width(w):
    from dataclasses import replace

    with pytest.raises(ValueError, match="array: field 'friction_width_rad_s'"):
        replace(paper_array(3), friction_width_rad_s=w)


@pytest.mark.slow
def test_latch_up_matches_mujoco_soft_joint_limits():
    """MuJoCo with the latch stops as soft joint limits (negative solref, constant
    impedance 1e-4, see peers/mujoco.latch_solref), linear cables: latch times and peak
    latch torques of every hinge (measured at MuJoCo dt = 1e-4 s, RK4: times within 4e-6;
    hinges 1-2 speeds and torques within 0.1 %, hinge 3 -- the last to latch, after the
    two contact jumps at hinges 1-2 that MuJoCo's fixed step straddles -- 1.9 % in speed
    and 1.6 % in torque; ccl_opt's values are converged to 1e-12 in its own step and
    MuJoCo's are the same at dt = 2e-5 s: MuJoCo's hinge 3 touches 47 us earlier while it
    accelerates at ~650 rad/s^2, pulled by the stops of hinges 1-2 through CCL-2; the
    O(1e-4) force error of MuJoCo's soft limits is the likely source)."""
    from ccl_opt.peers import mujoco as mujoco_peer

    arr = with_stops(paper_array(3), k=500.0, c=20.0)
    d = simulate(arr, cable_law="linear", stop="settled")
    lat = d.latches
    mj = mujoco_peer.latch_up(arr, 1e-4, float(lat.t_latch_s.max()) + 1.0)
    np.testing.assert_allclose(mj["t_latch_s"], lat.t_latch_s, rtol=2e-5)
    np.testing.assert_allclose(mj["latch_speed_rad_s"][:2], lat.latch_speed_rad_s[:2], rtol=2e-3)
    np.testing.assert_allclose(mj["latch_speed_rad_s"], lat.latch_speed_rad_s, rtol=3e-2)
    np.testing.assert_allclose(mj["peak_latch_torque_Nm"], lat.peak_latch_torque_Nm, rtol=3e-2)


def test_mjcf_latch_stops_are_soft_limits_at_zero():
    from ccl_opt.peers import mujoco as mujoco_peer

    arr = with_stops(paper_array(3), k=500.0, c=20.0)
    xml = mujoco_peer.mjcf(arr, latch_stops=True, solref=mujoco_peer.latch_solref(arr))
    assert xml.count('limited="true"') == 3 and 'range="0 4"' in xml and 'range="-4 0"' in xml
    assert 'constraint="disable"' not in xml
    assert 'limited="true"' not in mujoco_peer.mjcf(arr)  # the default chain stays unconstrained
