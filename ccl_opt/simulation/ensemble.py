"""Many deployments of one model structure at once: the engine of every Monte Carlo
(:func:`ccl_opt.sizing.tolerances.monte_carlo`, the ``montecarlo`` and ``sweep``
studies).

:func:`simulate_rows` deploys a list of arrays of the same n from release to the latch of
hinge 1 and returns, per array, the summary values of :func:`ccl_opt.simulation.simulate`
(its ``Deployment.row()`` but the wall time and the latch-up columns of a ``settled``
run), or None for an array it hands back. The arrays are integrated in lockstep,
``BLOCK`` per compiled call, each with **its own step**: the step rule is simulate's own
(:mod:`ccl_opt.simulation.step_control`: trial step from the array's fastest linearized
mode, runs at h and 2h -- no run at 2h where the run at h misses the energy criterion --,
the same acceptance and the same refinement factor), applied per array, so an array's
row depends on that array alone (not on the other arrays of its block, nor on the
chunking of a study) and equals simulate's row to rounding:

* the same compiled step, so the same states at the same nodes;
* node times as simulate forms them (chunks of 128 steps), the latch located the same
  way (cubic Hermite of theta_1, then simulate's Newton loop on the step fraction with
  the run's own integrator, theta_1 set to 0 at the latch node);
* peaks by the cubic Hermite interpolant of every step (values and exact rates at the
  nodes), the energy error by the corrected trapezoidal rule, the friction work by the
  plain one, the motorization margin and (linear law) the slack intervals at every node,
  as simulate computes them.

What differs is the evaluation order of some sums and roots (vector against scalar
forms): the rows agree with simulate's to about 1e-12 relative, measured in
``tests/test_ensemble.py``.

**The hand-back rule** (None; the caller runs the array through simulate, which models
it): an array is handed back when one of its runs meets what simulate would locate as a
transition before the latch of hinge 1, or a run the engine cannot finish:

* a strand within ``SLACK_MARGIN`` T0 of slack at a node, under a cable law whose
  strands go slack (``CableLaw.clips``: ``tension_only``; the linear law's slack
  intervals are flagged at the nodes, not located, and are computed here);
* a hinge other than hinge 1 reaching its latch stop or perfect lock (also inside hinge
  1's latch step);
* a non-finite state, no latch by ``t_max_s``, or no step meeting rtol after
  ``MAX_HALVINGS`` refinements (simulate then raises, as it does for that case).
"""

from __future__ import annotations

import math
from functools import lru_cache

import casadi as ca
import numpy as np

from ccl_opt.array import DEG, Array
from ccl_opt.compile import FastCall, compiled_bundle_by_key, compiled_by_key
from ccl_opt.integrator import SIMULATOR_SOURCES, chunked_stepper, scheme_order, structure_key
from ccl_opt.laws import CABLE_LAWS
from ccl_opt.laws import cable_law as cable_law_of
from ccl_opt.model import build_model
from ccl_opt.simulation.hermite import hermite_crossing_vec, hermite_step_max
from ccl_opt.simulation.kernels import OUTPUT_SOURCES, fastest_modes_rad_s, node_expressions
from ccl_opt.simulation.step_control import (AUTO_SCHEME, DEFAULT_RTOL, ENERGY_TOL_PER_RTOL, MAX_HALVINGS,
                                             PEAK_ORDER, judge, refine_factor, trial_step)

#: arrays per compiled call (a partial block is padded with copies of its last array)
BLOCK = 32
#: steps per compiled call; divides simulate's default chunk of 128 steps (node times).
CHUNK = 64
#: simulate's default chunk_steps: its node times restart from the chunk's last node
SIM_CHUNK = 128
#: a strand is treated as slack (hand-back) once min(T0 +- dF) <= SLACK_MARGIN * T0
SLACK_MARGIN = 1e-9
#: motorization-margin factors of simulate's summary (ECSS, see motorization_margin)
SPRING_FACTOR, MARGIN_FACTOR, FRICTION_FACTOR = 0.8, 2.0, 3.0


