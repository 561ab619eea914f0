"""MuJoCo validation peer: the same planar chain, modelled independently in MuJoCo.

This module is the *independent validation peer* of :mod:`ccl_opt.model`. It writes
the array as an MJCF model and lets MuJoCo's own multibody code do the dynamics; none
of the CasADi model is used here, so agreement between the two is evidence that both
are right.

The MJCF model (:func:`mjcf`):

* ``<compiler angle="radian"/>``: MJCF angles default to DEGREES, which would silently
  corrupt ``springref`` (see ``docs/domain.md``).
* gravity 0, contacts (and every other constraint) disabled, integrator RK4 by default.
* body i has its frame at hinge i, hinge axis z; hinge 1 sits at the world origin and
  body i+1 at ``pos = (l_i, 0, 0)`` in body i's frame, so MuJoCo's joint angle ``q_i``
  is the paper's relative angle theta_i (Eq. 7) and body i's world angle is alpha_i.
* body i's inertial: mass m_i at ``(e_i, 0, 0)``, ``diaginertia = (J_i, J_i, J_i)``;
  Izz = J_i is the only entry that matters for the planar motion, the other two just
  satisfy MuJoCo's inertia checks.
* hinge springs: ``stiffness = ks``, ``springref = theta0`` (Eq. 28, tau = ks (theta0 - q)),
  ``damping = hinge damping`` (+ the RHDA damping at hinge 1); armature, frictionloss 0,
  no limits.
* CCL i: one fixed tendon with joint coefficients (ra_i, rb_i), so its length is the
  cable stretch L_i = ra_i theta_i + rb_i theta_{i+1}; ``stiffness = 2 k_i``,
  ``springlength = 0``, ``damping = 2 c_i``. The tendon force is f = -2 k_i L_i - 2 c_i dL_i,
  and its joint torques ra_i f and rb_i f are exactly the Eq. 29 torques 2 ra_i dF_i and
  2 rb_i dF_i with dF_i = -k_i L_i - c_i dL_i (the energy is k_i L_i^2).

  ``springlength`` must be given explicitly: its default ``-1`` means "the tendon length
  in the spring reference configuration ``qpos_spring``", i.e. at the hinge springs'
  neutral angles, which would give the cable a non-zero rest stretch.
* RHDA: a motor actuator with gear 1 on hinge 1 driven by a constant ``ctrl = tauA``.

Initial state: the stowed angles at rest.
"""

from __future__ import annotations

import math


import numpy as np

from ccl_opt.array import Array
from ccl_opt.simulation.hermite import hermite_crossing, hermite_peak, hermite_position_velocity

_INTEGRATORS = ("Euler", "RK4", "implicit", "implicitfast")


def _f(x: float) -> str:
    """Full-precision decimal for the XML (repr round-trips a float64 exactly)."""
    return repr(float(x))


#: Impedance of the latch stops' soft joint limits (MuJoCo's minimum): the constraint force
#: is then f = (aref - a0) / (A + R) with R = (1 - d)/d * invweight >> A, so that with
#: aref = -B v - K r, K = kL R and B = cL R, f = kL pen + cL dpen/dt to O(d) (see
#: :func:`latch_solref`).
LATCH_IMPEDANCE = 1e-4


