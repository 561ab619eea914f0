"""Benchmark: the CCL sizing call a user makes, ``size_ccl(paper_array(n), 2.5)``, against
its peers, every one at its best configuration, in one run.

Case: the paper's array ``paper_array(n)``, asynchronous-angle limit 2.5 deg, every other
option at its default (k, T0 and pulley scale free per CCL); the quality cases also with
the paper's pulleys (``pulley="fixed"``). The problem and the peers are stated in
``sizing_peers.py``.

Methods (the ``n`` of ``--n``, default 3 and 6, with free pulleys):

* **HEAD default**: ``size_ccl(paper_array(n), 2.5)`` of the ccl_opt this script imports
  (its git revision is recorded), each call in a fresh Python process: *cold* (
  ``CCL_OPT_CACHE`` a new, empty folder: every C library is generated and compiled inside
  the timed call) and *warm* (a second fresh process on the same, now filled, folder).
  Wall time of the call; the import is reported apart.
* **HEAD local**: one local solve, ``size_ccl(paper_array(n), 2.5, search="local")``
  cold (it picks its own start and records it in ``design.stats["start"]``, a DataFrame
  with columns k_N_per_m, T0_N, pulley_scale per CCL), then warm with that start given,
  ``size_ccl(..., search="local", start=<that DataFrame>)``. Where the imported ccl_opt
  has no such interface (its ``size_ccl`` rejects ``search``/``start``), the local-solve
  rows and the speed target on them are skipped with a printed note.
* **baseline revision** (``--baseline``, default 417b016): the same default call on that
  revision, checked out in a temporary ``git worktree`` beside HEAD and imported in a
  subprocess through ``PYTHONPATH`` (the child checks that ``ccl_opt`` comes from that
  checkout), cold and warm as above.
* **fair SLSQP from the same start** (``sizing_peers.ScipyProblem``, compiled rhs,
  ``solve_ivp`` DOP853, forward-difference gradients): from the start HEAD's local solve
  used (without the interface: from ``paper_design``, labelled), warm (its rhs compiled
  beforehand); its rhs's cold compile, measured in a fresh process with an empty cache, is
  reported beside and added for its cold time. A wall budget per n; a run stopped by it is
  flagged (its time, and any ratio on it, is then a lower bound).
* **fair SLSQP from a set of starts** (the global comparison): ``sizing_peers.slsqp_multistart``
  from the starts HEAD's default solved from, where its design records them in
  ``design.stats["starts"]`` (rows start, ccl, k_N_per_m, T0_N, pulley_scale), else from
  the 32 scrambled Sobol starts of ``sizing_peers.slsqp_starts`` (the same for every n);
  each run capped at 100 iterations and 120 s; the best design that verifies.
* **black-box search**: ``sizing_peers.blackbox_search`` (2,048 Sobol points, 12
  Nelder-Mead polishes, on ``simulate(..., cable_law="linear")``), in this process on a
  warm cache; the cold compile of the simulator's C libraries (fresh process, empty
  cache) is reported beside.

Quality cases (full mode): n = 3..6, free and paper pulleys: HEAD's default call (a fresh
process; the speed rows' calls where they exist) and the black-box search in this run. The
best of three per case is the smallest verified sum T0 of the project's multi-start at 256
starts at 417b016, the black-box search and the fair SLSQP from 32 starts:
``results/benchmarks/sizing_references.json`` (made by ``sizing_references.py``; the three
are deterministic, the multi-start takes up to an hour per case) together with this run's
black-box and SLSQP results where they are smaller.

Every design is verified by ``ccl_opt.sizing.verify(array, 2.5, None)`` (re-simulation
at simulate's accuracy-driven step): it verifies when every margin is >= 0 and it latched.

Targets, each printed with PASS / FAIL (or NOT MEASURED, with the reason), computed from
this run:

1. quality: HEAD's default sum T0 <= 1.005 x the best of three, verified, for every
   quality case;
2. local speed: SLSQP from the same start / HEAD's local solve >= 3, warm, n = 3 and n = 6;
3. global speed: HEAD's default cold wall at n = 6 <= the baseline revision's default cold
   wall at n = 6 (ratio baseline / HEAD >= 1), same machine, same run.

Headline ratios: peer time / HEAD time, on the call a user makes (the default), cold and
warm; compile times beside.

Outputs: ``results/benchmarks/sizing.json`` (everything) and ``sizing.csv`` (one row per n,
pulleys and method), written atomically. ``--quick`` is a smoke run (n = 2, free pulleys
only: HEAD default cold and warm, one local solve warm from the paper design's start, the
baseline revision warm on HEAD's cache, SLSQP with a 5 s budget, a 2-start SLSQP, a
64-point black-box search); it writes nothing unless ``--out`` is given.

Run from the repository root with ccl_opt importable, e.g.::

    nice -n 10 python benchmarks/bench_sizing.py [--quick] [--out DIR] [--n 3 6] [--baseline REV]
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import io
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path

MAX_ASYNC_DEG = 2.5
#: target 1: the default's sum T0 at most this times the best of three
QUALITY_FACTOR = 1.005
#: target 2: SLSQP from the same start / one local solve, warm, at these n
TARGET_LOCAL_RATIO = 3.0
LOCAL_TARGET_NS = (3, 6)
#: target 3: the baseline revision's default cold / HEAD's default cold at this n, at least 1
TARGET_GLOBAL_RATIO = 1.0
GLOBAL_TARGET_N = 6
BASELINE_REVISION = "417b016"
QUALITY_CASES = tuple((n, p) for n in (3, 4, 5, 6) for p in ("free", "fixed"))
DEFAULT_OUT = Path(__file__).resolve().parents[1] / "results" / "benchmarks"
REFERENCES = DEFAULT_OUT / "sizing_references.json"
CHILD_MARK = "@@BENCH_SIZING_JSON@@"


@dataclass(frozen=True)
class Config:
    mode: str
    ns: tuple[int, ...]
    quality_cases: tuple[tuple[int, str], ...]
    slsqp_budget_s: dict
    slsqp_starts: int
    slsqp_start_budget_s: float
    slsqp_start_maxiter: int
    blackbox: dict
    baseline_cold: bool  # quick: the baseline revision runs warm only, on HEAD's cache
    local_start: str  # "own" (HEAD's local solve picks it, cold) or "paper" (paper_design, given)
    compile_probes: bool
    child_timeout_s: float = 3600.0


FULL = Config("full", (3, 6), QUALITY_CASES, {3: 1200.0, 6: 600.0, "other": 600.0}, 32, 120.0, 100,
              dict(points=2048, polish=12), True, "own", True)
QUICK = Config("quick", (2,), (), {"other": 5.0}, 2, 2.0, 100, dict(points=64, polish=2), False, "paper", True,
               child_timeout_s=300.0)


def _sibling(name: str):
    """A module of this folder, loaded from its file (the folder is not a package)."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, Path(__file__).with_name(name + ".py"))
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    try:
        spec.loader.exec_module(mod)
    except BaseException:
        sys.modules.pop(name, None)
        raise
    return mod


