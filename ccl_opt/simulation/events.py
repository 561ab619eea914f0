"""Events of a deployment: every kink or jump of the force laws and every latch, as a
zero of an affine switching function of the state, located inside its step, and what
each kind of event does to the run.

Kinds (:data:`EVENT_KINDS`, one :class:`EventKind` each):

* ``end``: s0 theta_1 = 0, the latch of hinge 1 that ends a ``latch1`` run;
* ``strand``: T0_i +- dF_i = 0, a strand going slack or taut again (a cable law that
  clips its strands, :class:`ccl_opt.laws.CableLaw`);
* ``pen``: the penetration past theta_i = 0 of a hinge with a latch stop (contact and
  separation: the stop's contact mode is switched there);
* ``force``: kL pen + cL dpen/dt = 0, where the damped stop force's clamp at 0 switches
  (counted only while pen > 0);
* ``lock``: a hinge with a perfect lock reaches theta_i = 0: the plastic impact of
  :func:`lock_impact`, and the hinge is held from then on.

The event loop (:mod:`ccl_opt.simulation.loop`) finds the first step in which a
switching function changes sign, locates the crossing (:func:`locate`) and hands it to
its kind's ``handle``, which stores the located nodes, records the event and sets the
state the run restarts from.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ccl_opt.array import Array
from ccl_opt.laws import LATCH
from ccl_opt.laws import cable_law as cable_law_of
from ccl_opt.simulation.hermite import hermite_crossing
from ccl_opt.simulation.kernels import mass_matrix_map


@dataclass
class Switching:
    """The switching functions of a run, all affine in the state: g = A x + b, one row
    per function, with its ``kind`` (a key of :data:`EVENT_KINDS`), its hinge or CCL
    ``index``, its ``strand`` (+1, -1; 0 for the others) and ``pen_row`` (hinge -> row of
    its ``pen`` function)."""

    A: np.ndarray
    b: np.ndarray
    kind: list
    index: list
    strand: list
    pen_row: dict

    def only(self, kinds: tuple) -> "Switching":
        """The rows of the given kinds alone (``pen_row`` dropped)."""
        keep = [i for i, k in enumerate(self.kind) if k in kinds]
        return Switching(self.A[keep], self.b[keep], [self.kind[i] for i in keep], [self.index[i] for i in keep],
                         [self.strand[i] for i in keep], {})


def switching(array: Array, cable_law: str, stop: str) -> Switching:
    """The switching functions of ``array`` deployed with ``cable_law`` to ``stop``: the
    latch of hinge 1 that ends a ``latch1`` run, the cable law's strand rows and the latch
    model's rows of every hinge (:mod:`ccl_opt.laws`)."""
    rows = LATCH.end_rows(array, stop) + cable_law_of(cable_law).strand_rows(array) + LATCH.hinge_rows(array, stop)
    A = np.array([r.a for r in rows]).reshape(len(rows), 2 * array.n)
    pen_row = {r.index: e for e, r in enumerate(rows) if r.kind == "pen"}
    return Switching(A, np.array([r.b for r in rows], dtype=float), [r.kind for r in rows], [r.index for r in rows],
                     [r.strand for r in rows], pen_row)


def locate(one, rhs, p, sw: Switching, e: int, xa, xb, ta, h, bracket: bool = True):
    """Crossing of switching function e inside the step [ta, ta + h] from xa to xb: the
    time first by the cubic Hermite of g (values and rates g' = A_e xdot at both ends,
    :func:`ccl_opt.simulation.hermite.hermite_crossing`), then Newton on the step
    fraction with the run's own integrator (x(tau) = one step of length tau from xa; g'
    from the rhs), so the location has the integrator's accuracy. Returns (tau, x) of the
    located crossing and (tau-, x-), (tau+, x+): two states a hair (<= 1e-9 h) before and
    past it, on the sides of xa and xb (``bracket=False``: not searched, both None; a lock
    restarts from the located state itself)."""
    a, b0 = sw.A[e], sw.b[e]
    n = a.size // 2
    if not a[n:].any():  # a function of the angles alone: its rate is a . dtheta, no rhs call
        def rate(x):
            return a[:n] @ x[n:]
    else:
        def rate(x):
            return a @ rhs(x, p)[0].ravel()
    ga, gb = a @ xa + b0, a @ xb + b0
    da, db = rate(xa), rate(xb)
    tau = hermite_crossing(0.0, h, ga, gb, da, db)

    def at(tt):
        x = one(xa, p, tt)[0].ravel()
        return x, a @ x + b0

    x, g = at(tau)
    for _ in range(4):
        dg = rate(x)
        if dg == 0.0 or g == 0.0:
            break
        new = min(max(tau - g / dg, 0.0), h)
        if abs(new - tau) <= 1e-15 * max(h, 1.0):
            tau = new
            break
        tau = new
        x, g = at(tau)
    if not bracket:
        return tau, x, None, None
    side_a, side_b = ga > 0, gb > 0
    d = 1e-11 * h
    lo = hi = None
    for _ in range(8):
        t_lo, t_hi = max(tau - d, 0.0), min(tau + d, h)
        x_lo, g_lo = at(t_lo)
        x_hi, g_hi = at(t_hi)
        if (g_lo > 0) == side_a and (g_hi > 0) == side_b:
            lo, hi = (t_lo, x_lo), (t_hi, x_hi)
            break
        d *= 10
    if lo is None:  # fall back on the step's ends
        lo, hi = (0.0, np.asarray(xa, float)), (h, np.asarray(xb, float))
    return tau, x, lo, hi


