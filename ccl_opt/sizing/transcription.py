"""The sizing NLP's transcription of the flexible deployment: multi-phase single shooting.

The deployment from release to the latch of hinge 1 (theta_1 = 0) is Eq. 21 with
Eqs. 26-29 integrated by the project's own RK4 (:mod:`ccl_opt.integrator`) on a fixed
grid per *phase*. A phase ends at an event of the array's own motion: a perfect lock that
engages before hinge 1 latches (hinge i reaches theta_i = 0; the plastic impact of
:func:`ccl_opt.model.lock_impact_expr` follows, and the hinge is held in the next phases,
the lock mask of :class:`ccl_opt.model.ParamLayout`), and, last, the latch of hinge 1.
An array without locks has one phase. The order of the events (the *plan*) comes from a
simulation of the design (:func:`plan_of`); each phase's duration tau is a decision
variable of the NLP, tied to its event by an equality theta_i(end of the phase) = 0.

Sensitivities. The motion depends on the design only through a few *dynamic entries* of
the model's parameter vector (:class:`Structure`): with the linear cable law, through
k_i s_i^2 (and c_i s_i^2 with cable damping, T0_i with bearing friction) alone (the joint
torques 2 r dF of Eq. 29 scale with s^2 when both radii of CCL i scale by s_i, and the
bearings carry T+ + T- = 2 T0), else through (k, T0, r_a, r_b, c) of each CCL; and on the
phase durations. The states' forward
sensitivities along those directions are propagated with the states through the discrete
map (RK4 steps, the impact maps between phases), so the Jacobian of every node output
is exact for the discrete rollout and costs one sweep. The node outputs (async_i and
dF_i, Eq. 29) are the model's own ``ccl`` Function.

Everything runs in compiled chunks of ``CHUNK`` steps (:mod:`ccl_opt.compile`), built
once per :class:`Structure` and reused for every grid, array and scenario of that
structure: a new grid costs no compilation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from ccl_opt.array import Array
from ccl_opt.compile import Build, FastCall, compiled_build
from ccl_opt.integrator import scheme_of
from ccl_opt.model import build_model

#: steps per compiled chunk: a phase runs chunks of BIG_CHUNK steps, then of CHUNK; its step
#: count is a multiple of CHUNK
CHUNK = 16
BIG_CHUNK = 128
#: node outputs per compiled call of their Jacobian
OUT_BLOCK = 64
#: the files whose code writes the expressions compiled here (their fingerprint keys the libraries)
SOURCES = tuple(str(Path(__file__).parents[1] / f) for f in ("model.py", "integrator.py", "compile.py")) + (
    __file__,)
#: the physical design entries of the parameter vector that the node outputs depend on
OUTPUT_ENTRIES = ("kc", "ra", "rb", "cc")


@dataclass(frozen=True)
class Structure:
    """What the compiled pieces depend on: ``n``, the NLP's cable law (``linear`` or
    ``smooth``), ``friction`` (the friction torques in the right-hand side: T0 then enters
    the motion), ``lock`` (the perfect locks' mask), the dynamic ``entries`` (names of
    the per-CCL entries of the parameter vector that vary with the design, the
    sensitivity directions) and ``n_tau`` (phase durations: one direction each)."""

    n: int
    cable_law: str
    friction: bool
    lock: bool
    entries: tuple[str, ...]
    n_tau: int

    @property
    def m(self) -> int:
        return self.n - 1

    @property
    def d(self) -> int:
        """Sensitivity directions: every dynamic entry of every CCL, then the phases."""
        return len(self.entries) * self.m + self.n_tau

    @property
    def tag(self) -> str:
        return (f"n{self.n}_{self.cable_law}{'_fr' if self.friction else ''}{'_lk' if self.lock else ''}"
                f"_{''.join(e[0] + e[-1] for e in self.entries)}_t{self.n_tau}")


def dynamic_entries(cable_law: str, friction: bool, damped: bool) -> tuple[tuple[str, ...], bool]:
    """(entries, reduced): the dynamic entries of a structure and whether they are the
    reduced ones: with the linear law the joint torques are s^2 (k, c) times those of the
    base radii and the bearing friction sees T+ + T- = 2 T0, so the motion depends on
    (k s^2, c s^2, T0) with the base radii (T0 only with friction, c only with damping)."""
    if cable_law == "linear":
        return ("kc",) + (("cc",) if damped else ()) + (("T0",) if friction else ()), True
    return (("kc", "T0", "ra", "rb", "cc") if damped else ("kc", "T0", "ra", "rb")), False


def _seed(st: Structure) -> ca.DM:
    """d p / d (direction): 1 at each dynamic entry's row in its column, 0 for the phases."""
    lay = build_model(st.n).layout
    D = np.zeros((lay.size, st.d))
    col = 0
    for name in st.entries:
        sl = lay.slices[name]
        for i in range(st.m):
            D[sl.start + i, col] = 1.0
            col += 1
    return ca.DM(D)


