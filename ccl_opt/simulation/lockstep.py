"""The compiled kernel of the ensemble engine: K steps of B deployments in one call, every
quantity of simulate's summary accumulated step by step inside the compiled code.

Per deployment (a column) the state carried from step to step is z = (x, xdot, A): the
state, its rate (the next step's first stage: first same as last, as simulate's fused
chunks) and the accumulators A (:data:`FIELDS`): the last node before the latch crossing
and its outputs, the running peaks of every |dF_i| and |async_i| refined by the cubic
Hermite of each step (their values and rates at both nodes, as
:func:`ccl_opt.simulation.hermite.hermite_step_max`), the work of the non-conservative
forces by the corrected trapezoidal rule and the energy error, the friction work, the
motorization margin, the smallest slack margin, the linear law's slack time and largest
|async| while slack, a contact of a hinge other than hinge 1 with its stop or lock, and
the steps. Node times are simulate's: the chunk's base time plus h times the node's rank
in simulate's chunk of ``SIM_CHUNK`` steps. At the first node with s0 theta_1 <= 0 (the
latch crossed) the accumulators freeze: the driver (:mod:`ccl_opt.simulation.ensemble`)
locates the latch inside that step and adds its partial step.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca

from ccl_opt.compile import FastCall, compiled_by_key
from ccl_opt.integrator import simulator_step, structure_key
from ccl_opt.simulation.kernels import OUTPUT_SOURCES, node_expressions

#: motorization-margin factors of simulate's summary (ECSS, see motorization_margin)
SPRING_FACTOR, MARGIN_FACTOR, FRICTION_FACTOR = 0.8, 2.0, 3.0
#: a strand is treated as slack (hand-back) once min(T0 +- dF) <= SLACK_MARGIN * T0
SLACK_MARGIN = 1e-9


def fields(n: int) -> tuple:
    """(name, size) of the accumulators, in their order in A."""
    m = n - 1
    return (("x_valid", 2 * n), ("xb", 2 * n), ("t_prev", 1), ("y_prev", 2 * m), ("yd_prev", 2 * m),
            ("peak", 2 * m), ("t_peak", m), ("P_prev", 1), ("dP_prev", 1), ("W", 1), ("eerr", 1), ("Pf_prev", 1),
            ("Wf", 1), ("mos", n), ("slack_min", 1), ("over_prev", m), ("slack_t", m), ("slack_as", m),
            ("contact", 1), ("live", 1), ("steps", 1), ("E0", 1))


def layout(n: int) -> dict:
    """name -> slice of A."""
    out, k = {}, 0
    for name, size in fields(n):
        out[name] = slice(k, k + size)
        k += size
    return out


def hermite_step_max_sx(h, y0, y1, d0, d1):
    """:func:`ccl_opt.simulation.hermite.hermite_step_max` in CasADi symbolics,
    elementwise: (largest |cubic Hermite| on the step, its fraction s of the step)."""
    best = ca.fabs(y0)
    end = ca.fabs(y1) > best
    best, s_best = ca.if_else(end, ca.fabs(y1), best), ca.if_else(end, 1.0, 0.0)
    qa = 6 * y0 + 3 * h * d0 - 6 * y1 + 3 * h * d1
    qb = -6 * y0 - 4 * h * d0 + 6 * y1 - 2 * h * d1
    qc = h * d0
    scale = ca.fabs(qa) + ca.fabs(qb) + ca.fabs(qc)
    quad = ca.fabs(qa) > 1e-14 * scale
    disc = qb * qb - 4 * qa * qc
    r = ca.sqrt(ca.fmax(disc, 0.0))
    qq = -0.5 * (qb + ca.copysign(r, qb))
    lin = ca.logic_and(ca.logic_not(quad), ca.fabs(qb) > 0)
    roots = (ca.if_else(quad, qq / qa, ca.if_else(lin, -qc / qb, 2.0)),
             ca.if_else(ca.logic_and(quad, qq != 0), qc / qq, 2.0))
    for s in roots:
        ok = ca.logic_and(ca.logic_and(s > 0, s < 1), ca.logic_and(scale > 0, ca.if_else(quad, disc >= 0, 1)))
        s = ca.if_else(ok, s, 0.5)
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        v = ca.fabs(h00 * y0 + h10 * h * d0 + h01 * y1 + h11 * h * d1)
        up = ca.logic_and(ok, v > best)
        best, s_best = ca.if_else(up, v, best), ca.if_else(up, s, s_best)
    return best, s_best


def _step_function(n: int, scheme: str, law: str) -> ca.Function:
    """One step of one deployment: (z, p, h, base, stops, r) -> z+ (module docstring)."""
    m = n - 1
    L = layout(n)
    nA = sum(s for _, s in fields(n))
    x_s, p, e = node_expressions(n, law, contact=False)
    out = ca.Function("ens_out", [x_s, p], [e["xdot"], ca.vertcat(e["dF"], e["async_angle"]),
                                            ca.vertcat(e["dF_dot"], e["async_dot"]), e["E"], e["P_nc"],
                                            e["P_nc_dot"], e["tau_s"], e["F_fr"], e["tau_f"]])
    step = simulator_step(n, scheme, law, False, fsal=True, contact=False)
    z = ca.SX.sym("z", 4 * n + nA)
    h, base, r = ca.SX.sym("h"), ca.SX.sym("base"), ca.SX.sym("r")
    stops = ca.SX.sym("stops", n)
    x, xdot, A = z[:2 * n], z[2 * n:4 * n], z[4 * n:]
    a = {k: A[s] for k, s in L.items()}
    xn = step(x, xdot, p, h)
    xdn, y, yd, E, Pnc, dPnc, tau_s, F_fr, tau_f = out(xn, p)
    lay_T0 = p[_slice(n, "T0")]
    th_stow = p[_slice(n, "theta_stow")]
    s0 = ca.sign(th_stow[0])
    sg = ca.if_else(th_stow < 0, -1.0, 1.0)
    t = base + h * r  # simulate's node time
    hs = t - a["t_prev"]
    live = a["live"]
    crossed = s0 * xn[0] <= 0
    now = ca.logic_and(live, ca.logic_not(crossed))  # a node of simulate's run: accumulate
    # a hinge other than hinge 1 at its stop or lock (up to the crossing node): simulate locates it
    pen = ca.logic_and(xn[1:n] * sg[1:n] <= 0, stops[1:] > 0)
    contact = ca.fmax(a["contact"], ca.if_else(live, ca.mmax(ca.if_else(pen, 1.0, 0.0)), 0.0))
    v, s = hermite_step_max_sx(hs, a["y_prev"], y, a["yd_prev"], yd)
    up = ca.logic_and(now, v > a["peak"])
    peak = ca.if_else(up, v, a["peak"])
    t_peak = ca.if_else(up[:m], a["t_prev"] + s[:m] * hs, a["t_peak"])
    W = a["W"] + (0.5 * hs * (Pnc + a["P_prev"]) + hs**2 / 12.0 * (a["dP_prev"] - dPnc))  # simulate's order
    eerr = ca.fmax(a["eerr"], ca.fabs(E - a["E0"] - W))
    Pf = ca.dot(tau_f, xn[n:])
    Wf = a["Wf"] + 0.5 * hs * (Pf + a["Pf_prev"])
    drive = -sg * tau_s
    resist = MARGIN_FACTOR * FRICTION_FACTOR * F_fr
    mos = ca.fmin(a["mos"], ca.if_else(resist > 0, SPRING_FACTOR * drive / ca.if_else(resist > 0, resist, 1.0) - 1.0,
                                       ca.inf))
    slack_min = ca.fmin(a["slack_min"], ca.mmin(lay_T0 - ca.fabs(y[:m]) - SLACK_MARGIN * lay_T0))
    over = ca.fabs(y[:m]) > lay_T0
    slack_t = a["slack_t"] + ca.if_else(ca.logic_and(over, a["over_prev"] > 0), hs, 0.0)
    slack_as = ca.if_else(over, ca.fmax(a["slack_as"], ca.fabs(y[m:])), a["slack_as"])
    new = {"x_valid": xn, "t_prev": t, "y_prev": y, "yd_prev": yd, "peak": peak, "t_peak": t_peak, "P_prev": Pnc,
           "dP_prev": dPnc, "W": W, "eerr": eerr, "Pf_prev": Pf, "Wf": Wf, "mos": mos, "slack_min": slack_min,
           "over_prev": ca.if_else(over, 1.0, 0.0), "slack_t": slack_t, "slack_as": slack_as,
           "steps": a["steps"] + 1}
    A_next = []
    for k, _ in fields(n):
        if k in new:
            A_next.append(ca.if_else(now, new[k], a[k]))
        elif k == "xb":
            A_next.append(ca.if_else(ca.logic_and(live, crossed), xn, a["xb"]))
        elif k == "contact":
            A_next.append(contact)
        elif k == "live":
            A_next.append(ca.if_else(now, 1.0, 0.0))
        else:
            A_next.append(a[k])
    return ca.Function("ens_step", [z, p, h, base, stops, r], [ca.cse(ca.vertcat(xn, xdn, *A_next))])


def _slice(n: int, name: str) -> slice:
    from ccl_opt.model import ParamLayout

    return ParamLayout(n).slices[name]


@lru_cache(maxsize=None)
def kernel(n: int, scheme: str, law: str, K: int, B: int) -> FastCall:
    """K steps of B deployments: (z (nz, B), p (np, B), h (1, B), base (1, B), stops (n, B),
    r (1, K)) -> z after the K steps (nz, B); compiled once per structure."""
    name = f"lockstep_{scheme}_n{n}_K{K}_B{B}_{law}"

    def build() -> ca.Function:
        f = _step_function(n, scheme, law)
        zs = ca.MX.sym("z", f.size1_in(0))
        ps = ca.MX.sym("p", f.size1_in(1))
        h, base, stops = ca.MX.sym("h"), ca.MX.sym("base"), ca.MX.sym("stops", n)
        r = ca.MX.sym("r", 1, K)
        acc = f.mapaccum("acc", K, [0], [0])
        Z = acc(zs, ca.repmat(ps, 1, K), ca.repmat(h, 1, K), ca.repmat(base, 1, K), ca.repmat(stops, 1, K), r)
        one = ca.Function("lockstep_chunk", [zs, ps, h, base, stops, r], [Z[:, K - 1]])
        return one.map(name, "serial", B, [5], [])

    return FastCall(compiled_by_key(name, build, OUTPUT_SOURCES + (__file__,),
                                    repr(("lockstep", n, structure_key(scheme, law), K, B))))
