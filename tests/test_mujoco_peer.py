"""The MuJoCo peer (ccl_opt.peers.mujoco) against the CasADi model (ccl_opt.model).

MuJoCo builds the chain with its own multibody code (joint springs, fixed tendons, a
motor for the RHDA), so agreement of the accelerations at arbitrary states checks
Eqs. 21-29 of the model end to end.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from ccl_opt import paper_array  # noqa: E402
from ccl_opt.peers import mujoco as mp  # noqa: E402
from ccl_opt.array import CCL, RHDA, Array, Body, Hinge  # noqa: E402
from ccl_opt.model import build_model  # noqa: E402

RTOL = 1e-10


def unequal_array(damped: bool = True, rhda: bool = True) -> Array:
    """Four unequal bodies, unequal pulleys, optional damping everywhere and an RHDA."""
    bodies = (
        Body(1.9, 0.07, 0.71, 0.35),
        Body(9.3, 1.10, 1.12, 0.58),
        Body(13.1, 1.71, 1.41, 0.80),
        Body(7.7, 0.93, 0.97, 0.41),
    )
    stow = np.deg2rad([90.0, -170.0, 175.0, -180.0])
    c = 1.0 if damped else 0.0
    hinges = (
        Hinge(0.16, -0.09, stow[0], 0.02 * c),
        Hinge(0.08, 0.05, stow[1], 0.011 * c),
        Hinge(0.07, -0.07, stow[2], 0.0),
        Hinge(0.09, 0.06, stow[3], 0.03 * c),
    )
    rb = (0.024, 0.031, 0.027)
    ccls = tuple(
        CCL(-rb[i] * stow[i + 1] / stow[i], rb[i], k, t0, cc * c)
        for i, (k, t0, cc) in enumerate(((6e4, 80.0, 3.0), (3e4, 50.0, 0.0), (9e4, 120.0, 7.5)))
    )
    return Array(bodies, hinges, ccls, RHDA(0.35, 0.4) if rhda else RHDA())


ARRAYS = {
    "paper3": lambda: paper_array(3, cable_stiffness_N_per_m=2e4, pretension_N=50.0),
    "paper6": lambda: paper_array(6, cable_stiffness_N_per_m=1e5, pretension_N=100.0),
    "unequal_damped_rhda": lambda: unequal_array(),
}


def random_states(arr: Array, rng: np.random.Generator, k: int = 8):
    """Near-synchronous states (cable torques comparable to the inertial ones) and
    arbitrary states (cable torques dominate)."""
    n = arr.n
    c = arr.sync_ratios
    for _ in range(k):
        th1 = rng.uniform(0.0, arr.stowed_angles_rad[0])
        th = c * th1 + rng.normal(scale=1e-3, size=n)
        dth = c * rng.uniform(-0.5, 0.0) + rng.normal(scale=1e-2, size=n)
        yield th, dth
    for _ in range(k):
        yield rng.uniform(-4.0, 4.0, n), rng.uniform(-3.0, 3.0, n)


def rel_err(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


# ------------------------------------------------------------------------------ MJCF
def test_mjcf_is_in_radians_and_compiles_to_the_array():
    arr = unequal_array()
    xml = mp.mjcf(arr)
    root = ET.fromstring(xml)
    assert root.find("compiler").get("angle") == "radian"
    m, d = mp.build(arr)
    # springref in radians (a degree reading would scale it by pi/180)
    np.testing.assert_array_equal(m.qpos_spring, [h.neutral_angle_rad for h in arr.hinges])
    np.testing.assert_array_equal(m.jnt_stiffness, [h.stiffness_Nm_per_rad for h in arr.hinges])
    # cable rest length 0 (the MJCF default -1 would take the length at qpos_spring)
    np.testing.assert_array_equal(m.tendon_lengthspring, 0.0)
    np.testing.assert_array_equal(m.tendon_stiffness, [2 * c.stiffness_N_per_m for c in arr.ccls])
    np.testing.assert_array_equal(m.tendon_damping, [2 * c.damping_Ns_per_m for c in arr.ccls])
    np.testing.assert_array_equal(m.dof_armature, 0.0)
    np.testing.assert_array_equal(m.dof_frictionloss, 0.0)
    np.testing.assert_array_equal(m.jnt_limited, 0)
    np.testing.assert_array_equal(m.tendon_limited, 0)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    np.testing.assert_array_equal(m.opt.gravity, 0.0)
    np.testing.assert_array_equal(d.qpos, arr.stowed_angles_rad)
    np.testing.assert_array_equal(m.body_mass[1:], [b.mass_kg for b in arr.bodies])
    np.testing.assert_array_equal(m.body_inertia[1:, 2], [b.inertia_kgm2 for b in arr.bodies])
    np.testing.assert_array_equal(m.body_ipos[1:, 0], [b.com_m for b in arr.bodies])


def test_tendon_force_is_minus_2k_L():
    """Tendon length, generalized spring/damper forces and the RHDA against Eq. 29 / the model."""
    arr = unequal_array()
    n = arr.n
    model = build_model(n)
    p = model.layout.pack(arr)
    m, d = mp.build(arr)
    rng = np.random.default_rng(11)
    ra = np.array([c.radius_a_m for c in arr.ccls])
    rb = np.array([c.radius_b_m for c in arr.ccls])
    k = np.array([c.stiffness_N_per_m for c in arr.ccls])
    cc = np.array([c.damping_Ns_per_m for c in arr.ccls])
    for th, dth in random_states(arr, rng, 4):
        d.qpos[:] = th
        d.qvel[:] = dth
        mujoco.mj_forward(m, d)
        L = ra * th[:-1] + rb * th[1:]
        dL = ra * dth[:-1] + rb * dth[1:]
        np.testing.assert_allclose(d.ten_length, L, rtol=1e-14, atol=0)
        np.testing.assert_allclose(d.ten_velocity, dL, rtol=1e-14, atol=0)
        f = -2 * k * L - 2 * cc * dL  # tendon force
        dF, tau_c, _ = (np.array(x).ravel() for x in model.ccl(th, dth, p))
        # near sync L is a small difference of large terms: measure roundoff against them
        sF = np.max(k * (ra * abs(th[:-1]) + rb * abs(th[1:])) + cc * (ra * abs(dth[:-1]) + rb * abs(dth[1:])))
        assert np.max(np.abs(f / 2 - dF)) < 1e-13 * sF
        assert np.max(np.abs(mp.cable_force_change(arr, th, dth) - dF)) < 1e-13 * sF
        tau, tau_s, _ = (np.array(x).ravel() for x in model.hinge_torque(np.r_[th, dth], p))
        assert rel_err(d.qfrc_passive + d.qfrc_actuator, tau) < RTOL
        # the tendon alone: J^T f equals the model's CCL torque. MuJoCo 4 stores ten_J
        # sparse (structure in mjModel.ten_J_rownnz/rowadr/colind).
        tenJ = np.zeros((m.ntendon, m.nv))
        mujoco.mju_sparse2dense(tenJ, d.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)
        np.testing.assert_array_equal(tenJ, np.diag(ra) @ np.eye(n - 1, n) + np.diag(rb) @ np.eye(n - 1, n, 1))
        assert np.max(np.abs(tenJ.T @ f - tau_c)) < 1e-13 * 4 * max(ra.max(), rb.max()) * sF


# ------------------------------------------------------------------------------ qacc
@pytest.mark.parametrize("name", list(ARRAYS))
def test_model_rhs_equals_mujoco_qacc(name):
    arr = ARRAYS[name]()
    n = arr.n
    model = build_model(n)
    p = model.layout.pack(arr)
    m, d = mp.build(arr)
    rng = np.random.default_rng(list(ARRAYS).index(name) + 101)
    for th, dth in random_states(arr, rng):
        d.qpos[:] = th
        d.qvel[:] = dth
        d.ctrl[:] = arr.rhda.torque_Nm
        mujoco.mj_forward(m, d)
        xdot = np.array(model.rhs(np.r_[th, dth], p)).ravel()
        np.testing.assert_array_equal(xdot[:n], dth)
        e = rel_err(d.qacc, xdot[n:])
        assert e < RTOL, (name, th, dth, e)
    # the helper gives the same numbers
    th, dth = next(random_states(arr, rng, 1))
    assert rel_err(mp.qacc(arr, th, dth), np.array(model.rhs(np.r_[th, dth], p)).ravel()[n:]) < RTOL


# ------------------------------------------------------------------------------ rollouts
def test_energy_conserved_undamped():
    """Undamped, no RHDA: total energy (model's energy Function and MuJoCo's own) is constant."""
    arr = unequal_array(damped=False, rhda=False)
    assert arr.conservative
    n = arr.n
    model = build_model(n)
    p = model.layout.pack(arr)
    rng = np.random.default_rng(5)
    # start off-sync and moving, so the cables and all couplings are exercised
    x0 = np.r_[arr.stowed_angles_rad + rng.normal(scale=2e-3, size=n), rng.normal(scale=0.3, size=n)]
    dt, nsteps = 1e-4, 3000
    t, q, v = mp.rollout(arr, dt, nsteps, x0=x0)
    assert t.shape == (nsteps + 1,) and q.shape == v.shape == (nsteps + 1, n)
    np.testing.assert_allclose(t[-1], nsteps * dt, rtol=1e-12)
    np.testing.assert_array_equal(np.r_[q[0], v[0]], x0)
    X = np.hstack([q, v]).T
    T, U = (np.array(z).ravel() for z in model.energy.map(X.shape[1])(X, p))
    E = T + U
    assert np.ptp(U) > 1e-2 * E[0]  # energy really moves between forms
    assert np.max(np.abs(E - E[0])) / E[0] < 1e-6
    # MuJoCo's own energy bookkeeping agrees with the model's energy
    m, d = mp.build(arr)
    m.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    for j in (0, nsteps // 2, nsteps):
        d.qpos[:], d.qvel[:] = q[j], v[j]
        mujoco.mj_forward(m, d)
        assert abs(d.energy[0] - U[j]) < 1e-12 * E[0]
        assert abs(d.energy[1] - T[j]) < 1e-12 * E[0]


def test_rollout_matches_rk4_of_model_rhs():
    """Same method (classical RK4), same step, same ODE: trajectories agree to roundoff."""
    arr = unequal_array()
    n = arr.n
    model = build_model(n)
    p = model.layout.pack(arr)
    f = lambda x: np.array(model.rhs(x, p)).ravel()  # noqa: E731
    dt, nsteps = 2e-3, 400
    t, q, v = mp.rollout(arr, dt, nsteps)
    x = np.r_[arr.stowed_angles_rad, np.zeros(n)]
    for j in range(nsteps):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    ref = np.r_[q[-1], v[-1]]
    assert np.max(np.abs(x - ref)) < 1e-10 * np.max(np.abs(ref)), np.max(np.abs(x - ref))
    assert np.max(np.abs(q[-1] - q[0])) > 1e-3  # it actually moved


def test_simulate_to_latch_paper6():
    arr = paper_array(6, cable_stiffness_N_per_m=1e5)
    r = mp.simulate_to_latch(arr, 1e-3)
    assert r["latched"]
    assert 0.0 < r["t_latch_s"] < r["t"][-1] and r["t"][-2] < r["t_latch_s"]
    assert abs(r["theta_latch_rad"][0]) < 1e-12
    assert r["qpos"][-2, 0] > 0.0 >= r["qpos"][-1, 0]
    assert r["max_abs_dF_N"].shape == (5,)
    np.testing.assert_allclose(
        r["max_abs_dF_N"], np.max(np.abs(r["dF"][:-1]), axis=0), rtol=1e-2
    )  # latch state only adds the last fraction of a step
    # the step size does not matter at this accuracy (RK4 + Hermite crossing)
    r2 = mp.simulate_to_latch(arr, 5e-4)
    assert abs(r2["t_latch_s"] - r["t_latch_s"]) < 1e-8
    np.testing.assert_allclose(r2["max_abs_dF_N"], r["max_abs_dF_N"], rtol=1e-6)
    # chunking does not change the result
    r3 = mp.simulate_to_latch(arr, 1e-3, chunk_steps=777)
    assert r3["t_latch_s"] == r["t_latch_s"]
    np.testing.assert_array_equal(r3["max_abs_dF_N"], r["max_abs_dF_N"])


def test_simulate_to_latch_not_latched():
    arr = paper_array(3)
    r = mp.simulate_to_latch(arr, 1e-3, t_max_s=0.5)
    assert not r["latched"] and np.isnan(r["t_latch_s"])
    assert r["n_steps"] == 500 and r["qpos"].shape == (501, 3)