def _pieces(st: Structure) -> list[ca.Function]:
    """The compiled pieces of one structure (see :class:`Transcription`).

    Time is scaled by the phase duration tau (the deployment runs over s in [0, 1] with
    dx/ds = tau f(x, p)), so tau is a parameter of the right-hand side and the scheme
    applied to the augmented system (x, S), with S' = tau (f_x S + f_p seed) + f e_tau,
    gives the exact sensitivities of the discrete rollout (an explicit Runge-Kutta method
    differentiated is the method applied to its variational equations). f_x S + f_p seed
    is one forward derivative of the model's right-hand side, mapped over the directions:
    the generated C holds the right-hand side and one derivative direction, not d of them
    (n = 6: 8x less C than the derivative of the whole step in every direction)."""
    n, m, d = st.n, st.m, st.d
    nx = 2 * n
    scheme = scheme_of("rk4")
    model = build_model(n, st.cable_law, contact=False, friction=st.friction, lock=st.lock)
    npar = model.layout.size
    seed = _seed(st)
    rhs = model.rhs
    fwd = rhs.forward(1).map(d)  # (x, p, out, dx, dp) -> d f along each column

    def sens_rate(xa, pa):
        x, S = xa[:nx], ca.reshape(xa[nx:], nx, d)
        p, tau, e = pa[:npar], pa[npar], ca.reshape(pa[npar + 1:], 1, d)
        f = rhs(x, p)
        dS = tau * fwd(x, p, f, S, seed) + ca.mtimes(f, e)
        return ca.vertcat(tau * f, ca.vec(dS))

    def rate(x, pa):
        return pa[npar] * rhs(x, pa[:npar])

    def one_fn(fun, size, extra, name):
        a = ca.MX.sym("a", size)
        pa = ca.MX.sym("pa", npar + 1 + extra)
        ds = ca.MX.sym("ds")
        return ca.Function(name, [a, pa, ds], [scheme.step(fun, a, pa, ds)])

    one = one_fn(rate, nx, 0, "one")
    one_s = one_fn(sens_rate, nx * (1 + d), d, "one_s")

    def chunk(f, size, extra, name, K):
        a0 = ca.MX.sym("a0", size)
        pa = ca.MX.sym("pa", npar + 1 + extra)
        ds = ca.MX.sym("ds")
        acc = f.mapaccum("acc", K, [0], [0])
        A = acc(a0, ca.repmat(pa, 1, K), ca.repmat(ds, 1, K))
        return ca.Function(name, [a0, pa, ds], [ca.densify(A)])

    chunks = [chunk(one, nx, 0, f"trx{K}_{st.tag}", K) for K in (BIG_CHUNK, CHUNK)]
    chunks += [chunk(one_s, nx * (1 + d), d, f"trs{K}_{st.tag}", K) for K in (BIG_CHUNK, CHUNK)]
    x = ca.SX.sym("x", nx)
    S = ca.SX.sym("S", nx, d)
    p = ca.SX.sym("p", npar)
    # the impact of the locks set in p (positions unchanged; sensitivities through the map;
    # the dynamic entries do not enter the mass matrix, so only d x+/d x carries them)
    xp = model.impact(x, p)
    impact_s = ca.Function(f"tri_{st.tag}", [x, S, p], [ca.densify(xp), ca.densify(ca.jtimes(xp, x, S))])
    # node outputs: async and dF of every CCL (Eq. 29, the model's ccl Function), and the
    # hinge angles; all linear in the state
    th, dth = x[:n], x[n:]
    dF, _, asyn = model.ccl(th, dth, p)
    y = ca.vertcat(asyn, dF, th)
    out1 = ca.Function("out1", [x, p], [ca.densify(y)])
    X = ca.MX.sym("X", nx, CHUNK)
    pm = ca.MX.sym("p", npar)
    outs = ca.Function(f"tro_{st.tag}", [X, pm], [out1.map(CHUNK)(X, ca.repmat(pm, 1, CHUNK))])
    # their Jacobian in the states and in the physical design entries (kc, ra, rb, cc per CCL)
    lay = model.layout
    cols = [lay.slices[e].start + i for e in OUTPUT_ENTRIES for i in range(m)]
    Jx = ca.jacobian(y, x)
    Jp = ca.jacobian(y, p)[:, cols]
    jac1 = ca.Function("jac1", [x, p], [ca.densify(ca.vec(Jx)), ca.densify(ca.vec(Jp))])
    Xb = ca.MX.sym("X", nx, OUT_BLOCK)
    pb = ca.MX.sym("p", npar)
    jx, jp = jac1.map(OUT_BLOCK)(Xb, ca.repmat(pb, 1, OUT_BLOCK))
    outjac = ca.Function(f"trj_{st.tag}", [Xb, pb], [jx, jp])
    # the state's rate f(x, p) (physical time) and its sensitivity d f/dx S + d f/dp seed
    xm = ca.MX.sym("x", nx)
    Sm = ca.MX.sym("S", nx, d)
    pmm = ca.MX.sym("p", npar)
    fm = rhs(xm, pmm)
    rate1 = ca.Function("rate1", [xm, Sm, pmm], [ca.densify(fm), ca.densify(ca.vec(fwd(xm, pmm, fm, Sm, seed)))])
    Sb = ca.MX.sym("S", nx * d, OUT_BLOCK)
    fb, dfb = rate1.map(OUT_BLOCK)(Xb, ca.reshape(Sb, nx, d * OUT_BLOCK), ca.repmat(pb, 1, OUT_BLOCK))
    rates = ca.Function(f"trf_{st.tag}", [Xb, Sb, pb], [fb, dfb])
    return chunks + [impact_s, outs, outjac, rates]