# -- the child process: one size_ccl call ---------------------------------------------------------------
def child_main(spec: dict) -> int:
    """Run one ``size_ccl`` call described by ``spec`` (n, pulley, call = "default" or
    "local", start rows or None) and print its figures as JSON after CHILD_MARK."""
    t0 = time.perf_counter()
    import ccl_opt
    from ccl_opt.array import paper_array
    from ccl_opt.sizing import size_ccl

    t1 = time.perf_counter()
    kw = {"pulley": "fixed"} if spec["pulley"] == "fixed" else {}
    if spec["call"] == "local":
        kw["search"] = "local"
        if spec.get("start") is not None:
            import pandas as pd

            kw["start"] = pd.DataFrame(spec["start"])
    out = {"import_s": t1 - t0, "ccl_opt_file": ccl_opt.__file__, "cache_dir": os.environ.get("CCL_OPT_CACHE")}
    try:
        d = size_ccl(paper_array(spec["n"]), MAX_ASYNC_DEG, **kw)
    except (TypeError, ValueError) as exc:
        if spec["call"] == "local" and ("search" in str(exc) or "start" in str(exc)):
            out["unsupported"] = f"{type(exc).__name__}: {exc}"
            print(CHILD_MARK + json.dumps(_sibling("sizing_peers").plain(out)))
            return 0
        raise
    t2 = time.perf_counter()
    stats = dict(d.stats)
    start = stats.pop("start", None)
    out.update({
        "wall_s": t2 - t1, "status": d.status, "success": bool(d.success),
        "sum_T0_N": float(d.table.T0_N.sum()),
        "stats": {k: v for k, v in stats.items() if not k.startswith("_")},
        "start_used": start,
        "table": d.table, "own_verification": d.verification,
        "local_optima": getattr(d, "local_optima", None),
    })
    print(CHILD_MARK + json.dumps(_sibling("sizing_peers").plain(out)))
    return 0


def run_child(spec: dict, cache: str, timeout: float, code_root: Path) -> dict:
    """One size_ccl call in a fresh process importing ccl_opt from ``code_root``, on the
    compile cache ``cache``; the figures it printed plus the process wall time."""
    env = dict(os.environ, CCL_OPT_CACHE=str(cache), PYTHONPATH=str(code_root))
    env.pop("CCL_OPT_NO_COMPILE", None)
    was_empty = not any(Path(cache).glob("*.so"))
    t0 = time.perf_counter()
    try:
        p = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", json.dumps(spec)],
                           env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout:g} s", "process_wall_s": time.perf_counter() - t0}
    wall = time.perf_counter() - t0
    line = next((ln for ln in p.stdout.splitlines() if ln.startswith(CHILD_MARK)), None)
    if p.returncode != 0 or line is None:
        return {"error": f"exit {p.returncode}: {p.stderr[-800:]}", "process_wall_s": wall}
    r = json.loads(line[len(CHILD_MARK):])
    r["process_wall_s"] = wall
    r["cache_was_empty"] = was_empty
    r["cache_files"] = len(list(Path(cache).glob("*.so")))
    if Path(r["ccl_opt_file"]).resolve().parents[1] != Path(code_root).resolve():
        return {"error": f"the child imported ccl_opt from {r['ccl_opt_file']}, not from {code_root}",
                "process_wall_s": wall}
    return r


def _fresh_process_probe(code: str, code_root: Path, timeout: float = 600.0) -> dict:
    """Run ``code`` (it prints seconds) in a fresh process with an empty compile cache."""
    with tempfile.TemporaryDirectory(prefix="ccl_opt_cache_") as cache:
        env = dict(os.environ, CCL_OPT_CACHE=cache, PYTHONPATH=str(code_root))
        env.pop("CCL_OPT_NO_COMPILE", None)
        try:
            p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=timeout)
            return {"values": [float(v) if v not in ("True", "False") else v == "True" for v in p.stdout.split()]}
        except (subprocess.SubprocessError, ValueError, OSError) as exc:
            return {"error": str(exc)[:300]}


def rhs_cold_compile(n: int, code_root: Path) -> dict:
    """The SLSQP peer's compile cost: build_model(n) and compiled(rhs), fresh process, empty cache."""
    code = ("import time; t0 = time.perf_counter(); from ccl_opt.model import build_model; "
            "from ccl_opt.compile import compiled, is_compiled; t1 = time.perf_counter(); "
            f"m = build_model({n}); t2 = time.perf_counter(); f = compiled(m.rhs); t3 = time.perf_counter(); "
            "print(t1 - t0, t2 - t1, t3 - t2, is_compiled(f))")
    r = _fresh_process_probe(code, code_root)
    if "error" in r or len(r["values"]) != 4:
        return {"seconds": None, "error": r.get("error", "unexpected output")}
    imp, build, comp, ok = r["values"]
    return {"seconds": build + comp, "build_model_s": build, "compile_s": comp, "import_s": imp, "compiled": ok,
            "what": "fresh process, empty cache: build_model(n) + C generation and compilation of its rhs"}


