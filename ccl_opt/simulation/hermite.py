"""Cubic Hermite helpers of the simulators: values, zero crossings and peaks of a signal
sampled at the integrator's nodes with its exact rates there.

Every engine of the package locates with these and refines its peaks with these (the
event loop, the ensemble engine, the MuJoCo peer and the benchmarks), so a crossing or a
peak is computed one way everywhere: :func:`hermite_crossing` (scalar, Newton in a
bracket) and :func:`hermite_crossing_vec` (elementwise, bisection), :func:`hermite_peak`
and :func:`hermite_peaks` (every step searched, the rigorous bound of
:func:`hermite_peak` skips the steps that cannot beat the largest node),
:func:`hermite_step_max` (the largest |value| on each of many steps).
"""

from __future__ import annotations

import math

import numpy as np


def hermite_basis(s):
    """Cubic Hermite basis (h00, h10, h01, h11) at s in [0, 1]."""
    return 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2


def hermite_value(t0, t1, y0, y1, dy0, dy1, t):
    """The cubic Hermite interpolant (values y0, y1 and slopes dy0, dy1 at t0, t1) at t.
    Works elementwise on arrays (every argument broadcasts)."""
    h = t1 - t0
    h00, h10, h01, h11 = hermite_basis((t - t0) / h)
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
        h00, h10, h01, h11 = hermite_basis(s)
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


def hermite_crossing_vec(h, y0, y1, dy0, dy1) -> np.ndarray:
    """:func:`hermite_crossing` (t0 = 0, t1 = h) elementwise, by bisection of the cubic
    (numpy's s**3 may round apart from Python's: the crossings agree with the scalar form
    to about 1e-16 of the step)."""
    h, y0, y1, dy0, dy1 = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (h, y0, y1, dy0, dy1)))

    def H(s):
        h00, h10, h01, h11 = hermite_basis(s)
        return h00 * y0 + h10 * h * dy0 + h01 * y1 + h11 * h * dy1

    a, b = np.zeros(h.shape), np.ones(h.shape)
    fa = H(a)
    act = y1 != 0.0
    for _ in range(200):
        if not act.any():
            break
        m = 0.5 * (a + b)
        fm = H(m)
        stop = act & ((fm == 0.0) | (b - a < 1e-16))
        a, b = np.where(stop, m, a), np.where(stop, m, b)
        act = act & ~stop
        same = (fm > 0) == (fa > 0)
        ua, ub = act & same, act & ~same
        a2, fa2, b2 = np.where(ua, m, a), np.where(ua, fm, fa), np.where(ub, m, b)
        # a bracket of adjacent floats no longer changes: stop there, the same result
        act = act & ~((a2 == a) & (b2 == b))
        a, fa, b = a2, fa2, b2
    return np.where(y1 == 0.0, h, 0.0 + 0.5 * (a + b) * h)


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
            h00, h10, h01, h11 = hermite_basis(s)
            out.append((s, h00 * y0 + h10 * h * dy0 + h01 * y1 + h11 * h * dy1))
    return out


def _step_best(h, y0, y1, d0, d1, score) -> tuple[np.ndarray, np.ndarray]:
    """The largest ``score`` of the cubic Hermite interpolant on steps of length h over its
    end values and its interior extrema (arrays broadcast): (value, s), s in [0, 1] the
    fraction of the step where it lies. ``score`` is abs (the largest |y|) or the identity
    (the largest y)."""
    y0, y1, d0, d1, h = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (y0, y1, d0, d1, h)))
    best = score(y0)
    s_best = np.zeros(best.shape)
    end = score(y1) > best
    best, s_best = np.where(end, score(y1), best), np.where(end, 1.0, s_best)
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
            h00, h10, h01, h11 = hermite_basis(s)
            v = score(h00 * y0 + h10 * h * d0 + h01 * y1 + h11 * h * d1)
            up = ok & (v > best)
            best, s_best = np.where(up, v, best), np.where(up, s, s_best)
    return best, s_best


def hermite_step_max(h, y0, y1, d0, d1) -> tuple[np.ndarray, np.ndarray]:
    """Largest |cubic Hermite interpolant| on steps of length h (values y0, y1 and
    rates d0, d1 at the ends; arrays broadcast): the end values and the interior extrema
    (the vector form of :func:`hermite_extrema`). Returns (value, s), s in [0, 1] the
    fraction of the step where it lies."""
    return _step_best(h, y0, y1, d0, d1, np.abs)


def hermite_step_argmax(h, y0, y1, d0, d1) -> tuple[np.ndarray, np.ndarray]:
    """:func:`hermite_step_max` of the signed interpolant (its largest value, not of
    |.|): the sizing NLP's peak rows."""
    return _step_best(h, y0, y1, d0, d1, lambda v: v)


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
