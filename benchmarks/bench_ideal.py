"""Benchmark: the ideal-synchronization curve.

Case: ``paper_array(6)``, the ideal curve (Eqs. 40-45) at 1,000 angles theta_1 from the
stowed 90 deg to 0. Timed after a first call (which builds and loads the compiled CasADi
Function; its time is reported separately), median of ``--repeats`` calls:

* ``ideal_sync_torques``  (the public API: DataFrame out) -- target < 5 ms;
* ``ideal_curve_arrays``  (numpy arrays out).

Peers in the same process, on the same equations, written here independently of
ccl_opt's CasADi model (numpy only):

* ``numpy_vectorized`` -- Eqs. 33-45 in absolute-angle coordinates alpha = d theta_1
  (d = cumsum(c), Eq. 35), vectorized over all angles with broadcasting: the strongest
  "straightforward numpy" implementation we could write in a few lines;
* ``numpy_per_angle``  -- the same formulas called once per angle in a Python loop (the
  literal "evaluate Eqs. 40-45 per angle" reading).

Two private helpers show where ccl_opt's own time goes (evidence for a proposed library
change, not a library API): ``proposed_fastcall`` calls the same compiled, mapped
``ideal_curve`` through CasADi's buffer API (``ccl_opt.compile.FastCall``, p shared, not
repeated) instead of DM in / DM out; ``proposed_compiled_map`` compiles the mapped
Function as a whole (one C loop over the angles) and calls it the same way.

The peers are checked against ccl_opt (max |dF| difference relative to max |dF|) so the
ratios compare equal work. Output: ``results/benchmarks/ideal.json`` (written atomically;
``--out`` to change the folder) and a printed table.

Run from the repository root with ccl_opt installed::

    python benchmarks/bench_ideal.py [--quick] [--out DIR] [--repeats N]
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import time
from pathlib import Path

import numpy as np

from ccl_opt.study.output.folders import write_text_atomic as _atomic_write
from ccl_opt.study.output.provenance import environment
import ccl_opt
from ccl_opt.array import DEG, Array
from ccl_opt.compile import FastCall, compiled, is_compiled
from ccl_opt.ideal import build_ideal, ideal_curve_arrays, ideal_sync_torques
from ccl_opt.model import build_model

N_BODIES = 6
N_ANGLES = 1000
TARGET_MS = 5.0
DEFAULT_OUT = Path(__file__).resolve().parents[1] / "results" / "benchmarks"


# -- an independent numpy implementation of the ideal curve --------------------------------
class NumpyIdeal:
    """Eqs. 33-45 in numpy. Constants of the array are prepared once (like a compiled
    Function's parameters); ``curve(theta1)`` does the per-angle work.

    Along the ideal motion theta = c theta_1 (Eq. 31) and the absolute angles are
    alpha = S theta = d theta_1 (S lower-triangular ones, d = cumsum(c), Eq. 35). With
    A_jk = sum_{i >= max(j,k)} m_i g_ij g_ik (g of Eq. 12) the kinetic energy of the chain
    is 1/2 alpha'^T M_a alpha' with M_a,jk = A_jk cos(alpha_j - alpha_k) + delta_jk J_j,
    and the joint-space terms are M = S^T M_a S and V = S^T V_a with
    V_a,j = sum_k A_jk sin(alpha_j - alpha_k) alpha'_k^2. Then J = d^T M_a d (Eq. 34),
    J' = -sum A_jk d_j d_k (d_j - d_k) sin((d_j - d_k) theta_1) (Eq. 36), Eqs. 37-41 for
    the motion and Eqs. 43-45 for the CCL torques.
    """

    def __init__(self, arr: Array):
        n = arr.n
        self.n = n
        m = np.array([b.mass_kg for b in arr.bodies])
        Jc = np.array([b.inertia_kgm2 for b in arr.bodies])
        l = np.array([b.length_m for b in arr.bodies])
        e = np.array([b.com_m for b in arr.bodies])
        g = np.array([[e[j] if j == i else (l[j] if j < i else 0.0) for j in range(n)] for i in range(n)])
        self.A = np.einsum("i,ij,ik->jk", m, g, g)  # g_ij = 0 for j > i does the i >= max(j, k)
        self.Jc = Jc
        self.c = arr.sync_ratios
        self.d = np.cumsum(self.c)
        self.D = self.d[:, None] - self.d[None, :]
        self.ks = np.array([h.stiffness_Nm_per_rad for h in arr.hinges])
        self.th0 = np.array([h.neutral_angle_rad for h in arr.hinges])
        self.tauA = arr.rhda.torque_Nm
        self.ra = np.array([cc.radius_a_m for cc in arr.ccls])
        t_stow = arr.stowed_angles_rad[0]
        self.sgn = -math.copysign(1.0, t_stow)
        self.U0 = self._U(np.array([t_stow]))[0]
        # J's constant part and the weights of its cosine / sine terms
        self.Jw = self.A * np.outer(self.d, self.d)

    def _U(self, t):
        return 0.5 * np.sum(self.ks[:, None] * (self.th0[:, None] - self.c[:, None] * t) ** 2, axis=0) - self.tauA * t

    def curve(self, theta1: np.ndarray) -> dict[str, np.ndarray]:
        t = np.atleast_1d(np.asarray(theta1, dtype=float))
        c, d = self.c, self.d
        arg = self.D[None, :, :] * t[:, None, None]  # (N, n, n): alpha_j - alpha_k
        C, Sn = np.cos(arg), np.sin(arg)
        J = np.einsum("jk,njk->n", self.Jw, C) + np.sum(self.Jc * d * d)  # Eq. 34
        dJ = -np.einsum("jk,jk,njk->n", self.Jw, self.D, Sn)  # Eq. 36
        U = self._U(t)  # Eq. 37 (+ RHDA)
        dU = -np.sum((self.ks * c)[:, None] * (self.th0[:, None] - c[:, None] * t), axis=0) - self.tauA  # Eq. 38
        E = self.U0 - U  # Eq. 39
        dth1 = self.sgn * np.sqrt(2.0 * np.maximum(E, 0.0) / J)  # Eq. 40
        ddth1 = -dJ / J**2 * E - dU / J  # Eq. 41
        # M theta'' + V in alpha coordinates, then S^T (suffix sums over the bodies)
        Ma_d = np.einsum("jk,njk,k->nj", self.A, C, d) + self.Jc * d
        Va = np.einsum("jk,njk,k->nj", self.A, Sn, d * d) * (dth1**2)[:, None]
        qa = Ma_d * ddth1[:, None] + Va
        q = np.cumsum(qa[:, ::-1], axis=1)[:, ::-1]  # (S^T qa)_j = sum_{k >= j} qa_k
        tau_s = self.ks * (self.th0 - c * t[:, None])  # Eq. 28
        tau_c = q - tau_s  # Eq. 43
        tau_c[:, 0] -= self.tauA
        n = self.n
        tcc = np.empty((t.size, n - 1))
        prev = 0.0
        for i in range(n - 1):  # Eq. 45
            prev = tau_c[:, i] + (c[i - 1] / c[i] * prev if i > 0 else 0.0)
            tcc[:, i] = prev
        dF = tcc / (2.0 * self.ra)  # Eq. 29
        return {"dtheta1": dth1, "ddtheta1": ddth1, "tau_cc": tcc.T, "dF": dF.T, "J": J}


class ProposedCall:
    """The ideal curve through the buffer API (see the module docstring). ``whole``:
    compile the mapped Function itself instead of mapping the compiled point Function."""

    def __init__(self, arr: Array, n_angles: int, whole: bool):
        fi = build_ideal(arr.n)
        if whole:
            f = compiled(fi.curve.map(f"ideal_curve_map{n_angles}", "serial", n_angles, [1], []))
        else:
            fi.curve_map(1)  # builds and caches the compiled point Function
            f = fi.curve_map_cache["compiled"].map(f"ideal_curve_pmap{n_angles}", "serial", n_angles, [1], [])
        self.f = f
        self.call = FastCall(f)
        self.names = f.name_out()
        self.p = build_model(arr.n).layout.pack(arr)

    def __call__(self, theta1_rad: np.ndarray) -> dict[str, np.ndarray]:
        out = self.call(theta1_rad[None, :], self.p)
        return {k: v.T for k, v in zip(self.names, out)}  # FastCall returns transposes


def numpy_per_angle(peer: NumpyIdeal, theta1: np.ndarray) -> dict[str, np.ndarray]:
    """The literal per-angle loop: one small numpy evaluation per angle."""
    outs = [peer.curve(np.array([t])) for t in theta1]
    return {k: np.concatenate([o[k] for o in outs], axis=-1) for k in ("dtheta1", "ddtheta1", "tau_cc", "dF", "J")}


# -- timing --------------------------------------------------------------------------------
def _time_calls(fn, repeats: int) -> list[float]:
    """Wall times (s) of ``repeats`` calls of ``fn`` (the caller has already warmed it up)."""
    out = []
    gc.collect()
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def _stats(ts: list[float]) -> dict:
    a = np.asarray(ts) * 1e3
    return {"median_ms": float(np.median(a)), "min_ms": float(a.min()), "p90_ms": float(np.percentile(a, 90)),
            "repeats": int(a.size)}




# -- main ----------------------------------------------------------------------------------
def run(n_angles: int = N_ANGLES, repeats: int = 50, loop_repeats: int = 10) -> dict:
    arr = ccl_opt.paper_array(N_BODIES)
    th_deg = np.linspace(arr.stowed_angles_rad[0] / DEG, 0.0, n_angles)
    th_rad = th_deg * DEG

    # first calls (build, code generation, compile or load from the on-disk cache)
    t0 = time.perf_counter()
    build_ideal(N_BODIES)
    t_build = time.perf_counter() - t0
    t0 = time.perf_counter()
    df = ideal_sync_torques(arr, th_deg)
    t_first = time.perf_counter() - t0

    res = ideal_curve_arrays(arr, th_rad)
    peer = NumpyIdeal(arr)
    ref = peer.curve(th_rad)
    loop = numpy_per_angle(peer, th_rad)
    scale = float(np.max(np.abs(res["dF"])))
    check = {
        "max_abs_dF_N": scale,
        "numpy_vs_ccl_opt_max_rel_dF": float(np.max(np.abs(ref["dF"] - res["dF"])) / scale),
        "numpy_vs_ccl_opt_max_rel_dtheta1": float(
            np.max(np.abs(ref["dtheta1"] - res["dtheta1"][0])) / np.max(np.abs(res["dtheta1"]))),
        "per_angle_vs_vectorized_max_rel_dF": float(np.max(np.abs(loop["dF"] - ref["dF"])) / scale),
        "dataframe_vs_arrays_max_abs_dF": float(max(
            np.max(np.abs(df[f"dF_ccl{i + 1}_N"].to_numpy() - res["dF"][i])) for i in range(N_BODIES - 1))),
    }
    if not check["numpy_vs_ccl_opt_max_rel_dF"] < 1e-9:
        raise RuntimeError(f"the numpy peer disagrees with ccl_opt: {check}")
    compile_s = {}
    proposed = {}
    for name, whole in (("proposed_fastcall", False), ("proposed_compiled_map", True)):
        t0 = time.perf_counter()
        proposed[name] = ProposedCall(arr, n_angles, whole)
        compile_s[name] = time.perf_counter() - t0
        out = proposed[name](th_rad)
        check[f"{name}_vs_ccl_opt_max_abs_dF"] = float(np.max(np.abs(out["dF"] - res["dF"])))
        check[f"{name}_is_compiled"] = bool(is_compiled(proposed[name].f) or not whole)

    # warm-up, then interleaved repeats (load on the 2-core machine drifts; interleaving
    # spreads it over all contenders alike)
    calls = {
        "ideal_sync_torques": lambda: ideal_sync_torques(arr, th_deg),
        "ideal_curve_arrays": lambda: ideal_curve_arrays(arr, th_rad),
        "numpy_vectorized": lambda: peer.curve(th_rad),
        "proposed_fastcall": lambda: proposed["proposed_fastcall"](th_rad),
        "proposed_compiled_map": lambda: proposed["proposed_compiled_map"](th_rad),
    }
    for f in calls.values():
        for _ in range(3):
            f()
    times = {k: [] for k in calls}
    for _ in range(repeats):
        for k, f in calls.items():
            times[k] += _time_calls(f, 1)
    numpy_per_angle(peer, th_rad)
    times["numpy_per_angle"] = _time_calls(lambda: numpy_per_angle(peer, th_rad), loop_repeats)
    stats = {k: _stats(v) for k, v in times.items()}
    own = stats["ideal_sync_torques"]["median_ms"]
    for k, s in stats.items():
        s["ratio_vs_ideal_sync_torques"] = s["median_ms"] / own
        s["us_per_angle"] = s["median_ms"] * 1e3 / n_angles
    return {
        "benchmark": "ideal_curve",
        "case": {"array": f"paper_array({N_BODIES})", "n_angles": n_angles,
                 "theta1_deg": [float(th_deg[0]), float(th_deg[-1])]},
        "target_ms": TARGET_MS,
        "target_met": bool(own < TARGET_MS),
        "first_call": {"build_ideal_s": t_build, "first_ideal_sync_torques_s": t_first,
                       "proposed_setup_s": compile_s,
                       "note": "first_ideal_sync_torques_s (after build_ideal) includes code generation and "
                               "compiling or loading the C library from the on-disk cache"},
        "timings": stats,
        "checks": check,
        "peer_notes": {
            "numpy_vectorized": "independent numpy implementation of Eqs. 33-45 (absolute-angle form), broadcast over all angles",
            "numpy_per_angle": "the same numpy formulas called once per angle in a Python loop",
            "proposed_fastcall": "private helper: ccl_opt's compiled mapped ideal_curve via the buffer API (FastCall), p shared",
            "proposed_compiled_map": "private helper: the mapped ideal_curve compiled as a whole, via FastCall",
        },
        "environment": environment(),
    }


def report(r: dict) -> str:
    lines = [
        f"Ideal curve, {r['case']['array']}, {r['case']['n_angles']} angles "
        f"({r['case']['theta1_deg'][0]:g} -> {r['case']['theta1_deg'][1]:g} deg)",
        f"first calls (excluded from the timings): build_ideal {r['first_call']['build_ideal_s'] * 1e3:.1f} ms, "
        f"then the first ideal_sync_torques (codegen + compile or load from cache) "
        f"{r['first_call']['first_ideal_sync_torques_s'] * 1e3:.1f} ms; setup of the proposed paths "
        + ", ".join(f"{k} {v * 1e3:.0f} ms" for k, v in r["first_call"]["proposed_setup_s"].items()),
        "",
        f"{'contender':<22}{'median ms':>11}{'min ms':>9}{'us/angle':>10}{'x own':>9}{'repeats':>9}",
    ]
    for k, s in r["timings"].items():
        lines.append(f"{k:<22}{s['median_ms']:>11.3f}{s['min_ms']:>9.3f}{s['us_per_angle']:>10.3f}"
                     f"{s['ratio_vs_ideal_sync_torques']:>9.2f}{s['repeats']:>9d}")
    own = r["timings"]["ideal_sync_torques"]["median_ms"]
    lines += [
        "",
        f"target: ideal_sync_torques < {r['target_ms']:g} ms -> {own:.3f} ms: "
        + ("MET" if r["target_met"] else "NOT MET"),
        f"numpy peer vs ccl_opt: max |dF| difference {r['checks']['numpy_vs_ccl_opt_max_rel_dF']:.2e} of max |dF| "
        f"({r['checks']['max_abs_dF_N']:.4g} N)",
    ]
    for k in ("numpy_vectorized", "numpy_per_angle", "proposed_fastcall", "proposed_compiled_map"):
        ratio = r["timings"][k]["median_ms"] / own
        word = "slower" if ratio >= 1 else "faster"
        lines.append(f"{k}: {ratio:.2f}x the time of ideal_sync_torques ({max(ratio, 1 / ratio):.2f}x {word})")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a few repeats, 100 angles, no output file unless --out")
    ap.add_argument("--out", type=Path, default=None, help=f"results folder (default {DEFAULT_OUT})")
    ap.add_argument("--repeats", type=int, default=None, help="timed repeats (default 50, quick 3)")
    args = ap.parse_args(argv)
    if args.quick:
        r = run(n_angles=100, repeats=args.repeats or 3, loop_repeats=1)
    else:
        r = run(repeats=args.repeats or 50)
    r["mode"] = "quick" if args.quick else "full"
    print(report(r))
    out = args.out if args.out is not None else (None if args.quick else DEFAULT_OUT)
    if out is not None:
        path = Path(out) / "ideal.json"
        _atomic_write(path, json.dumps(r, indent=2) + "\n")
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