def simulate_cold_compile(n: int, code_root: Path) -> dict:
    """The black-box peer's compile cost: prebuild_simulate of its simulate call, fresh process, empty cache."""
    code = ("import time; t0 = time.perf_counter(); from ccl_opt.array import paper_array; "
            "from ccl_opt.simulation import prebuild_simulate; t1 = time.perf_counter(); "
            f"prebuild_simulate(paper_array({n}), cable_law='linear'); t2 = time.perf_counter(); print(t1 - t0, t2 - t1)")
    r = _fresh_process_probe(code, code_root)
    if "error" in r or len(r["values"]) != 2:
        return {"seconds": None, "error": r.get("error", "unexpected output")}
    imp, comp = r["values"]
    return {"seconds": comp, "import_s": imp,
            "what": "fresh process, empty cache: prebuild_simulate(paper_array(n), cable_law='linear')"}


# -- the baseline revision -------------------------------------------------------------------------------------
@contextmanager
def revision_checkout(rev: str):
    """A temporary ``git worktree`` of ``rev`` beside HEAD: yields (its folder, the full
    commit hash), or (None, the reason) when it cannot be made; removed afterwards."""
    import ccl_opt

    here = Path(ccl_opt.__file__).resolve().parents[1]
    tmp = Path(tempfile.mkdtemp(prefix="ccl_opt_baseline_"))
    path = tmp / "src"
    made = False
    try:
        top = subprocess.run(["git", "-C", str(here), "rev-parse", "--show-toplevel"], capture_output=True, text=True)
        sha = subprocess.run(["git", "-C", str(here), "rev-parse", "--verify", rev + "^{commit}"], capture_output=True,
                             text=True)
        if top.returncode != 0 or sha.returncode != 0:
            why = " ".join((top.stderr + " " + sha.stderr).split())[:200]
            yield None, f"no git checkout with revision {rev!r} at {here}: {why}"
            return
        p = subprocess.run(["git", "-C", top.stdout.strip(), "worktree", "add", "--detach", str(path), sha.stdout.strip()],
                           capture_output=True, text=True)
        if p.returncode != 0:
            yield None, f"git worktree add failed: {' '.join(p.stderr.split())[:200]}"
            return
        made = True
        yield path, sha.stdout.strip()
    finally:
        if made:
            subprocess.run(["git", "-C", str(here), "worktree", "remove", "--force", str(path)], capture_output=True)
        shutil.rmtree(tmp, ignore_errors=True)


# -- helpers ------------------------------------------------------------------------------------------------------
def _ratio(num, den):
    return num / den if (num is not None and den) else None


def _verify_rows(rows: list[dict], n: int) -> dict:
    from ccl_opt.array import paper_array

    peers = _sibling("sizing_peers")
    return peers.verification(peers.array_of(paper_array(n), rows), MAX_ASYNC_DEG)


def _call_summary(r: dict, n: int) -> dict:
    """A size_ccl child's result with its design verified here."""
    if "error" in r or "unsupported" in r:
        return r
    r = dict(r)
    r["verify_default_step"] = _verify_rows(r["table"], n)
    r["verifies"] = bool(r["success"] and r["verify_default_step"]["ok"])
    return r


def start_rows(start) -> list[dict] | None:
    """The start a local solve used (``design.stats["start"]``) as rows k_N_per_m, T0_N, pulley_scale."""
    if not start:
        return None
    return [{"k_N_per_m": float(r["k_N_per_m"]), "T0_N": float(r["T0_N"]), "pulley_scale": float(r["pulley_scale"])}
            for r in start]


def paper_start_rows(n: int) -> list[dict]:
    """The paper design's start (Eq. 50 k clipped to the bounds, T0 of paper_design, s = 1)."""
    import numpy as np

    from ccl_opt.array import paper_array
    from ccl_opt.sizing import SizingOptions, paper_design

    ws = paper_design(paper_array(n), MAX_ASYNC_DEG)
    k = np.clip(ws.k_N_per_m.values, *SizingOptions().stiffness_bounds_N_per_m)
    return [{"k_N_per_m": float(a), "T0_N": float(b), "pulley_scale": 1.0} for a, b in zip(k, ws.T0_N.values)]


