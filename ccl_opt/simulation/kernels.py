"""The compiled CasADi Functions of the simulators, and how they are called.

* the node outputs (:func:`node_expressions`: tension changes, asynchronous angles,
  energy, powers, strand tensions, friction, latch force and the rates the Hermite
  refinement needs), mapped over blocks of nodes (:func:`eval_outputs`);
* the right-hand side (:func:`rhs_function`), for the event location;
* the mass matrix mapped over samples of the ideal path (:func:`mass_matrix_map`), for
  the fastest linearized mode (:func:`fastest_modes_rad_s`) that sets the first trial
  step, and for the lock impacts.

Each is compiled to C once per structure (cached on disk under a key of the files that
write its expressions, :func:`ccl_opt.compile.compiled_build`) and kept per process
(``lru_cache``); without a compiler it runs on CasADi's VM.
"""

from __future__ import annotations

import math
from functools import lru_cache

import casadi as ca
import numpy as np

from ccl_opt.array import Array
from ccl_opt.compile import Build, FastCall, compiled_build
from ccl_opt.integrator import SIMULATOR_SOURCES, simulator_step, structure_key
from ccl_opt.laws import cable_law as cable_law_of
from ccl_opt.model import build_model

#: The files that write the node outputs' expressions (:func:`node_expressions`).
OUTPUT_SOURCES = SIMULATOR_SOURCES + (__file__,)
#: Chunk used right after a located transition (transitions come in clusters: bounces
#: in a stop, a strand that flickers), so that less of a chunk is thrown away; also the
#: block of the node outputs for short segments.
SMALL_CHUNK = 16
#: The former default step (kept as :func:`default_step` for callers that want it): a
#: fraction of the period of the fastest linearized mode; 1/60 of the period keeps RK4's
#: energy error below 1e-6. ``simulate`` does not use it.
STEPS_PER_FASTEST_PERIOD = 60.0
DT_MAX_S = 2e-3


def mass_matrix_build(n: int, samples: int) -> Build:
    name = f"mass_matrix_map{samples}"
    return Build(name, (name,), lambda: [build_model(n).mass_matrix.map(name, "serial", samples, [1], [])],
                 SIMULATOR_SOURCES, repr(("mass_matrix_map", n, samples)))


@lru_cache(maxsize=None)
def mass_matrix_map(n: int, samples: int) -> FastCall:
    return FastCall(compiled_build(mass_matrix_build(n, samples))[0])


def fastest_mode_rad_s(array: Array, samples: int = 7) -> float:
    """Largest natural frequency of the linearized model along the ideal path.

    K = d^2 U/d theta^2 (hinge springs plus cables) and M(theta) of Eq. 22, sampled at
    theta = c theta_1 for several theta_1."""
    return float(fastest_modes_rad_s([array], samples)[0])


def fastest_modes_rad_s(arrays: list, samples: int = 7) -> np.ndarray:
    """:func:`fastest_mode_rad_s` of many arrays of one n, with one eigenvalue call for
    all (the Monte Carlo engine's first step; the same LAPACK call per matrix, so the same
    values as one array at a time)."""
    n = arrays[0].n
    lay = build_model(n).layout
    mm = mass_matrix_map(n, samples)
    K = np.zeros((len(arrays), n, n))
    Ms = np.empty((len(arrays), samples, n, n))
    for b, array in enumerate(arrays):
        K[b][np.diag_indices(n)] = [h.stiffness_Nm_per_rad for h in array.hinges]
        for i, c in enumerate(array.ccls):
            g = np.zeros(n)
            g[i], g[i + 1] = c.radius_a_m, c.radius_b_m
            K[b] += 2 * c.stiffness_N_per_m * np.outer(g, g)
        th = np.outer(array.sync_ratios, np.linspace(0, array.stowed_angles_rad[0], samples))
        Ms[b] = mm(th, lay.pack(array))[0].reshape(samples, n, n)
    w2 = np.linalg.eigvals(np.linalg.solve(Ms, K[:, None])).real
    return np.sqrt(np.maximum(w2.max(axis=(1, 2)), 0.0))


