"""M(theta) of Eq. 22 and V of Eq. 23 against independent constructions.

References, none of which calls ccl_opt.model:
  (a) MuJoCo's mj_fullM on the MJCF of the same chain (ccl_opt.peers.mujoco);
  (b) the Hessian w.r.t. dtheta of a freshly written kinetic energy
      T = sum 1/2 m_i |v_c^i|^2 + 1/2 J_i alpha_dot_i^2, with r_c^i from body positions
      (Eq. 9 built as R^i + A^i E^i) and v_c^i = (d r_c^i / d theta) dtheta by CasADi AD;
  (c) the classical geometric Jacobian in numpy: joint k moves the mass centre of body
      i >= k with velocity z x (r_c^i - R^k) per unit dtheta_k and turns it at unit rate,
      M = sum_i m_i Jv_i^T Jv_i + J_i Jw_i^T Jw_i.
V is checked against the Lagrangian: V = (dM/dt) dtheta - dT/dtheta, with both terms by
AD on (b)'s T. Arrays have unequal random bodies; all RNGs are seeded.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from ccl_opt.array import CCL, Array, Body, Hinge
from ccl_opt.model import build_model

RTOL = 1e-10
NS = list(range(2, 9))


def random_array(n: int, rng: np.random.Generator) -> Array:
    """Unequal bodies, alternating-sign stowed angles, pulley radii matching the folds."""
    bodies = []
    for _ in range(n):
        length = rng.uniform(0.3, 2.0)
        bodies.append(Body(rng.uniform(0.5, 20.0), rng.uniform(0.01, 2.0), length, rng.uniform(0.0, length)))
    sgn = 1.0
    stow = []
    for _ in range(n):
        stow.append(sgn * rng.uniform(0.3, 3.1))
        sgn = -sgn
    hinges = [
        Hinge(rng.uniform(0.05, 0.5), rng.uniform(-0.1, 0.1), stow[i], rng.uniform(0.0, 0.1)) for i in range(n)
    ]
    ccls = []
    for i in range(n - 1):
        rb = rng.uniform(0.01, 0.06)
        ra = -rb * stow[i + 1] / stow[i]
        ccls.append(CCL(ra, rb, rng.uniform(1e3, 1e5), rng.uniform(10.0, 200.0), rng.uniform(0.0, 5.0)))
    return Array(tuple(bodies), tuple(hinges), tuple(ccls))


def independent_T(n: int):
    """CasADi Functions (theta, dtheta, m, J, l, e) -> T, M = hess_dtheta T, V (Lagrangian)."""
    th = ca.SX.sym("th", n)
    dth = ca.SX.sym("dth", n)
    m = ca.SX.sym("m", n)
    J = ca.SX.sym("J", n)
    l = ca.SX.sym("l", n)
    e = ca.SX.sym("e", n)
    T = 0
    R = ca.SX.zeros(2)  # hinge i position
    ang = 0  # body i world angle
    for i in range(n):
        ang = ang + th[i]
        A = ca.vertcat(ca.horzcat(ca.cos(ang), -ca.sin(ang)), ca.horzcat(ca.sin(ang), ca.cos(ang)))
        rc = R + ca.mtimes(A, ca.vertcat(e[i], 0))
        vc = ca.mtimes(ca.jacobian(rc, th), dth)
        w = ca.jtimes(ang, th, dth)
        T = T + 0.5 * m[i] * ca.dot(vc, vc) + 0.5 * J[i] * w**2
        R = R + ca.mtimes(A, ca.vertcat(l[i], 0))
    M = ca.hessian(T, dth)[0]
    p = ca.gradient(T, dth)  # = M dtheta
    V = ca.mtimes(ca.jacobian(p, th), dth) - ca.gradient(T, th)
    return ca.Function("indep", [th, dth, m, J, l, e], [T, M, V])


def geometric_M(array: Array, theta: np.ndarray) -> np.ndarray:
    """Mass matrix from the geometric Jacobian of each body (numpy, no differentiation)."""
    n = array.n
    alpha = np.cumsum(theta)
    hinge_pos = np.zeros((n, 2))
    rc = np.zeros((n, 2))
    for i, b in enumerate(array.bodies):
        u = np.array([np.cos(alpha[i]), np.sin(alpha[i])])
        rc[i] = hinge_pos[i] + b.com_m * u
        if i + 1 < n:
            hinge_pos[i + 1] = hinge_pos[i] + b.length_m * u
    M = np.zeros((n, n))
    for i, b in enumerate(array.bodies):
        Jv = np.zeros((2, n))
        Jw = np.zeros(n)
        for k in range(i + 1):
            d = rc[i] - hinge_pos[k]
            Jv[:, k] = [-d[1], d[0]]  # z x d
            Jw[k] = 1.0
        M += b.mass_kg * Jv.T @ Jv + b.inertia_kgm2 * np.outer(Jw, Jw)
    return M


def body_params(array: Array):
    return (
        np.array([b.mass_kg for b in array.bodies]),
        np.array([b.inertia_kgm2 for b in array.bodies]),
        np.array([b.length_m for b in array.bodies]),
        np.array([b.com_m for b in array.bodies]),
    )


def configurations(array: Array, rng: np.random.Generator, k: int = 6) -> list[np.ndarray]:
    n = array.n
    out = [np.zeros(n), array.stowed_angles_rad]
    out += [rng.uniform(-np.pi, np.pi, n) for _ in range(k)]
    out.append(rng.uniform(-20.0, 20.0, n))  # far outside one turn: still exact trigonometry
    return out


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


@pytest.mark.parametrize("n", NS)
def test_mass_matrix_against_independent_constructions(n):
    rng = np.random.default_rng(1000 + n)
    model = build_model(n)
    indep = independent_T(n)
    for _ in range(3):
        arr = random_array(n, rng)
        p = model.layout.pack(arr)
        bp = body_params(arr)
        for th in configurations(arr, rng):
            M = np.array(model.mass_matrix(th, p))
            dth = rng.normal(size=n)
            M_ad = np.array(indep(th, dth, *bp)[1])
            M_geo = geometric_M(arr, th)
            assert np.allclose(M, M.T, rtol=0, atol=0), "Eq. 22 M must be exactly symmetric"
            assert rel_err(M, M_ad) < RTOL, (n, th, rel_err(M, M_ad))
            assert rel_err(M, M_geo) < RTOL, (n, th, rel_err(M, M_geo))
            assert np.all(np.linalg.eigvalsh(M) > 0)


@pytest.mark.parametrize("n", NS)
def test_mass_matrix_against_mujoco(n):
    pytest.importorskip("mujoco")
    import mujoco

    from ccl_opt.peers import mujoco as mujoco_peer

    rng = np.random.default_rng(2000 + n)
    model = build_model(n)
    for _ in range(2):
        arr = random_array(n, rng)
        p = model.layout.pack(arr)
        m, d = mujoco_peer.build(arr)
        for th in configurations(arr, rng):
            d.qpos[:] = th
            d.qvel[:] = 0.0
            mujoco.mj_forward(m, d)
            Mj = np.zeros((n, n))
            mujoco.mj_fullM(m, d, Mj)
            M = np.array(model.mass_matrix(th, p))
            assert rel_err(M, Mj) < RTOL, (n, th, rel_err(M, Mj))
        # the module-level helper gives the same
        th = rng.uniform(-np.pi, np.pi, n)
        assert rel_err(np.array(model.mass_matrix(th, p)), mujoco_peer.mass_matrix(arr, th)) < RTOL


@pytest.mark.parametrize("n", NS)
def test_bias_against_lagrangian(n):
    rng = np.random.default_rng(3000 + n)
    model = build_model(n)
    indep = independent_T(n)
    for _ in range(3):
        arr = random_array(n, rng)
        p = model.layout.pack(arr)
        bp = body_params(arr)
        for th in configurations(arr, rng)[1:]:  # theta = 0 makes every sin vanish; skip it
            for scale in (1.0, 10.0):
                dth = scale * rng.normal(size=n)
                V = np.array(model.bias(th, dth, p)).ravel()
                T_ref, _, V_ref = (np.array(x) for x in indep(th, dth, *bp))
                T_ref, V_ref = T_ref.item(), V_ref.ravel()
                assert rel_err(V, V_ref) < RTOL, (n, th, dth, rel_err(V, V_ref))
                # and the model's kinetic energy is the same function
                T = np.array(model.energy(np.r_[th, dth], p)[0]).item()
                assert abs(T - T_ref) < RTOL * abs(T_ref)


def test_bias_zero_at_rest_and_quadratic():
    rng = np.random.default_rng(7)
    n = 5
    arr = random_array(n, rng)
    model = build_model(n)
    p = model.layout.pack(arr)
    th = rng.uniform(-np.pi, np.pi, n)
    dth = rng.normal(size=n)
    assert np.max(np.abs(np.array(model.bias(th, np.zeros(n), p)))) == 0.0
    V1 = np.array(model.bias(th, dth, p)).ravel()
    V3 = np.array(model.bias(th, 3.0 * dth, p)).ravel()
    assert rel_err(V3, 9.0 * V1) < RTOL