def mjcf(array: Array, dt: float = 1e-3, integrator: str = "RK4", latch_stops: bool = False,
         solref: dict | None = None) -> str:
    """MJCF XML of the array's planar chain (see the module docstring for the mapping).

    ``latch_stops``: every hinge with a latch stop (``Hinge.latch_stiffness_Nm_per_rad``)
    gets a joint range with its limit at theta_i = 0 on the deployed side (the far end at
    -+4 rad, never reached), soft (``solimplimit`` = constant impedance LATCH_IMPEDANCE,
    ``solreflimit`` = the negative (-stiffness, -damping) form, values from ``solref``, a
    dict hinge index -> (solref0, solref1), see :func:`latch_solref`); constraints are
    then enabled (contacts stay disabled)."""
    if integrator not in _INTEGRATORS:
        raise ValueError(f"mjcf: field 'integrator' = {integrator!r}; expected one of {_INTEGRATORS}")
    if not (dt > 0.0 and math.isfinite(dt)):
        raise ValueError(f"mjcf: field 'dt' = {dt!r} must be a finite number > 0")
    n = array.n
    lines = [
        '<mujoco model="ccl_array">',
        '  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>',
        f'  <option timestep="{_f(dt)}" integrator="{integrator}" gravity="0 0 0"'
        + (' solver="Newton" iterations="200" tolerance="1e-14">' if latch_stops else ">"),
        ('    <flag contact="disable" gravity="disable"/>' if latch_stops
         else '    <flag contact="disable" constraint="disable" gravity="disable"/>'),
        "  </option>",
        "  <worldbody>",
    ]
    indent = "    "
    for i in range(n):
        b, h = array.bodies[i], array.hinges[i]
        pos = "0 0 0" if i == 0 else f"{_f(array.bodies[i - 1].length_m)} 0 0"
        damping = h.damping_Nms_per_rad + (array.rhda.damping_Nms_per_rad if i == 0 else 0.0)
        J = _f(b.inertia_kgm2)
        lines += [
            f'{indent}<body name="body{i + 1}" pos="{pos}">',
            f'{indent}  <inertial pos="{_f(b.com_m)} 0 0" mass="{_f(b.mass_kg)}" diaginertia="{J} {J} {J}"/>',
            f'{indent}  <joint name="hinge{i + 1}" type="hinge" axis="0 0 1" pos="0 0 0"'
            f' stiffness="{_f(h.stiffness_Nm_per_rad)}" springref="{_f(h.neutral_angle_rad)}"'
            f' damping="{_f(damping)}" armature="0" frictionloss="0" {_limit(array, i, latch_stops, solref)}/>',
        ]
        indent += "  "
    for i in reversed(range(n)):
        indent = indent[:-2]
        lines.append(f"{indent}</body>")
    lines += ["  </worldbody>", "  <tendon>"]
    for i, c in enumerate(array.ccls):
        lines += [
            f'    <fixed name="ccl{i + 1}" stiffness="{_f(2.0 * c.stiffness_N_per_m)}" springlength="0"'
            f' damping="{_f(2.0 * c.damping_Ns_per_m)}" limited="false" frictionloss="0" armature="0">',
            f'      <joint joint="hinge{i + 1}" coef="{_f(c.radius_a_m)}"/>',
            f'      <joint joint="hinge{i + 2}" coef="{_f(c.radius_b_m)}"/>',
            "    </fixed>",
        ]
    lines += [
        "  </tendon>",
        "  <actuator>",
        '    <motor name="rhda" joint="hinge1" gear="1" ctrllimited="false" forcelimited="false"/>',
        "  </actuator>",
        "</mujoco>",
    ]
    return "\n".join(lines) + "\n"


def _limit(array: Array, i: int, latch_stops: bool, solref) -> str:
    h = array.hinges[i]
    if not (latch_stops and h.has_stop):
        return 'limited="false"'
    rng = "0 4" if h.stowed_angle_rad > 0 else "-4 0"
    s0, s1 = (solref or {}).get(i, (-1.0, -1.0))
    d = _f(LATCH_IMPEDANCE)
    return (f'limited="true" range="{rng}" margin="0" solreflimit="{_f(s0)} {_f(s1)}" '
            f'solimplimit="{d} {d} 0.001 0.5 2"')


def latch_solref(array: Array, dt: float = 1e-3, integrator: str = "RK4") -> dict:
    """The ``solreflimit`` pair per hinge that makes MuJoCo's soft limit the stop of
    :mod:`ccl_opt.model`: K = kL R, B = cL R with R MuJoCo's regularizer of that limit row.
    MuJoCo's K and B are linear in -solref (the negative form), so one probe forward at
    solref = (-1, -1) with every hinge 1e-3 rad into its stop reads K1, B1 and R
    (``efc_KBIP``, ``efc_R``) and the pair is (-kL R / K1, -cL R / B1)."""
    import mujoco

    m = mujoco.MjModel.from_xml_string(mjcf(array, dt, integrator, latch_stops=True))
    d = mujoco.MjData(m)
    d.qpos[:] = [-1e-3 * np.sign(h.stowed_angle_rad) for h in array.hinges]
    d.qvel[:] = 0.0
    mujoco.mj_forward(m, d)
    out = {}
    for r in range(d.nefc):
        if d.efc_type[r] != mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT:
            continue
        i = int(d.efc_id[r])
        K1, B1 = d.efc_KBIP[r, 0], d.efc_KBIP[r, 1]
        R = d.efc_R[r]
        h = array.hinges[i]
        out[i] = (-h.latch_stiffness_Nm_per_rad * R / K1,
                  -(h.latch_damping_Nms_per_rad * R / B1 if h.latch_damping_Nms_per_rad > 0 else 1e-300 * R / B1))
    return out