def default_step(array: Array) -> float:
    """Default fixed step: 1/STEPS_PER_FASTEST_PERIOD of the fastest mode's period, capped."""
    w = fastest_mode_rad_s(array)
    return min(DT_MAX_S, 2 * math.pi / w / STEPS_PER_FASTEST_PERIOD)


def node_expressions(n: int, cable_law: str = "linear", lock: bool = False, contact: bool = True) -> tuple:
    """(x, p, expressions): the symbolic per-node quantities of a deployment, by name: dF,
    tau_c, async_angle, E, P_nc, xdot, the time derivatives dF_dot, async_dot and P_nc_dot
    along the motion (for the cubic Hermite peak refinement and the corrected-trapezoid work
    integral), T (kinetic energy), the strand tensions T_plus, T_minus and their rates, the
    torque tau_ccl of every CCL at its hinge i (ra (T+ - T-), the cable law's force), the
    spring torque tau_s, the friction capacity F_fr and torque tau_f, the latch-stop force
    f_L and its rate (see :mod:`ccl_opt.model`). Shared by simulate's node outputs and the
    ensemble engine (:mod:`ccl_opt.simulation.ensemble`), which picks a subset (and
    ``contact=False``: no latch-stop terms, see :func:`ccl_opt.integrator.simulator_step`)."""
    model = build_model(n, cable_law, contact, True, lock)
    x = ca.SX.sym("x", 2 * n)
    p = ca.SX.sym("p", model.layout.size)
    dF, tau_c, asyn = model.ccl(x[:n], x[n:], p)
    T, U = model.energy(x, p)
    power = model.power_nc(x, p)
    Tp, Tm = model.strands(x, p)
    F_fr, tau_f = model.friction(x, p)
    _, _, f_L = model.latch(x, p)
    xdot = model.rhs(x, p)
    P = model.layout.split(p)
    e = {"dF": dF, "tau_ccl": P["ra"] * cable_law_of(cable_law).net(dF, P), "tau_c": tau_c, "async_angle": asyn, "E": T + U, "P_nc": power, "xdot": xdot,
         "dF_dot": ca.jtimes(dF, x, xdot), "async_dot": ca.jtimes(asyn, x, xdot),
         "P_nc_dot": ca.jtimes(power, x, xdot), "T": T, "T_plus": Tp, "T_minus": Tm,
         "T_plus_dot": ca.jtimes(Tp, x, xdot), "T_minus_dot": ca.jtimes(Tm, x, xdot),
         "tau_s": model.spring_torque(x[:n], p), "F_fr": F_fr, "tau_f": tau_f,
         "f_L": f_L, "f_L_dot": ca.jtimes(f_L, x, xdot)}
    # common subexpressions merged (casadi.cse): the rates repeat the right-hand side's
    # nodes; the same operations on the same operands, so the same values (n = 6: 3817 ->
    # 2091 instructions)
    return x, p, dict(zip(e, ca.cse(list(e.values()))))


#: the node outputs (see :func:`output_functions`)
OUTPUT_NAMES = ("dF", "async_angle", "E", "P_nc", "dF_dot", "async_dot", "P_nc_dot", "T", "T_plus", "T_minus",
                "T_plus_dot", "T_minus_dot", "tau_ccl", "tau_s", "F_fr", "tau_f", "f_L", "f_L_dot")


def output_build(n: int, cable_law: str = "linear", lock: bool = False) -> Build:
    fname = f"node_outputs_n{n}" + ("" if cable_law == "linear" else "_" + cable_law) + ("_lock" if lock else "")
    names = list(OUTPUT_NAMES)

    def build() -> list:
        x, p, e = node_expressions(n, cable_law, lock)
        return [ca.Function(fname, [x, p], [e[k] for k in names], ["x", "p"], names)]

    return Build(fname, (fname,), build, OUTPUT_SOURCES, repr(("node_outputs", n, cable_law_of(cable_law).key, lock)))