# -- one speed case (n, free pulleys) ---------------------------------------------------------------------------
def run_speed_case(n: int, cfg: Config, head_root: Path, baseline, caches: dict, log=print) -> dict:
    from ccl_opt.array import paper_array
    from ccl_opt.study.output.provenance import loadavg

    peers = _sibling("sizing_peers")
    case = {"n": n, "pulley": "free", "array": f"paper_array({n})", "loadavg_start": loadavg()}
    base = paper_array(n)
    # HEAD's default, cold then warm
    cache = caches.setdefault(("head", n), tempfile.mkdtemp(prefix="ccl_opt_cache_"))
    log(f"n = {n}: HEAD size_ccl default, cold (empty cache) ...")
    cold = _call_summary(run_child(dict(n=n, pulley="free", call="default"), cache, cfg.child_timeout_s, head_root), n)
    log(f"  {_fmt_call(cold)}")
    log(f"n = {n}: HEAD size_ccl default, warm ...")
    warm = _call_summary(run_child(dict(n=n, pulley="free", call="default"), cache, cfg.child_timeout_s, head_root), n)
    log(f"  {_fmt_call(warm)}")
    case["head_default"] = {"cold": cold, "warm": warm}
    # HEAD's local solve
    loc = {}
    if cfg.local_start == "own":
        log(f"n = {n}: HEAD local solve (search='local'), cold, its own start ...")
        lcache = caches.setdefault(("head_local", n), tempfile.mkdtemp(prefix="ccl_opt_cache_"))
        lc = _call_summary(run_child(dict(n=n, pulley="free", call="local"), lcache, cfg.child_timeout_s, head_root), n)
        log(f"  {_fmt_call(lc)}")
        loc["cold"] = lc
        start = start_rows(lc.get("start_used")) if "unsupported" not in lc and "error" not in lc else None
        start_label = "the start HEAD's local solve picked (design.stats['start'] of its cold call)"
    else:
        start = paper_start_rows(n)
        start_label = "paper_design (Eq. 50 k clipped to the bounds, its T0, s = 1), given to both"
    if "unsupported" in loc.get("cold", {}):
        loc["note"] = f"HEAD's size_ccl has no search='local' / start= interface ({loc['cold']['unsupported']}): skipped"
    elif start is None and cfg.local_start == "own":
        loc["note"] = ("HEAD's local solve " + (f"failed ({loc['cold']['error'][:200]})" if "error" in loc["cold"] else
                                                "recorded no design.stats['start']")
                       + ": the warm call with a given start is skipped")
    else:
        log(f"n = {n}: HEAD local solve (search='local', start given), warm ...")
        lw = _call_summary(run_child(dict(n=n, pulley="free", call="local", start=start),
                                     caches.get(("head", n)), cfg.child_timeout_s, head_root), n)
        log(f"  {_fmt_call(lw)}")
        loc["warm"] = lw
        if "unsupported" in lw:
            loc["note"] = f"HEAD's size_ccl has no search='local' / start= interface ({lw['unsupported']}): skipped"
        elif "error" not in lw:
            used = start_rows(lw.get("start_used"))
            loc["start_recorded_equals_given"] = (None if used is None else bool(all(
                math.isclose(a[k], b[k], rel_tol=1e-9, abs_tol=1e-12) for a, b in zip(used, start) for k in a)))
    if "note" in loc:
        log(f"  NOTE: {loc['note']}")
    loc["start"], loc["start_label"] = start, start_label
    case["head_local"] = loc
    # the baseline revision's default
    bl = {"revision": baseline[1] if baseline[0] is not None else None}
    if baseline[0] is None:
        bl["note"] = f"baseline revision not available: {baseline[1]}"
        log(f"  NOTE: {bl['note']}")
    else:
        if cfg.baseline_cold:
            bcache = caches.setdefault(("baseline", n), tempfile.mkdtemp(prefix="ccl_opt_cache_"))
            log(f"n = {n}: baseline {baseline[1][:10]} size_ccl default, cold ...")
            bl["cold"] = _call_summary(run_child(dict(n=n, pulley="free", call="default"), bcache, cfg.child_timeout_s,
                                                 baseline[0]), n)
            log(f"  {_fmt_call(bl['cold'])}")
        else:
            bcache = caches[("head", n)]
            bl["note"] = "quick mode: warm only, on HEAD's compile cache (no cold run)"
        log(f"n = {n}: baseline {baseline[1][:10]} size_ccl default, warm ...")
        bl["warm"] = _call_summary(run_child(dict(n=n, pulley="free", call="default"), bcache, cfg.child_timeout_s,
                                             baseline[0]), n)
        log(f"  {_fmt_call(bl['warm'])}")
    case["baseline_default"] = bl
    # the fair SLSQP from the same start
    if cfg.compile_probes:
        log(f"n = {n}: SLSQP's rhs and the black-box's simulate, cold compiles (fresh processes, empty caches) ...")
        rcc, scc = rhs_cold_compile(n, head_root), simulate_cold_compile(n, head_root)
    else:
        rcc = scc = {"seconds": None, "note": "not measured"}
    prob = peers.ScipyProblem(base, MAX_ASYNC_DEG)
    if start is not None:
        x0 = prob.x_from([r["k_N_per_m"] for r in start], [r["T0_N"] for r in start], [r["pulley_scale"] for r in start])
        sl_label = start_label
    else:
        x0 = prob.x_paper
        sl_label = "paper_design (no ccl_opt local solve to share a start with)"
    prob.x0 = x0
    budget = cfg.slsqp_budget_s.get(n, cfg.slsqp_budget_s["other"])
    log(f"n = {n}: fair SLSQP from the same start, budget {budget:g} s ...")
    sl = peers.run_slsqp(prob, budget, log=None)
    xs = sl.pop("x")
    sl.pop("history")
    sl.update(start=sl_label, x0=x0, sum_T0_N=prob.sum_T0_N(xs), objective=prob.objective(xs),
              min_constraint=float(min(prob.constraints(xs))), table=peers.design_rows(prob.design(xs), base),
              rhs_is_compiled=prob.rhs_compiled, rhs_cold_compile=rcc, k_ref_N_per_m=prob.k_ref, T_ref_N=prob.T_ref,
              wall_cold_s=sl["wall_s"] + (rcc["seconds"] or 0.0) if rcc.get("seconds") is not None else None)
    sl["verify_default_step"] = peers.verification(prob.design(xs), MAX_ASYNC_DEG)
    sl["verifies"] = sl["verify_default_step"]["ok"]
    log(f"  {sl['wall_s']:.2f} s, {sl['iterations']} iterations, sum T0 {sl['sum_T0_N']:.4f} N, "
        f"{'converged' if sl['converged'] else sl['message']}")
    case["slsqp_local"] = sl
    # the fair SLSQP from a set of starts: those HEAD's global search solved from, if it records them
    prob2 = peers.ScipyProblem(base, MAX_ASYNC_DEG)
    head_starts = global_starts(warm if "error" not in warm else cold)
    if head_starts is not None:
        X0 = [prob2.x_from([r["k_N_per_m"] for r in st], [r["T0_N"] for r in st], [r["pulley_scale"] for r in st])
              for st in head_starts]
        ms_label = "the starts HEAD's default solved from (design.stats['starts'])"
    else:
        X0 = None
        ms_label = (f"{cfg.slsqp_starts} scrambled Sobol starts (sizing_peers.slsqp_starts; HEAD's default records "
                    "no design.stats['starts'])")
    log(f"n = {n}: fair SLSQP from a set of starts: {ms_label} ...")
    ms = peers.slsqp_multistart(prob2, cfg.slsqp_starts, cfg.slsqp_start_budget_s, cfg.slsqp_start_maxiter, log=None,
                                starts=X0)
    ms["starts_from"] = ms_label
    ms["verifies"] = bool(ms.get("verification", {}).get("ok"))
    ms["rhs_cold_compile"] = rcc
    log(f"  {ms['wall_s']:.1f} s, best verified sum T0 {_f(ms.get('sum_T0_N'), '.4f')} N "
        f"({ms['feasible_runs']} of {ms['points']} runs verify)")
    case["slsqp_multistart"] = ms
    # the black-box search
    log(f"n = {n}: black-box search ({cfg.blackbox['points']} points, {cfg.blackbox['polish']} polishes) ...")
    bb = peers.blackbox_search(base, MAX_ASYNC_DEG, log=None, **cfg.blackbox)
    bb["verifies"] = bool(bb.get("verification", {}).get("ok"))
    bb["simulate_cold_compile"] = scc
    log(f"  {bb['wall_s']:.1f} s, sum T0 {_f(bb.get('sum_T0_N'), '.4f')} N")
    case["blackbox"] = bb
    case["ratios"] = speed_ratios(case)
    case["loadavg_end"] = loadavg()
    return case


