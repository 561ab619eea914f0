"""The sizing transcription's sensitivities (ccl_opt.sizing.transcription):
``integrator.rollout_sensitivity`` equals CasADi's AD of the rollout; the transcription's
forward sensitivities along its directions (the dynamic entries of every CCL and every
phase duration, through the RK4 steps and the lock impacts) match central differences of
its own rollout, and its states are the same bit for bit with and without sensitivities;
the reduced parametrization (k s^2 with the base radii) moves as the sized array's own
parameter vector; the sampled stage's score of a design does not depend on what the
problem evaluated before."""

import casadi as ca
import numpy as np
import pytest

import ccl_opt
from ccl_opt.integrator import rollout, rollout_sensitivity
from ccl_opt.model import build_model
from ccl_opt.sizing.search import scan_score, search_dims
from ccl_opt.sizing.transcription import transcription

from tests.helpers import sizing_problem
from tests.test_physics import with_friction
from tests.test_sizing_derivatives import locked_array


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


#: relative step of the state differences. A radius alone (the non-reduced directions r_a,
#: r_b) breaks its CCL's kinematic ratio, an error that grows with the hinge angle: the
#: states near the latch respond steeply, and the O(h^4) remainder of Richardson's
#: differences needs a small step (measured in an r_a column with friction: 4e-2 at 1e-3,
#: 6e-4 at 1e-4, 8e-8 at 1e-5, 5e-10 at 1e-6; the k and T0 columns 2e-10..1e-7 at 1e-5)
STATE_FD_STEP = 1e-5


def _check_transcription(prob, w, tol: float):
    """The transcription of scenario 0 at w: its rollout with sensitivities has the states
    and node times of the rollout without, bit for bit; every sensitivity column (a
    dynamic entry of one CCL, set in every phase's parameter vector, or one phase
    duration) matches Richardson-extrapolated central differences of the plain rollout's
    states at every node (step STATE_FD_STEP of the entry, relative), within ``tol`` of
    the column's largest entry."""
    st = prob.structures[0]
    tr = transcription(st)
    sc = prob.scenarios[0]
    _, pph, _, _ = prob.rollout(w, 0, sens=False)
    taus = w[prob.tau_index[0]] * prob.ref[2]
    plain = tr.rollout(pph, taus, sc.steps, False)
    sens = tr.rollout(pph, taus, sc.steps, True)
    assert plain.S is None and len(sens.S) == len(sc.plan)
    for a, b in zip(plain.X, sens.X):
        assert a.tobytes() == b.tobytes()
    for a, b in zip(plain.t, sens.t):
        assert a.tobytes() == b.tobytes()
    assert plain.h == sens.h
    lay = build_model(st.n).layout
    cols = [("p", lay.slices[e].start + i) for e in st.entries for i in range(st.m)]
    cols += [("tau", k) for k in range(st.n_tau)]
    assert len(cols) == st.d

    def states(kind, idx, h):
        if kind == "p":
            pp = [p.copy() for p in pph]
            for p in pp:
                p[idx] += h
            return np.concatenate(tr.rollout(pp, taus, sc.steps, False).X, axis=1)
        t2 = taus.copy()
        t2[idx] += h
        return np.concatenate(tr.rollout(pph, t2, sc.steps, False).X, axis=1)

    for c, (kind, idx) in enumerate(cols):
        h = STATE_FD_STEP * abs(pph[0][idx] if kind == "p" else taus[idx])
        assert h > 0

        def central(hh):
            return (states(kind, idx, hh) - states(kind, idx, -hh)) / (2 * hh)

        fd = (4 * central(h / 2) - central(h)) / 3
        S = np.concatenate([Sk[:, c, :] for Sk in sens.S], axis=1)
        scale = np.max(np.abs(fd))
        assert scale > 0, (kind, idx)
        assert np.max(np.abs(S - fd)) / scale < tol, (kind, idx, np.max(np.abs(S - fd)) / scale)