@lru_cache(maxsize=None)
def output_functions(n: int, compile_c: bool, cable_law: str = "linear", lock: bool = False):
    """Per-node outputs (:func:`node_expressions`), mapped over columns: every one the
    summary, the peaks and the history read over all nodes. Not ``xdot`` (its angle rows
    are the state's rates, its accelerations are read by nobody) nor ``tau_c`` (the hinge
    sums; the history reads ``tau_ccl``): arrays of up to 10^5-10^6 nodes."""
    b = output_build(n, cable_law, lock)
    return compiled_build(b)[0] if compile_c else b.build()[0]


def rhs_build(n: int, cable_law: str, lock: bool = False) -> Build:
    # the model's rhs is named "rhs" for every n and law: the key tells them apart
    return Build("rhs", ("rhs",), lambda: [build_model(n, cable_law, lock=lock).rhs], SIMULATOR_SOURCES,
                 repr(("rhs", n, cable_law_of(cable_law).key, lock)))


@lru_cache(maxsize=None)
def rhs_function(n: int, compile_c: bool, cable_law: str, lock: bool = False) -> FastCall:
    if not compile_c:
        return FastCall(build_model(n, cable_law, lock=lock).rhs)
    return FastCall(compiled_build(rhs_build(n, cable_law, lock))[0])


def fused_chunk_function(n: int, scheme: str, K: int, cable_law: str, lock: bool, name: str) -> ca.Function:
    """K steps and the node outputs at their nodes in one call: ``(x0, p, h) -> (X, O)``,
    X the states after each step (nx x K), O the outputs of :data:`OUTPUT_NAMES` stacked
    (rows of :func:`output_rows`) at those nodes. The outputs at a node compute its
    right-hand side, which is the next step's first stage (first same as last,
    :func:`ccl_opt.integrator.simulator_step`): a node's outputs cost what they add to one
    rhs, not a second pass over the nodes. The same states and outputs, bit for bit, as
    the chunk and :func:`output_functions` apart (the same operations on the same values)."""
    x, p, e = node_expressions(n, cable_law, lock)
    out = ca.Function("node_outputs", [x, p], [e["xdot"], ca.vertcat(*[ca.vec(e[k]) for k in OUTPUT_NAMES])])
    step = simulator_step(n, scheme, cable_law, lock, fsal=True)
    xx, hs = ca.SX.sym("xx", 4 * n), ca.SX.sym("h")
    x_next = step(xx[:2 * n], xx[2 * n:], p, hs)
    xdot_next, o_next = out(x_next, p)
    aug = ca.Function("fused_step", [xx, p, hs], [ca.vertcat(x_next, xdot_next), o_next])
    x0, pm, h = ca.MX.sym("x0", 2 * n), ca.MX.sym("p", p.numel()), ca.MX.sym("h")
    acc = aug.mapaccum("acc", K, [0], [0])
    XX, O = acc(ca.vertcat(x0, build_model(n, cable_law, lock=lock).rhs(x0, pm)), ca.repmat(pm, 1, K),
                ca.repmat(h, 1, K))
    return ca.Function(name, [x0, pm, h], [XX[:2 * n, :], O], ["x0", "p", "h"], ["X", "O"])


