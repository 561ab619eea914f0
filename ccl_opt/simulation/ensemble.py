"""Many deployments of one model structure at once: the engine of every Monte Carlo
(:func:`ccl_opt.sizing.tolerances.monte_carlo`, the ``montecarlo`` and ``sweep``
studies).

:func:`simulate_rows` deploys a list of arrays of the same n from release to the latch of
hinge 1 and returns, per array, the summary values of :func:`ccl_opt.simulation.simulate`
(its ``Deployment.row()`` but the wall time and the latch-up columns of a ``settled``
run), or None for an array it hands back. The arrays are integrated in lockstep,
``BLOCK`` per compiled call (:mod:`ccl_opt.simulation.lockstep`: every summary quantity
accumulated step by step in the compiled code), each with **its own step**: the step
rule is simulate's own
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

What differs is the evaluation order of some sums and roots (compiled and vector against
scalar forms): the values agree with simulate's to about 1e-12 relative, the step (dt_s)
to 1e-9 where it was refined (its factor comes from the difference of two runs, which
amplifies their rounding), measured in ``tests/test_ensemble.py``.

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
from ccl_opt.compile import FastCall, compiled_by_key
from ccl_opt.integrator import SIMULATOR_SOURCES, chunked_stepper, scheme_order, structure_key
from ccl_opt.laws import CABLE_LAWS
from ccl_opt.laws import cable_law as cable_law_of
from ccl_opt.model import build_model
from ccl_opt.simulation.hermite import hermite_crossing_vec, hermite_step_max
from ccl_opt.simulation.kernels import OUTPUT_SOURCES, fastest_modes_rad_s, node_expressions
from ccl_opt.simulation.lockstep import (FRICTION_FACTOR, MARGIN_FACTOR, SLACK_MARGIN, SPRING_FACTOR, fields, kernel,
                                         layout)
from ccl_opt.simulation.step_control import (AUTO_SCHEME, DEFAULT_RTOL, ENERGY_TOL_PER_RTOL, MAX_HALVINGS,
                                             PEAK_ORDER, judge, refine_factor, trial_step)

#: arrays per compiled call (a partial block is padded with copies of its last array)
BLOCK = 32
#: the block of the last arrays of a run when they are few (a refinement round's): less padding
SMALL_BLOCK = 8
#: steps per compiled call; divides simulate's default chunk of 128 steps (node times)
CHUNK = 64
#: simulate's default chunk_steps: its node times restart from the chunk's last node
SIM_CHUNK = 128


@lru_cache(maxsize=None)
def one_step(n: int, scheme: str, law: str, B: int) -> FastCall:
    """One step of its own length per array of a block: (x (2n, B), p (np, B), h (1, B)) ->
    x+ (the latch location's partial steps; the same step as the kernel's)."""
    name = f"ens_one_{scheme}_n{n}_B{B}_{law}"

    def build() -> ca.Function:
        return chunked_stepper(n, scheme, 1, False, law).chunk.map(name, "serial", B, [], [])

    return FastCall(compiled_by_key(name, build, SIMULATOR_SOURCES, repr(("ens_one", n, structure_key(scheme, law),
                                                                          B))))


#: the outputs at release and at the latch node
OUT_NAMES = ("xdot", "pk", "pk_dot", "E", "P_nc", "P_nc_dot", "tau_s", "F_fr", "tau_f", "T", "T_plus", "T_minus")


@lru_cache(maxsize=None)
def outputs(n: int, law: str, width: int) -> FastCall:
    """The node outputs of the release and latch nodes (:data:`OUT_NAMES`, from
    :func:`ccl_opt.simulation.kernels.node_expressions`), mapped over ``width`` columns."""
    name = f"ens_outputs_n{n}_{law}_W{width}"

    def build() -> ca.Function:
        x, p, e = node_expressions(n, law)
        e = {**e, "pk": ca.vertcat(e["dF"], e["async_angle"]), "pk_dot": ca.vertcat(e["dF_dot"], e["async_dot"])}
        f = ca.Function(f"ens_outputs_n{n}_{law}", [x, p], [e[k] for k in OUT_NAMES])
        return f.map(name, "serial", width, [], [])

    fc = FastCall(compiled_by_key(name, build, OUTPUT_SOURCES + (__file__,),
                                  repr(("ens_outputs", n, cable_law_of(law).key, width))))
    return fc


def _eval(fc: FastCall, X: np.ndarray, P: np.ndarray) -> dict:
    """Outputs at the columns of X, by name: (rows, B) arrays."""
    return {k: v.T for k, v in zip(OUT_NAMES, fc(X, P))}


def _margin(sg, o) -> np.ndarray:
    """The motorization margin MoS at a node (simulate's summary factors, no T_D, T_L)."""
    drive = -sg * o["tau_s"]
    resist = MARGIN_FACTOR * FRICTION_FACTOR * o["F_fr"]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(resist > 0, SPRING_FACTOR * drive / np.where(resist > 0, resist, 1.0) - 1.0, np.inf)


def run_block(n, scheme, law, P, h, t_max_s, stops, slack_hands_back: bool) -> dict:
    """Integrate a block of arrays (the B columns of P, B = BLOCK or SMALL_BLOCK), array j
    at step h[j], to the latch of hinge 1: the kernel
    (:func:`ccl_opt.simulation.lockstep.kernel`) chunk by chunk, then the latch step of
    every array that crossed it."""
    B, K, m = P.shape[1], CHUNK, n - 1
    f, one, out1 = kernel(n, scheme, law, K, B), one_step(n, scheme, law, B), outputs(n, law, B)
    lay = build_model(n).layout
    L = layout(n)
    nA = sum(sz for _, sz in fields(n))
    x = np.vstack([P[lay.slices["theta_stow"]], np.zeros((n, B))])  # released at rest from the stowed angles
    s0 = np.sign(x[0])
    sg = np.where(x[:n] < 0, -1.0, 1.0)  # math.copysign(1, stowed angle)
    T0 = P[lay.slices["T0"]]
    o = _eval(out1, x, P)
    A = np.zeros((nA, B))
    A[L["x_valid"]], A[L["y_prev"]], A[L["yd_prev"]] = x, o["pk"], o["pk_dot"]
    A[L["peak"]], A[L["P_prev"]], A[L["dP_prev"]] = np.abs(o["pk"]), o["P_nc"], o["P_nc_dot"]
    A[L["Pf_prev"]] = np.sum(o["tau_f"] * x[n:], axis=0)
    A[L["mos"]] = _margin(sg, o)
    A[L["slack_min"]] = np.min(T0 - np.abs(o["pk"][:m]) - SLACK_MARGIN * T0, axis=0)
    over = np.abs(o["pk"][:m]) > T0
    A[L["over_prev"]], A[L["slack_as"]] = over, np.where(over, np.abs(o["pk"][m:]), -np.inf)
    A[L["live"]], A[L["E0"]] = 1.0, o["E"][0]
    z = np.vstack([x, o["xdot"], A])
    stops_b = np.repeat(stops.astype(float)[:, None], B, axis=1)
    hand = np.zeros(B, bool)
    why = np.zeros(B, int)  # the hand-back reason (HAND_BACK), 0: none

    def give_back(mask, code):
        nonlocal hand
        why[:] = np.where(mask & ~hand & (why == 0), code, why)
        hand = hand | mask

    base = np.zeros(B)
    g = 0
    while True:
        a = z[4 * n:]
        fin = np.isfinite(a[L["x_valid"]]).all(axis=0) & np.isfinite(a[L["W"]][0]) & np.isfinite(a[L["Wf"]][0])
        give_back(~fin, 1)
        give_back(a[L["contact"]][0] > 0, 2)
        if slack_hands_back:
            give_back(a[L["slack_min"]][0] <= 0, 4)
        live = a[L["live"]][0] > 0
        give_back(live & (g > 0) & (a[L["t_prev"]][0] > t_max_s * (1 - 1e-12)), 3)
        if not (live & ~hand).any():
            break
        r = np.arange(g % SIM_CHUNK + 1, g % SIM_CHUNK + K + 1, dtype=float)
        z = f(z, P, h[None, :], base[None, :], stops_b, r[None, :])[0].T
        g += K
        if g % SIM_CHUNK == 0:
            base = base + h * r[-1]  # simulate's node time of the chunk's last node
    a = {k: z[4 * n:][sl] for k, sl in L.items()}
    # the latch step of every array that crossed (cubic Hermite of theta_1, then simulate's
    # Newton loop on the step fraction with the run's own integrator, ccl_opt.simulation.events.locate)
    sel = ~hand & (a["live"][0] == 0)
    xa, xb, t_a = a["x_valid"], a["xb"], a["t_prev"][0]
    tau = h.copy()
    if sel.any():
        tau[sel] = hermite_crossing_vec(h[sel], s0[sel] * xa[0, sel], s0[sel] * xb[0, sel], s0[sel] * xa[n, sel],
                                        s0[sel] * xb[n, sel])
    xx = one(xa, P, tau[None, :])[0].T
    gg = s0 * xx[0] + 0.0
    act = sel.copy()
    for _ in range(4):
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
    give_back(sel & ((xx[1:n] * sg[1:n] <= 0) & stops[1:, None]).any(axis=0), 2)
    oL = _eval(out1, xL, P)
    hl = tL - t_a
    v, sv = hermite_step_max(hl[None, :], a["y_prev"], oL["pk"], a["yd_prev"], oL["pk_dot"])
    up = sel[None] & (v > a["peak"])
    peak = np.where(up, v, a["peak"])
    t_peak = np.where(up[:m], t_a + sv[:m] * hl, a["t_peak"])
    WL = a["W"][0] + (0.5 * hl * (oL["P_nc"][0] + a["P_prev"][0])
                      + hl**2 / 12.0 * (a["dP_prev"][0] - oL["P_nc_dot"][0]))
    eerr = np.where(sel, np.maximum(a["eerr"][0], np.abs(oL["E"][0] - a["E0"][0] - WL)), a["eerr"][0])
    PfL = np.sum(oL["tau_f"] * xL[n:], axis=0)
    Wf = a["Wf"][0] + 0.5 * hl * (PfL + a["Pf_prev"][0])
    mos = np.where(sel[None], np.minimum(a["mos"], _margin(sg, oL)), a["mos"])
    slack_min = np.minimum(a["slack_min"][0], np.min(T0 - np.abs(oL["pk"][:m]) - SLACK_MARGIN * T0, axis=0))
    if slack_hands_back:
        give_back(sel & (slack_min <= 0), 4)
    overL = np.abs(oL["pk"][:m]) > T0
    slack_t = a["slack_t"] + np.where(overL & (a["over_prev"] > 0), hl[None], 0.0)
    slack_as = np.where(overL, np.maximum(a["slack_as"], np.abs(oL["pk"][m:])), a["slack_as"])
    done = sel & ~hand
    return {"t": np.where(done, tL, np.nan), "dF": peak[:m], "t_dF": t_peak, "as": peak[m:],
            "E_err": eerr / np.abs(a["E0"][0]), "Wf": Wf, "mos": mos, "x": xL, "o": oL,
            "steps": (a["steps"][0] + 1).astype(int), "hand": ~done, "why": why, "slack": slack_min <= 0,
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
    a = 0
    while a < B:
        width = BLOCK if B - a > BLOCK - SMALL_BLOCK else SMALL_BLOCK
        cols = order[a: a + width]
        a += cols.size
        pad = np.r_[cols, np.full(width - cols.size, cols[-1])]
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
