"""The event loop of one deployment: fixed steps in compiled chunks, every transition
located inside its step and the integration restarted there, until the end (the latch of
hinge 1, the settled motion, or t_max).

After each chunk the switching functions (:mod:`ccl_opt.simulation.events`) are
evaluated at its nodes; in the first step where one changes sign the crossing is located,
its kind's handler stores the located nodes and sets the restart state, and the rest of
the chunk is discarded. So no step straddles a transition and the scheme keeps its order
(measured in ``tests/test_physics.py``). The chunks are fused: each also gives the node
outputs at its nodes (:func:`ccl_opt.simulation.kernels.fused_chunk_function`); the
located nodes get theirs at the end.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ccl_opt.array import Array
from ccl_opt.model import build_model
from ccl_opt.simulation import events
from ccl_opt.simulation.events import EVENT_KINDS, Crossing, Switching
from ccl_opt.simulation.kernels import SMALL_CHUNK, eval_outputs, fused_chunks, output_functions, output_rows, rhs_function

#: Settling (stop="settled"): every hinge has latched and, over a trailing window of
#: SETTLE_PERIODS periods of the slowest mode of the latched array, every |dtheta_i| stays
#: below SETTLE_RTOL times the largest latch speed.
SETTLE_RTOL = 1e-3
SETTLE_PERIODS = 2.0


@dataclass
class Trajectory:
    """Integrator nodes from release to the end (latch of hinge 1, settled, or t_max):
    times t (N,), states X (nx, N), node outputs ``out`` (see
    :func:`ccl_opt.simulation.kernels.eval_outputs`), the steps taken and the located
    transitions ``events`` (rows: kind, index, strand, t_s, node index of the state just
    past it), the first contact time per hinge ``first_contact``."""

    t: np.ndarray
    X: np.ndarray
    latched: bool
    steps: int
    dt_s: float
    scheme: str
    out: dict | None = None
    events: list = field(default_factory=list)
    k_latch1: int = -1  # node of theta_1 = 0 (the last node with stop="latch1")
    settled: bool = False
    cable_law: str = "linear"
    first_contact: dict = field(default_factory=dict)


class TransitionBudgetExceeded(RuntimeError):
    """A probe run located more transitions than its budget (see
    :func:`ccl_opt.simulation.step_control.auto`)."""


def settle_window_s(array: Array, p: np.ndarray) -> float:
    """SETTLE_PERIODS periods of the slowest mode of the array latched at theta = 0
    (hinge springs, cables and latch stops, M(0) of Eq. 22; hinges with a perfect lock
    held, so they are left out; 0 when every hinge locks)."""
    n = array.n
    K = np.diag([h.stiffness_Nm_per_rad + h.latch_stiffness_Nm_per_rad for h in array.hinges])
    for i, c in enumerate(array.ccls):
        g = np.zeros(n)
        g[i], g[i + 1] = c.radius_a_m, c.radius_b_m
        K += 2 * c.stiffness_N_per_m * np.outer(g, g)
    M = np.array(build_model(n).mass_matrix(np.zeros(n), p))
    free = [i for i, h in enumerate(array.hinges) if not h.latch_lock]  # locked hinges are held
    if not free:
        return 0.0
    M, K = M[np.ix_(free, free)], K[np.ix_(free, free)]
    w2 = np.linalg.eigvals(np.linalg.solve(M, K)).real
    return SETTLE_PERIODS * 2 * math.pi / math.sqrt(max(w2.min(), 1e-300))


@dataclass
class RunState:
    """What the event loop and the event handlers share: the stored nodes, the current
    state and parameters, the events so far and the latch bookkeeping."""

    n: int
    sw: Switching
    p: np.ndarray
    stop: str
    x: np.ndarray
    cmode_slice: slice
    lock_slice: slice
    t: float = 0.0
    N: int = 0
    Ts: list = field(default_factory=list)
    Xs: list = field(default_factory=list)
    events: list = field(default_factory=list)
    locked: list = field(default_factory=list)
    first_contact: dict = field(default_factory=dict)
    v_ref: float = 0.0
    k_latch1: int = -1
    latched: bool = False
    settled: bool = False
    t_settled: float = math.nan
    pos_x: np.ndarray | None = None  # the sides of the switching functions at x, carried over
    quick: int = 0  # chunks of SMALL_CHUNK steps still to run after a transition
    chunk_t: np.ndarray | None = None  # the current chunk's kept node times and states
    chunk_X: np.ndarray | None = None

    Os: list = field(default_factory=list)  # per block of nodes: its outputs, or None (computed at the end)

    def add_nodes(self, t, X, O=None) -> None:
        """Store nodes (times, states and, from a fused chunk, their outputs; located nodes
        get theirs at the end, with the locks engaged at them, see :func:`integrate`)."""
        self.Ts.append(np.asarray(t, dtype=float))
        self.Xs.append(X)
        self.Os.append(O if O is not None else tuple(self.p[self.lock_slice]))
        self.N += X.shape[1]


def integrate(array: Array, p: np.ndarray, scheme: str, dt_s: float, t_max_s: float, chunk_steps: int,
              compile_c: bool, cable_law: str = "linear", stop: str = "latch1", locate: bool = True,
              max_transitions: int | None = None) -> Trajectory:
    """Fixed-step integration in compiled chunks, every transition located inside its
    step and the step restarted there (module docstring), until the end: theta_1
    crosses 0 (``latch1``), the motion has settled (``settled``), or t_max_s.

    ``locate=False`` (for the convergence-order measurements only) steps straight over
    the transitions. ``max_transitions``: raise :class:`TransitionBudgetExceeded` once more
    transitions than that have been located (the probe's guard against a run at too
    large a step, see :func:`ccl_opt.simulation.step_control.auto`)."""
    n = array.n
    lock = any(h.latch_lock for h in array.hinges)  # the lock mask is compiled only where needed
    Ks = tuple(dict.fromkeys((chunk_steps, min(SMALL_CHUNK, chunk_steps))))
    st = fused_chunks(n, scheme, Ks, compile_c, cable_law, lock)
    by_k = dict(zip(Ks, st))
    big, small, one = by_k[chunk_steps], by_k[min(SMALL_CHUNK, chunk_steps)], st[-1]
    rhs = rhs_function(n, compile_c, cable_law, lock)
    sw = events.switching(array, cable_law, stop)
    if not locate:
        sw = sw.only(("end",))
    x = np.r_[array.stowed_angles_rad, np.zeros(n)]
    lay = build_model(n).layout
    run = RunState(n, sw, np.array(p, dtype=float), stop, x, lay.slices["cmode"], lay.slices["lock"])
    run.p[run.lock_slice] = 0.0  # the contact modes of the stops and the locks are set here, run by run
    for i in sw.pen_row:
        run.p[run.cmode_slice.start + i] = 0.0 if -math.copysign(1.0, array.hinges[i].stowed_angle_rad) * x[i] <= 0 else 1.0
    run.add_nodes([0.0], x[:, None])
    steps = 0
    inside_pen = [EVENT_KINDS[k].inside_pen for k in sw.kind]
    window = settle_window_s(array, run.p) if stop == "settled" else math.inf
    last_viol = -math.inf
    while run.t < t_max_s * (1 - 1e-12):
        f = small if run.quick > 0 else big
        K = SMALL_CHUNK if run.quick > 0 else chunk_steps
        run.quick = max(run.quick - 1, 0)
        X, O = f(run.x, run.p, dt_s)
        X, O = X.T, O.T
        tk = run.t + dt_s * np.arange(1, K + 1)
        take = int(np.searchsorted(tk, t_max_s * (1 + 1e-12), side="right"))
        take = max(min(take, K), 1)
        X, O, tk = X[:, :take], O[:, :take], tk[:take]
        if not np.all(np.isfinite(X)):
            raise FloatingPointError(
                f"simulate: the state became non-finite near t = {tk[-1]:.4g} s "
                f"(step dt_s = {dt_s:g} s with scheme {scheme!r}); try a smaller dt_s"
            )
        j_ev = None
        if len(sw.kind):
            G = sw.A @ np.hstack([run.x[:, None], X]) + sw.b[:, None]
            pos = G > 0
            if run.pos_x is not None:  # the sides at x as the last chunk or transition left them
                pos[:, 0] = run.pos_x
            ch = pos[:, :-1] != pos[:, 1:]
            for e, inside in enumerate(inside_pen):
                if inside:  # the clamp switches only inside the stop
                    pr = sw.pen_row[sw.index[e]]
                    ch[e] &= pos[pr, :-1] & pos[pr, 1:]
            cols = np.nonzero(ch.any(axis=0))[0]
            if cols.size:
                j_ev = int(cols[0])
        if j_ev is None:
            run.add_nodes(tk, X, O)
            steps += take
            run.x, run.t = X[:, -1], tk[-1]
            run.pos_x = pos[:, -1].copy() if len(sw.kind) else None
            run.chunk_t, run.chunk_X = tk, X
        else:
            xa = run.x if j_ev == 0 else X[:, j_ev - 1]
            ta = run.t if j_ev == 0 else tk[j_ev - 1]
            xb = X[:, j_ev]
            run.add_nodes(tk[:j_ev], X[:, :j_ev], O[:, :j_ev])
            steps += j_ev + 1
            run.chunk_t, run.chunk_X = tk, X
            cands = []
            for e in np.nonzero(ch[:, j_ev])[0]:
                loc = events.locate(one, rhs, run.p, sw, int(e), xa, xb, ta, dt_s,
                                    bracket=EVENT_KINDS[sw.kind[e]].bracket)
                cands.append((loc, int(e)))
            (tau, x_at, lo, hi), e = min(cands, key=lambda c: c[0][0])
            ended = EVENT_KINDS[sw.kind[e]].handle(run, Crossing(e, sw.index[e], tau, x_at, lo, hi, ta, xb, j_ev))
            if ended:
                break
        if max_transitions is not None and len(run.events) > max_transitions:
            err = TransitionBudgetExceeded(f"{len(run.events)} transitions located by t = {run.t:.4g} s at "
                                           f"dt_s = {dt_s:g} s")
            err.steps = steps
            raise err
        if stop == "settled" and len(run.first_contact) == n:
            # every hinge has latched: the trailing-window test on the new nodes
            vm = np.max(np.abs(run.chunk_X[n:]), axis=0)
            t_all = max(run.first_contact.values())
            thr = SETTLE_RTOL * run.v_ref
            for tt, v in zip(run.chunk_t, vm):
                if v > thr:
                    last_viol = tt
                elif tt - window >= max(last_viol, t_all):
                    run.settled, run.t_settled = True, tt
                    break
            if run.settled:
                break
    T = np.concatenate(run.Ts)
    Xall = np.hstack(run.Xs)
    out = _node_outputs(run, Xall, p, compile_c, cable_law, lock)
    if run.settled:  # cut at the first settled node
        kcut = int(np.searchsorted(T, run.t_settled, side="right"))
        T, Xall, out = T[:kcut], Xall[:, :kcut], {k: v[:, :kcut] for k, v in out.items()}
    return Trajectory(T, Xall, run.latched, steps, dt_s, scheme, out=out, events=run.events,
                      k_latch1=run.k_latch1, settled=run.settled, cable_law=cable_law,
                      first_contact=run.first_contact)


def _node_outputs(run: RunState, Xall: np.ndarray, p: np.ndarray, compile_c: bool, cable_law: str,
                  lock: bool) -> dict:
    """The outputs of every node (:data:`ccl_opt.simulation.kernels.OUTPUT_NAMES`): those of
    the fused chunks as computed there, those of the located nodes (and the release) by
    the output Function with the parameters as packed (the stops' contact decided by the
    state) and the locks engaged at the node (a pre-impact node still the old set, the
    post-impact node the new one). A chunk's node sees the contact mode the loop set,
    which the state agrees with at every node it keeps: the same outputs."""
    names, rows = output_rows(run.n, compile_c, cable_law, lock)
    O = np.empty((sum(rows), Xall.shape[1]))
    pending: dict = {}  # lock mask -> node indices
    k = 0
    for Xb, Ob in zip(run.Xs, run.Os):
        m = Xb.shape[1]
        if isinstance(Ob, tuple):
            pending.setdefault(Ob, []).extend(range(k, k + m))
        else:
            O[:, k:k + m] = Ob
        k += m
    if pending:
        outs = output_functions(run.n, compile_c, cable_law, lock)
        for mask, idx in pending.items():
            pj = np.array(p, dtype=float)
            pj[run.lock_slice] = mask
            o = eval_outputs(outs, Xall[:, idx], pj, SMALL_CHUNK)
            O[:, idx] = np.vstack([o[q] for q in names])
    cuts = np.cumsum((0,) + rows)
    return {q: O[cuts[i]:cuts[i + 1]] for i, q in enumerate(names)}


def run(array, p, scheme, dt_s, t_max_s, chunk_steps, compile_c, cable_law="linear", stop="latch1",
        locate=True, max_transitions=None) -> Trajectory:
    """:func:`integrate` (the trajectory with its node outputs)."""
    return integrate(array, p, scheme, dt_s, t_max_s, chunk_steps, compile_c, cable_law, stop, locate,
                     max_transitions)