@lru_cache(maxsize=None)
def steppers(n: int, scheme: str, law: str) -> tuple[FastCall, FastCall]:
    """CHUNK steps of BLOCK arrays, each with its own step: (x (2n,B), p (np,B), h (1,B)),
    and one step of each; one library (the two share their step Function's C,
    :func:`ccl_opt.compile.compiled_bundle`)."""
    names = (f"rows_chunk_{scheme}_n{n}_K{CHUNK}_B{BLOCK}_{law}", f"rows_one_{scheme}_n{n}_B{BLOCK}_{law}")

    def build() -> list:
        return [chunked_stepper(n, scheme, K, False, law).chunk.map(nm, "serial", BLOCK, [], [])
                for K, nm in zip((CHUNK, 1), names)]

    fs = compiled_bundle_by_key(f"rows_steps_{scheme}_n{n}_K{CHUNK}_B{BLOCK}_{law}", names, build,
                                SIMULATOR_SOURCES, repr(("rows_steps", n, structure_key(scheme, law), CHUNK, BLOCK)))
    return FastCall(fs[0]), FastCall(fs[1])


#: the outputs at every node of a chunk; ``pk``, ``pk_dot``: (dF, async) stacked, and their
#: rates (the peaks of both in one pass; dF_i is ``pk[i]``, i < n - 1)
NODE_NAMES = ("pk", "pk_dot", "E", "P_nc", "P_nc_dot", "tau_s", "F_fr", "tau_f")
#: the outputs at release and at the latch node: the node outputs and the latch's own
OUT_NAMES = NODE_NAMES + ("T", "T_plus", "T_minus")


@lru_cache(maxsize=None)
def outputs(n: int, law: str, width: int, names: tuple = OUT_NAMES) -> FastCall:
    """The node outputs simulate uses for the summary (``names`` of
    :func:`ccl_opt.simulation.kernels.node_expressions`), mapped over ``width`` columns of
    x and p."""
    tag = "" if names == OUT_NAMES else "_nodes"
    name = f"rows_outputs{tag}_n{n}_{law}_W{width}"

    def build() -> ca.Function:
        x, p, e = node_expressions(n, law)
        e = {**e, "pk": ca.vertcat(e["dF"], e["async_angle"]), "pk_dot": ca.vertcat(e["dF_dot"], e["async_dot"])}
        f = ca.Function(f"rows_outputs{tag}_n{n}_{law}", [x, p], [e[k] for k in names])
        return f.map(name, "serial", width, [], [])

    fc = FastCall(compiled_by_key(name, build, OUTPUT_SOURCES + (__file__,),
                                  repr(("rows_outputs", n, cable_law_of(law).key, width, names))))
    fc.names = names
    return fc


def _eval(fc: FastCall, X: np.ndarray, P: np.ndarray, shape: tuple) -> dict:
    """Outputs at the columns of X (reshaped to (rows,) + shape), by name."""
    return {k: v.T.reshape((-1,) + shape) for k, v in zip(fc.names, fc(X, P))}


class RunningPeak:
    """Running max |y| over the steps (cubic Hermite with the node rates), with its time."""

    def __init__(self, y0: np.ndarray, t0: np.ndarray, timed: bool):
        self.v = np.abs(y0)
        self.t = np.broadcast_to(t0, y0.shape).copy() if timed else None

    def add(self, hs, ta, y0, y1, d0, d1, ok):
        """Steps (..., K): length hs, start time ta, end values and rates; ok: steps to count."""
        hs, ta, ok = (np.broadcast_to(v, y0.shape) for v in (hs, ta, ok))
        node = np.maximum(np.abs(y0), np.abs(y1))
        vals = np.where(ok, node, -np.inf)
        s = np.where(np.abs(y1) > np.abs(y0), 1.0, 0.0)
        # only steps whose bound can beat both the running peak and this chunk's largest
        # node (hermite_peak's rule): the others cannot change it
        lb = np.maximum(self.v, np.max(vals, axis=-1))[..., None]
        cand = np.nonzero(ok & (node + (4.0 / 27.0) * hs * (np.abs(d0) + np.abs(d1)) > lb))
        if cand[0].size:
            v, sv = hermite_step_max(hs[cand], y0[cand], y1[cand], d0[cand], d1[cand])
            vals[cand], s[cand] = v, sv
        k = np.argmax(vals, axis=-1)
        best = np.take_along_axis(vals, k[..., None], -1)[..., 0]
        up = best > self.v
        self.v = np.where(up, best, self.v)
        if self.t is not None:
            sk = np.take_along_axis(s, k[..., None], -1)[..., 0]
            hk = np.take_along_axis(hs, k[..., None], -1)[..., 0]
            tk = np.take_along_axis(ta, k[..., None], -1)[..., 0]
            self.t = np.where(up, tk + sk * hk, self.t)