def lock_impact(M: np.ndarray, dtheta: np.ndarray, locked) -> tuple[np.ndarray, np.ndarray, float]:
    """The plastic impact of perfect locks: the generalized velocities just after hinges
    ``locked`` (indices) are held, from those just before (positions unchanged).

    With E the columns of the identity at the locked hinges, the impulsive torques iota
    at the locks make M (dtheta+ - dtheta-) = E iota with E^T dtheta+ = 0 (Eq. 21
    integrated over the impact; the smooth torques give no impulse), so

        iota = -(E^T M^-1 E)^-1 E^T dtheta-,   dtheta+ = dtheta- + M^-1 E iota,

    the velocities with the locks held that are closest to dtheta- in the kinetic-energy
    metric (Gauss's principle of least constraint). The
    kinetic energy lost is dE = (1/2) dtheta-^T E (E^T M^-1 E)^-1 E^T dtheta- >= 0.

    Returns (dtheta+, iota per locked hinge in N*m*s, in the order of ``locked``, dE in J)."""
    L = list(locked)
    Minv_E = np.linalg.solve(M, np.eye(M.shape[0])[:, L])
    S = Minv_E[L, :]  # E^T M^-1 E
    iota = -np.linalg.solve(S, dtheta[L])
    plus = dtheta + Minv_E @ iota
    plus[L] = 0.0  # exactly held (the solve leaves ~1e-16)
    dE = float(0.5 * dtheta @ M @ dtheta - 0.5 * plus @ M @ plus)
    return plus, iota, dE


@dataclass
class Crossing:
    """A located crossing of switching row ``e`` (hinge or CCL ``index``) in the step from
    ``xa`` at ``ta`` to ``xb``: at ``tau`` into the step, state ``x``; ``lo`` and ``hi``
    the (fraction, state) pairs a hair before and past it (None for a lock); ``j`` the
    step's index in the chunk."""

    e: int
    index: int
    tau: float
    x: np.ndarray
    lo: tuple | None
    hi: tuple | None
    ta: float
    xb: np.ndarray
    j: int


def _end(run, c: Crossing) -> bool:
    """The latch of hinge 1: the last node, theta_1 set to 0; the run ends."""
    x_l = c.x.copy()
    x_l[0] = 0.0
    run.add_nodes([c.ta + c.tau], x_l[:, None])
    run.k_latch1 = run.N - 1
    run.latched = True
    run.events.append(dict(kind="end", index=0, strand=0, t_s=c.ta + c.tau, node=run.N - 1, rising=False))
    run.t = c.ta + c.tau
    return True


