"""An independent reference for deployments whose strands go slack: MuJoCo's multibody
dynamics, a tension-only cable law written here, and scipy's ``solve_ivp`` with event
location at every slack and re-taut transition.

Nothing of ccl_opt's model, integrator or simulator is used. The chain (bodies, hinge
springs and dampers, the RHDA) is MuJoCo's (:func:`ccl_opt.peers.mujoco.mjcf` with the
cables removed); the CCL forces are computed here from the joint angles and applied as
generalized forces (``qfrc_applied``):

    stretch-rate form of Eq. 29:  dF_i = k_i rb_i a_i + c_i rb_i da_i/dt,
                                  a_i = -(ra_i/rb_i) theta_i - theta_{i+1}
    strand tensions:              T_i^+ = T0_i + dF_i,   T_i^- = T0_i - dF_i
    tension-only law:             each strand max(0, T_i^+-);  linear law: as they are
    joint torques:                tau_i += ra_i (T^+ - T^-),  tau_{i+1} += rb_i (T^+ - T^-)

With both strands taut, T^+ - T^- = 2 dF_i and the torques are Eq. 29's. A strand that
goes slack carries nothing; the CCL then pulls through the taut strand alone with
T0_i + |dF_i|.

Integration: DOP853 at tight tolerances. The tension-only law has a kink where a strand
goes slack or taut again; each such crossing (T_i^+ = 0 or T_i^- = 0) is located as a
``solve_ivp`` event and the integration restarted there, so no step straddles a kink.
The run ends at the latch, theta_1 = 0 (an event as well).

Perfect locks (``locks=True``): every hinge locks where theta_i crosses 0 (an
event). The impact is solved here as the KKT system of the plastic impact with MuJoCo's
mass matrix (``mj_fullM``),

    [ M   E ] [ dtheta+ ]   [ M dtheta- ]
    [ E^T 0 ] [ -iota   ] = [ 0         ],     E = identity columns of the locked hinges,

and the held hinges' accelerations are removed from MuJoCo's unconstrained ones
(qacc_f = M_ff^-1 (M qacc)_f, qacc_l = 0). The run ends when every hinge is locked.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ccl_opt.array import Array


@dataclass
class SlackReference:
    """Result of :func:`deploy`.

    Attributes:
        t_latch_s: time of theta_1 = 0.
        max_tension_N: per CCL, the largest strand tension over the run.
        max_abs_dF_N: per CCL, the largest |dF_i| (Eq. 29 with damping).
        max_abs_async_rad: per CCL, the largest |a_i|.
        slack_intervals: (ccl, strand '+' or '-', t_start_s, t_end_s) of every interval
            in which a strand carried no tension.
        events: number of slack/re-taut transitions located.
        t, x: the dense samples used for the maxima.
        t_lock_s, impulse_Nms, lock_speed_rad_s: with ``locks=True``, per hinge its lock
            time, the |angular impulse| of its own lock and |dtheta_i| just before it.
    """

    t_latch_s: float
    max_tension_N: np.ndarray
    max_abs_dF_N: np.ndarray
    max_abs_async_rad: np.ndarray
    slack_intervals: list
    events: int
    t: np.ndarray
    x: np.ndarray
    t_lock_s: np.ndarray | None = None
    impulse_Nms: np.ndarray | None = None
    lock_speed_rad_s: np.ndarray | None = None


def _cables(array: Array):
    ra = np.array([c.radius_a_m for c in array.ccls])
    rb = np.array([c.radius_b_m for c in array.ccls])
    k = np.array([c.stiffness_N_per_m for c in array.ccls])
    c = np.array([c.damping_Ns_per_m for c in array.ccls])
    T0 = np.array([c.pretension_N for c in array.ccls])
    return ra, rb, k, c, T0


def strand_tensions(array: Array, theta, dtheta, law: str = "tension_only"):
    """(dF, T_plus, T_minus) per CCL at one state (see the module docstring)."""
    ra, rb, k, c, T0 = _cables(array)
    theta, dtheta = np.asarray(theta, float), np.asarray(dtheta, float)
    a = -(ra / rb) * theta[:-1] - theta[1:]
    da = -(ra / rb) * dtheta[:-1] - dtheta[1:]
    dF = k * rb * a + c * rb * da
    Tp, Tm = T0 + dF, T0 - dF
    if law == "tension_only":
        Tp, Tm = np.maximum(Tp, 0.0), np.maximum(Tm, 0.0)
    elif law != "linear":
        raise ValueError(f"strand_tensions: field 'law' = {law!r}; expected 'tension_only' or 'linear'")
    return dF, Tp, Tm


def deploy(array: Array, law: str = "tension_only", rtol: float = 1e-11, atol: float = 1e-12,
           t_max_s: float = 600.0, samples_per_s: float = 20000.0, locks: bool = False) -> SlackReference:
    """Deploy ``array`` from its stowed angles at rest to the latch (theta_1 = 0), or with
    ``locks`` until every hinge is locked."""
    import mujoco
    from scipy.integrate import solve_ivp

    from ccl_opt.peers.mujoco import build

    m, d = build(array)
    m.tendon_stiffness[:] = 0.0  # the cables are applied below, by the law asked for
    m.tendon_damping[:] = 0.0
    n = array.n
    ra, rb, k, c, T0 = _cables(array)
    held = np.zeros(n, bool)
    M_full = np.zeros((n, n))

    def mass(th):
        d.qpos[:] = th
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, M_full)  # MuJoCo 4 signature: (m, d, dst)
        return M_full.copy()

    def rhs(t, x, active_plus, active_minus):
        th, dth = x[:n], x[n:]
        dF, _, _ = strand_tensions(array, th, dth, "linear")
        Tp = np.where(active_plus, T0 + dF, 0.0)
        Tm = np.where(active_minus, T0 - dF, 0.0)
        net = Tp - Tm
        tau = np.zeros(n)
        tau[:-1] += ra * net
        tau[1:] += rb * net
        d.qpos[:] = th
        d.qvel[:] = dth
        d.qfrc_applied[:] = tau
        mujoco.mj_forward(m, d)
        qacc = d.qacc.copy()
        if held.any():
            mujoco.mj_fullM(m, d, M_full)  # MuJoCo 4 signature: (m, d, dst)
            f = M_full @ qacc
            fr = ~held
            qacc = np.zeros(n)
            qacc[fr] = np.linalg.solve(M_full[np.ix_(fr, fr)], f[fr])
        return np.concatenate([dth, qacc])

    x = np.concatenate([array.stowed_angles_rad, np.zeros(n)])
    t = 0.0
    ts, xs = [np.array([t])], [x[:, None]]
    intervals, open_slack, n_events = [], {}, 0
    sign1 = np.sign(array.stowed_angles_rad[0])
    signs = np.sign(array.stowed_angles_rad)
    t_lock, imp, v_lock = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)
    while True:
        dF, _, _ = strand_tensions(array, x[:n], x[n:], "linear")
        if law == "linear":
            ap = am = np.ones(n - 1, bool)
        else:
            ap, am = T0 + dF > 0.0, T0 - dF > 0.0
            # at a located transition the tension is 0 to rounding: decide by its rate
            if n_events:
                eps = 1e-9 * np.maximum(T0, 1.0)
                dF_rate = _dF_rate(array, x, rhs, ap, am)
                ap = np.where(np.abs(T0 + dF) < eps, dF_rate > 0, ap)
                am = np.where(np.abs(T0 - dF) < eps, -dF_rate > 0, am)
        for i in range(n - 1):
            for s, act in (("+", ap[i]), ("-", am[i])):
                key = (i + 1, s)
                if not act and key not in open_slack:
                    open_slack[key] = t
                elif act and key in open_slack:
                    intervals.append((i + 1, s, open_slack.pop(key), t))

        events = [_latch_event(sign1)] if not locks else [_lock_event(i, signs[i]) for i in range(n) if not held[i]]
        if law != "linear":
            for i in range(n - 1):  # a taut strand may go slack (falling), a slack one taut (rising)
                events.append(_strand_event(array, i, +1, n, -1 if ap[i] else +1))
                events.append(_strand_event(array, i, -1, n, -1 if am[i] else +1))
        sol = solve_ivp(rhs, (t, t_max_s), x, method="DOP853", rtol=rtol, atol=atol, events=events,
                        dense_output=True, args=(ap, am))
        t_end = sol.t[-1]
        grid = np.linspace(t, t_end, max(int((t_end - t) * samples_per_s), 2) + 1)
        ts.append(grid[1:])
        xs.append(sol.sol(grid[1:]))
        t, x = t_end, sol.y[:, -1]
        if sol.status == 0:
            raise RuntimeError(f"slack_reference.deploy: no latch within t_max_s = {t_max_s} s")
        if sol.status < 0:
            raise RuntimeError(f"slack_reference.deploy: solve_ivp failed: {sol.message}")
        if not locks and len(sol.t_events[0]):  # the latch
            break
        hit = [i for i, te in zip([i for i in range(n) if not held[i]], sol.t_events[: n - held.sum()])
               if len(te)] if locks else []
        if hit:
            i = hit[0]
            x = x.copy()
            x[i] = 0.0
            v_lock[i], t_lock[i] = abs(x[n + i]), t
            held[i] = True
            L = np.nonzero(held)[0]
            M = mass(x[:n])
            E = np.eye(n)[:, L]
            K = np.block([[M, E], [E.T, np.zeros((len(L), len(L)))]])
            sol_kkt = np.linalg.solve(K, np.concatenate([M @ x[n:], np.zeros(len(L))]))
            x[n:] = sol_kkt[:n]
            x[n:][held] = 0.0
            imp[i] = abs(sol_kkt[n + list(L).index(i)])
            ts.append(np.array([t]))
            xs.append(x[:, None])
            if held.all():
                break
            continue
        n_events += 1
    for (ccl, s), t0 in open_slack.items():
        intervals.append((ccl, s, t0, t))
    T = np.concatenate(ts)
    X = np.concatenate(xs, axis=1)
    dF = np.array([strand_tensions(array, X[:n, j], X[n:, j], "linear")[0] for j in range(X.shape[1])]).T
    Tp, Tm = T0[:, None] + dF, T0[:, None] - dF
    if law != "linear":
        Tp, Tm = np.maximum(Tp, 0), np.maximum(Tm, 0)
    a = -(ra / rb)[:, None] * X[: n - 1] - X[1:n]
    return SlackReference(t_latch_s=float(t), max_tension_N=np.maximum(Tp, Tm).max(axis=1),
                          max_abs_dF_N=np.abs(dF).max(axis=1), max_abs_async_rad=np.abs(a).max(axis=1),
                          slack_intervals=sorted(intervals), events=n_events, t=T, x=X,
                          t_lock_s=t_lock if locks else None, impulse_Nms=imp if locks else None,
                          lock_speed_rad_s=v_lock if locks else None)


def _dF_rate(array: Array, x, rhs, ap, am) -> np.ndarray:
    """d(dF_i)/dt at state x (the strand's tension rate decides its state at a kink)."""
    ra, rb, k, c, T0 = _cables(array)
    n = array.n
    xd = rhs(0.0, x, ap, am)
    da = -(ra / rb) * x[n:][:-1] - x[n:][1:]
    dda = -(ra / rb) * xd[n:][:-1] - xd[n:][1:]
    return k * rb * da + c * rb * dda


def _latch_event(sign1: float):
    def ev(t, x, *args):
        return x[0] * sign1

    ev.terminal, ev.direction = True, -1
    return ev


def _lock_event(i: int, sign: float):
    """theta_i reaching its deployed angle 0 from the stowed side."""
    def ev(t, x, *args):
        return x[i] * sign

    ev.terminal, ev.direction = True, -1
    return ev


def _strand_event(array: Array, i: int, strand: int, n: int, direction: int):
    """Zero of the strand tension T0_i + strand*dF_i, crossed in ``direction``."""
    ra, rb, k, c, T0 = _cables(array)

    def ev(t, x, *args):
        a = -(ra[i] / rb[i]) * x[i] - x[i + 1]
        da = -(ra[i] / rb[i]) * x[n + i] - x[n + i + 1]
        return T0[i] + strand * (k[i] * rb[i] * a + c[i] * rb[i] * da)

    ev.terminal, ev.direction = True, direction
    return ev