def global_starts(call: dict) -> list[list[dict]] | None:
    """The starts a global search solved from, if its design records them: ``design.stats["starts"]``
    as rows with columns start, ccl, k_N_per_m, T0_N, pulley_scale (one row per start and
    CCL); a list of starts, each a list of per-CCL rows in CCL order, or None."""
    rows = (call.get("stats") or {}).get("starts") if "error" not in call else None
    if not rows or not isinstance(rows, list) or not all(
            isinstance(r, dict) and {"start", "ccl", "k_N_per_m", "T0_N", "pulley_scale"} <= set(r) for r in rows):
        return None
    by = {}
    for r in rows:
        by.setdefault(r["start"], []).append(r)
    return [sorted(v, key=lambda r: r["ccl"]) for v in by.values()]  # in the order recorded


def _wall(r: dict | None) -> float | None:
    return r.get("wall_s") if r and "error" not in r and "unsupported" not in r else None


def speed_ratios(case: dict) -> dict:
    """Peer time / HEAD time: the headline on the default call, and the local comparison."""
    hd = case["head_default"]
    hc, hw = _wall(hd.get("cold")), _wall(hd.get("warm"))
    bl = case["baseline_default"]
    sl, ms, bb = case["slsqp_local"], case["slsqp_multistart"], case["blackbox"]
    rcc = sl.get("rhs_cold_compile", {}).get("seconds")
    scc = bb.get("simulate_cold_compile", {}).get("seconds")
    lw = _wall(case["head_local"].get("warm"))
    out = {
        "definitions": {
            "cold": "peer cold time / HEAD default cold wall (fresh process, empty cache); a scipy peer's cold time is "
                    "its wall plus its cold compile",
            "warm": "peer warm time / HEAD default warm wall (fresh process, cache filled)",
            "local_warm": "SLSQP from the same start (warm) / HEAD's local solve from that start (warm)"},
        "baseline_default": {"cold": _ratio(_wall(bl.get("cold")), hc), "warm": _ratio(_wall(bl.get("warm")), hw)},
        "slsqp_multistart": {"cold": _ratio(ms["wall_s"] + rcc if rcc is not None else None, hc),
                             "warm": _ratio(ms["wall_s"], hw)},
        "blackbox": {"cold": _ratio(bb["wall_s"] + scc if scc is not None else None, hc), "warm": _ratio(bb["wall_s"], hw)},
        "slsqp_local_over_head_local_warm": _ratio(sl["wall_s"], lw),
        "slsqp_local_is_lower_bound": bool(sl["stopped_by_budget"]),
    }
    return out


# -- the quality cases ------------------------------------------------------------------------------------------------
def load_references(path: Path = REFERENCES) -> dict:
    """Per (n, pulley): the best verified sum T0 of each method in sizing_references.json."""
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return {}
    out = {}
    for case in doc.get("paper", {}).values():
        out[(case["n"], case["pulley"])] = {
            m: r["sum_T0_N"] for m, r in case.get("methods", {}).items()
            if r.get("sum_T0_N") is not None and r.get("verification", {}).get("ok")}
    return out


def run_quality(cfg: Config, head_root: Path, speed_cases: list[dict], caches: dict, refs: dict, log=print) -> list[dict]:
    from ccl_opt.array import paper_array

    peers = _sibling("sizing_peers")
    rows = []
    by_n = {c["n"]: c for c in speed_cases}
    for n, pulley in cfg.quality_cases:
        q = {"n": n, "pulley": pulley}
        sc = by_n.get(n) if pulley == "free" else None
        if sc is not None:
            call = sc["head_default"]["cold"] if "error" not in sc["head_default"]["cold"] else sc["head_default"]["warm"]
            q["head_default"] = {k: v for k, v in call.items() if k not in ("stats", "own_verification")}
            q["head_default"]["from"] = "the speed case's call"
            bb = sc["blackbox"]
        else:
            cache = caches.setdefault(("head", n), tempfile.mkdtemp(prefix="ccl_opt_cache_"))
            log(f"quality n = {n}, pulleys {pulley}: HEAD size_ccl default ...")
            call = _call_summary(run_child(dict(n=n, pulley=pulley, call="default"), cache, cfg.child_timeout_s,
                                           head_root), n)
            log(f"  {_fmt_call(call)}")
            q["head_default"] = {k: v for k, v in call.items() if k not in ("stats", "own_verification")}
            log(f"quality n = {n}, pulleys {pulley}: black-box search ...")
            bb = peers.blackbox_search(paper_array(n), MAX_ASYNC_DEG, pulley=pulley, log=None, **cfg.blackbox)
            bb["verifies"] = bool(bb.get("verification", {}).get("ok"))
            log(f"  {bb['wall_s']:.1f} s, sum T0 {_f(bb.get('sum_T0_N'), '.4f')} N")
        q["blackbox_this_run"] = {"sum_T0_N": bb.get("sum_T0_N"), "verifies": bb["verifies"], "wall_s": bb["wall_s"],
                                  "table": bb.get("table")}
        cands = {f"references:{m}": v for m, v in refs.get((n, pulley), {}).items()}
        if bb["verifies"]:
            cands["this run:blackbox"] = bb["sum_T0_N"]
        if sc is not None and sc["slsqp_multistart"]["verifies"]:
            cands["this run:slsqp_multistart"] = sc["slsqp_multistart"]["sum_T0_N"]
        q["candidates"] = cands
        q["references_complete"] = {"multistart", "blackbox", "slsqp"} <= {k.split(":")[1] for k in cands
                                                                           if k.startswith("references:")}
        hd = q["head_default"]
        q.update(quality_verdict(hd.get("sum_T0_N"), hd.get("verifies"), cands))
        rows.append(q)
    return rows


