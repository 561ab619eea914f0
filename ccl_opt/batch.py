"""Many deployments of one model structure at once: the Monte Carlo engine.

:func:`deploy_batch` deploys a list of arrays of the same n (the hardware samples of a
Monte Carlo) from their stowed angles at rest to the latch of hinge 1 (theta_1 = 0) and
returns, per array, the quantities that decide a design: t_deploy, every max |dF_i|
(Eq. 29) and every max |async_i|. It integrates the samples in lockstep, ``BLOCK``
samples per compiled call (CasADi ``map`` over the simulator's own compiled chunk of
``CHUNK`` steps, :func:`ccl_opt.integrator.chunked_stepper`), so the Python work per step
is shared by the block; no per-sample DataFrames are built.

Same physics and the same accuracy rule as :func:`ccl_opt.simulation.simulate` with
``cable_law="linear"`` and ``stop="latch1"`` (Eq. 21 with Eqs. 26-29, friction and the
RHDA included), with two differences that are stated, not hidden:

* **Step.** The accuracy-driven step is chosen per block instead of per sample: the
  trial step is simulate's first trial step for the stiffest sample of the block (the
  fastest linearized mode), the block is run at h and at 2h, and each sample's
  Richardson estimate err(h) = d / (2^q - 1) (d the largest relative change of its
  quantities, q = 4 as in simulate) must be <= ``rtol``; samples that miss it are run
  again at a smaller step (the same factor rule as simulate, applied to the worst of
  them) until each has. So every sample's quantities are within rtol of the converged
  values, the same guarantee as simulate's default, with a step that may differ from the
  one simulate would pick (simulate also checks the energy drift; the batch does not).
* **What it does not model** it does not guess: a sample in which a hinge other than
  hinge 1 reaches its latch stop or perfect lock before hinge 1 latches (a contact
  transition or a lock impact; also inside hinge 1's latch step), a
  non-finite state, no latch by ``t_max_s`` or no step meeting rtol is returned with
  ``exact_needed`` set, and the caller runs it through :func:`simulate`
  (:func:`ccl_opt.sizing.tolerances.monte_carlo` does).

The latch time is located by the cubic Hermite of theta_1 in its step and corrected by
one Newton step with the run's own integrator; peaks are refined on every step by the
cubic Hermite interpolant of dF_i and async_i with their exact rates at the nodes (the
extrema inside each step, :func:`ccl_opt.integrator.hermite_extrema` in vector form).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from ccl_opt.array import DEG, Array
from ccl_opt.compile import FastCall, compiled, compiled_bundle
from ccl_opt.integrator import chunked_stepper, hermite_crossing, hermite_step_max
from ccl_opt.model import build_model

#: samples per compiled call (the last block is padded with copies of its last sample)
BLOCK = 32
#: steps per compiled call
CHUNK = 32
#: Richardson order of the quantities (the cubic Hermite peak refinement), as simulate
PEAK_ORDER = 4
#: step refinements before a sample is handed to simulate
MAX_REFINEMENTS = 8


@dataclass
class BatchResult:
    """Per sample (arrays of length B): ``t_deploy_s``, ``latched``, ``max_abs_dF_N``
    and ``max_abs_async_deg`` (B, m), ``dt_s`` (the step of the returned run),
    ``est_rel_error`` (its Richardson estimate), ``steps`` and ``exact_needed`` (True:
    not decided here, see the module docstring) with ``reason``."""

    t_deploy_s: np.ndarray
    latched: np.ndarray
    max_abs_dF_N: np.ndarray
    max_abs_async_deg: np.ndarray
    dt_s: np.ndarray
    est_rel_error: np.ndarray
    steps: np.ndarray
    exact_needed: np.ndarray
    reason: list


@lru_cache(maxsize=None)
def _block_steppers(n: int, scheme: str) -> tuple[FastCall, FastCall]:
    """CHUNK steps of BLOCK samples: (x0 (2n, B), p (np, B), h) -> X (2n, CHUNK B); and one
    step of its own length per sample: (x (2n, B), p (np, B), h (1, B)) -> x+. One library
    (they share the step Function's C, :func:`ccl_opt.compile.compiled_bundle`)."""
    chunk = chunked_stepper(n, scheme, CHUNK, False, "linear").chunk
    one = chunked_stepper(n, scheme, 1, False, "linear").chunk
    fs = compiled_bundle([chunk.map(f"block_chunk_{scheme}_n{n}_K{CHUNK}_B{BLOCK}", "serial", BLOCK, [2], []),
                          one.map(f"block_one_{scheme}_n{n}_B{BLOCK}", "serial", BLOCK, [], [])],
                         f"block_steps_{scheme}_n{n}_K{CHUNK}_B{BLOCK}")
    return FastCall(fs[0]), FastCall(fs[1])


@lru_cache(maxsize=None)
def _node_outputs(n: int, width: int) -> FastCall:
    """(x (2n, W), p (np, W)) -> dF, dF_dot, async, async_dot (each (m, W)): Eq. 29 and
    its rate along the motion (the rate of the damping part needs the accelerations)."""
    model = build_model(n, "linear")
    x = ca.SX.sym("x", 2 * n)
    p = ca.SX.sym("p", model.layout.size)
    dF, _, asyn = model.ccl(x[:n], x[n:], p)
    xdot = model.rhs(x, p)
    f = ca.Function("batch_outputs", [x, p], [dF, ca.jtimes(dF, x, xdot), asyn, ca.jtimes(asyn, x, xdot)])
    return FastCall(compiled(f.map(f"batch_outputs_n{n}_W{width}", "serial", width, [], [])))


def _run_block(n: int, scheme: str, P: np.ndarray, x0: np.ndarray, stops: np.ndarray, h: float,
               t_max_s: float) -> dict:
    """Integrate one block (BLOCK columns) at step h to each sample's latch; returns the
    quantities per column and the flags."""
    m = n - 1
    chunk, one = _block_steppers(n, scheme)
    outs_nodes = _node_outputs(n, CHUNK * BLOCK)
    outs_one = _node_outputs(n, BLOCK)
    B = BLOCK
    s0 = np.sign(x0[0])
    sg = np.sign(x0[:n])  # stowed side of every hinge
    x = x0.copy()
    o = outs_one(x, P)
    prev = {"x": x.copy(), "dF": o[0].T, "dFd": o[1].T, "as": o[2].T, "asd": o[3].T}
    peak_dF, peak_as = np.abs(prev["dF"]), np.abs(prev["as"])
    done = np.zeros(B, bool)
    bad = np.zeros(B, bool)
    contact = np.zeros(B, bool)
    t_lat = np.full(B, np.nan)
    t = 0.0
    steps = 0
    PK = np.repeat(P, CHUNK, axis=1)  # column j*CHUNK + k: sample j, step k
    while not done.all() and t < t_max_s:
        X = chunk(x, P, h)[0].T.reshape(2 * n, B, CHUNK)  # (2n, B, K)
        steps += CHUNK
        fin = np.isfinite(X).all(axis=(0, 2))
        bad |= ~fin & ~done
        X = np.where(fin[None, :, None], X, x[:, :, None])
        o = outs_nodes(X.reshape(2 * n, B * CHUNK), PK)
        dF, dFd, asy, asd = (v.T.reshape(m, B, CHUNK) for v in o)
        # nodes 0..K: node 0 is the previous end
        th1 = np.concatenate([prev["x"][0][:, None], X[0]], axis=1) * s0[:, None]  # (B, K+1)
        cross = (th1[:, 1:] <= 0) & ~done[:, None]
        any_c = cross.any(axis=1)
        first = np.where(any_c, np.argmax(cross, axis=1), CHUNK)  # step index of the crossing
        # hinges with a stop that reach theta_i = 0 before hinge 1 latches: not modelled here
        pen = (X[1:n] * sg[1:n, :, None] <= 0) & stops[1:, :, None]
        kk = np.arange(CHUNK)[None, None, :]
        contact |= (pen & (kk < first[None, :, None])).any(axis=(0, 2)) & ~done
        # per-step peak over the steps before the crossing step
        Y0 = lambda a, p_: np.concatenate([p_[:, :, None], a[:, :, :-1]], axis=2)  # noqa: E731
        valid = (kk[0] < first[:, None])[None]  # (1, B, K): step k ends before the crossing step
        ok = np.broadcast_to(valid & ~done[None, :, None], (m, B, CHUNK))
        for key_y, key_d, arr, arrd, store in (("dF", "dFd", dF, dFd, "dF"), ("as", "asd", asy, asd, "as")):
            y0, d0 = Y0(arr, prev[key_y]), Y0(arrd, prev[key_d])
            cur = peak_dF if store == "dF" else peak_as
            node = np.maximum(np.abs(y0), np.abs(arr))
            vals = np.where(ok, node, 0.0)
            # the Hermite interior only where its rigorous bound can beat the running peak
            # (|p| <= max|y| + (4/27) h (|y'0| + |y'1|), see integrator.hermite_peak)
            cand = np.nonzero(ok & (node + (4.0 / 27.0) * h * (np.abs(d0) + np.abs(arrd)) > cur[:, :, None]))
            if cand[0].size:
                vals[cand] = np.maximum(vals[cand], hermite_step_max(h, y0[cand], arr[cand], d0[cand], arrd[cand])[0])
            v = vals.max(axis=2)
            if store == "dF":
                peak_dF = np.maximum(peak_dF, v)
            else:
                peak_as = np.maximum(peak_as, v)
        # the latch step of the samples that cross here
        idx = np.nonzero(any_c)[0]
        if idx.size:
            XX = np.concatenate([prev["x"][:, :, None], X], axis=2)
            xa = XX[:, np.arange(B), first]  # state at the crossing step's start (cols of non-crossing: ignored)
            xb = XX[:, np.arange(B), np.minimum(first + 1, CHUNK)]
            tau = np.zeros(B)
            for j in idx:
                ga, gb = s0[j] * xa[0, j], s0[j] * xb[0, j]
                da, db = s0[j] * xa[n, j], s0[j] * xb[n, j]
                tau[j] = hermite_crossing(0.0, h, ga, gb, da, db)
            hh = np.where(any_c, tau, h)
            xl = one(xa, P, hh[None, :])[0].T
            # one Newton correction of tau on theta_1 with the integrator itself
            g = s0 * xl[0]
            dg = s0 * xl[n]
            with np.errstate(divide="ignore", invalid="ignore"):
                tau2 = np.clip(hh - np.where(dg != 0, g / dg, 0.0), 0.0, h)
            xl = one(xa, P, tau2[None, :])[0].T
            # a stop or lock reached inside the latch step, before hinge 1: handed back as well
            contact |= ((xl[1:n] * sg[1:n] <= 0) & stops[1:]).any(axis=0) & any_c & ~done
            ol = outs_one(xl, P)
            ya = {"dF": dF, "dFd": dFd, "as": asy, "asd": asd}
            for key_y, key_d, oi, oid in (("dF", "dFd", 0, 1), ("as", "asd", 2, 3)):
                arrY = np.concatenate([prev[key_y][:, :, None], ya[key_y]], axis=2)
                arrD = np.concatenate([prev[key_d][:, :, None], ya[key_d]], axis=2)
                y0 = arrY[:, np.arange(B), first.clip(0, CHUNK)]
                d0 = arrD[:, np.arange(B), first.clip(0, CHUNK)]
                v = hermite_step_max(tau2[None, :], y0, ol[oi].T, d0, ol[oid].T)[0]
                v = np.where(any_c[None, :] & ~done[None, :], v, 0.0)
                if key_y == "dF":
                    peak_dF = np.maximum(peak_dF, v)
                else:
                    peak_as = np.maximum(peak_as, v)
            newly = any_c & ~done
            t_lat[newly] = t + h * first[newly] + tau2[newly]
            done |= any_c
        x = X[:, :, -1].copy()
        prev = {"x": x.copy(), "dF": dF[:, :, -1], "dFd": dFd[:, :, -1], "as": asy[:, :, -1], "asd": asd[:, :, -1]}
        t += CHUNK * h
        done |= bad | contact
    return {"t": t_lat, "dF": peak_dF, "as": peak_as, "latched": done & ~bad & ~contact & np.isfinite(t_lat),
            "bad": bad, "contact": contact, "steps": steps}


def _trial_step(arrays: list[Array], scheme: str, rtol: float) -> np.ndarray:
    from ccl_opt.simulation import _fastest_modes_rad_s, trial_step

    return trial_step(_fastest_modes_rad_s(arrays), scheme, rtol)


def _run_all(n, scheme, P, X0, stops, h, t_max_s):
    B = P.shape[1]
    res = {k: [] for k in ("t", "dF", "as", "latched", "bad", "contact")}
    steps = []
    for a in range(0, B, BLOCK):
        cols = np.arange(a, min(a + BLOCK, B))
        pad = np.r_[cols, np.full(BLOCK - cols.size, cols[-1])]
        r = _run_block(n, scheme, P[:, pad], X0[:, pad], stops[:, pad], h, t_max_s)
        for k in res:
            res[k].append(r[k][..., : cols.size])
        steps.append(np.full(cols.size, r["steps"]))
    out = {k: np.concatenate(v, axis=-1) for k, v in res.items()}
    out["steps"] = np.concatenate(steps)
    return out


def deploy_batch(arrays: list[Array], rtol: float = 1e-4, scheme: str = "rk6", t_max_s: float = 600.0) -> BatchResult:
    """Deploy every array of ``arrays`` (same n) to the latch of hinge 1 with the linear
    cable law; see the module docstring for the step rule and what is handed back."""
    if not arrays:
        raise ValueError("deploy_batch: field 'arrays' is empty; expected at least one Array")
    n = arrays[0].n
    if any(a.n != n for a in arrays):
        raise ValueError("deploy_batch: field 'arrays' mixes body counts; expected one n for all")
    if not (math.isfinite(rtol) and 0 < rtol < 1):
        raise ValueError(f"deploy_batch: field 'rtol' = {rtol!r}; expected 0 < rtol < 1")
    m = n - 1
    lay = build_model(n).layout
    P = np.column_stack([lay.pack(a) for a in arrays])
    cm = lay.slices["cmode"]
    P[cm, :] = 0.0  # no stop engaged at release (a contact is handed to simulate)
    X0 = np.vstack([np.column_stack([a.stowed_angles_rad for a in arrays]), np.zeros((n, len(arrays)))])
    # per hinge and sample: a stop or a lock, handed back when reached before hinge 1 latches
    stops = np.array([[h.has_latch for h in a.hinges] for a in arrays]).T
    B = len(arrays)
    h0 = float(np.min(_trial_step(arrays, scheme, rtol)))

    def quantities(r):
        return np.column_stack([r["t"], r["dF"].T, r["as"].T])

    out = {"t": np.full(B, np.nan), "dF": np.full((m, B), np.nan), "as": np.full((m, B), np.nan),
           "dt": np.full(B, np.nan), "est": np.full(B, np.nan), "steps": np.zeros(B, int)}
    exact = np.zeros(B, bool)
    reason = [""] * B
    todo = np.arange(B)
    h = h0
    coarse = _run_all(n, scheme, P, X0, stops, 2 * h, t_max_s)
    fine = _run_all(n, scheme, P, X0, stops, h, t_max_s)
    total_steps = coarse["steps"] + fine["steps"]
    ratio = 2.0
    for _ in range(MAX_REFINEMENTS + 1):
        ok_run = fine["latched"] & coarse["latched"]
        qf, qc = quantities(fine), quantities(coarse)
        with np.errstate(divide="ignore", invalid="ignore"):
            d = np.max(np.abs(qc - qf) / np.maximum(np.abs(qf), 1e-300), axis=1)
        est = d / (ratio**PEAK_ORDER - 1.0)
        est = np.where(ok_run, est, np.inf)
        # hand-backs: contact or non-finite in the fine run, no latch by t_max
        hand = fine["contact"] | fine["bad"] | (~fine["latched"] & ~fine["contact"] & ~fine["bad"])
        passed = ~hand & (est <= rtol)
        for loc, gi in enumerate(todo):
            if passed[loc]:
                out["t"][gi], out["dF"][:, gi], out["as"][:, gi] = fine["t"][loc], fine["dF"][:, loc], fine["as"][:, loc]
                out["dt"][gi], out["est"][gi] = h, est[loc]
            elif hand[loc]:
                exact[gi] = True
                reason[gi] = ("a hinge reached its latch stop or lock before hinge 1" if fine["contact"][loc] else
                              "non-finite state" if fine["bad"][loc] else f"no latch by t_max_s = {t_max_s:g} s")
            out["steps"][gi] += total_steps[loc]
        keep = ~passed & ~hand
        if not keep.any():
            todo = todo[:0]
            break
        if _ == MAX_REFINEMENTS:
            break
        worst = float(np.max(est[keep]))
        f = 0.9 * (rtol / worst) ** (1.0 / PEAK_ORDER) if math.isfinite(worst) and worst > 0 else 0.5
        f = min(max(f, 0.25), 0.75)
        todo = todo[keep]
        sel = np.nonzero(keep)[0]
        coarse = {k: (v[..., sel] if k != "steps" else v[sel]) for k, v in fine.items()}
        ratio = 1.0 / f
        h = h * f
        fine = _run_all(n, scheme, P[:, todo], X0[:, todo], stops[:, todo], h, t_max_s)
        total_steps = fine["steps"]
    for gi in todo:  # no step met rtol
        exact[gi] = True
        reason[gi] = f"no step met rtol = {rtol:g} after {MAX_REFINEMENTS} refinements"
    latched = np.isfinite(out["t"]) & ~exact
    return BatchResult(out["t"], latched, out["dF"].T, out["as"].T / DEG, out["dt"], out["est"], out["steps"],
                       exact, reason)
