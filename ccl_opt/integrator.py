"""The project's own fixed-step integrators, written in CasADi symbolics.

A scheme is a plain step builder: given the model's ``rhs`` Function (x, p) -> xdot it
returns a Function ``step(x, p, h) -> x_next``. An N-step rollout is composed once into
one Function with ``mapaccum`` (no Python loop per step), so a whole deployment is a
single CasADi Function of the initial state and of every model parameter, including the
design variables (cable stiffness, pretension, pulley radii, damping), and can be
differentiated by CasADi's AD.

Schemes (``SCHEMES``):

* ``rk4``   classic Runge-Kutta, order 4, explicit.
* ``rk6``   Butcher's 7-stage Runge-Kutta of order 6, explicit.
* ``gl4``   2-stage Gauss-Legendre collocation, order 4, implicit and symplectic, solved
  by a fixed number of Newton iterations started from an explicit predictor (so it stays
  one differentiable expression graph).

Grid forms:

* :func:`rollout` — the free-final-time form: N steps of T_f/N, T_f an input (for the NLP).
* :class:`ChunkedStepper` — the simulator form's engine: compiled chunks of K steps at a
  fixed h, called until the latch (used by :mod:`ccl_opt.simulation`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from ccl_opt.compile import Build, compiled_build, compiled_by_key
from ccl_opt.model import build_model

# Butcher's sixth-order, seven-stage method (Butcher 1964; Hairer-Norsett-Wanner, Sec. II.5)
_RK6_A = [
    [],
    [1 / 3],
    [0, 2 / 3],
    [1 / 12, 1 / 3, -1 / 12],
    [-1 / 16, 9 / 8, -3 / 16, -3 / 8],
    [0, 9 / 8, -3 / 8, -3 / 4, 1 / 2],
    [9 / 44, -9 / 11, 63 / 44, 18 / 11, 0, -16 / 11],
]
_RK6_B = [11 / 120, 0, 27 / 40, 27 / 40, -4 / 15, -4 / 15, 11 / 120]


def _explicit_step(f, x, p, h, A, b):
    ks = []
    for row in A:
        xi = x
        for a, k in zip(row, ks):
            if a != 0:
                xi = xi + h * a * k
        ks.append(f(xi, p))
    return x + h * sum(bi * k for bi, k in zip(b, ks) if bi != 0)


def _rk4(f, x, p, h):
    k1 = f(x, p)
    k2 = f(x + h / 2 * k1, p)
    k3 = f(x + h / 2 * k2, p)
    k4 = f(x + h * k3, p)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _rk6(f, x, p, h):
    return _explicit_step(f, x, p, h, _RK6_A, _RK6_B)


GL4_NEWTON_ITERS = 3


def _gl4(f, x, p, h):
    """2-stage Gauss-Legendre: K_i = f(x + h sum_j a_ij K_j); x+ = x + h/2 (K1 + K2)."""
    s3 = math.sqrt(3.0)
    A = [[0.25, 0.25 - s3 / 6], [0.25 + s3 / 6, 0.25]]
    nx = x.shape[0]
    # predictor: the RK4-like explicit stage values
    K1 = f(x, p)
    K2 = f(x + h * K1 * (0.5 + s3 / 6), p)
    K = ca.vertcat(K1, K2)
    Ks = ca.SX.sym("K", 2 * nx)
    res = ca.vertcat(
        Ks[:nx] - f(x + h * (A[0][0] * Ks[:nx] + A[0][1] * Ks[nx:]), p),
        Ks[nx:] - f(x + h * (A[1][0] * Ks[:nx] + A[1][1] * Ks[nx:]), p),
    )
    jac = ca.jacobian(res, Ks)
    newton = ca.Function("gl4_newton", [Ks, x, p, h], [Ks - ca.solve(jac, res)])
    for _ in range(GL4_NEWTON_ITERS):
        K = newton(K, x, p, h)
    return x + h / 2 * (K[:nx] + K[nx:])


SCHEMES = {"rk4": (_rk4, 4), "rk6": (_rk6, 6), "gl4": (_gl4, 4)}


def scheme_order(scheme: str) -> int:
    """Theoretical order of accuracy of a scheme."""
    return SCHEMES[_check_scheme(scheme)][1]


def _check_scheme(scheme: str) -> str:
    if scheme not in SCHEMES:
        raise ValueError(f"integrator: field 'scheme' = {scheme!r}; expected one of {sorted(SCHEMES)}")
    return scheme


@lru_cache(maxsize=None)
def step_function(n: int, scheme: str = "rk4", cable_law: str = "linear", contact: bool = True,
                  friction: bool | None = None, lock: bool = False) -> ca.Function:
    """``step(x, p, h) -> x_next`` for the n-body model with the named scheme (and cable
    law, contact, friction and lock flags, see :func:`ccl_opt.model.build_model`)."""
    model = build_model(n, cable_law, contact, friction, lock)
    stepper, _ = SCHEMES[_check_scheme(scheme)]
    x = ca.SX.sym("x", model.nx)
    p = ca.SX.sym("p", model.layout.size)
    h = ca.SX.sym("h")
    rhs = model.rhs
    xn = stepper(lambda xx, pp: rhs(xx, pp), x, p, h)
    tag = (("" if cable_law == "linear" else f"_{cable_law}") + ("" if contact else "_nocontact")
           + ("_friction" if (not contact and friction) else "") + ("_lock" if lock else ""))
    return ca.Function(f"step_{scheme}_n{n}{tag}", [x, p, h], [xn], ["x", "p", "h"], ["x_next"])


#: Forward-mode directions per derivative call of a rollout. One direction at a time keeps
#: the generated C small: for n = 6, N = 3700 and 16 directions, gcc -O2 took 61 s with
#: CasADi's default (64), 28 s with 4 and 8 s with 1, for an 18 % slower Jacobian.
ROLLOUT_MAX_NUM_DIR = 1


def rollout(n: int, N: int, scheme: str = "rk4", contact: bool = True, friction: bool | None = None,
            cable_law: str = "linear") -> ca.Function:
    """Free-final-time form: ``(x0, p, T_f) -> X`` with X the nx-by-(N+1) states at
    t_k = k T_f / N (column 0 is x0). Differentiable in x0, p and T_f. ``contact=False``:
    without friction and latch stops (the sizing NLP's model); ``friction=True`` keeps
    the friction (an array with friction); ``cable_law`` as :func:`ccl_opt.model.build_model`."""
    step = step_function(n, scheme, cable_law, contact, friction)
    nx = 2 * n
    x0 = ca.MX.sym("x0", nx)
    p = ca.MX.sym("p", step.size1_in(1))
    Tf = ca.MX.sym("T_f")
    opts = {"max_num_dir": ROLLOUT_MAX_NUM_DIR}
    acc = step.mapaccum("acc", N, [0], [0], opts)
    X = acc(x0, ca.repmat(p, 1, N), ca.repmat(Tf / N, 1, N))
    tag = (("" if contact else "_nocontact") + ("_friction" if (not contact and friction) else "")
           + ("" if cable_law == "linear" else f"_{cable_law}"))
    return ca.Function(f"rollout_{scheme}_n{n}_N{N}{tag}", [x0, p, Tf], [ca.horzcat(x0, X)], ["x0", "p", "T_f"], ["X"], opts)


def rollout_sensitivity(n: int, N: int, seed: ca.Sparsity, scheme: str = "rk4", contact: bool = False,
                        friction: bool | None = None, cable_law: str = "linear") -> ca.Function:
    """:func:`rollout` with its forward sensitivities in d = ``seed.size2()`` directions:
    ``(x0, p, T_f, dp, dT_f) -> XA``, with ``dp`` (parameters x d, of sparsity ``seed``)
    and ``dT_f`` (1 x d) the derivatives of p and T_f along each direction (x0 held fixed).
    XA has nx (1 + d) rows and N+1 columns: rows 0..nx-1 the states X, rows nx (1 + j) to
    nx (2 + j) - 1 their derivatives along direction j.

    The sensitivities S_k = dx_k/dq are propagated with the states through the discrete
    map, S_{k+1} = (d step/dx) S_k + (d step/dp) dp + (d step/dh) dT_f / N (the forward
    derivative of the step in all d directions at once, one symbolic step function): the
    exact derivative of the discrete rollout, as CasADi's AD of :func:`rollout` gives it,
    in one sweep instead of one sweep (each re-running the states) per direction. The
    structural zeros of ``seed`` are zeros of the generated code."""
    step = step_function(n, scheme, cable_law, contact, friction)
    nx = 2 * n
    npar = step.size1_in(1)
    if seed.size1() != npar:
        raise ValueError(f"rollout_sensitivity: seed has {seed.size1()} rows; expected {npar} (the parameters)")
    nd = seed.size2()
    x = ca.SX.sym("x", nx)
    S = ca.SX.sym("S", nx, nd)
    p = ca.SX.sym("p", npar)
    h = ca.SX.sym("h")
    dp = ca.SX.sym("dp", seed)
    dh = ca.SX.sym("dh", 1, nd)  # dT_f / N
    xn = step(x, p, h)
    Sn = ca.jtimes(xn, ca.vertcat(x, p, h), ca.vertcat(S, dp, dh))
    xa = ca.vertcat(x, ca.vec(S))
    sens = ca.Function(f"{step.name()}_sens{nd}", [xa, p, h, dp, dh], [ca.vertcat(xn, ca.vec(Sn))])
    x0 = ca.MX.sym("x0", nx)
    pm = ca.MX.sym("p", npar)
    Tf = ca.MX.sym("T_f")
    dpm = ca.MX.sym("dp", seed)
    dTf = ca.MX.sym("dT_f", 1, nd)
    acc = sens.mapaccum("acc", N, [0], [0])
    start = ca.vertcat(x0, ca.MX.zeros(nx * nd))
    XA = acc(start, ca.repmat(pm, 1, N), ca.repmat(Tf / N, 1, N), ca.repmat(dpm, 1, N), ca.repmat(dTf / N, 1, N))
    return ca.Function(f"rollout_sens_{scheme}_n{n}_N{N}_d{nd}", [x0, pm, Tf, dpm, dTf], [ca.horzcat(start, XA)],
                       ["x0", "p", "T_f", "dp", "dT_f"], ["XA"])


@dataclass
class ChunkedStepper:
    """Compiled chunks of ``K`` fixed steps: ``chunk(x0, p, h) -> X`` (nx-by-K).

    One instance per (n, scheme, K) is kept by :func:`chunked_stepper`; the chunk is
    compiled to C once (cached on disk) and falls back to CasADi's VM without a compiler.
    ``batch(B)`` maps the chunk over B designs at once (columns of x0 and p).
    """

    n: int
    scheme: str
    K: int
    chunk: ca.Function
    _batches: dict = field(default_factory=dict)

    def batch(self, B: int) -> ca.Function:
        f = self._batches.get(B)
        if f is None:
            f = self._batches[B] = self.chunk.map(B, "serial")
        return f


@lru_cache(maxsize=None)
def _simulator_step(n: int, scheme: str, cable_law: str, lock: bool) -> ca.Function:
    """:func:`step_function` with its common subexpressions merged (casadi.cse): the stages
    repeat the parameter-only parts of the model (mass-matrix coefficients, spring and
    cable constants). The same operations on the same operands, so the same values to the
    last bit; n = 6, rk6: 8142 -> 6441 instructions, 2.29 -> 1.91 us per step. Only for the
    simulator's chunks: the NLP's rollouts keep step_function as it is (their derivatives
    are built from it)."""
    base = step_function(n, scheme, cable_law, lock=lock)
    xs, ps, hs = ca.SX.sym("x", base.size1_in(0)), ca.SX.sym("p", base.size1_in(1)), ca.SX.sym("h")
    return ca.Function(base.name(), [xs, ps, hs], [ca.cse(base(xs, ps, hs))], ["x", "p", "h"], ["x_next"])


#: The files that write the simulator's expressions (the keys of its compiled Functions,
#: :func:`ccl_opt.compile.compiled_by_key`).
SIMULATOR_SOURCES = tuple(str(Path(__file__).with_name(f)) for f in ("model.py", "integrator.py", "compile.py"))


def _chunk_function(n: int, scheme: str, K: int, cable_law: str, lock: bool, name: str) -> ca.Function:
    step = _simulator_step(n, scheme, cable_law, lock)
    # MX wrapper: the K steps stay a loop over one step Function in the generated C
    x0 = ca.MX.sym("x0", 2 * n)
    p = ca.MX.sym("p", step.size1_in(1))
    h = ca.MX.sym("h")
    acc = step.mapaccum("acc", K, [0], [0])
    X = acc(x0, ca.repmat(p, 1, K), ca.repmat(h, 1, K))
    return ca.Function(name, [x0, p, h], [X], ["x0", "p", "h"], ["X"])


def _law_tag(cable_law: str, lock: bool) -> str:
    return ("" if cable_law == "linear" else f"_{cable_law}") + ("_lock" if lock else "")


def _chunk_name(n: int, scheme: str, K: int, cable_law: str, lock: bool) -> str:
    return f"chunk_{scheme}_n{n}_K{K}{_law_tag(cable_law, lock)}"


@lru_cache(maxsize=None)
def chunked_stepper(n: int, scheme: str = "rk4", K: int = 256, compile_c: bool = True,
                    cable_law: str = "linear", lock: bool = False) -> ChunkedStepper:
    name = _chunk_name(n, scheme, K, cable_law, lock)

    def build() -> ca.Function:
        return _chunk_function(n, scheme, K, cable_law, lock, name)

    f = (compiled_by_key(name, build, SIMULATOR_SOURCES, repr(("chunk", n, scheme, K, cable_law, lock)))
         if compile_c else build())
    return ChunkedStepper(n, scheme, K, f)


def chunked_steppers_build(n: int, scheme: str, Ks: tuple[int, ...], cable_law: str = "linear",
                           lock: bool = False) -> Build:
    """The library of :func:`chunked_steppers` (for :func:`ccl_opt.compile.prebuild`)."""
    Ks = tuple(dict.fromkeys(int(K) for K in Ks))
    names = tuple(_chunk_name(n, scheme, K, cable_law, lock) for K in Ks)

    def build() -> list:
        return [_chunk_function(n, scheme, K, cable_law, lock, nm) for K, nm in zip(Ks, names)]

    lib = f"chunks_{scheme}_n{n}_K" + "_".join(str(K) for K in Ks) + _law_tag(cable_law, lock)
    return Build(lib, names, build, SIMULATOR_SOURCES, repr(("chunks", n, scheme, Ks, cable_law, lock)))


@lru_cache(maxsize=None)
def chunked_steppers(n: int, scheme: str, Ks: tuple[int, ...], compile_c: bool = True, cable_law: str = "linear",
                     lock: bool = False) -> tuple[ChunkedStepper, ...]:
    """:func:`chunked_stepper` for several chunk lengths ``Ks`` at once, compiled into one
    library (:func:`ccl_opt.compile.compiled_bundle`): the chunks share their step
    Function, whose C is most of each chunk's, so one gcc run instead of one per length
    (simulate's chunks of 128, 16 and 1 steps at n = 6, rk6: about 1.5 s of gcc instead of
    5.7 s cold). The same C for the step, so the same values as separate chunks."""
    Ks = tuple(dict.fromkeys(int(K) for K in Ks))
    b = chunked_steppers_build(n, scheme, Ks, cable_law, lock)
    fs = compiled_build(b) if compile_c else b.build()
    return tuple(ChunkedStepper(n, scheme, K, f) for K, f in zip(Ks, fs))


def _hermite_basis(s):
    """Cubic Hermite basis (h00, h10, h01, h11) at s in [0, 1]."""
    return 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2


def hermite_value(t0, t1, y0, y1, dy0, dy1, t):
    """The cubic Hermite interpolant (values y0, y1 and slopes dy0, dy1 at t0, t1) at t.
    Works elementwise on arrays (every argument broadcasts)."""
    h = t1 - t0
    h00, h10, h01, h11 = _hermite_basis((t - t0) / h)
    return h00 * y0 + h10 * h * dy0 + h01 * y1 + h11 * h * dy1


def hermite_crossing(t0, t1, y0, y1, dy0, dy1) -> float:
    """Time in [t0, t1] where the cubic Hermite interpolant of y (values y0, y1 and
    slopes dy0, dy1) crosses zero; y0 and y1 must have opposite signs (or y1 == 0).

    Newton on the cubic inside a shrinking sign-change bracket (a step that leaves the
    bracket is replaced by bisection), to machine precision: quadratic convergence,
    typically 5-8 evaluations instead of bisection's 53 (the one crossing helper of the
    package: the simulator, the MuJoCo peer and the benchmarks all locate with it)."""
    if y1 == 0.0:
        return float(t1)
    t0, t1, y0, y1, dy0, dy1 = (float(v) for v in (t0, t1, y0, y1, dy0, dy1))  # Python floats: ~10x numpy scalars
    h = t1 - t0
    m0, m1 = h * dy0, h * dy1

    def H(s):
        h00, h10, h01, h11 = _hermite_basis(s)
        return h00 * y0 + h10 * m0 + h01 * y1 + h11 * m1

    def dH(s):
        return (6 * s * s - 6 * s) * (y0 - y1) + (3 * s * s - 4 * s + 1) * m0 + (3 * s * s - 2 * s) * m1

    a, b = 0.0, 1.0
    fa = y0
    if fa == 0.0:
        return float(t0)
    s = y0 / (y0 - y1)  # the secant's zero: a start inside the bracket
    for _ in range(200):
        fs = H(s)
        if fs == 0.0:
            break
        if (fs > 0) == (fa > 0):
            a, fa = s, fs
        else:
            b = s
        if b - a <= 2.3e-16:  # bracket at machine precision
            s = 0.5 * (a + b)
            break
        d = dH(s)
        new = s - fs / d if d != 0.0 else -1.0
        if not (a < new < b):
            new = 0.5 * (a + b)
        if abs(new - s) <= 1e-16 * max(1.0, abs(s)):
            s = new
            break
        s = new
    return float(t0 + s * h)


def hermite_position_velocity(t0, t1, q0, q1, v0, v1, t):
    """(q, v) at t inside one step when only positions and velocities are known at its
    ends (a MuJoCo rollout): q by the cubic Hermite of (q, v), v linearly."""
    s = (t - t0) / (t1 - t0)
    q = hermite_value(t0, t1, np.asarray(q0), np.asarray(q1), np.asarray(v0), np.asarray(v1), t)
    return q, (1 - s) * np.asarray(v0) + s * np.asarray(v1)


def hermite_extrema(h, y0, y1, dy0, dy1):
    """Interior extrema of the cubic Hermite interpolant on one step of length h: a list
    of (s, value) with s in (0, 1) the fraction of the step (0, 1 or 2 entries)."""
    # p(s) = h00 y0 + h10 h dy0 + h01 y1 + h11 h dy1;  p'(s) = qa s^2 + qb s + qc
    qa = 6 * y0 + 3 * h * dy0 - 6 * y1 + 3 * h * dy1
    qb = -6 * y0 - 4 * h * dy0 + 6 * y1 - 2 * h * dy1
    qc = h * dy0
    scale = abs(qa) + abs(qb) + abs(qc)
    if scale == 0.0:
        return []
    if abs(qa) > 1e-14 * scale:
        disc = qb * qb - 4 * qa * qc
        if disc < 0:
            return []
        r = math.sqrt(disc)
        # numerically stable pair of roots
        qq = -0.5 * (qb + math.copysign(r, qb))
        roots = [qq / qa] + ([qc / qq] if qq != 0 else [])
    elif abs(qb) > 0:
        roots = [-qc / qb]
    else:
        return []
    out = []
    for s in roots:
        if 0.0 < s < 1.0:
            h00, h10, h01, h11 = _hermite_basis(s)
            out.append((s, h00 * y0 + h10 * h * dy0 + h01 * y1 + h11 * h * dy1))
    return out


def hermite_step_max(h, y0, y1, d0, d1) -> tuple[np.ndarray, np.ndarray]:
    """Largest |cubic Hermite interpolant| on steps of length h (values y0, y1 and
    rates d0, d1 at the ends; arrays broadcast): the end values and the interior extrema
    (the vector form of :func:`hermite_extrema`). Returns (value, s), s in [0, 1] the
    fraction of the step where it lies."""
    y0, y1, d0, d1, h = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (y0, y1, d0, d1, h)))
    best = np.abs(y0)
    s_best = np.zeros(best.shape)
    end = np.abs(y1) > best
    best, s_best = np.where(end, np.abs(y1), best), np.where(end, 1.0, s_best)
    qa = 6 * y0 + 3 * h * d0 - 6 * y1 + 3 * h * d1
    qb = -6 * y0 - 4 * h * d0 + 6 * y1 - 2 * h * d1
    qc = h * d0
    scale = np.abs(qa) + np.abs(qb) + np.abs(qc)
    with np.errstate(invalid="ignore", divide="ignore"):
        quad = np.abs(qa) > 1e-14 * scale
        disc = qb * qb - 4 * qa * qc
        r = np.sqrt(np.maximum(disc, 0.0))
        qq = -0.5 * (qb + np.copysign(r, qb))
        lin = ~quad & (np.abs(qb) > 0)
        roots = (np.where(quad, qq / qa, np.where(lin, -qc / qb, np.nan)),
                 np.where(quad & (qq != 0), qc / qq, np.nan))
        for s in roots:
            ok = np.isfinite(s) & (s > 0) & (s < 1) & (scale > 0) & np.where(quad, disc >= 0, True)
            s = np.where(ok, s, 0.5)
            h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
            h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
            v = np.abs(h00 * y0 + h10 * h * d0 + h01 * y1 + h11 * h * d1)
            up = ok & (v > best)
            best, s_best = np.where(up, v, best), np.where(up, s, s_best)
    return best, s_best


def hermite_step_argmax(h, y0, y1, d0, d1) -> tuple[np.ndarray, np.ndarray]:
    """Largest value (signed, not of |.|) of the cubic Hermite interpolant on steps of
    length h (values y0, y1 and rates d0, d1 at the ends; arrays broadcast): the end values
    and the interior maxima. Returns (value, s), s in [0, 1] the fraction of the step."""
    y0, y1, d0, d1, h = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (y0, y1, d0, d1, h)))
    best = y0.copy()
    s_best = np.zeros(best.shape)
    end = y1 > best
    best, s_best = np.where(end, y1, best), np.where(end, 1.0, s_best)
    qa = 6 * y0 + 3 * h * d0 - 6 * y1 + 3 * h * d1
    qb = -6 * y0 - 4 * h * d0 + 6 * y1 - 2 * h * d1
    qc = h * d0
    scale = np.abs(qa) + np.abs(qb) + np.abs(qc)
    with np.errstate(invalid="ignore", divide="ignore"):
        quad = np.abs(qa) > 1e-14 * scale
        disc = qb * qb - 4 * qa * qc
        r = np.sqrt(np.maximum(disc, 0.0))
        qq = -0.5 * (qb + np.copysign(r, qb))
        lin = ~quad & (np.abs(qb) > 0)
        roots = (np.where(quad, qq / qa, np.where(lin, -qc / qb, np.nan)),
                 np.where(quad & (qq != 0), qc / qq, np.nan))
        for s in roots:
            ok = np.isfinite(s) & (s > 0) & (s < 1) & (scale > 0) & np.where(quad, disc >= 0, True)
            s = np.where(ok, s, 0.5)
            h00, h10, h01, h11 = _hermite_basis(s)
            v = h00 * y0 + h10 * h * d0 + h01 * y1 + h11 * h * d1
            up = ok & (v > best)
            best, s_best = np.where(up, v, best), np.where(up, s, s_best)
    return best, s_best


def hermite_basis(s):
    """The cubic Hermite basis (h00, h10, h01, h11) at s in [0, 1] (arrays broadcast): the
    interpolant is h00 y0 + h10 h dy0 + h01 y1 + h11 h dy1."""
    return _hermite_basis(np.asarray(s, dtype=float))


def hermite_peak(t, y, dy, k=None) -> tuple[float, float, int]:
    """Peak of |y| over a sampled trajectory with known rates dy, refined by the cubic
    Hermite interpolant of every step (error O(h^4) in the peak value, against O(h^2)
    for the largest node alone). Every step is searched, not only the two beside the
    largest node: of two nearly equal peaks the one between the nodes may be the larger
    (measured: a Monte Carlo sample of the paper's n = 3 array missed its max |dF| by
    1e-3 with the largest-node rule). With ``k`` given, only the steps beside node k.

    Returns (peak of |y|, time of the peak, index of the step start it lies in)."""
    t, y, dy = (np.asarray(v, dtype=float) for v in (t, y, dy))
    a = np.abs(y)
    if k is not None or len(y) < 2:
        if k is None:
            k = int(np.argmax(a))
        best, tb, kb = float(a[k]), float(t[k]), k
        for j in (k - 1, k):
            if j < 0 or j + 1 >= len(y):
                continue
            h = t[j + 1] - t[j]
            if h <= 0:
                continue
            for s, v in hermite_extrema(h, y[j], y[j + 1], dy[j], dy[j + 1]):
                if abs(v) > best:
                    best, tb, kb = abs(float(v)), float(t[j] + s * h), j
        return best, tb, kb
    h = np.where(np.diff(t) > 0, np.diff(t), 0.0)
    k = int(np.argmax(a))
    # only steps that can beat the largest node: |p(s)| <= max(|y0|, |y1|) + (4/27) h (|dy0| + |dy1|)
    # (h00 + h01 = 1 with both in [0, 1]; |h10|, |h11| <= 4/27), a rigorous bound
    ub = np.maximum(a[:-1], a[1:]) + (4.0 / 27.0) * h * (np.abs(dy[:-1]) + np.abs(dy[1:]))
    return _peak_over(t, y, dy, h, k, float(a[k]), np.nonzero(ub > a[k])[0])


def _peak_over(t, y, dy, h, k: int, top: float, cand: np.ndarray) -> tuple[float, float, int]:
    """The search of :func:`hermite_peak` over the candidate steps ``cand`` (those whose
    bound beats the largest node k, of value ``top``); h the step lengths."""
    if cand.size == 0:
        return top, float(t[k]), min(k, len(y) - 2)
    if cand.size <= 32:  # the usual case: a few steps around the top nodes, scalar form
        best, tb, kb = top, float(t[k]), min(k, len(y) - 2)
        for j in cand.tolist():
            for sj, vj in hermite_extrema(h[j], y[j], y[j + 1], dy[j], dy[j + 1]):
                if abs(vj) > best:
                    best, tb, kb = abs(float(vj)), float(t[j] + sj * h[j]), j
        return best, tb, kb
    v, s = hermite_step_max(h[cand], y[cand], y[cand + 1], dy[cand], dy[cand + 1])
    i = int(np.argmax(v))
    if v[i] <= top:
        return top, float(t[k]), min(k, len(y) - 2)
    j = int(cand[i])
    return float(v[i]), float(t[j] + s[i] * h[j]), j


#: :func:`hermite_peaks` goes row by row above this many nodes (measured at n = 6: the
#: single pass is 4x faster at 10^3 nodes and 2-5x slower at 10^5, where its temporaries
#: of rows x nodes are fresh memory)
PEAKS_ROWWISE_NODES = 8192


def hermite_peaks(t, Y, dY) -> list[tuple[float, float, int]]:
    """:func:`hermite_peak` (every step searched) of every row of Y (rows x nodes) with
    its rates dY at once: the bounds and the largest nodes of all rows in one pass (one
    call per row cost as much as the whole pass for the short runs of a Monte Carlo
    sample). The same steps and the same arithmetic per row, so the same results. Long
    runs (over ``PEAKS_ROWWISE_NODES`` nodes) go row by row: there the pass's rows x
    nodes temporaries cost more than the calls they save."""
    t, Y, dY = (np.asarray(v, dtype=float) for v in (t, Y, dY))
    if Y.ndim != 2 or Y.shape[1] < 2 or Y.shape[1] > PEAKS_ROWWISE_NODES:
        return [hermite_peak(t, y, dy) for y, dy in zip(Y, dY)]
    dt = np.diff(t)
    h = np.where(dt > 0, dt, 0.0)
    A = np.abs(Y)
    K = np.argmax(A, axis=1)
    top = A[np.arange(A.shape[0]), K]
    ub = np.maximum(A[:, :-1], A[:, 1:]) + (4.0 / 27.0) * h * (np.abs(dY[:, :-1]) + np.abs(dY[:, 1:]))
    over = ub > top[:, None]
    return [_peak_over(t, Y[r], dY[r], h, int(K[r]), float(top[r]), np.nonzero(over[r])[0]) for r in range(Y.shape[0])]