def quality_verdict(head_sum_T0_N, head_verifies, candidates: dict) -> dict:
    """The quality target of one case: the best of the candidates (source -> verified sum
    T0), the target QUALITY_FACTOR x best, and pass = HEAD's sum T0 <= target and HEAD's
    design verifies (None when there is no candidate or no HEAD design)."""
    out = {"head_sum_T0_N": head_sum_T0_N, "head_verifies": head_verifies}
    if candidates:
        best = min(candidates, key=candidates.get)
        out["best_of_three"] = {"source": best, "sum_T0_N": candidates[best]}
        out["target_sum_T0_N"] = QUALITY_FACTOR * candidates[best]
    out["ratio_head_over_best"] = _ratio(head_sum_T0_N, out.get("best_of_three", {}).get("sum_T0_N"))
    out["pass"] = (None if "target_sum_T0_N" not in out or head_sum_T0_N is None
                   else bool(head_sum_T0_N <= out["target_sum_T0_N"] and head_verifies))
    return out


# -- the targets ----------------------------------------------------------------------------------------------------------
def targets(r: dict) -> list[dict]:
    """The three targets, each with its measured values and a pass flag computed from them
    (None: not measured, with the reason)."""
    out = []
    qual = r.get("quality", [])
    if r["mode"] == "quick" or not qual:
        out.append({"name": "quality", "pass": None, "reason": "no quality cases in this run"})
    else:
        missing = [f"n={q['n']} {q['pulley']}" for q in qual if q["pass"] is None]
        incomplete = [f"n={q['n']} {q['pulley']}" for q in qual if not q["references_complete"]]
        out.append({"name": "quality",
                    "what": f"HEAD default sum T0 <= {QUALITY_FACTOR} x best of three, verified, every case",
                    "cases": [{k: q.get(k) for k in ("n", "pulley", "head_sum_T0_N", "target_sum_T0_N", "head_verifies",
                                                     "ratio_head_over_best", "pass")} for q in qual],
                    "pass": (None if missing else all(q["pass"] for q in qual)),
                    "reason": (f"not measured for {missing}" if missing else None),
                    "references_incomplete": incomplete})
    loc = []
    for c in r["cases"]:
        if c["n"] in LOCAL_TARGET_NS:
            ratio = c["ratios"]["slsqp_local_over_head_local_warm"]
            loc.append({"n": c["n"], "ratio": ratio, "lower_bound": c["ratios"]["slsqp_local_is_lower_bound"],
                        "note": c["head_local"].get("note"),
                        "pass": None if ratio is None else bool(ratio >= TARGET_LOCAL_RATIO)})
    have = {q["n"] for q in loc}
    reason = None
    if set(LOCAL_TARGET_NS) - have:
        reason = f"n = {sorted(set(LOCAL_TARGET_NS) - have)} not run"
    elif any(q["pass"] is None for q in loc):
        reason = "; ".join(sorted({q["note"] or "no local-solve time" for q in loc if q["pass"] is None}))
    out.append({"name": "local speed",
                "what": f"SLSQP from the same start / HEAD local solve >= {TARGET_LOCAL_RATIO:g}, warm, n = "
                        f"{', '.join(map(str, LOCAL_TARGET_NS))}",
                "cases": loc, "pass": None if reason else all(q["pass"] for q in loc), "reason": reason})
    g = next((c for c in r["cases"] if c["n"] == GLOBAL_TARGET_N), None)
    if g is None:
        out.append({"name": "global speed", "pass": None, "reason": f"n = {GLOBAL_TARGET_N} not run"})
    else:
        ratio = g["ratios"]["baseline_default"]["cold"]
        out.append({"name": "global speed",
                    "what": f"baseline default cold / HEAD default cold >= {TARGET_GLOBAL_RATIO:g}, n = {GLOBAL_TARGET_N}",
                    "ratio": ratio, "pass": None if ratio is None else bool(ratio >= TARGET_GLOBAL_RATIO),
                    "reason": None if ratio is not None else (g["baseline_default"].get("note") or "no cold times")})
    return out


# -- the run ----------------------------------------------------------------------------------------------------------------
def run(cfg: Config, baseline_rev: str = BASELINE_REVISION, log=print) -> dict:
    import ccl_opt
    from ccl_opt.study.output.provenance import environment, loadavg

    t0 = time.perf_counter()
    head_root = Path(ccl_opt.__file__).resolve().parents[1]
    out = {"benchmark": "sizing", "mode": cfg.mode, "environment": environment(),
           "config": {"ns": list(cfg.ns), "quality_cases": [list(q) for q in cfg.quality_cases],
                      "slsqp_budget_s": {str(k): v for k, v in cfg.slsqp_budget_s.items()},
                      "slsqp_starts": cfg.slsqp_starts, "slsqp_start_budget_s": cfg.slsqp_start_budget_s,
                      "slsqp_start_maxiter": cfg.slsqp_start_maxiter, "slsqp_options": _sibling("sizing_peers").SLSQP_OPTIONS,
                      "blackbox": cfg.blackbox, "baseline_revision": baseline_rev, "local_start": cfg.local_start,
                      "quality_factor": QUALITY_FACTOR, "target_local_ratio": TARGET_LOCAL_RATIO,
                      "local_target_ns": list(LOCAL_TARGET_NS), "target_global_ratio": TARGET_GLOBAL_RATIO,
                      "global_target_n": GLOBAL_TARGET_N, "references": str(REFERENCES)},
           "cases": [], "quality": []}
    caches: dict = {}
    try:
        with revision_checkout(baseline_rev) as baseline:
            out["baseline"] = {"revision": baseline[1] if baseline[0] else None,
                               "note": None if baseline[0] else baseline[1]}
            for n in cfg.ns:
                out["cases"].append(run_speed_case(n, cfg, head_root, baseline, caches, log))
        refs = load_references()
        out["references_loaded"] = {f"n{n}_{p}": v for (n, p), v in refs.items()}
        out["quality"] = run_quality(cfg, head_root, out["cases"], caches, refs, log)
    finally:
        for d in caches.values():
            shutil.rmtree(d, ignore_errors=True)
    out["targets"] = targets(out)
    out["total_wall_s"] = time.perf_counter() - t0
    out["environment"]["loadavg_end"] = loadavg()
    return out