def _build(st: Structure) -> Build:
    names = tuple(f"{k}_{st.tag}" for k in (f"trx{BIG_CHUNK}", f"trx{CHUNK}", f"trs{BIG_CHUNK}", f"trs{CHUNK}",
                                             "tri", "tro", "trj", "trf"))
    return Build(f"transcription_{st.tag}", names, lambda: _pieces(st), SOURCES, repr(("transcription", st)))


@lru_cache(maxsize=None)
def transcription(st: Structure) -> "Transcription":
    """The compiled pieces of ``st`` (built or loaded from the cache once per process)."""
    return Transcription(st, [FastCall(f) for f in compiled_build(_build(st))])


def builds(structures) -> list[Build]:
    """The libraries of several structures (for :func:`ccl_opt.compile.prebuild`)."""
    return [_build(st) for st in structures]


@dataclass
class Run:
    """One rollout of one scenario: per phase, the states ``X[k]`` (nx, N_k + 1) from the
    phase's start (after the impact that began it) to its end (before the impact that ends
    it), their sensitivities ``S[k]`` (nx, d, N_k + 1) along the structure's directions
    (None without), the step ``h[k]`` and the node times ``t[k]``."""

    X: list
    S: list | None
    h: list
    t: list


class Transcription:
    """Compiled rollout pieces of one :class:`Structure`:

    * states of ``CHUNK`` RK4 steps (``trx``), and states with their sensitivities (``trs``);
    * the impact map with its sensitivities (``tri``);
    * the node outputs y = (async_1..m, dF_1..m) of ``CHUNK`` nodes (``tro``) and their
      Jacobians in the state and in the physical design entries kc, ra, rb, cc of every
      CCL, ``OUT_BLOCK`` nodes a call (``trj``).
    """

    def __init__(self, st: Structure, fs: list[FastCall]):
        self.st = st
        xb, xs, sb, ss, self._imp, self._out, self._jac, self._rate = fs
        self._x = {BIG_CHUNK: xb, CHUNK: xs}
        self._s = {BIG_CHUNK: sb, CHUNK: ss}
        self.nx = 2 * st.n
        #: node outputs: async (m), dF (m), theta (n)
        self.ny = 2 * st.m + st.n

    def rollout(self, p_phases: list[np.ndarray], taus: np.ndarray, steps: tuple[int, ...],
                sens: bool) -> Run:
        """Roll out from the stowed state at rest (read from ``p_phases[0]``) through the
        phases: phase k runs ``steps[k]`` steps of ``taus[k] / steps[k]`` with parameters
        ``p_phases[k]`` (whose lock mask holds the hinges locked before it); between
        phases the impact map of the next phase's mask. ``sens``: with sensitivities."""
        st, nx = self.st, self.nx
        d = st.d
        lay = build_model(st.n).layout
        x = np.r_[p_phases[0][lay.slices["theta_stow"]], np.zeros(st.n)]
        S = np.zeros((nx, d)) if sens else None
        Xs, Ss, hs, ts = [], [], [], []
        t0 = 0.0
        for k, (p, tau, N) in enumerate(zip(p_phases, taus, steps)):
            if N % CHUNK:
                raise ValueError(f"transcription: phase {k} has {N} steps; expected a multiple of {CHUNK}")
            if k > 0:  # the lock that ended the previous phase engages
                if sens:
                    xp, Sp = self._imp(x, S, p)
                    x, S = xp[0], Sp.T
                else:
                    x = self._imp(x, np.zeros((nx, d)), p)[0][0]
            h = float(tau) / N
            ds = 1.0 / N
            X = np.empty((nx, N + 1))
            X[:, 0] = x
            if sens:
                e = np.zeros(d)
                e[len(st.entries) * st.m + k] = 1.0  # this phase's duration direction
                pa = np.r_[p, float(tau), e]
                SA = np.empty((nx * (1 + d), N + 1))
                SA[:nx, 0] = x
                SA[nx:, 0] = S.T.ravel()  # column-major vec of S (nx, d)
                a = SA[:, 0]
                for c, K in _chunks(N):
                    out = self._s[K](a, pa, ds)[0]  # (K, nx (1 + d))
                    SA[:, 1 + c: 1 + c + K] = out.T
                    a = out[-1]
                X = SA[:nx]
                Sk = SA[nx:].reshape(d, nx, N + 1).transpose(1, 0, 2)
                x, S = X[:, -1].copy(), Sk[:, :, -1].copy()
                Ss.append(Sk)
            else:
                a = x
                pa = np.r_[p, float(tau)]
                for c, K in _chunks(N):
                    out = self._x[K](a, pa, ds)[0]  # (K, nx)
                    X[:, 1 + c: 1 + c + K] = out.T
                    a = out[-1]
                x = X[:, -1].copy()
            Xs.append(X)
            hs.append(h)
            ts.append(t0 + h * np.arange(N + 1))
            t0 += float(tau)
        return Run(Xs, Ss if sens else None, hs, ts)

    def outputs(self, X: np.ndarray, p: np.ndarray) -> np.ndarray:
        """(2m, N) node outputs (async rows, then dF rows) of the states X (nx, N)."""
        N = X.shape[1]
        full = N - N % CHUNK
        Y = np.empty((self.ny, N))
        for a in range(0, full, CHUNK):
            Y[:, a:a + CHUNK] = self._out(X[:, a:a + CHUNK], p)[0].T
        if full < N:
            pad = np.repeat(X[:, -1:], CHUNK, axis=1)
            pad[:, : N - full] = X[:, full:]
            Y[:, full:] = self._out(pad, p)[0].T[:, : N - full]
        return Y

    def output_jacobians(self, X: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per node of X (nx, B): d y / d x (B, ny, nx) and d y / d (kc, ra, rb, cc of every
        CCL) (B, ny, 4m). The outputs are linear in the state, so d y/dx depends on p alone
        and the rates' Jacobian in p is this one evaluated at the state's rate."""
        m, nx, ny = self.st.m, self.nx, self.ny
        B = X.shape[1]
        Jx = np.empty((B, ny, nx))
        Jp = np.empty((B, ny, len(OUTPUT_ENTRIES) * m))
        for a in range(0, B, OUT_BLOCK):
            blk = X[:, a:a + OUT_BLOCK]
            w = blk.shape[1]
            if w < OUT_BLOCK:
                blk = np.concatenate([blk, np.repeat(blk[:, -1:], OUT_BLOCK - w, axis=1)], axis=1)
            jx, jp = self._jac(blk, p)
            # casadi's column-major vec of (2m, nx) per node, nodes along the rows of FastCall's transpose
            Jx[a:a + w] = jx.reshape(OUT_BLOCK, nx, ny).transpose(0, 2, 1)[:w]
            Jp[a:a + w] = jp.reshape(OUT_BLOCK, Jp.shape[2], ny).transpose(0, 2, 1)[:w]
        return Jx, Jp

    def rates(self, X: np.ndarray, S: np.ndarray | None, p: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """The state's rate f(x, p) (Eq. 21) at the nodes X (nx, B) and, with their
        sensitivities S (nx, d, B), its sensitivities (nx, d, B) along the directions."""
        nx, d = self.nx, self.st.d
        B = X.shape[1]
        F = np.empty((nx, B))
        dF = np.empty((nx, d, B)) if S is not None else None
        Sv = np.zeros((nx * d, B)) if S is None else S.transpose(1, 0, 2).reshape(nx * d, B)  # vec per node
        for a in range(0, B, OUT_BLOCK):
            w = min(OUT_BLOCK, B - a)
            xb, sb = X[:, a:a + w], Sv[:, a:a + w]
            if w < OUT_BLOCK:
                xb = np.concatenate([xb, np.repeat(xb[:, -1:], OUT_BLOCK - w, axis=1)], axis=1)
                sb = np.concatenate([sb, np.repeat(sb[:, -1:], OUT_BLOCK - w, axis=1)], axis=1)
            fb, dfb = self._rate(xb, sb, p)
            F[:, a:a + w] = fb.T[:, :w]
            if dF is not None:
                dF[:, :, a:a + w] = dfb[:w].reshape(w, d, nx).transpose(2, 1, 0)
        return F, dF


def _chunks(N: int):
    """(first step, chunk length) of the chunks that make N steps: BIG_CHUNK ones, then CHUNK ones."""
    c = 0
    while N - c >= BIG_CHUNK:
        yield c, BIG_CHUNK
        c += BIG_CHUNK
    while c < N:
        yield c, CHUNK
        c += CHUNK


def steps_for(tau_s: float, h_target_s: float) -> int:
    """Steps of a phase of ``tau_s`` at a step of at most ``h_target_s`` (a multiple of CHUNK)."""
    return max(CHUNK, int(math.ceil(tau_s / h_target_s / CHUNK)) * CHUNK)


def plan_of(array: Array, latches) -> tuple[int, ...]:
    """The event plan of a design from its simulation's latch table (``Deployment.latches``):
    the hinges (0-based) whose perfect locks engage before hinge 1 latches, in the order
    they engage, then hinge 1 (0). Hinges without a lock never end a phase."""
    t1 = float(latches.loc[latches.hinge == 1, "t_latch_s"].iloc[0])
    ev = []
    for r in latches.sort_values("t_latch_s").itertuples():
        h = int(r.hinge) - 1
        if h != 0 and array.hinges[h].latch_lock and np.isfinite(r.t_latch_s) and r.t_latch_s < t1:
            ev.append((float(r.t_latch_s), h))
    return tuple(h for _, h in sorted(ev)) + (0,)