def fused_chunks_build(n: int, scheme: str, Ks: tuple, cable_law: str, lock: bool) -> Build:
    """One library: the fused chunks of ``Ks`` steps and the plain one-step chunk (the
    event location's partial steps)."""
    Ks = tuple(dict.fromkeys(int(K) for K in Ks))
    tag = ("" if cable_law == "linear" else f"_{cable_law}") + ("_lock" if lock else "")
    names = tuple(f"fused_{scheme}_n{n}_K{K}{tag}" for K in Ks) + (f"one_{scheme}_n{n}{tag}",)

    def build() -> list:
        one = simulator_step(n, scheme, cable_law, lock)
        x0, pm, h = ca.MX.sym("x0", 2 * n), ca.MX.sym("p", one.size1_in(1)), ca.MX.sym("h")
        return ([fused_chunk_function(n, scheme, K, cable_law, lock, nm) for K, nm in zip(Ks, names)]
                + [ca.Function(names[-1], [x0, pm, h], [one(x0, pm, h)], ["x0", "p", "h"], ["X"])])

    lib = f"fused_{scheme}_n{n}_K" + "_".join(str(K) for K in Ks) + tag
    return Build(lib, names, build, OUTPUT_SOURCES, repr(("fused", n, structure_key(scheme, cable_law), Ks, lock)))


@lru_cache(maxsize=None)
def fused_chunks(n: int, scheme: str, Ks: tuple, compile_c: bool, cable_law: str, lock: bool) -> tuple:
    """The FastCalls of :func:`fused_chunks_build`: one per K, then the one-step chunk."""
    b = fused_chunks_build(n, scheme, Ks, cable_law, lock)
    return tuple(FastCall(f) for f in (compiled_build(b) if compile_c else b.build()))


def output_rows(n: int, compile_c: bool, cable_law: str = "linear", lock: bool = False) -> tuple:
    """(names, rows) of the node outputs (:data:`OUTPUT_NAMES`) of n bodies."""
    return out_layout(output_functions(n, compile_c, cable_law, lock))


@lru_cache(maxsize=None)
def mapped(f: ca.Function, width: int) -> ca.Function:
    """``f(x, p)`` mapped over ``width`` columns of x, with p shared (not repeated)."""
    return f.map(f"{f.name()}_map{width}", "serial", width, [1], [])


def eval_outputs(outs: ca.Function, X: np.ndarray, p: np.ndarray, width: int) -> dict[str, np.ndarray]:
    """Node outputs over the columns of X, in mapped blocks of a fixed width (the mapped
    Function is built once per width), the rest in blocks of ``SMALL_CHUNK`` if it is at
    most half a block (the segments between lock impacts are short), else one padded
    block. Returns a dict of (rows, N) arrays keyed by the output names of
    :func:`output_functions`, filled in place block by block (a stiff run has 10^5 nodes:
    stacking per-block copies cost as much as the evaluation)."""
    N = X.shape[1]
    F = fast(mapped(outs, width))
    small = min(SMALL_CHUNK, width)
    F_small = fast(mapped(outs, small))
    names, rows = out_layout(outs)
    res = [np.empty((r, N)) for r in rows]
    full = N - N % width
    tail = N - full
    starts = [(s, width) for s in range(0, full, width)]
    if tail > width // 2:
        starts.append((full, width))
    else:
        starts += [(s, small) for s in range(full, N, small)]
    for s, size in starts:
        blk = X[:, s : s + size]
        m = blk.shape[1]
        f, w = (F_small, small) if size == small else (F, width)
        if m < w:
            blk = np.hstack([blk, np.repeat(blk[:, -1:], w - m, axis=1)])

        def sink(vs, s=s, m=m):
            for r, v in zip(res, vs):
                r[:, s : s + m] = v[:m].T

        f.call_into((blk, p), sink)
    return dict(zip(names, res))


@lru_cache(maxsize=None)
def out_layout(outs: ca.Function) -> tuple[tuple, tuple]:
    """(names, rows) of a Function's outputs (looked up once: a run with many lock
    segments evaluates its outputs segment by segment)."""
    return (tuple(outs.name_out(i) for i in range(outs.n_out())), tuple(outs.size1_out(i) for i in range(outs.n_out())))


@lru_cache(maxsize=None)
def fast(f: ca.Function) -> FastCall:
    return FastCall(f)