# -- report -------------------------------------------------------------------------------------------------------------------
def _f(x, fmt, none="-"):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        width = "".join(ch for ch in fmt.split(".")[0] if ch.isdigit())
        return none.rjust(int(width)) if width else none
    return format(x, fmt)


def _fmt_call(c: dict) -> str:
    if "error" in c:
        return f"ERROR {c['error'][:300]}"
    if "unsupported" in c:
        return f"unsupported: {c['unsupported'][:200]}"
    return (f"{c['wall_s']:.2f} s (import {c['import_s']:.2f} s), {c['status']}, sum T0 {c['sum_T0_N']:.4f} N, "
            f"verifies {c.get('verifies')}, cache {'empty' if c.get('cache_was_empty') else 'filled'}")


def _flag(p) -> str:
    return "NOT MEASURED" if p is None else ("PASS" if p else "FAIL")


def method_rows(r: dict) -> list[dict]:
    """One row per (n, pulleys, method): times, compile, sum T0, verification, ratio to HEAD's default."""
    rows = []
    for c in r["cases"]:
        n = c["n"]
        hd = c["head_default"]
        hc, hw = _wall(hd.get("cold")), _wall(hd.get("warm"))

        def call_row(name, call, desc, cold_key="cold", warm_key="warm"):
            cold, warm = call.get(cold_key) or {}, call.get(warm_key) or {}
            good = warm if _wall(warm) is not None else cold
            wc, ww = _wall(cold), _wall(warm)
            return dict(n=n, pulley="free", method=name, call=desc, wall_cold_s=wc, wall_warm_s=ww,
                        compile_s=(wc - ww if wc is not None and ww is not None else None),
                        sum_T0_N=good.get("sum_T0_N"), verifies=good.get("verifies"),
                        status=good.get("status") or good.get("unsupported") or good.get("error") or call.get("note"),
                        ratio_cold=_ratio(wc, hc), ratio_warm=_ratio(ww, hw))

        rows.append(call_row("head_default", hd, "size_ccl(paper_array(n), 2.5)"))
        rows.append(call_row("head_local", c["head_local"], "size_ccl(..., search='local'[, start=...])"))
        rows[-1].update(ratio_cold=None, ratio_warm=None)
        rows.append(call_row(f"baseline_default", c["baseline_default"],
                             f"size_ccl(paper_array(n), 2.5) at {str(c['baseline_default'].get('revision'))[:10]}"))
        sl, ms, bb = c["slsqp_local"], c["slsqp_multistart"], c["blackbox"]
        rcc = sl["rhs_cold_compile"].get("seconds")
        lw = _wall(c["head_local"].get("warm"))
        rows.append(dict(n=n, pulley="free", method="slsqp_same_start", call=f"SLSQP from {sl['start']}",
                         wall_cold_s=sl.get("wall_cold_s"), wall_warm_s=sl["wall_s"], compile_s=rcc,
                         sum_T0_N=sl["sum_T0_N"], verifies=sl["verifies"],
                         status=("BUDGET STOP (lower bound) " if sl["stopped_by_budget"] else "") + sl["message"],
                         ratio_cold=None, ratio_warm=_ratio(sl["wall_s"], lw)))
        rows.append(dict(n=n, pulley="free", method="slsqp_multistart", call=f"SLSQP from {ms['points']} Sobol starts",
                         wall_cold_s=(ms["wall_s"] + rcc if rcc is not None else None), wall_warm_s=ms["wall_s"],
                         compile_s=rcc, sum_T0_N=ms.get("sum_T0_N"), verifies=ms["verifies"],
                         status=f"{ms['feasible_runs']} of {ms['points']} runs verify",
                         ratio_cold=c["ratios"]["slsqp_multistart"]["cold"], ratio_warm=c["ratios"]["slsqp_multistart"]["warm"]))
        scc = bb["simulate_cold_compile"].get("seconds")
        rows.append(dict(n=n, pulley="free", method="blackbox", call=f"Sobol {bb['points']} + Nelder-Mead on simulate()",
                         wall_cold_s=(bb["wall_s"] + scc if scc is not None else None), wall_warm_s=bb["wall_s"],
                         compile_s=scc, sum_T0_N=bb.get("sum_T0_N"), verifies=bb["verifies"],
                         status=f"{bb['simulations']} simulations", ratio_cold=c["ratios"]["blackbox"]["cold"],
                         ratio_warm=c["ratios"]["blackbox"]["warm"]))
    for q in r.get("quality", []):
        if q["head_default"].get("from"):
            continue
        hd = q["head_default"]
        rows.append(dict(n=q["n"], pulley=q["pulley"], method="head_default", call="size_ccl(paper_array(n), 2.5"
                         + (", pulley='fixed')" if q["pulley"] == "fixed" else ")"), wall_cold_s=None,
                         wall_warm_s=_wall(hd), compile_s=None, sum_T0_N=hd.get("sum_T0_N"), verifies=hd.get("verifies"),
                         status=hd.get("status") or hd.get("error"), ratio_cold=None, ratio_warm=None))
        bb = q["blackbox_this_run"]
        rows.append(dict(n=q["n"], pulley=q["pulley"], method="blackbox", call="Sobol + Nelder-Mead on simulate()",
                         wall_cold_s=None, wall_warm_s=bb["wall_s"], compile_s=None, sum_T0_N=bb["sum_T0_N"],
                         verifies=bb["verifies"], status="", ratio_cold=None, ratio_warm=None))
    return rows