def _lock(run, c: Crossing) -> bool:
    """A perfect lock engages: the pre- and post-impact nodes at the located time
    (:func:`lock_impact`), the strands the velocity jump slackens or re-tautens, and the
    run restarts from the post-impact state with the hinge held."""
    n, i = run.n, c.index
    t_ev = c.ta + c.tau
    x_pre = c.x.copy()
    x_pre[i] = 0.0
    M = mass_matrix_map(n, 1)(x_pre[:n], run.p)[0].reshape(n, n)
    run.locked.append(i)
    plus, iota, dE = lock_impact(M, x_pre[n:], run.locked)
    x_post = np.r_[x_pre[:n], plus]
    run.add_nodes([t_ev], x_pre[:, None])  # the pre-impact node: the locks engaged before
    run.p[run.lock_slice.start + i] = 1.0
    run.add_nodes([t_ev], x_post[:, None])
    run.events.append(dict(kind="lock", index=i, strand=0, t_s=t_ev, node=run.N - 1, rising=True,
                           impulse_Nms=float(abs(iota[-1])), dE_J=dE,
                           impulses_Nms={j: float(v) for j, v in zip(run.locked, iota)}))
    # strands that the velocity jump slackens or re-tautens (their damping term jumps)
    sw = run.sw
    g0, g1 = sw.A @ x_pre + sw.b, sw.A @ x_post + sw.b
    for e2 in np.nonzero((g0 > 0) != (g1 > 0))[0]:
        if sw.kind[e2] == "strand":
            run.events.append(dict(kind="strand", index=sw.index[e2], strand=sw.strand[e2], t_s=t_ev,
                                   node=run.N - 1, rising=bool(g1[e2] > 0)))
    run.first_contact[i] = t_ev
    run.v_ref = max(run.v_ref, abs(x_pre[n + i]))
    if i == 0 and run.k_latch1 < 0:
        run.k_latch1 = run.N - 2  # the node just before the impact: theta_1 = 0
        run.latched = True
    run.x, run.t = x_post, t_ev
    run.pos_x = None
    run.quick = 2
    run.chunk_t = np.r_[run.chunk_t[:c.j], t_ev, t_ev]
    run.chunk_X = np.column_stack([run.chunk_X[:, :c.j], x_pre, x_post])
    if run.stop == "settled" and len(run.locked) == n:  # every hinge held: no motion is left
        run.settled, run.t_settled = True, t_ev
        return True
    return False


def _switch(run, c: Crossing) -> bool:
    """A kink of a force law: the nodes a hair before and past it, the run restarts past
    it with the located function on its new side."""
    sw, e = run.sw, c.e
    rising = bool(sw.A[e] @ c.xb + sw.b[e] > 0)
    lo, hi = c.lo, c.hi
    run.add_nodes([c.ta + lo[0], c.ta + hi[0]], np.column_stack([lo[1], hi[1]]))
    run.events.append(dict(kind=sw.kind[e], index=c.index, strand=sw.strand[e], t_s=c.ta + c.tau, node=run.N - 1,
                           rising=rising))
    run.x, run.t = hi[1], c.ta + hi[0]
    # the located function is past its crossing at x by construction (locate's bracket):
    # recomputed there, its value of ~1e-11 h g' can round to the old side and the same
    # crossing would be found again at once
    run.pos_x = sw.A @ run.x + sw.b > 0
    run.pos_x[e] = rising
    run.quick = 2
    run.chunk_t = np.r_[run.chunk_t[:c.j], c.ta + lo[0], run.t]
    run.chunk_X = np.column_stack([run.chunk_X[:, :c.j], lo[1], hi[1]])
    return False


def _pen(run, c: Crossing) -> bool:
    """Contact with a latch stop, or separation from it: a kink (:func:`_switch`), the
    stop's contact mode set for the steps that follow, the hinge's first contact (its
    latch) recorded."""
    rising = bool(run.sw.A[c.e] @ c.xb + run.sw.b[c.e] > 0)
    i, n = c.index, run.n
    run.p[run.cmode_slice.start + i] = 1.0 if rising else 0.0
    if rising:
        if i not in run.first_contact:
            run.first_contact[i] = c.ta + c.tau
            run.v_ref = max(run.v_ref, abs(c.x[n + i]))
        if i == 0 and run.k_latch1 < 0:
            run.k_latch1 = run.N  # the node before contact (_switch adds it next): theta_1 = 0 to rounding
            run.latched = True
    return _switch(run, c)


@dataclass(frozen=True)
class EventKind:
    """One kind of event: ``handle(run, crossing)`` -> whether the run ends there;
    ``bracket``: the run restarts a hair past the crossing (False: from the located
    state, as a lock does); ``inside_pen``: the function counts only while its hinge's
    penetration is positive."""

    name: str
    handle: Callable
    bracket: bool = True
    inside_pen: bool = False


EVENT_KINDS = {k.name: k for k in (EventKind("end", _end), EventKind("lock", _lock, bracket=False),
                                   EventKind("strand", _switch), EventKind("pen", _pen),
                                   EventKind("force", _switch, inside_pen=True))}