def _margin(sg, oo) -> np.ndarray:
    """The motorization margin MoS at nodes (simulate's summary factors, no T_D, T_L)."""
    drive = -sg.reshape(sg.shape + (1,) * (oo["tau_s"].ndim - 2)) * oo["tau_s"]
    resist = MARGIN_FACTOR * FRICTION_FACTOR * oo["F_fr"] + 1.25 * 0.0 + 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(resist > 0, SPRING_FACTOR * drive / np.where(resist > 0, resist, 1.0) - 1.0, np.inf)


def run_block(n, scheme, law, P, h, t_max_s, stops, slack_hands_back: bool) -> dict:
    """Integrate BLOCK arrays (columns of P), array j at step h[j], to the latch of hinge 1."""
    B, K = BLOCK, CHUNK
    m = n - 1
    chunk, one = steppers(n, scheme, law)
    outK, out1 = outputs(n, law, K * B, NODE_NAMES), outputs(n, law, B)
    lay = build_model(n).layout
    x = np.vstack([P[lay.slices["theta_stow"]], np.zeros((n, B))])  # released at rest from the stowed angles
    s0 = np.sign(x[0])
    sg = np.where(x[:n] < 0, -1.0, 1.0)  # math.copysign(1, stowed angle)
    T0 = P[lay.slices["T0"]]
    PK = np.repeat(P, K, axis=1)
    o = _eval(out1, x, P, (B,))
    prev = {"x": x.copy(), "t": np.zeros(B), **o}
    E0 = o["E"][0].copy()
    pk = RunningPeak(o["pk"], np.zeros(B), True)  # rows: max |dF_i| (and its time), then max |async_i|
    W = np.zeros(B)
    eerr = np.abs(o["E"][0] - E0 - W)
    Wf = np.zeros(B)
    mos = _margin(sg, o)
    margin = SLACK_MARGIN * T0
    slack = np.any(T0 - np.abs(o["pk"][:m]) <= margin, axis=0)
    # the linear law's slack intervals at the nodes (|dF_i| > T0_i): their time and largest |async|
    over = np.abs(o["pk"][:m]) > T0
    slack_t = np.zeros((m, B))
    slack_as = np.where(over, np.abs(o["pk"][m:]), -np.inf)
    done = np.zeros(B, bool)
    hand = np.zeros(B, bool)
    why = np.zeros(B, int)  # the hand-back reason (HAND_BACK), 0: none

    def give_back(mask, code):
        nonlocal hand
        why[:] = np.where(mask & ~hand & (why == 0), code, why)
        hand = hand | mask

    t_lat = np.full(B, np.nan)
    xl = np.full((2 * n, B), np.nan)
    lat_o = {k: np.full(v.shape, np.nan) for k, v in o.items()}
    steps = np.zeros(B, int)
    base = np.zeros(B)
    g = 0
    r = np.arange(1, SIM_CHUNK + 1, dtype=float)
    while not (done | hand).all():
        X = chunk(x, P, h[None, :])[0].T.reshape(2 * n, B, K)
        fin = np.isfinite(X).all(axis=(0, 2))
        give_back(~fin & ~done, 1)
        X = np.where(fin[None, :, None], X, x[:, :, None])
        tk = base[:, None] + h[:, None] * r[None, g % SIM_CHUNK: g % SIM_CHUNK + K]  # simulate's node times
        oK = _eval(outK, X.reshape(2 * n, B * K), PK, (B, K))
        th1 = np.concatenate([prev["x"][0][:, None], X[0]], axis=1) * s0[:, None]
        cross = (th1[:, 1:] <= 0) & ~done[:, None] & ~hand[:, None]
        any_c = cross.any(axis=1)
        first = np.where(any_c, np.argmax(cross, axis=1), K)
        kk = np.arange(K)[None, :]
        upto = kk <= first[:, None]  # nodes up to the crossing step's end node
        # a hinge with a stop other than hinge 1 at theta_i = 0: contact (simulate locates it)
        pen = (X[1:n] * sg[1:n, :, None] <= 0) & stops[1:, None, None]
        give_back((pen & upto[None]).any(axis=(0, 2)) & ~done, 2)
        # strands: at the nodes before the crossing step (in that step: at the latch node, below)
        slack |= (np.any(T0[:, :, None] - np.abs(oK["pk"][:m]) <= margin[:, :, None], axis=0)
                  & (kk < first[:, None])).any(axis=1) & ~done
        if slack_hands_back:
            give_back(slack & ~done, 4)
        give_back((tk[:, -1] > t_max_s * (1 - 1e-12)) & ~any_c & ~done, 3)
        live = ~done & ~hand
        ok = (kk < first[:, None]) & live[:, None]  # full steps before the crossing step
        ta = np.concatenate([prev["t"][:, None], tk[:, :-1]], axis=1)
        hs = tk - ta

        def y0(key):
            return np.concatenate([prev[key][:, :, None], oK[key][:, :, :-1]], axis=2)

        pk.add(hs[None], ta[None], y0("pk"), oK["pk"], y0("pk_dot"), oK["pk_dot"], ok[None])
        Pn, dPn = oK["P_nc"][0], oK["P_nc_dot"][0]
        P0, dP0 = y0("P_nc")[0], y0("P_nc_dot")[0]
        dW = np.where(ok, 0.5 * hs * (Pn + P0) + hs**2 / 12.0 * (dP0 - dPn), 0.0)
        Wn = np.cumsum(np.concatenate([W[:, None], dW], axis=1), axis=1)[:, 1:]
        eerr = np.maximum(eerr, np.max(np.where(ok, np.abs(oK["E"][0] - E0[:, None] - Wn), 0.0), axis=1))
        Pf = np.sum(oK["tau_f"] * X[n:], axis=0)
        Pf0 = np.concatenate([np.sum(prev["tau_f"] * prev["x"][n:], axis=0)[:, None], Pf[:, :-1]], axis=1)
        Wfn = np.cumsum(np.concatenate([Wf[:, None], np.where(ok, 0.5 * hs * (Pf + Pf0), 0.0)], axis=1), axis=1)[:, 1:]
        mos = np.minimum(mos, np.min(np.where(ok[None], _margin(sg, oK), np.inf), axis=2))
        overK = np.abs(oK["pk"][:m]) > T0[:, :, None]
        over0 = np.concatenate([over[:, :, None], overK[:, :, :-1]], axis=2)
        slack_t += np.sum(np.where(ok[None] & overK & over0, hs[None], 0.0), axis=2)
        slack_as = np.maximum(slack_as, np.max(np.where(ok[None] & overK, np.abs(oK["pk"][m:]), -np.inf), axis=2))
        # the latch step of the arrays that cross here
        cidx = np.nonzero(any_c & live)[0]
        if cidx.size:
            XX = np.concatenate([prev["x"][:, :, None], X], axis=2)
            TT = np.concatenate([prev["t"][:, None], tk], axis=1)
            f_ = np.minimum(first, K - 1)
            cols = np.arange(B)
            xa, xb, t_a = XX[:, cols, f_], XX[:, cols, f_ + 1], TT[cols, f_]
            tau = h.copy()
            tau[cidx] = hermite_crossing_vec(h[cidx], s0[cidx] * xa[0, cidx], s0[cidx] * xb[0, cidx],
                                             s0[cidx] * xa[n, cidx], s0[cidx] * xb[n, cidx])
            xx = one(xa, P, tau[None, :])[0].T
            gg = s0 * xx[0] + 0.0
            act = any_c & live
            for _ in range(4):  # simulate's Newton loop (ccl_opt.simulation.events.locate)
                dg = s0 * xx[n]
                act = act & ~((dg == 0.0) | (gg == 0.0))
                if not act.any():
                    break
                with np.errstate(divide="ignore", invalid="ignore"):
                    new = np.minimum(np.maximum(tau - gg / dg, 0.0), h)
                conv = act & (np.abs(new - tau) <= 1e-15 * np.maximum(h, 1.0))
                tau = np.where(act, new, tau)
                act = act & ~conv
                if act.any():
                    x2 = one(xa, P, tau[None, :])[0].T
                    xx = np.where(act[None], x2, xx)
                    gg = np.where(act, s0 * x2[0] + 0.0, gg)
            xL = xx.copy()
            xL[0] = 0.0
            tL = t_a + tau
            # a stop or lock reached inside the latch step, before hinge 1: handed back as well
            give_back((any_c & live) & ((xx[1:n] * sg[1:n] <= 0) & stops[1:, None]).any(axis=0), 2)
            oL = _eval(out1, xL, P, (B,))
            oA = {k: np.take_along_axis(np.concatenate([prev[k][:, :, None], oK[k]], axis=2),
                                        f_[None, :, None], 2)[:, :, 0] for k in NODE_NAMES}
            sel = np.zeros(B, bool)
            sel[cidx] = True
            hl = tL - t_a
            okl = sel[None, :, None]
            pk.add(hl[None, :, None], t_a[None, :, None], oA["pk"][..., None], oL["pk"][..., None],
                   oA["pk_dot"][..., None], oL["pk_dot"][..., None], okl)
            Wa = np.where(f_ > 0, np.take_along_axis(Wn, np.maximum(f_ - 1, 0)[:, None], 1)[:, 0], W)
            WL = Wa + (0.5 * hl * (oL["P_nc"][0] + oA["P_nc"][0]) + hl**2 / 12.0 * (oA["P_nc_dot"][0] - oL["P_nc_dot"][0]))
            eerr = np.where(sel, np.maximum(eerr, np.abs(oL["E"][0] - E0 - WL)), eerr)
            Wfa = np.where(f_ > 0, np.take_along_axis(Wfn, np.maximum(f_ - 1, 0)[:, None], 1)[:, 0], Wf)
            PfL = np.sum(oL["tau_f"] * xL[n:], axis=0)
            PfA = np.sum(oA["tau_f"] * xa[n:], axis=0)
            WfL = Wfa + 0.5 * hl * (PfL + PfA)
            mos = np.where(sel[None], np.minimum(mos, _margin(sg, oL)), mos)
            slack |= sel & np.any(T0 - np.abs(oL["pk"][:m]) <= margin, axis=0)
            if slack_hands_back:
                give_back(sel & slack, 4)
            overL = np.abs(oL["pk"][:m]) > T0
            overA = np.take_along_axis(np.concatenate([over[:, :, None], overK], axis=2), f_[None, :, None], 2)[:, :, 0]
            slack_t = np.where(sel[None], slack_t + np.where(overL & overA, hl[None], 0.0), slack_t)
            slack_as = np.where(sel[None] & overL, np.maximum(slack_as, np.abs(oL["pk"][m:])), slack_as)
            t_lat[sel] = tL[sel]
            xl[:, sel] = xL[:, sel]
            for k in OUT_NAMES:
                lat_o[k][:, sel] = oL[k][:, sel]
            steps[sel] = g + first[sel] + 1
            Wf = np.where(sel, WfL, Wf)
            done |= sel
        W = np.where(done, W, Wn[:, -1])
        Wf = np.where(done, Wf, Wfn[:, -1])
        over = np.where(done[None], over, overK[:, :, -1])
        x = X[:, :, -1].copy()
        prev = {"x": x.copy(), "t": tk[:, -1].copy(), **{k: v[:, :, -1] for k, v in oK.items()}}
        g += K
        if g % SIM_CHUNK == 0:
            base = tk[:, -1].copy()
    return {"t": t_lat, "dF": pk.v[:m], "t_dF": pk.t[:m], "as": pk.v[m:], "E_err": eerr / np.abs(E0), "Wf": Wf,
            "mos": mos, "x": xl, "o": lat_o, "steps": steps, "hand": hand | ~done, "why": why, "slack": slack,
            "slack_t": slack_t, "slack_as": slack_as}