def test_transcription_sensitivities_reduced_one_phase():
    """The paper's n = 3 array: one phase, the reduced direction k s^2 per CCL and T_f
    (measured agreement 1e-9)."""
    prob, w = sizing_problem(ccl_opt.paper_array(3))
    assert prob.structures[0].entries == ("kc",) and prob.structures[0].n_tau == 1
    _check_transcription(prob, w, 1e-6)


def test_transcription_sensitivities_through_lock_impacts():
    """Four phases ended by the locks of hinges 3, 2, 4 and the latch of hinge 1: the
    sensitivities pass the plastic impacts between phases (measured agreement 2e-9)."""
    prob, w = sizing_problem(locked_array(), dk=-0.5)
    assert len(prob.scenarios[0].plan) >= 2
    _check_transcription(prob, w, 1e-6)


def test_transcription_sensitivities_with_friction():
    """Bearing friction with the linear law: the reduced directions (k s^2 and T0 of every
    CCL; the bearings carry 2 T0, so T0 enters the motion), checked against differences."""
    arr = with_friction(ccl_opt.paper_array(3), mu=0.05, r_bear=0.01, tau_h=0.002)
    prob, w = sizing_problem(arr)
    assert prob.structures[0].entries == ("kc", "T0")
    _check_transcription(prob, w, 1e-6)


@pytest.mark.parametrize("cable_damping", [
    0.0, 2.0])
def test_reparametrized_motion_equals_the_scaled_radii_motion(cable_damping):
    """The reduced path rolls out (k s^2, c s^2, base radii) instead of (k, c, s ra, s rb):
    the same motion (Eq. 29's torques), so the problem's node outputs equal those of the
    plain rollout of the sized array's own parameter vector to round-off."""
    arr = ccl_opt.paper_array(3).with_ccls(damping_Ns_per_m=cable_damping)
    prob, w = sizing_problem(arr)
    assert prob.reduced
    w = w.copy()
    w[prob.index["s"][0]] = 1.7
    w[prob.index["s"][1]] = 0.6
    w[prob.index["k"][1]] += 0.3
    ev = prob.evaluate(w, 0)
    sized = prob.sized_array(w)
    lay = build_model(3).layout
    p = lay.pack(sized)
    x0 = np.r_[p[lay.slices["theta_stow"]], np.zeros(3)]
    N = prob.scenarios[0].steps[0]
    tau = float(w[prob.tau_index[0][0]] * prob.ref[2])
    X = np.array(rollout(3, N, "rk4", contact=False, friction=False)(x0, p, tau))
    ra = np.array([c.radius_a_m for c in sized.ccls])
    rb = np.array([c.radius_b_m for c in sized.ccls])
    asyn = (-ra / rb)[:, None] * X[:2, 1:] - X[1:3, 1:]
    assert np.max(np.abs(ev["async"] - asyn)) <= 1e-12 * np.max(np.abs(asyn))
    assert np.max(np.abs(ev["theta"] - X[:3, 1:])) <= 1e-12 * np.max(np.abs(X[:3]))
    assert abs(ev["events"][0] - X[0, N] / x0[0]) <= 1e-12


def test_a_score_does_not_depend_on_what_was_scored_before():
    """The sampled stage (:func:`ccl_opt.sizing.search.scan_score`) scores each start on a
    problem that has scored other starts before (each worker's problem has its own
    history): the score of a design is the same bit for bit in any order, which is what
    lets the search give the same design with any number of workers."""
    prob, w0 = sizing_problem(ccl_opt.paper_array(3))
    dims = search_dims(prob)
    rows = []
    for dk in np.linspace(-1.0, 1.5, 7):
        z = w0[: prob.nz].copy()
        z[dims] += dk
        rows.append(z)
    first = [scan_score(prob, z) for z in rows]
    prob2, _ = sizing_problem(ccl_opt.paper_array(3))
    again = [scan_score(prob2, z) for z in reversed(rows)][::-1]
    for (wa, fa, ra), (wb, fb, rb) in zip(first, again):
        assert wa.tobytes() == wb.tobytes() and fa == fb and ra == rb
    assert sum(np.isfinite(f) for _, f, _ in first) >= 3