def latch_up(array: Array, dt: float, t_end_s: float, integrator: str = "RK4") -> dict:
    """MuJoCo run through the latch-up of every hinge with a latch stop (joint-limit soft
    constraints, :func:`latch_solref`) until ``t_end_s``. Returns per hinge (index i):
    ``t_latch_s`` (first crossing of theta_i = 0, cubic Hermite in the crossing step),
    ``latch_speed_rad_s`` (|dtheta_i| there, linear), ``peak_latch_torque_Nm`` (largest
    |qfrc_constraint_i| over the steps, from ``mj_forward`` at every stored state after
    the first crossing) and the wall time."""
    import time as _time

    import mujoco

    wall0 = _time.perf_counter()
    n = array.n
    sr = latch_solref(array, dt, integrator)
    m = mujoco.MjModel.from_xml_string(mjcf(array, dt, integrator, latch_stops=True, solref=sr))
    d = mujoco.MjData(m)
    s0 = _initial_state(m, d, array, None)
    states = np.vstack([s0[None, :], _run(m, d, s0, array.rhda.torque_Nm, int(math.ceil(t_end_s / dt)))])
    t, q, v = states[:, 0], states[:, 1 : 1 + n], states[:, 1 + n : 1 + 2 * n]
    sg = np.sign(array.stowed_angles_rad)
    res = {"t_latch_s": np.full(n, np.nan), "latch_speed_rad_s": np.full(n, np.nan),
           "peak_latch_torque_Nm": np.zeros(n)}
    k_first = len(t)
    for i in range(n):
        hit = np.flatnonzero(sg[i] * q[:, i] <= 0.0)
        if not hit.size:
            continue
        k = int(hit[0])
        k_first = min(k_first, k)
        res["t_latch_s"][i] = hermite_crossing(t[k - 1], t[k], q[k - 1, i], q[k, i], v[k - 1, i], v[k, i])
        res["latch_speed_rad_s"][i] = abs(v[k - 1, i] + (v[k, i] - v[k - 1, i]) * (res["t_latch_s"][i] - t[k - 1])
                                          / (t[k] - t[k - 1]))
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS.value
    for k in range(max(k_first - 1, 0), len(t)):
        mujoco.mj_setState(m, d, states[k], spec)
        mujoco.mj_forward(m, d)
        res["peak_latch_torque_Nm"] = np.maximum(res["peak_latch_torque_Nm"], np.abs(d.qfrc_constraint))
    res["solref"] = sr
    res["wall_time_s"] = _time.perf_counter() - wall0
    return res


def build(array: Array, dt: float = 1e-3, integrator: str = "RK4"):
    """Compiled ``(MjModel, MjData)``; data at the stowed angles, at rest, ctrl = tauA."""
    import mujoco

    m = mujoco.MjModel.from_xml_string(mjcf(array, dt, integrator))
    d = mujoco.MjData(m)
    d.qpos[:] = array.stowed_angles_rad
    d.qvel[:] = 0.0
    d.ctrl[:] = array.rhda.torque_Nm
    mujoco.mj_forward(m, d)
    return m, d


def _set(m, d, array: Array, theta, dtheta=None) -> None:
    import mujoco

    d.qpos[:] = np.asarray(theta, dtype=float)
    d.qvel[:] = 0.0 if dtheta is None else np.asarray(dtheta, dtype=float)
    d.ctrl[:] = array.rhda.torque_Nm
    mujoco.mj_forward(m, d)