def _take(r: dict, idx) -> dict:
    return {k: ({q: w[..., idx] for q, w in v.items()} if k == "o" else v[..., idx]) for k, v in r.items()}


def run_all(n, scheme, law, P, h, t_max_s, stops, key, slack_hands_back) -> dict:
    """Every column of P at its step h, in blocks of arrays of similar step counts
    (sorted by ``key``, the expected steps: a block runs until its last array latches;
    an array's result does not depend on its block)."""
    B = P.shape[1]
    order = np.argsort(key, kind="stable")
    parts, where = [], []
    for a in range(0, B, BLOCK):
        cols = order[a: a + BLOCK]
        pad = np.r_[cols, np.full(BLOCK - cols.size, cols[-1])]
        r = run_block(n, scheme, law, P[:, pad], h[pad], t_max_s, stops, slack_hands_back)
        parts.append(_take(r, slice(0, cols.size)))
        where.append(cols)
    inv = np.argsort(np.concatenate(where))
    return _take({k: (np.concatenate([p[k] for p in parts], axis=-1) if k != "o" else
                      {q: np.concatenate([p["o"][q] for p in parts], axis=-1) for q in parts[0]["o"]})
                  for k in parts[0]}, inv)


def _scatter(r: dict | None, idx: np.ndarray, like: dict) -> dict:
    """A result over all arrays (the shapes of ``like``) holding ``r``'s columns at
    ``idx``; the other columns: NaN values, no hand-back, no slack, infinite energy error."""
    def blank(v):
        if v.dtype == bool:
            return np.zeros_like(v)
        return np.full(v.shape, np.nan if v.dtype.kind == "f" else 0, dtype=v.dtype)

    out = {k: ({q: blank(w) for q, w in v.items()} if k == "o" else blank(v)) for k, v in like.items()}
    out["E_err"][...] = np.inf
    if r is not None:
        for k, v in r.items():
            if k == "o":
                for q, w in v.items():
                    out["o"][q][..., idx] = w
            else:
                out[k][..., idx] = v
    return out


