"""The project's own fixed-step integrators, written in CasADi symbolics.

A scheme is a step builder: given the model's ``rhs`` Function (x, p) -> xdot it
gives ``step(x, p, h) -> x_next`` (:func:`step_function`). An N-step rollout is composed once into
one Function with ``mapaccum`` (no Python loop per step), so a whole deployment is a
single CasADi Function of the initial state and of every model parameter, including the
design variables (cable stiffness, pretension, pulley radii, damping), and can be
differentiated by CasADi's AD.

Schemes (:data:`SCHEMES`, one :class:`Scheme` subclass each, with its order and the auto
step of the accuracy-driven step control):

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

from ccl_opt.compile import Build, compiled_build, compiled_by_key
from ccl_opt.laws import cable_law as cable_law_of
from ccl_opt.laws import lookup, register, source_key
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


class Scheme:
    """A fixed-step scheme: ``step(f, x, p, h)`` -> x_next for the right-hand side f, its
    theoretical ``order`` and ``auto_step_rad``, the first trial step of the
    accuracy-driven step control times the fastest linearized mode (calibrated so that the
    first probe usually succeeds; the probe, not this constant, guarantees the accuracy).
    A new scheme is one subclass, registered with :func:`register_scheme`."""

    name: str = ""
    order: int = 0
    auto_step_rad: float = 0.0

    @property
    def key(self) -> str:
        return source_key(self)

    def step(self, f, x, p, h):
        raise NotImplementedError


class RK4(Scheme):
    """Classic Runge-Kutta, order 4, explicit."""

    name, order, auto_step_rad = "rk4", 4, 0.15

    def step(self, f, x, p, h):
        k1 = f(x, p)
        k2 = f(x + h / 2 * k1, p)
        k3 = f(x + h / 2 * k2, p)
        k4 = f(x + h * k3, p)
        return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


class RK6(Scheme):
    """Butcher's 7-stage Runge-Kutta of order 6, explicit."""

    name, order, auto_step_rad = "rk6", 6, 0.45

    def step(self, f, x, p, h):
        return _explicit_step(f, x, p, h, _RK6_A, _RK6_B)


GL4_NEWTON_ITERS = 3


class GL4(Scheme):
    """2-stage Gauss-Legendre: K_i = f(x + h sum_j a_ij K_j); x+ = x + h/2 (K1 + K2);
    order 4, implicit and symplectic, a fixed number of Newton iterations from an explicit
    predictor (so it stays one differentiable expression graph)."""

    name, order, auto_step_rad = "gl4", 4, 0.15

    def step(self, f, x, p, h):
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


#: the schemes by name
SCHEMES: dict[str, Scheme] = {}


def register_scheme(scheme: Scheme) -> Scheme:
    """Add a scheme with an order and an auto step to :data:`SCHEMES` (:func:`ccl_opt.laws.register`)."""
    return register(SCHEMES, scheme, "scheme",
                    isinstance(scheme, Scheme) and scheme.order > 0 and scheme.auto_step_rad > 0)


for _s in (RK4(), RK6(), GL4()):
    register_scheme(_s)


def scheme_of(scheme: str) -> Scheme:
    """The registered scheme of that name."""
    return lookup(SCHEMES, scheme, "integrator", "scheme")


def scheme_order(scheme: str) -> int:
    """Theoretical order of accuracy of a scheme."""
    return scheme_of(scheme).order


def check_scheme(scheme: str) -> str:
    return scheme_of(scheme).name


@lru_cache(maxsize=None)
def step_function(n: int, scheme: str = "rk4", cable_law: str = "linear", contact: bool = True,
                  friction: bool | None = None, lock: bool = False) -> ca.Function:
    """``step(x, p, h) -> x_next`` for the n-body model with the named scheme (and cable
    law, contact, friction and lock flags, see :func:`ccl_opt.model.build_model`)."""
    model = build_model(n, cable_law, contact, friction, lock)
    stepper = scheme_of(scheme).step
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
def simulator_step(n: int, scheme: str, cable_law: str, lock: bool, fsal: bool = False,
                   contact: bool = True) -> ca.Function:
    """:func:`step_function` with its common subexpressions merged (casadi.cse): the stages
    repeat the parameter-only parts of the model (mass-matrix coefficients, spring and
    cable constants). The same operations on the same operands, so the same values to the
    last bit; n = 6, rk6: 8142 -> 6441 instructions. Only for the simulator's chunks: the
    NLP's rollouts keep step_function as it is (their derivatives are built from it).

    ``fsal``: ``(x, xdot, p, h) -> x_next`` with the first stage's rhs(x) given as
    ``xdot`` (first same as last: the node outputs at x computed it already), for the
    schemes whose first stage evaluates f at x itself (all three); the same values.
    ``contact=False``: without the latch-stop torques, friction kept (the ensemble
    engine's runs, which end at a stop's first contact: the same values, the stop force
    being 0 before it)."""
    base = step_function(n, scheme, cable_law, contact, True, lock)
    xs, ps, hs = ca.SX.sym("x", base.size1_in(0)), ca.SX.sym("p", base.size1_in(1)), ca.SX.sym("h")
    if not fsal:
        return ca.Function(base.name(), [xs, ps, hs], [ca.cse(base(xs, ps, hs))], ["x", "p", "h"], ["x_next"])
    rhs = build_model(n, cable_law, contact, True, lock).rhs
    xd = ca.SX.sym("xdot", base.size1_in(0))

    def f(xx, pp):
        return xd if xx is xs else rhs(xx, pp)

    xn = scheme_of(scheme).step(f, xs, ps, hs)
    return ca.Function(base.name() + "_fsal", [xs, xd, ps, hs], [ca.cse(xn)], ["x", "xdot", "p", "h"], ["x_next"])


#: The files that write the simulator's expressions (the keys of its compiled Functions,
#: :func:`ccl_opt.compile.compiled_by_key`).
SIMULATOR_SOURCES = tuple(str(Path(__file__).with_name(f)) for f in ("model.py", "laws.py", "integrator.py",
                                                                   "compile.py"))


def structure_key(scheme: str, cable_law: str) -> tuple:
    """The keys of a scheme and a cable law (name and source hash) for the compiled
    Functions' structure keys: a law or scheme defined outside these files (a user's or a
    test's) is compiled again when its code changes."""
    return scheme_of(scheme).key, cable_law_of(cable_law).key


def _chunk_function(n: int, scheme: str, K: int, cable_law: str, lock: bool, name: str) -> ca.Function:
    step = simulator_step(n, scheme, cable_law, lock)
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

    f = (compiled_by_key(name, build, SIMULATOR_SOURCES, repr(("chunk", n, structure_key(scheme, cable_law), K, lock)))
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
    return Build(lib, names, build, SIMULATOR_SOURCES, repr(("chunks", n, structure_key(scheme, cable_law), Ks, lock)))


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