def mass_matrix(array: Array, theta) -> np.ndarray:
    """Dense joint-space mass matrix M(theta) from MuJoCo (``mj_fullM`` after ``mj_forward``)."""
    import mujoco

    m, d = build(array)
    _set(m, d, array, theta)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)  # MuJoCo 4 signature: (m, d, dst)
    return M


def qacc(array: Array, theta, dtheta) -> np.ndarray:
    """Joint accelerations d2theta/dt2 from MuJoCo's ``mj_forward`` at one state."""
    m, d = build(array)
    _set(m, d, array, theta, dtheta)
    return d.qacc.copy()


def cable_force_change(array: Array, qpos, qvel) -> np.ndarray:
    """dF_i = -k_i L_i - c_i dL_i (Eq. 29 sign) from the tendon stretch, for rows of states.

    ``qpos``, ``qvel``: (..., n). Returns (..., n-1). L_i = ra_i theta_i + rb_i theta_{i+1}
    is MuJoCo's fixed-tendon length (coefficients ra_i, rb_i).
    """
    q = np.asarray(qpos, dtype=float)
    v = np.asarray(qvel, dtype=float)
    ra = np.array([c.radius_a_m for c in array.ccls])
    rb = np.array([c.radius_b_m for c in array.ccls])
    k = np.array([c.stiffness_N_per_m for c in array.ccls])
    cd = np.array([c.damping_Ns_per_m for c in array.ccls])
    L = ra * q[..., :-1] + rb * q[..., 1:]
    dL = ra * v[..., :-1] + rb * v[..., 1:]
    return -k * L - cd * dL


def _initial_state(m, d, array: Array, x0) -> np.ndarray:
    import mujoco

    n = array.n
    if x0 is None:
        d.qpos[:] = array.stowed_angles_rad
        d.qvel[:] = 0.0
    else:
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if x0.shape != (2 * n,):
            raise ValueError(f"rollout: field 'x0' has shape {x0.shape}; expected ({2 * n},) = (theta, dtheta)")
        d.qpos[:] = x0[:n]
        d.qvel[:] = x0[n:]
    d.time = 0.0
    d.ctrl[:] = array.rhda.torque_Nm
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS.value
    s = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, s, spec)
    return s


def _run(m, d, state0: np.ndarray, ctrl: float, n_steps: int) -> np.ndarray:
    """States after steps 1..n_steps (n_steps x nstate) from one C rollout call."""
    from mujoco import rollout as mj_rollout

    control = np.full((1, 1, m.nu), ctrl)
    out, _ = mj_rollout.rollout(m, d, state0[None, :], control, nstep=int(n_steps))
    return out[0]


def rollout(array: Array, dt: float, n_steps: int, x0=None, integrator: str = "RK4"):
    """Fixed-step MuJoCo trajectory (RK4 by default) from ``x0`` (default: stowed, at rest).

    Returns ``(t, qpos, qvel)`` with shapes (n_steps+1,), (n_steps+1, n), (n_steps+1, n);
    row 0 is the initial state.
    """
    n_steps = int(n_steps)
    if n_steps < 0:
        raise ValueError(f"rollout: field 'n_steps' = {n_steps} must be >= 0")
    m, d = build(array, dt, integrator)
    s0 = _initial_state(m, d, array, x0)
    n = array.n
    states = np.vstack([s0[None, :], _run(m, d, s0, array.rhda.torque_Nm, n_steps)]) if n_steps else s0[None, :]
    return states[:, 0].copy(), states[:, 1 : 1 + n].copy(), states[:, 1 + n : 1 + 2 * n].copy()


def _peak_dF(array: Array, t, q, v, dF) -> np.ndarray:
    """max |dF_i| over the nodes; for undamped cables refined between the nodes by the
    cubic Hermite of dF_i with its exact rate -k_i dL_i (the same refinement as
    ``ccl_opt.simulate``). With cable damping the rate would need qacc: node maximum."""
    node = np.max(np.abs(dF), axis=0)
    if any(c.damping_Ns_per_m for c in array.ccls):
        return node
    ra = np.array([c.radius_a_m for c in array.ccls])
    rb = np.array([c.radius_b_m for c in array.ccls])
    k = np.array([c.stiffness_N_per_m for c in array.ccls])
    rate = -k * (ra * v[:, :-1] + rb * v[:, 1:])
    return np.array([hermite_peak(t, dF[:, i], rate[:, i])[0] for i in range(dF.shape[1])])


