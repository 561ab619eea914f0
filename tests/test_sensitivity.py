"""The sizing NLP's trajectory Jacobian by forward sensitivities:
``integrator.rollout_sensitivity`` equals CasADi's AD of the rollout (the same discrete
map, differentiated exactly), and the NLP's hand-chained Jacobian along the dynamic
parameters q = (k s^2, [c s^2], T_f) matches central differences for undamped and damped
cables (the two structures of the reduced path)."""

import casadi as ca
import numpy as np
import pytest

import ccl_opt
from ccl_opt.integrator import rollout, rollout_sensitivity
from ccl_opt.model import build_model
from ccl_opt.sizing.nlp import SizingOptions, _Problem, _refs, _warm_start

from tests.helpers import check_trajectory_jacobian


def test_rollout_sensitivity_equals_automatic_differentiation():
    n, N = 3, 200
    lay = build_model(n).layout
    arr = ccl_opt.paper_array(n).with_ccls(damping_Ns_per_m=3.0)
    p0 = lay.pack(arr)
    x0 = np.r_[p0[lay.slices["theta_stow"]], np.zeros(n)]
    Tf = 20.0
    # directions: every cable stiffness, the damping of CCL-2, one pulley radius, T_f
    dirs = [lay.slices["kc"].start, lay.slices["kc"].start + 1, lay.slices["cc"].start + 1, lay.slices["ra"].start]
    seed = ca.DM(lay.size, len(dirs) + 1)
    for j, i in enumerate(dirs):
        seed[i, j] = 1.0
    dTf = ca.DM(1, len(dirs) + 1)
    dTf[0, len(dirs)] = 1.0
    XA = np.array(rollout_sensitivity(n, N, seed.sparsity())(x0, p0, Tf, seed, dTf))
    nx = 2 * n
    # reference: CasADi's Jacobian of the plain rollout in the same entries
    q = ca.MX.sym("q", len(dirs) + 1)
    p = ca.MX(ca.DM(p0))
    for j, i in enumerate(dirs):
        p[i] = q[j]
    F = rollout(n, N, "rk4", contact=False, friction=False)  # the same model as rollout_sensitivity's default
    X = F(ca.DM(x0), p, q[-1])
    Jf = ca.Function("J", [q], [X, ca.jacobian(ca.vec(X), q)])
    qv = np.r_[p0[dirs], Tf]
    Xr, Jr = (np.array(v) for v in Jf(qv))
    assert np.max(np.abs(XA[:nx] - Xr)) <= 1e-12 * np.max(np.abs(Xr))
    for j in range(len(dirs) + 1):
        got = XA[nx * (1 + j): nx * (2 + j)].ravel(order="F")
        want = Jr[:, j]
        assert np.max(np.abs(want)) > 0
        assert np.max(np.abs(got - want)) <= 1e-10 * np.max(np.abs(want)), j


@pytest.mark.parametrize("cable_damping", [0.0, 5.0])
def test_nlp_jacobian_by_dynamic_parameters_matches_finite_differences(cable_damping):
    arr = ccl_opt.paper_array(3).with_ccls(damping_Ns_per_m=cable_damping)
    opt = SizingOptions()
    refs, _, ws = _refs(arr, opt)
    prob = _Problem(arr, opt, 300, dict(refs))
    assert prob.damped == (cable_damping > 0)
    z0 = _warm_start(prob, ws, opt) + 0.01
    J = check_trajectory_jacobian(prob, z0, 1e-7)
    # the pulley-scale columns carry the s^2 of q = k s^2 (and c s^2) and the outputs' own s
    js = prob.index["s"][0]
    assert np.max(np.abs(J[:, js])) > 0


def test_reparametrized_motion_equals_the_scaled_radii_motion():
    """The reduced path rolls out (k s^2, base radii) instead of (k, s ra, s rb): the same
    motion (Eq. 29's torques), so the NLP's outputs equal those of the plain rollout of the
    sized array's own parameter vector to round-off."""
    arr = ccl_opt.paper_array(3).with_ccls(damping_Ns_per_m=2.0)
    opt = SizingOptions()
    refs, _, ws = _refs(arr, opt)
    N = 300
    prob = _Problem(arr, opt, N, dict(refs))
    z = _warm_start(prob, ws, opt)
    z[prob.index["s"][0]] = 1.7
    z[prob.index["s"][1]] = 0.6
    z[prob.index["k"][1]] += 0.3
    ev = prob.evaluate_all(z)
    kk, TT, ra, rb, Tf = (np.array(v).ravel() for v in prob.params_fun(z, prob.p0, prob.ref))
    sized = arr.with_ccls(stiffness_N_per_m=kk, pretension_N=TT, radius_a_m=ra, radius_b_m=rb)
    lay = build_model(3).layout
    p = lay.pack(sized)
    x0 = np.r_[p[lay.slices["theta_stow"]], np.zeros(3)]
    X = np.array(rollout(3, N, "rk4", contact=False, friction=False)(x0, p, float(Tf[0])))
    rho = -ra / rb
    asyn = rho[:, None] * X[:2, 1:] - X[1:3, 1:]
    assert np.max(np.abs(ev["async"] - asyn)) <= 1e-12 * np.max(np.abs(asyn))
    assert abs(ev["latch"] - X[0, N] / x0[0]) <= 1e-12


def test_batched_latch_times_equal_one_at_a_time():
    """The start scan's lockstep secant (_latch_times, the trajectory mapped over chunks in
    threads) gives each row exactly the iterates of its own secant (_latch_time's loop as
    it was: one evaluation per step), so the scan's start does not depend on the batch."""
    from ccl_opt.sizing.nlp import _latch_times

    arr = ccl_opt.paper_array(3)
    opt = SizingOptions()
    refs, _, ws = _refs(arr, opt)
    prob = _Problem(arr, opt, 300, dict(refs))
    z0 = _warm_start(prob, ws, opt)
    rows = []
    for dk in np.linspace(-1.0, 1.5, 19):  # more rows than one chunk (16), the last chunk padded
        z = z0.copy()
        for j in prob.index["k"]:
            z[j] += dk
        rows.append(z)
    Z, Y = _latch_times(prob, np.array(rows))
    j = prob.index["Tf"]
    for r, z in enumerate(rows):
        # the secant of the original scalar code, written out
        za, f0 = z.copy(), prob.evaluate_all(z)["latch"]
        zb = za.copy()
        zb[j] *= 1.01
        f1 = prob.evaluate_all(zb)["latch"]
        for _ in range(30):
            if not (np.isfinite(f0) and np.isfinite(f1)) or f1 == f0:
                break
            nxt = zb[j] - f1 * (zb[j] - za[j]) / (f1 - f0)
            za, f0 = zb, f1
            zb = za.copy()
            zb[j] = float(np.clip(nxt, prob.lbz[j], prob.ubz[j]))
            f1 = prob.evaluate_all(zb)["latch"]
            if abs(f1) < 1e-12:
                break
        assert np.array_equal(Z[r], zb), r
        assert np.array_equal(Y[:, r], np.array(prob.traj(zb, prob.p0, prob.ref)).ravel()), r