def _quantities(r: dict) -> np.ndarray:
    """simulate's controlled quantities per array: (t_deploy, max |dF_i|, max |async_i|) x B."""
    return np.vstack([r["t"][None], r["dF"], r["as"]])


def simulate_rows(arrays: list[Array], cable_law: str = "tension_only", rtol: float = DEFAULT_RTOL,
                  scheme: str = AUTO_SCHEME, t_max_s: float = 600.0, reasons: list | None = None) -> list[dict | None]:
    """Per array, simulate's summary values, or None where the array is handed back
    (module docstring). Same arguments as :func:`ccl_opt.simulation.simulate` with
    ``dt_s=None`` and ``stop="latch1"``. ``reasons``: a list, filled with the hand-back
    reason per array ("" where decided)."""
    if not arrays:
        return []
    n = arrays[0].n
    if any(a.n != n for a in arrays):
        raise ValueError("simulate_rows: field 'arrays' mixes body counts; expected one n for all")
    law_c = cable_law_of(cable_law) if isinstance(cable_law, str) and cable_law in CABLE_LAWS else None
    if law_c is None or not (law_c.simulated and law_c.linear_while_taut):
        ok = [k for k, v in CABLE_LAWS.items() if v.simulated and v.linear_while_taut]
        raise ValueError(f"simulate_rows: field 'cable_law' = {cable_law!r}; expected one of {ok}")
    if not (math.isfinite(rtol) and 0 < rtol < 1):
        raise ValueError(f"simulate_rows: field 'rtol' = {rtol!r}; expected 0 < rtol < 1")
    # a stop or a perfect lock at a hinge: handed back when reached before hinge 1 latches
    stops = np.array([hg.has_latch for hg in arrays[0].hinges])
    if any(np.any(np.array([hg.has_latch for hg in a.hinges]) != stops) for a in arrays):
        raise ValueError("simulate_rows: field 'arrays' mixes latch models; expected the same hinges with a stop "
                         "or lock")
    lay = build_model(n, cable_law).layout
    P = np.column_stack([lay.pack(a) for a in arrays])
    cm = lay.slices["cmode"]
    for i in np.nonzero(stops)[0]:  # simulate: no stop engaged at release (stowed side)
        P[cm.start + i, :] = 0.0
    B = len(arrays)
    order = min(scheme_order(scheme), PEAK_ORDER)
    e_tol = ENERGY_TOL_PER_RTOL * rtol
    h = trial_step(fastest_modes_rad_s(arrays), scheme, rtol)
    # the probe runs use the linear law: identical to the tension-only law (to the last bit of
    # the torques) while both strands are taut; a run with a strand at slack is handed back
    law, slack_hands_back = "linear", law_c.clips
    t_est = np.array([abs(float(a.stowed_angles_rad[0])) or 1.0 for a in arrays])  # sort key: steps ~ t / h
    fine = run_all(n, scheme, law, P, h, t_max_s, stops, t_est / h, slack_hands_back)
    # simulate's shortcut: no run at 2h for an array whose run at h is over the energy
    # criterion (its placeholder: no quantities, never accepted, never handed back), nor
    # for one already handed back
    need = np.nonzero((fine["E_err"] <= e_tol) & ~fine["hand"])[0]
    coarse = _scatter(run_all(n, scheme, law, P[:, need], 2 * h[need], t_max_s, stops, t_est[need] / h[need],
                              slack_hands_back) if need.size else None, need, fine)
    result: list = [None] * B
    why = [""] * B
    chosen: dict = {}
    todo = np.arange(B)
    fine_l, coarse_l = fine, coarse  # local (over todo) results
    hh, hc = h.copy(), 2 * h
    for _ in range(MAX_HALVINGS):
        hand = fine_l["hand"] | coarse_l["hand"]
        for loc in np.nonzero(hand)[0]:
            why[todo[loc]] = _reason(fine_l, coarse_l, loc)
        qf, qc = _quantities(fine_l), _quantities(coarse_l)
        with np.errstate(divide="ignore", invalid="ignore"):
            d = np.max(np.abs(qc - qf) / np.maximum(np.abs(qf), 1e-300), axis=0)
        take_c, take_f, _, est_f = judge(d, hc / hh, order, coarse_l["E_err"], fine_l["E_err"], rtol, e_tol)
        take_c, take_f = take_c & ~hand, take_f & ~hand
        for loc in np.nonzero(take_c)[0]:
            chosen[todo[loc]] = (_take(coarse_l, loc), hc[loc])
        for loc in np.nonzero(take_f)[0]:
            chosen[todo[loc]] = (_take(fine_l, loc), hh[loc])
        keep = ~hand & ~take_c & ~take_f
        if not keep.any():
            todo = todo[:0]
            break
        f = refine_factor(est_f, fine_l["E_err"], rtol, e_tol, order, scheme_order(scheme))
        sel = np.nonzero(keep)[0]
        todo = todo[sel]
        coarse_l, hc = _take(fine_l, sel), hh[sel]
        hh = hh[sel] * f[sel]
        fine_l = run_all(n, scheme, law, P[:, todo], hh, t_max_s, stops, t_est[todo] / hh, slack_hands_back)
    for j in todo:  # no step met rtol after MAX_HALVINGS refinements: simulate raises for it
        why[j] = f"no step met rtol = {rtol:g} after {MAX_HALVINGS} refinements"
    for j, (r, dt) in chosen.items():
        result[j] = summary_row(arrays[j], r, dt, cable_law, rtol, scheme, stops)
    if reasons is not None:
        reasons[:] = why
    return result