def simulate_to_latch(
    array: Array,
    dt: float,
    t_max_s: float = 600.0,
    chunk_steps: int = 2048,
    integrator: str = "RK4",
    x0=None,
) -> dict:
    """Run MuJoCo from stowed (or ``x0``) until theta_1 crosses 0 (latch of the root hinge).

    Rollouts run in chunks of ``chunk_steps`` C-side steps. The crossing time is the root
    of the cubic Hermite interpolant of theta_1 (values and velocities at the two ends of
    the crossing step).

    Returns a dict:
        ``latched`` (bool), ``t_latch_s`` (float, nan if not latched within t_max_s),
        ``theta_latch_rad``, ``dtheta_latch_rad_s`` (state at latch: Hermite for
        theta, linear for dtheta), ``max_abs_dF_N`` ((n-1,) max |dF_i| over the states up
        to latch, including the interpolated latch state; refined between the nodes by
        the cubic Hermite of dF_i for undamped cables, see :func:`_peak_dF`), ``n_steps`` (steps taken),
        ``t``, ``qpos``, ``qvel``, ``dF`` (history from t=0 to the first state past the
        latch; ``dF`` from :func:`cable_force_change`), ``wall_time_s``.
    """
    import time as _time

    wall0 = _time.perf_counter()
    n = array.n
    m, d = build(array, dt, integrator)
    s = _initial_state(m, d, array, x0)
    th1_0 = s[1]
    if th1_0 == 0.0:
        raise ValueError("simulate_to_latch: theta_1 starts at 0; nothing to deploy")
    sign = math.copysign(1.0, th1_0)
    chunks = [s[None, :]]
    steps = 0
    k_cross = None
    max_steps = int(math.ceil(t_max_s / dt))
    while steps < max_steps:
        nstep = min(chunk_steps, max_steps - steps)
        out = _run(m, d, s, array.rhda.torque_Nm, nstep)
        steps += nstep
        chunks.append(out)
        th1 = out[:, 1] * sign
        hit = np.flatnonzero(th1 <= 0.0)
        if hit.size:
            k_cross = steps - nstep + int(hit[0]) + 1  # index into the full history (row 0 = initial)
            break
        s = out[-1]
    states = np.vstack(chunks)
    result: dict = {"latched": k_cross is not None, "n_steps": steps}
    if k_cross is None:
        t, q, v = states[:, 0], states[:, 1 : 1 + n], states[:, 1 + n : 1 + 2 * n]
        dF = cable_force_change(array, q, v)
        result.update(
            t_latch_s=float("nan"),
            theta_latch_rad=None,
            dtheta_latch_rad_s=None,
            max_abs_dF_N=np.max(np.abs(dF), axis=0),
        )
    else:
        states = states[: k_cross + 1]
        t, q, v = states[:, 0], states[:, 1 : 1 + n], states[:, 1 + n : 1 + 2 * n]
        dF = cable_force_change(array, q, v)
        i0, i1 = k_cross - 1, k_cross
        t_l = hermite_crossing(t[i0], t[i1], q[i0, 0], q[i1, 0], v[i0, 0], v[i1, 0])
        q_l, v_l = hermite_position_velocity(t[i0], t[i1], q[i0], q[i1], v[i0], v[i1], t_l)
        dF_l = cable_force_change(array, q_l, v_l)
        result.update(
            t_latch_s=float(t_l),
            theta_latch_rad=q_l,
            dtheta_latch_rad_s=v_l,
            max_abs_dF_N=_peak_dF(array, np.r_[t[:i1], t_l], np.vstack([q[:i1], q_l]), np.vstack([v[:i1], v_l]),
                                  np.vstack([dF[:i1], dF_l])),
        )
    result.update(t=t.copy(), qpos=q.copy(), qvel=v.copy(), dF=dF, wall_time_s=_time.perf_counter() - wall0)
    return result