def report(r: dict) -> str:
    env = r["environment"]
    L = [f"CCL sizing benchmark ({r['mode']}): paper_array(n), max async {MAX_ASYNC_DEG} deg; {env['cpu_count']} CPUs, "
         f"git {str(env['git_revision'])[:10]}{' (dirty)' if env['git_dirty'] else ''}; baseline revision "
         f"{str(r.get('baseline', {}).get('revision'))[:10] or '-'}"
         + (f" ({r['baseline']['note']})" if r.get("baseline", {}).get("note") else ""), "",
         "Headline: the call a user makes, size_ccl(paper_array(n), 2.5) of HEAD, against its peers "
         "(ratio = peer time / HEAD default time; HEAD local: ratio = SLSQP same start / HEAD local, warm)",
         f"{'n':>2} {'pulleys':<7} {'method':<18}{'cold s':>9}{'warm s':>9}{'compile s':>10}{'sum T0 N':>10}"
         f"{'verifies':>9}{'ratio cold':>11}{'ratio warm':>11}  status"]
    for row in method_rows(r):
        L.append(f"{row['n']:>2} {row['pulley']:<7} {row['method']:<18}{_f(row['wall_cold_s'], '9.2f')}"
                 f"{_f(row['wall_warm_s'], '9.2f')}{_f(row['compile_s'], '10.2f')}{_f(row['sum_T0_N'], '10.4f')}"
                 f"{str(row['verifies']):>9}{_f(row['ratio_cold'], '11.2f')}{_f(row['ratio_warm'], '11.2f')}  "
                 f"{str(row['status'] or '')[:70]}")
    L += ["  (cold: fresh process, empty compile cache, compilation included; warm: fresh process, cache filled; a "
          "scipy peer's cold = its wall + its cold compile (compile s); verifies: verify(array, 2.5, None) at "
          "simulate's accuracy-driven step, and design.success for ccl_opt)", ""]
    for c in r["cases"]:
        loc = c["head_local"]
        L.append(f"n = {c['n']}: local comparison start: {loc.get('start_label')}"
                 + (f"; NOTE: {loc['note']}" if loc.get("note") else "")
                 + (f"; start recorded = start given: {loc['start_recorded_equals_given']}"
                    if "start_recorded_equals_given" in loc else ""))
        bl = c["baseline_default"]
        if bl.get("note"):
            L.append(f"  baseline: {bl['note']}")
    if r.get("quality"):
        L += ["", "Quality: HEAD default sum T0 against the best of three (multistart 256 at 417b016, black-box, "
                  "SLSQP from 32 starts; references file and this run)",
              f"{'n':>2} {'pulleys':<7}{'HEAD N':>10}{'best N':>10}  {'best from':<28}{'target N':>10}{'ratio':>8}"
              f"{'verifies':>9}  result"]
        for q in r["quality"]:
            b = q.get("best_of_three", {})
            L.append(f"{q['n']:>2} {q['pulley']:<7}{_f(q['head_sum_T0_N'], '10.4f')}{_f(b.get('sum_T0_N'), '10.4f')}  "
                     f"{str(b.get('source', '-')):<28}{_f(q.get('target_sum_T0_N'), '10.4f')}"
                     f"{_f(q['ratio_head_over_best'], '8.4f')}{str(q['head_verifies']):>9}  {_flag(q['pass'])}"
                     + ("" if q["references_complete"] else "  (references incomplete)"))
    L += ["", "Targets (computed from this run):"]
    for t in r["targets"]:
        extra = ""
        if t["name"] == "local speed" and t.get("cases"):
            extra = "; ".join(f"n = {q['n']}: {_f(q['ratio'], '.2f')}x{' (lower bound)' if q['lower_bound'] else ''}"
                              for q in t["cases"])
        if t["name"] == "global speed" and t.get("ratio") is not None:
            extra = f"{t['ratio']:.2f}x"
        what = f"{t['what']}: " if t.get("what") else ""
        L.append(f"  {t['name']}: {what}{extra + ' ' if extra else ''}-> {_flag(t['pass'])}"
                 + (f" ({t['reason']})" if t.get("reason") else ""))
    L.append(f"total {r['total_wall_s']:.1f} s; load average at start {env['loadavg_start']}, at end {env.get('loadavg_end')}")
    return "\n".join(L)


CSV_COLUMNS = ["n", "pulley", "method", "call", "wall_cold_s", "wall_warm_s", "compile_s", "sum_T0_N", "verifies",
               "ratio_cold", "ratio_warm", "status"]


def write(r: dict, out: Path) -> list[Path]:
    from ccl_opt.study.output.folders import write_text_atomic
    from ccl_opt.study.output.provenance import json_default

    out = Path(out)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, extrasaction="ignore")
    w.writeheader()
    for row in method_rows(r):
        w.writerow({k: ("" if row.get(k) is None else (f"{row[k]:.12g}" if isinstance(row.get(k), float) else row[k]))
                    for k in CSV_COLUMNS})
    paths = [out / "sizing.json", out / "sizing.csv"]
    doc = _sibling("sizing_peers").plain(r)
    write_text_atomic(paths[0], json.dumps(doc, indent=1, default=json_default, allow_nan=False) + "\n")
    write_text_atomic(paths[1], buf.getvalue())
    return paths


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--child"]:
        return child_main(json.loads(argv[1]))
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smoke mode (n = 2); writes nothing unless --out is given")
    ap.add_argument("--out", type=Path, default=None, help=f"results folder (default {DEFAULT_OUT})")
    ap.add_argument("--n", type=int, nargs="+", default=None, help="array sizes of the speed cases (default 3 6)")
    ap.add_argument("--no-quality", action="store_true", help="skip the quality cases")
    ap.add_argument("--baseline", default=BASELINE_REVISION, help=f"baseline revision (default {BASELINE_REVISION})")
    args = ap.parse_args(argv)
    cfg = QUICK if args.quick else FULL
    if args.n:
        cfg = replace(cfg, ns=tuple(args.n))
    if args.no_quality:
        cfg = replace(cfg, quality_cases=())
    # a terminated run still removes its baseline worktree and its compile caches (finally blocks)
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
    try:
        r = run(cfg, args.baseline)
    finally:
        signal.signal(signal.SIGTERM, previous)
    print()
    print(report(r))
    out = args.out if args.out is not None else (None if args.quick else DEFAULT_OUT)
    if out is not None:
        for p in write(r, out):
            print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