#: the hand-back reasons, by code of ``run_block``'s ``why``
HAND_BACK = {1: "a non-finite state", 2: "a hinge reached its latch stop or lock before hinge 1",
             3: "no latch by t_max_s", 4: "a strand goes slack (a located transition of the cable law)"}


def _reason(fine: dict, coarse: dict, loc: int) -> str:
    for r in (fine, coarse):
        if r["hand"][loc]:
            return HAND_BACK.get(int(r["why"][loc]), "no latch by t_max_s")
    return ""


def summary_row(arr: Array, r: dict, dt: float, cable_law: str, rtol: float, scheme: str, stops) -> dict:
    """simulate's summary values of one decided array from its run ``r``."""
    n, m = arr.n, arr.n - 1
    o = r["o"]
    s: dict = {"latched": True, "t_deploy_s": float(r["t"])}
    T0 = [c.pretension_N for c in arr.ccls]
    for i, c in enumerate(arr.ccls):
        jj = i + 1
        slack_i = bool(np.isfinite(r["slack_as"][i]))  # an over node (|dF_i| > T0_i), linear law
        s[f"max_abs_dF_ccl{jj}_N"] = float(r["dF"][i])
        s[f"t_max_dF_ccl{jj}_s"] = float(r["t_dF"][i])
        s[f"max_abs_tau_ccl{jj}_Nm"] = 2 * c.radius_a_m * float(r["dF"][i])
        s[f"max_abs_async_ccl{jj}_deg"] = float(r["as"][i]) / DEG
        s[f"slack_ccl{jj}"] = slack_i
        s[f"max_tension_ccl{jj}_N"] = T0[i] + float(r["dF"][i])
        s[f"slack_time_ccl{jj}_s"] = float(r["slack_t"][i]) if slack_i else 0.0
        s[f"max_abs_async_slack_ccl{jj}_deg"] = float(r["slack_as"][i]) / DEG if slack_i else float("nan")
        s[f"peak_tension_retaut_ccl{jj}_N"] = float("nan")
    s["T_latch_J"] = float(o["T"][0])
    s["energy_rel_error"] = float(r["E_err"])
    s["slack"] = any(s[f"slack_ccl{i + 1}"] for i in range(m))
    s["W_friction_J"] = float(r["Wf"])
    s.update(cable_law=cable_law, stop="latch1", settled=False, t_end_s=float(r["t"]))
    for i in range(n):
        first = i == 0
        s[f"t_latch_hinge{i + 1}_s"] = float(r["t"]) if first else float("nan")
        s[f"latch_speed_hinge{i + 1}_rad_s"] = float(abs(r["x"][n])) if first else float("nan")
        s[f"peak_latch_torque_hinge{i + 1}_Nm"] = (0.0 if stops[0] else float("nan")) if first else float("nan")
        s[f"peak_tension_latchup_hinge{i + 1}_N"] = (
            max(0.0, float(o["T_plus"][0]), float(o["T_minus"][0])) if first and m > 0 else
            (0.0 if first else float("nan")))
        s[f"latch_impulse_hinge{i + 1}_Nms"] = float("nan")  # no lock impact before hinge 1's latch
        s[f"mos_sim_hinge{i + 1}"] = float(r["mos"][i])
    s["mos_sim_min"] = float(np.min(r["mos"]))
    s.update(dt_s=float(dt), scheme=scheme, n_steps=int(r["steps"]), step_rule="auto", rtol=rtol)
    return s
