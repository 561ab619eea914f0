"""Robust CCL sizing: the sizing problem with hardware scenarios, then a pretension stage,
then an independent acceptance.

The nominal problem puts every constraint exactly at its limit on the nominal hardware,
so almost every manufactured unit fails. Robust sizing asks for the least total
pretension whose probability of any failure (a slack strand, |dF_i| > installed T0_i,
|async_i| above the limit, or no latch) is <= p_max (default 0.27 %), shown at 95 %
confidence. The failure probability is not a smooth function of the design, so the
problem stays exact and small: the one sizing problem of :mod:`ccl_opt.sizing.problem`
with its scenario list grown by refinement.

Stages (:func:`size_robust`):

1. **Nominal.** The nominal sizing (:mod:`ccl_opt.sizing.nominal`), its global search
   included: its distinct local optima join the robust sampled stage's points.
2. **The robust sampled stage** (the robust global search: the best nominal basin need
   not be the best robust one). The first round's scenarios are the worst failing
   samples of a search Monte Carlo at the nominal optimum (seed ``scenario_seed``). A
   Sobol set over the free log-stiffnesses (every free pulley at its upper bound, the box
   of the nominal sampled stage reaching ROBUST_BOX_DECADES stiffer), with the nominal
   search's distinct optima, is simulated on the nominal hardware and on each of those
   scenarios; each point is scored like the nominal sampled stage's, its T0 covering every
   scenario's slack and its async ratio the worst scenario's. The RERANKED best distinct
   points are re-ranked by the pretension stage's estimate on a small Monte Carlo each
   (RERANK_SAMPLES common samples), penalized by their share of samples failing otherwise.
3. **Scenario rounds** from each of the ``robust_starts`` best re-ranked points, the
   first round with those scenarios, each solve inside a box of BOX_DECADES around its
   start's log-stiffnesses (the rounds refine the basin the sampled stage chose). With the
   pretension stage to follow, a scenario's slack rows take the lowest pretension factor
   the tolerances allow (the tails that stage covers), whatever its own. Each round, a
   Monte Carlo of the current design on fresh samples (seed ``scenario_seed`` +
   1,000,003 x round) finds the samples that fail; the worst of them (per CCL and family
   the most violating, then the largest score) become scenarios of the problem: their
   own masses, inertias, springs, cable stiffness k_i f_k and installed pretension
   T0_i f_T0 (1 - loss), their own deployment and latch time (and lock plan), every row
   of the problem for each. A sample counts as failing in the search when its score
   (largest of max|dF_i|/T0_installed and max|async|/limit) exceeds 1/(1 + search_margin),
   and the scenario rows carry that margin too. With the pretension stage to follow, the
   search counts only the failures no pretension can cure (async, no latch, an error)
   against (1 - PRETENSION_STAGE_SHARE) p_max. The rounds stop when the one-sided 95 %
   Clopper-Pearson bound of the counted failures meets that target. A start is given up
   (status ABOVE_BEST_START, never chosen) once a converged solve of one of its rounds
   needs more than GIVE_UP_RATIO times the best finished start's total pretension.
4. **Pretension stage**: T0 from a larger Monte Carlo of the final k and pulleys
   (:func:`pretension_from_samples`: a conditional Monte Carlo, exact in the pretension
   factor), so that P(slack) <= PRETENSION_STAGE_SHARE p_max.
5. **Acceptance**: one more Monte Carlo with ``verification_seed`` (never used while
   sizing) of at least :func:`ccl_opt.sizing.tolerances.samples_needed` (p_max) samples;
   the design is accepted only if the one-sided 95 % upper Clopper-Pearson bound of
   P(any failure) there is <= p_max. Of the starts' designs the lightest is the one
   verified (the verification seed judges one design, so its samples stay independent of
   the choice), and the result.

A robust problem without a feasible design inside the bounds never raises: the Design
carries the status, the last design, its verification Monte Carlo and the constraint
family failing most often, by CCL (``Robustness.failing_by_ccl``).
"""

from __future__ import annotations

import math
import time
from contextlib import ExitStack
from dataclasses import replace

import numpy as np
import pandas as pd

from ccl_opt.array import Array
from ccl_opt.model import build_model
from ccl_opt.sizing import local as L
from ccl_opt.sizing.attribution import MIN_SAMPLES, attribute, items
from ccl_opt.sizing.design import Design, Robustness
from ccl_opt.sizing.nominal import make_design, nlp_step, size_nominal
from ccl_opt.sizing.options import DEFAULT_VERIFICATION_FAILURES, RobustOptions, SizingOptions
from ccl_opt.sizing.problem import Scenario, SizingProblem, nominal_scenario
from ccl_opt.sizing.search import BOX_DECADES, feasible, search_dims
from ccl_opt.sizing.stages import StageReporter
from ccl_opt.sizing.start import references, z_of_design
from ccl_opt.sizing.tolerances import (Tolerances, allowed_failures, cp_upper, factor_names, monte_carlo,
                                      samples_for_failures, samples_needed)
from ccl_opt.sizing.verify import deployment_outcomes, verify

#: the pretension stage keeps the estimated probability of a slack strand at most this
#: share of max_failure_probability
PRETENSION_STAGE_SHARE = 0.25
#: relative margin of the pretension stage over the largest covered tension change (the
#: simulator's own accuracy is 1e-4)
PRETENSION_STAGE_MARGIN = 1e-3
#: round r's search Monte Carlo uses the seed scenario_seed + SEARCH_SEED_STRIDE r
SEARCH_SEED_STRIDE = 1_000_003
#: status of a round whose solve failed but whose lifted start meets every scenario: that
#: start is kept as the round's design
FEASIBLE_START = "Feasible_Start_Kept"
ROUND_OK = (*L.SUCCESS, FEASIBLE_START)
#: a start is given up once one of its rounds' converged solves needs more than this many
#: times the best finished start's total pretension: later scenario rounds and node
#: refinements only add rows (a heuristic, not a bound: a re-planned lock order or grid
#: can move the optimum either way, and the pretension stage re-sizes T0; that stage
#: lowered a start's round T0 by 2.9-9.9 % in the committed runs: robust_sizing n = 3..6
#: at e7b9071, the robust locked wing 163.35 -> 155.67 N). On the robust locked wing, a
#: start 46 % above the best then spent 6 min 29 s on a node refinement that failed.
GIVE_UP_RATIO = 1.25
#: status of a start given up by GIVE_UP_RATIO
ABOVE_BEST_START = "Above_Best_Start"
#: common stiffness factors tried by :func:`lift_stiffness`, in order
LIFT_FACTORS = (1.0, 1.15, 1.3, 1.5, 1.75, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 13.0, 16.0, 20.0)


def search_seed(scenario_seed: int, rnd: int) -> int:
    """The seed of round ``rnd``'s search Monte Carlo (fresh samples every round)."""
    return int(scenario_seed) + SEARCH_SEED_STRIDE * int(rnd)


def resolved(ropt: RobustOptions, opt: SizingOptions) -> dict:
    """The robust options checked, with their derived values: the pretension stage, the
    search target and the sample counts (see the module docstring)."""
    ropt.check(opt.pretension)
    p = float(ropt.max_failure_probability)
    r = {"pmax": p, "loss": float(ropt.pretension_loss)}
    r["pre_stage"] = bool(ropt.pretension_samples) and opt.pretension != "fixed"
    r["search_target"] = (1.0 - PRETENSION_STAGE_SHARE) * p if r["pre_stage"] else p
    r["scenario_samples"] = ropt.scenario_samples or samples_needed(r["search_target"])
    r["verification_samples"] = ropt.verification_samples or samples_for_failures(p, DEFAULT_VERIFICATION_FAILURES)
    # the rounds' seeds and the re-ranking's (round max_rounds + 1)
    used = {search_seed(ropt.scenario_seed, k) for k in range(ropt.max_rounds + 2)}
    if ropt.verification_seed in used or ropt.verification_seed == ropt.pretension_seed:
        raise ValueError(f"size_ccl: field 'verification_seed' = {ropt.verification_seed!r} is one of the seeds used "
                         f"during the solve (pretension_seed {ropt.pretension_seed}, search seeds scenario_seed + "
                         f"{SEARCH_SEED_STRIDE} x round); expected a seed never used during the solve")
    if ropt.pretension_seed in used:
        raise ValueError(f"size_ccl: field 'pretension_seed' = {ropt.pretension_seed!r} is one of the search seeds "
                         f"(scenario_seed + {SEARCH_SEED_STRIDE} x round); expected another seed")
    return r


def scenario_of(prob: SizingProblem, f: dict, loss: float) -> Scenario:
    """The problem's scenario of one sample's factors: the perturbed masses, inertias and
    springs in its parameter vector, its stiffness factor in log_fk, its pretension factor
    in cT (installed, with the loss) and fT."""
    from ccl_opt.sizing.tolerances import perturb

    m = prob.m
    g = dict(f)
    for i in range(m):
        g[f"f_k_ccl{i + 1}"] = 1.0
        g[f"f_T0_ccl{i + 1}"] = 1.0
    p0 = build_model(prob.n).layout.pack(perturb(prob.array, g))
    fk = np.array([f[f"f_k_ccl{i + 1}"] for i in range(m)])
    fT = np.array([f[f"f_T0_ccl{i + 1}"] for i in range(m)])
    return Scenario(p0, np.log10(fk), fT * (1.0 - loss), fT, (0,), (16,), dict(f))


def _at_floor(f: dict, floor: float | None) -> dict:
    """Factors f with every pretension factor at ``floor`` (None: f)."""
    if floor is None:
        return f
    return {k: (floor if k.startswith("f_T0_") else v) for k, v in f.items()}


def _select(mc, thr: float, m: int, max_async_deg: float, per_round: int) -> list[int]:
    """Indices (rows of mc.samples) of new scenarios: per CCL and family the most
    violating sample, then the largest scores, among the samples with score > thr."""
    df = mc.samples
    fail = df.index[(df["score"] > thr) & (df["error"] == "")]
    out: list[int] = []
    if not len(fail):
        return out
    cand = df.loc[fail]
    for i in range(m):
        for col in (cand[f"max_abs_dF_ccl{i + 1}_N"] / cand[f"T0_installed_ccl{i + 1}_N"],
                    cand[f"max_abs_async_ccl{i + 1}_deg"] / max_async_deg):
            col = col[col > thr]
            for idx in col.sort_values(ascending=False, kind="stable").index:
                if idx not in out:
                    out.append(int(idx))
                    break
    for idx in cand["score"].sort_values(ascending=False, kind="stable").index:
        if len(out) >= per_round:
            break
        if idx not in out:
            out.append(int(idx))
    return out[: max(per_round, 1)]


def _search_failing(df: pd.DataFrame, thr: float, m: int, max_async_deg: float, pre_stage: bool) -> np.ndarray:
    """The samples a search Monte Carlo counts as failing: score > thr; with a pretension
    stage to follow, only the failures no pretension cures (|async| within the margin of
    the limit, no latch, an error)."""
    if not pre_stage:
        return (df["score"] > thr).to_numpy()
    asy = np.max(np.stack([df[f"max_abs_async_ccl{i + 1}_deg"].to_numpy() for i in range(m)]), axis=0)
    with np.errstate(invalid="ignore"):
        bad = ~(asy / max_async_deg <= thr)
    return bad | ~df["latched"].to_numpy().astype(bool) | (df["error"].to_numpy() != "")


def _store(ropt: RobustOptions, purpose: str, array: Array, seed: int, samples: int, loss: float, law: str):
    """The checkpoint store of one Monte Carlo (None without a checkpoint), named by what it
    computes, so a resumed run that reaches the same design reuses it."""
    if ropt.checkpoint is None:
        return None
    import hashlib

    p = build_model(array.n).layout.pack(array)
    key = hashlib.sha1(repr((p.tobytes(), seed, samples, loss, law, ropt.tolerances)).encode()).hexdigest()[:16]
    return ropt.checkpoint(f"robustmc_{purpose}_{key}")


def _state_store(ropt: RobustOptions, purpose: str, array: Array, opt: SizingOptions, z=None):
    """The checkpoint store of a stage's state (the nominal design, the scenario rounds),
    named by what decides it; None without a checkpoint."""
    if ropt.checkpoint is None:
        return None
    import hashlib

    p = build_model(array.n).layout.pack(array)
    o = replace(opt, progress=None, workers=1, start=None)
    key = hashlib.sha1(repr((p.tobytes(), repr(o), ropt.tolerances, ropt.scenario_seed, ropt.max_rounds,
                             ropt.search_margin, ropt.pretension_loss, ropt.max_failure_probability,
                             ropt.scenarios_per_round, None if z is None else np.asarray(z).tobytes())).encode()
                       ).hexdigest()[:16]
    return ropt.checkpoint(f"robust{purpose}_{key}")


def _nominal(array: Array, opt: SizingOptions, ropt: RobustOptions) -> Design:
    """The nominal sizing, or the one a checkpoint holds (a resumed run)."""
    store = _state_store(ropt, "nominal", array, opt)
    if store is not None and 0 in store.done:
        d = store.done[0]
        return Design(d["table"], d["status"], d["success"], d["verification"], None, d["active"], d["stats"],
                      d["array"], d["warm_start"], d["multipliers"], local_optima=d["local_optima"],
                      failure=d["failure"])
    nominal = size_nominal(array, opt)
    if store is not None:
        stats = {k: v for k, v in nominal.stats.items() if isinstance(v, (int, float, str, bool, tuple))}
        store.save([(0, {"table": nominal.table, "status": nominal.status, "success": nominal.success,
                         "verification": nominal.verification, "active": nominal.active, "stats": stats,
                         "array": nominal.array, "warm_start": nominal.warm_start,
                         "multipliers": {"names_x": list(nominal.multipliers.get("names_x", []))},
                         "local_optima": nominal.local_optima, "failure": nominal.failure})])
    return nominal


def lift_stiffness(prob: SizingProblem, w: np.ndarray) -> np.ndarray:
    """A start that meets every scenario's async limit, for IPOPT: the free and shared
    log-stiffnesses raised by the smallest common factor of LIFT_FACTORS with which the
    largest |async| over every scenario (each at its own latch time) is within the
    tightened limit (a stiffer cable stretches less, Eq. 29; not monotonically for soft
    cables, whose async is a vibration). Unchanged if none does or the stiffness is fixed:
    new scenarios from the tails of the tolerances otherwise start IPOPT far outside its
    feasible set."""
    kidx = sorted({j for j in prob.index["k"] if j is not None})
    if not kidx:
        return w
    _, lim = prob.limits()
    # each factor is tried on w's own layout: a factor's re-planning (the lock events of a
    # scenario can change with the stiffness) must not leak into the next factor's try
    layout = list(prob.scenarios)
    for c in LIFT_FACTORS:
        prob.set_scenarios(layout)
        wc = w.copy()
        wc[kidx] = np.minimum(w[kidx] + math.log10(c), prob.ubz[kidx])
        worst = 0.0
        for j in range(len(prob.scenarios)):
            wc = L.plan_scenario(prob, wc, j)
            worst = max(worst, float(np.max(prob.peaks(wc, j)["async"])) / lim)
            if worst > 1.0:
                break
        if worst <= 1.0:
            return wc
    prob.set_scenarios(layout)
    return w


def lift_pretension(prob: SizingProblem, w: np.ndarray) -> np.ndarray:
    """Raise the free/shared T0 entries so that every scenario's slack holds at w."""
    shrink, _ = prob.limits()
    need = np.zeros(prob.m)
    for j, sc in enumerate(prob.scenarios):
        need = np.maximum(need, prob.peaks(w, j)["dF"] / (shrink * sc.cT))
    w = w.copy()
    for i, jT in enumerate(prob.index["T0"]):
        if jT is not None:
            w[jT] = max(w[jT], need[i] / prob.ref[1] * 1.0001)
    return w


def add_scenarios(prob: SizingProblem, w: np.ndarray, new: list[Scenario]) -> np.ndarray:
    """The problem with ``new`` scenarios appended; w extended with their phase durations
    (each from its own motion at the current design)."""
    old = len(prob.scenarios)
    taus_old = [list(w[ix]) for ix in prob.tau_index]
    prob.set_scenarios(list(prob.scenarios) + list(new))
    w2 = np.empty(prob.nw)
    w2[: prob.nz] = w[: prob.nz]
    for j, ix in enumerate(prob.tau_index):
        w2[ix] = taus_old[j] if j < old else 1.0
    for j in range(old, len(prob.scenarios)):
        w2 = L.plan_scenario(prob, w2, j)
    return w2


def grid_for_all(prob: SizingProblem, w: np.ndarray) -> np.ndarray:
    """Every scenario's grid fine enough for its own fastest mode at w."""
    for j in range(len(prob.scenarios)):
        w = L.set_plan(prob, w, j, prob.scenarios[j].plan, list(w[prob.tau_index[j]] * prob.ref[2]),
                       prob.step_target(w, j))
    return w


def _rounds(array: Array, opt: SizingOptions, refs: dict, z: np.ndarray, r: dict, ropt: RobustOptions, mc: dict,
            timing: dict, init: list[dict] | None = None, rep: StageReporter | None = None, label: str = "",
            give_up_above: float | None = None) -> dict:
    """The scenario rounds from the design z (module docstring, stage 3); ``init``: the
    factors of the first round's scenarios (the robust sampled stage's), else that round
    selects its own from its search Monte Carlo. ``give_up_above`` (N): the rounds stop
    with status ABOVE_BEST_START once a converged solve needs more total pretension."""
    m = array.n - 1
    tol, loss = ropt.tolerances, r["loss"]
    thr = 1.0 / (1.0 + ropt.search_margin)
    per_round = ropt.scenarios_per_round or 2 * m
    prob = SizingProblem(array, opt, refs, [nominal_scenario(array)], margin=ropt.search_margin)
    # with the pretension stage to set T0, a scenario's slack rows take the lowest pretension
    # factor the tolerances allow: the rounds choose k and the pulleys for the tails that stage covers
    floor = (1.0 - tol.reach * tol.pretension) if r["pre_stage"] else None
    kdims = search_dims(prob)
    stats = L.new_stats()
    history, scen_factors = [], []
    status, sol, best, rounds, solved_any = "Nominal_Start", None, None, 0, False
    store = _state_store(ropt, "rounds", array, opt, np.r_[z, np.ravel(pd.DataFrame(init or []).to_numpy(float))])
    first = 0
    if store is not None and store.done:  # a resumed run: the finished rounds are not solved again
        last = max(store.done)
        stt = store.done[last]
        scen_factors, history, status = list(stt["scenarios"]), list(stt["history"]), stt["status"]
        rounds, solved_any = int(stt["rounds"]), bool(stt["solved_any"])
        scs = [nominal_scenario(array)] + [scenario_of(prob, _at_floor(f, floor), loss) for f in scen_factors]
        prob.set_scenarios([replace(sc, plan=tuple(pl), steps=tuple(st_)) for sc, (pl, st_) in zip(scs, stt["plans"])])
        w = np.asarray(stt["w"], dtype=float)
        best = (w.copy(), list(prob.scenarios), None, status) if status in ROUND_OK else None
        sol = L.Solved(w, status, None, None)
        first = last + 1 if status != ABOVE_BEST_START else ropt.max_rounds + 1
        history = history[: last + 1]
    else:
        w = L.plan_scenario(prob, np.r_[z, 1.0], 0)
        w = grid_for_all(prob, w)
    rep = rep or StageReporter(None)

    def save_state(rnd: int) -> None:  # the round's state, for a resumed run
        if store is not None:
            store.save([(rnd, {"w": w, "scenarios": scen_factors, "history": history, "status": status,
                               "rounds": rounds, "solved_any": solved_any,
                               "plans": [(list(sc.plan), list(sc.steps)) for sc in prob.scenarios]})])

    for rnd in range(first, ropt.max_rounds + 1):
        sized = prob.sized_array(w)
        t0 = time.perf_counter()
        seed = search_seed(ropt.scenario_seed, rnd)
        rep.stage(f"robust: {label}round {rnd} of at most {ropt.max_rounds}",
                  f"search Monte Carlo of {r['scenario_samples']} samples ({len(scen_factors)} scenarios so far)")
        # search Monte Carlos on the linear law: identical while taut, and what a sample lacks
        # in T0 is read off its taut-strand tension change (max|dF| / T0_installed)
        res = monte_carlo(sized, tol, r["scenario_samples"], seed, opt.max_async_deg, loss, **mc,
                          cable_law="linear", store=_store(ropt, "search", sized, seed, r["scenario_samples"], loss,
                                                           "linear"))
        timing["scenario_mc_s"] += time.perf_counter() - t0
        k_all = int((res.samples["score"] > thr).sum())
        k_fail = int(_search_failing(res.samples, thr, m, opt.max_async_deg, r["pre_stage"]).sum())
        history.append(dict(round=rnd, sum_T0_N=float(np.sum([c.pretension_N for c in sized.ccls])), status=status,
                            n_scenarios=len(scen_factors), search_failures=k_all,
                            search_failures_unmargined=int(res.samples["any_failure"].sum()),
                            search_failures_counted=k_fail, search_upper95=cp_upper(k_fail, r["scenario_samples"]),
                            search_target=r["search_target"]))
        if cp_upper(k_fail, r["scenario_samples"]) <= r["search_target"] or rnd == ropt.max_rounds:
            break
        if rnd > 0 and status not in ROUND_OK:
            break
        if rnd == 0 and init:  # the robust sampled stage's scenarios: this start was chosen on them
            facts = [dict(f) for f in init]
        else:
            new = _select(res, thr, m, opt.max_async_deg, per_round)
            if not new:
                break
            facts = [res.samples[factor_names(array.n)].iloc[i].to_dict() for i in new]
        scen_factors += facts
        rounds += 1
        tb = time.perf_counter()
        w = add_scenarios(prob, w, [scenario_of(prob, _at_floor(f, floor), loss) for f in facts])
        w = lift_stiffness(prob, w)
        w = grid_for_all(prob, w)
        w = lift_pretension(prob, w)
        timing["build_s"] += time.perf_counter() - tb
        w_start = w.copy()
        t1 = time.perf_counter()
        rep.stage(f"robust: {label}round {rnd} of at most {ropt.max_rounds}",
                  f"IPOPT on the nominal hardware and {len(scen_factors)} scenarios")
        # inside a box of BOX_DECADES around the start (reaching the lifted stiffnesses): the
        # rounds refine the basin the robust sampled stage chose, they do not leave it
        lo, hi = prob.lbz.copy(), prob.ubz.copy()
        lo[kdims] = np.maximum(prob.lbz[kdims], z[kdims] - BOX_DECADES)
        hi[kdims] = np.minimum(prob.ubz[kdims], np.maximum(z[kdims], w[kdims]) + BOX_DECADES)
        sol = L.solve_local(prob, w, stats, box=(lo, hi), converged_cap=give_up_above)
        timing["solve_s"] += time.perf_counter() - t1
        status = sol.status
        w = sol.w
        need = float(np.sum(prob.design(w)["T0"]))
        if status == L.CONVERGED_ABOVE_CAP or (status in L.SUCCESS and give_up_above is not None
                                               and need > give_up_above):
            history[-1]["solve_status"] = status = ABOVE_BEST_START
            rep.stage(f"robust: {label}given up", f"round {rnd} needs {need:.2f} N, "
                      f"above {GIVE_UP_RATIO} x the best start's")
            save_state(rnd)
            break
        if status not in L.SUCCESS and feasible(prob, w_start):
            w, status, sol = w_start, FEASIBLE_START, L.Solved(w_start, FEASIBLE_START, None, None)
        history[-1]["solve_status"] = status
        if status in ROUND_OK:
            solved_any = True
            best = (w.copy(), list(prob.scenarios), sol, status)
        elif best is not None:
            w = best[0].copy()
            prob.set_scenarios(best[1])
        save_state(rnd)
    given_up = status == ABOVE_BEST_START
    return {"prob": prob, "w": w, "sol": sol, "status": status, "stats": stats, "history": history,
            "scenarios": scen_factors, "rounds": rounds, "given_up": given_up,
            "solved_any": not given_up and (solved_any or rounds == 0)}


def pretension_from_samples(sized: Array, samples: pd.DataFrame, tol: Tolerances, loss: float,
                            target: float) -> tuple[np.ndarray, dict]:
    """The least pretensions whose estimated probability of a slack strand is at most
    ``target`` (split evenly over the CCLs), from one Monte Carlo of ``sized``.

    ``samples`` come from a Monte Carlo on the linear cable law, whose dynamics do not
    depend on T0 (and equal the tension-only law's while both strands are taut; with
    bearing friction 2 mu r_bearing T0 enters weakly, and the stage is an estimate that the
    verification Monte Carlo judges); the pretension factor f_T0 of a sample is drawn
    independently of its other factors. So for CCL i, with D_ij = max|dF_ij| of sample j,
    a strand goes slack iff T0_i f_T0,ij (1 - loss) < D_ij, and

        P(slack_i | T0_i) = E_j[ F(D_ij / (T0_i (1 - loss))) ],

    F the known CDF of the factor (:meth:`Tolerances.factor_cdf`): a conditional Monte Carlo
    estimate, exact in f_T0 and sampled only in the other factors. T0_i solves
    P(slack_i | T0_i) = target / m by bisection, times (1 + PRETENSION_STAGE_MARGIN).
    Samples that fail for another reason (async, no latch, an error) are left out of D:
    they fail at any T0 and are reported by the verification. Without a pretension
    tolerance F is a step and T0_i = max_j D_ij / (1 - loss)."""
    m = sized.n - 1
    T0_old = np.array([c.pretension_N for c in sized.ccls])
    other = (samples["async"].to_numpy().astype(bool) | ~samples["latched"].to_numpy().astype(bool)
             | (samples["error"].to_numpy() != ""))
    share = target / m
    T0_new, est = np.zeros(m), []
    for i in range(m):
        D = samples[f"max_abs_dF_ccl{i + 1}_N"].to_numpy()[~other]
        D = D[np.isfinite(D)]
        if D.size == 0:
            T0_new[i], p_i = T0_old[i], float("nan")
        elif tol.pretension == 0:
            T0_new[i] = float(np.max(D)) / (1.0 - loss)
            p_i = 0.0
        else:
            def prob(T0):
                return float(np.mean(tol.factor_cdf("pretension", D / (T0 * (1.0 - loss)))))

            lo, hi = 1e-9, float(np.max(D)) / ((1.0 - loss) * (1.0 - tol.reach * tol.pretension)) * (1 + 1e-9)
            for _ in range(200):  # bisection: prob(hi) = 0 <= share < prob(lo)
                mid = 0.5 * (lo + hi)
                if prob(mid) > share:
                    lo = mid
                else:
                    hi = mid
                if hi - lo <= 1e-12 * hi:
                    break
            T0_new[i], p_i = hi, prob(hi)
        est.append(p_i)
    T0_new *= 1.0 + PRETENSION_STAGE_MARGIN
    info = {"samples": int(len(samples)), "target_P_slack": float(target), "per_ccl_target": float(share),
            "failing_otherwise": int(other.sum()), "estimated_P_slack_per_ccl": est,
            "T0_before_N": T0_old.tolist(), "T0_after_N": T0_new.tolist(), "margin": PRETENSION_STAGE_MARGIN}
    return T0_new, info


def _with_pretension(prob: SizingProblem, w: np.ndarray, T0: np.ndarray, mode: str) -> np.ndarray:
    """w with the design's pretensions set to T0 (N); a shared pretension takes the largest."""
    w = w.copy()
    idx = prob.index["T0"]
    if mode == "shared":
        w[idx[0]] = float(np.max(T0)) / prob.ref[1]
    else:
        for i, j in enumerate(idx):
            if j is not None:
                w[j] = float(T0[i]) / prob.ref[1]
    return w


#: nominal local optima added to the robust sampled stage's points (the best distinct feasible ones)
ROBUST_CANDIDATES = 8
#: ... those within this many times the nominal design's sum T0: a nominal solve that ran
#: away to soft cables and hundreds of times the optimum's pretension (bearing friction: a
#: higher T0 also slows the panels) does not seed the robust stage, whether or not the
#: search's objective cap stopped it first (the committed robust designs sit at 3.0-6.2x their
#: nominal ones: paper n = 3..6 and the locked wing)
ROBUST_CANDIDATE_RATIO = 10.0
#: points of the robust sampled stage per free stiffness dimension (at least
#: ROBUST_MIN_POINTS), each simulated on the nominal hardware and on every first-round scenario
ROBUST_POINTS_PER_DIM = 128
ROBUST_MIN_POINTS = 384
#: the robust sampled stage's box reaches this many decades stiffer than the nominal
#: stage's (a robust design meets its async limit on every scenario: it is stiffer)
ROBUST_BOX_DECADES = 1.0
#: the best distinct points of the robust sampled stage re-ranked by a small Monte Carlo each
RERANKED = 8
#: samples of each re-ranking Monte Carlo (the same samples for every point)
RERANK_SAMPLES = 400
#: a point's estimated sum T0 is multiplied by 1 + RERANK_PENALTY x (its share of samples
#: failing otherwise: async, no latch; what no pretension cures)
RERANK_PENALTY = 100.0


def _candidates(nominal: Design) -> list[tuple]:
    """(k, T0, s) of the nominal design and of the next best distinct feasible local optima
    (at most ROBUST_CANDIDATE_RATIO times its sum T0)."""
    rows = [(nominal.table.k_N_per_m.to_numpy(), nominal.table.T0_N.to_numpy(), nominal.table.pulley_scale.to_numpy())]
    top = ROBUST_CANDIDATE_RATIO * float(np.sum(rows[0][1]))
    if nominal.local_optima is not None:
        for r in nominal.local_optima.itertuples():
            if r.feasible and len(rows) < ROBUST_CANDIDATES and r.sum_T0_N <= top:
                k = np.array(r.k_N_per_m)
                if all(np.max(np.abs(np.log10(k) - np.log10(x[0]))) >= 0.05 for x in rows):
                    rows.append((k, np.array(r.T0_N), np.array(r.pulley_scale)))
    return rows


def score_on_scenarios(arg) -> list:
    """Worker of the robust sampled stage: for each design z of a chunk, simulated (linear
    law, the ensemble engine; an array it hands back by :func:`ccl_opt.simulation.simulate`)
    on the nominal hardware and on every scenario of ``facts``: T0_i = the largest over the
    scenarios of max|dF_i| over ``floor`` (the lowest installed pretension factor the
    tolerances allow: what the pretension stage covers, whatever each scenario's own
    pretension factor), and max|async|, both with the search margin, then (objective,
    async ratio, z with those T0) as in the nominal sampled stage
    (:func:`ccl_opt.sizing.search.with_peak_pretension`). ``arg = (problem key, Z, facts,
    floor, margin)``."""
    from ccl_opt.array import DEG
    from ccl_opt.sizing.search import scan_rows, with_peak_pretension, worker_problem
    from ccl_opt.sizing.tolerances import perturb

    key, Z, facts, floor, margin = arg
    prob = worker_problem(key)
    m, per = prob.m, 1 + len(facts)
    _, lim = prob.limits()
    arrays = []
    for z in Z:
        sized = prob.sized_array(np.r_[z, np.ones(prob.nw - prob.nz)])
        arrays += [sized] + [perturb(sized, f) for f in facts]
    rows = scan_rows(arrays)
    out = []
    for a, z in enumerate(Z):
        dF, asy = np.zeros((per, m)), np.zeros((per, m))
        for j in range(per):
            row = rows[a * per + j]
            if row is None or not row.get("latched", False):
                break
            dF[j] = [row[f"max_abs_dF_ccl{i + 1}_N"] for i in range(m)]
            asy[j] = [row[f"max_abs_async_ccl{i + 1}_deg"] * DEG for i in range(m)]
        else:
            w, f, ratio = with_peak_pretension(prob, np.r_[z, np.ones(prob.nw - prob.nz)],
                                               (1.0 + margin) * np.max(dF, axis=0) / floor, lim,
                                               (1.0 + margin) * np.max(asy, axis=0))
            out.append((float(f), float(ratio), w[: prob.nz]))
            continue
        out.append((math.inf, math.inf, np.asarray(z, dtype=float)))
    return out


def _first_scenarios(nominal: Design, array: Array, opt: SizingOptions, ropt: RobustOptions, r: dict, mc: dict,
                     timing: dict, rep: StageReporter) -> list[dict]:
    """The factors of the scenarios the rounds from the nominal optimum would add first:
    the search Monte Carlo of round 0 at the nominal design, its worst failing samples."""
    t0 = time.perf_counter()
    seed = search_seed(ropt.scenario_seed, 0)
    sized = nominal.array
    rep.stage("robust: first scenarios",
              f"search Monte Carlo of {r['scenario_samples']} samples at the nominal optimum")
    res = monte_carlo(sized, ropt.tolerances, r["scenario_samples"], seed, opt.max_async_deg, r["loss"], **mc,
                      cable_law="linear", store=_store(ropt, "search", sized, seed, r["scenario_samples"], r["loss"],
                                                       "linear"))
    timing["scenario_mc_s"] += time.perf_counter() - t0
    m = array.n - 1
    new = _select(res, 1.0 / (1.0 + ropt.search_margin), m, opt.max_async_deg, ropt.scenarios_per_round or 2 * m)
    return [res.samples[factor_names(array.n)].iloc[i].to_dict() for i in new]


def _robust_search(nominal: Design, prob0: SizingProblem, refs: dict, array: Array, opt: SizingOptions,
                   ropt: RobustOptions, r: dict, mc: dict, timing: dict,
                   rep: StageReporter) -> tuple[list[dict], pd.DataFrame, list[np.ndarray]]:
    """The robust sampled stage (module docstring, stage 2): (the first-round scenarios'
    factors, the ranked table of the points with the re-ranked ones' estimates, the z of the
    ``robust_starts`` best re-ranked points). Deterministic: Sobol points of
    ``search_seed``, one Monte Carlo seed for every re-ranked point, ties by the point's
    index."""
    from scipy.stats import qmc

    from ccl_opt.sizing.search import DISTINCT_DECADES, problem_key, sample_box, search_dims

    facts = _first_scenarios(nominal, array, opt, ropt, r, mc, timing, rep)
    t0 = time.perf_counter()
    cands = [z_of_design(prob0.index, prob0.names, prob0.lbz, prob0.ubz, prob0.ref, array, opt, k, T0, s)
             for k, T0, s in _candidates(nominal)]
    dims = search_dims(prob0)
    Z = list(cands)
    if dims and facts:
        lo, hi = sample_box(prob0, opt)
        hi = np.minimum(prob0.ubz[dims], hi + ROBUST_BOX_DECADES)
        npts = max(ROBUST_MIN_POINTS, ROBUST_POINTS_PER_DIM * len(dims))
        u = qmc.Sobol(len(dims), scramble=True, seed=opt.search_seed).random_base2(int(math.ceil(math.log2(npts))))
        base = cands[0].copy()
        for j in {j for j in prob0.index["s"] if j is not None}:
            base[j] = prob0.ubz[j]
        for q in u[:npts]:
            z = base.copy()
            z[dims] = lo + q * (hi - lo)
            Z.append(z)
    key = problem_key(array, opt, refs)
    floor = (1.0 - ropt.tolerances.reach * ropt.tolerances.pretension) * (1.0 - r["loss"])
    chunks = [(key, np.array(Z[a:a + 16]), facts, floor, ropt.search_margin) for a in range(0, len(Z), 16)]
    rep.stage("robust: sampled stage", f"{len(Z)} points on the nominal hardware and {len(facts)} scenarios, in "
              f"{len(chunks)} tasks")
    mp = ropt.map or (mc["executor"].map if mc.get("executor") is not None else (lambda fn, it: [fn(x) for x in it]))
    scored = [x for part in mp(score_on_scenarios, chunks) for x in part]
    timing["robust_scan_s"] = time.perf_counter() - t0
    rows = []
    for i, (f, ratio, z) in enumerate(scored):
        pen = f * max(1.0, ratio) ** 2 if math.isfinite(f) and math.isfinite(ratio) else math.inf
        d = prob0.design(np.r_[z, np.ones(prob0.nw - prob0.nz)])
        rows.append({"point": i, "source": "nominal optimum" if i < len(cands) else "sampled",
                     "k_N_per_m": tuple(float(x) for x in d["k"]), "pulley_scale": tuple(float(x) for x in d["s"]),
                     "scan_sum_T0_N": float(np.sum(d["T0"])) if math.isfinite(f) else math.inf,
                     "async_ratio": ratio, "score": pen})
    ranked = pd.DataFrame(rows).sort_values(["score", "point"], kind="stable").reset_index(drop=True)
    picked = []
    for row in ranked.itertuples():
        if not math.isfinite(row.score):
            break
        z = scored[row.point][2]
        if all(np.max(np.abs(z[dims] - scored[q][2][dims])) >= DISTINCT_DECADES for q in picked) or not dims:
            picked.append(row.point)
        if len(picked) >= max(RERANKED, ropt.robust_starts):
            break
    if not picked:  # nothing scored: the nominal optimum, as before any search
        return facts, ranked, [cands[0]]
    # the best distinct points re-ranked by the pretension stage's estimate on a small Monte
    # Carlo each (common samples): a few scenarios rank stiffnesses, the tails decide T0
    t0 = time.perf_counter()
    seed = search_seed(ropt.scenario_seed, ropt.max_rounds + 1)
    est = {}
    for j, p in enumerate(picked):
        rep.stage("robust: re-ranking", f"point {j + 1} of {len(picked)}: Monte Carlo of {RERANK_SAMPLES} samples")
        z = scored[p][2]
        sized = prob0.sized_array(np.r_[z, np.ones(prob0.nw - prob0.nz)])
        res = monte_carlo(sized, ropt.tolerances, RERANK_SAMPLES, seed, opt.max_async_deg, r["loss"], **mc,
                          cable_law="linear")
        T0_est, info = pretension_from_samples(sized, res.samples, ropt.tolerances, r["loss"],
                                               PRETENSION_STAGE_SHARE * r["pmax"])
        other = info["failing_otherwise"] / RERANK_SAMPLES
        est[p] = (float(np.sum(T0_est)) * (1.0 + RERANK_PENALTY * other), float(np.sum(T0_est)), other)
    timing["robust_rerank_s"] = time.perf_counter() - t0
    ranked["estimated_sum_T0_N"] = ranked.point.map(lambda p: est[p][1] if p in est else math.nan)
    ranked["failing_otherwise"] = ranked.point.map(lambda p: est[p][2] if p in est else math.nan)
    ranked["rerank_score"] = ranked.point.map(lambda p: est[p][0] if p in est else math.nan)
    order = sorted(picked, key=lambda p: (est[p][0], p))
    return facts, ranked, [scored[p][2] for p in order[: ropt.robust_starts]]


def size_robust(array: Array, opt: SizingOptions, ropt: RobustOptions, nominal: Design | None = None) -> Design:
    """Robust sizing (see the module docstring); called by :func:`ccl_opt.sizing.size_ccl`
    when ``tolerances`` is given. ``nominal``: the nominal sizing of (array, opt), when
    already made (it does not depend on the tolerances)."""
    t_start = time.perf_counter()
    opt.check(array)
    r = resolved(ropt, opt)
    tol, loss, pmax = ropt.tolerances, r["loss"], r["pmax"]
    timing = {"nominal_s": 0.0, "solve_s": 0.0, "scenario_mc_s": 0.0, "pretension_mc_s": 0.0, "final_mc_s": 0.0,
              "build_s": 0.0}
    stack = ExitStack()
    mapper, executor = ropt.map, None
    rep = StageReporter(opt.progress)
    if mapper is None and opt.workers > 1:  # one local pool for every Monte Carlo of the run
        from ccl_opt.executor import Executor

        executor = stack.enter_context(Executor(workers=opt.workers, force_pool=True,
                                                progress=rep if rep.enabled else None))
    mc = {"map": mapper, "executor": executor}
    with stack:
        t0 = time.perf_counter()
        nominal = nominal if nominal is not None else _nominal(array, opt, ropt)
        timing["nominal_s"] = time.perf_counter() - t0
        refs, ws = references(array, opt)
        prob0 = SizingProblem(array, opt, refs, [nominal_scenario(array)])
        facts, ranked, zs = _robust_search(nominal, prob0, refs, array, opt, ropt, r, mc, timing, rep)
        tried = []
        for j, z in enumerate(zs):
            label = f"start {j + 1} of {len(zs)}, "
            done = [o["sum_T0"] for o in tried if o["solved_any"]]
            out = _rounds(array, opt, refs, z, r, ropt, mc, timing, init=facts, rep=rep, label=label,
                          give_up_above=GIVE_UP_RATIO * min(done) if done else None)
            prob, w = out["prob"], out["w"]
            pre_info = None
            if r["pre_stage"] and out["solved_any"]:
                t0 = time.perf_counter()
                sized = prob.sized_array(w)
                rep.stage(f"robust: {label}pretension stage", f"Monte Carlo of {ropt.pretension_samples} samples")
                pmc = monte_carlo(sized, tol, ropt.pretension_samples, ropt.pretension_seed, opt.max_async_deg, loss,
                                  **mc, cable_law="linear",
                                  store=_store(ropt, "pretension", sized, ropt.pretension_seed,
                                               ropt.pretension_samples, loss, "linear"))
                T0_new, pre_info = pretension_from_samples(sized, pmc.samples, tol, loss, PRETENSION_STAGE_SHARE * pmax)
                w = _with_pretension(prob, w, T0_new, opt.pretension)
                timing["pretension_mc_s"] += time.perf_counter() - t0
            out.update(w=w, pre_info=pre_info, sum_T0=float(np.sum(prob.design(w)["T0"])))
            tried.append(out)
        # the lightest design of the starts is verified (the others are not: the verification
        # seed judges one design only, so that its samples stay independent of the choice)
        usable = [o for o in tried if o["solved_any"]]
        chosen = min(usable or tried, key=lambda o: o["sum_T0"])
        prob, w = chosen["prob"], chosen["w"]
        sized = prob.sized_array(w)
        t0 = time.perf_counter()
        rep.stage("robust: verification", f"independent Monte Carlo of {r['verification_samples']} samples")
        ver = monte_carlo(sized, tol, r["verification_samples"], ropt.verification_seed, opt.max_async_deg, loss,
                          **mc, store=_store(ropt, "verification", sized, ropt.verification_seed,
                                                   r["verification_samples"], loss, "tension_only"))
        timing["final_mc_s"] = time.perf_counter() - t0
    wall = time.perf_counter() - t_start
    timing["wall_s"] = wall
    timing.setdefault("robust_scan_s", 0.0)  # the robust sampled stage's simulations
    timing.setdefault("robust_rerank_s", 0.0)  # and its re-ranking Monte Carlos
    parts = ("nominal", "robust_scan", "robust_rerank", "solve", "scenario_mc", "pretension_mc", "final_mc")
    timing["other_s"] = wall - sum(timing[f"{k}_s"] for k in parts)
    timing["shares"] = {k: timing[f"{k}_s"] / wall for k in (*parts, "other")}
    accepted = ver.p_any_upper <= pmax
    by = ver.by_ccl.copy()
    worst = None
    if len(by) and (by[["slack", "async"]].to_numpy().sum() > 0):
        flat = [(int(row[fam]), fam, int(row.ccl)) for _, row in by.iterrows() for fam in ("slack", "async")]
        cnt, fam, ccl = max(flat)
        worst = f"{fam}, CCL-{ccl} ({cnt} of {ver.n_samples} samples)"
    starts = pd.DataFrame([{"start": i + 1, "sum_T0_N": o["sum_T0"], "rounds": o["rounds"], "status": o["status"],
                            "n_scenarios": len(o["scenarios"]), "given_up": o["given_up"],
                            "usable": o["solved_any"], "chosen": o is chosen} for i, o in enumerate(tried)])
    probs = {k: dict(v) for k, v in ver.probabilities.items()}
    attr = attribute(ver.samples, tol, array.n) if len(ver.samples) >= MIN_SAMPLES else None
    rob = Robustness(
        P_any=probs.get("P_any"), P_slack=probs.get("P_slack"), P_async=probs.get("P_async"),
        P_no_latch=probs.get("P_no_latch"), P_load=probs.get("P_load"),
        samples=ver.n_samples, seed=ver.seed, accepted=bool(accepted), max_failure_probability=pmax,
        pretension_loss=loss, tolerances=tol, scenario_seed=ropt.scenario_seed,
        scenario_samples=r["scenario_samples"], search_margin=ropt.search_margin, search_target=r["search_target"],
        n_scenarios=len(chosen["scenarios"]), rounds=chosen["rounds"], allowed_failures=allowed_failures(
            pmax, ver.n_samples), round_history=pd.DataFrame(chosen["history"]), failing_by_ccl=by,
        most_frequent_failure=worst,
        scenarios=pd.DataFrame(chosen["scenarios"]) if chosen["scenarios"] else None,
        verification_mc=ver.samples, timing=timing, ipopt_status=chosen["status"],
        nominal_sum_T0_N=float(nominal.table.T0_N.sum()), nominal_array=nominal.array,
        pretension_stage=chosen["pre_info"], starts=starts, candidates=ranked, attribution=attr,
        attribution_items=items(attr) if attr is not None else None)
    design = _robust_design(prob, w, chosen, opt, ws, nominal, t_start)
    design.robustness = rob
    design.local_optima = nominal.local_optima
    design.success = bool(design.success and accepted and chosen["solved_any"])
    if not accepted and design.failure is None:
        design.failure = (f"the verification Monte Carlo does not accept the design: P(any failure) upper 95 % = "
                          f"{ver.p_any_upper:.3%} > {pmax:.3%}; most frequent failure: {worst}. Try more rounds "
                          "(max_rounds), a larger search_margin, or tighter tolerances.")
    return design


def _robust_design(prob: SizingProblem, w: np.ndarray, chosen: dict, opt: SizingOptions, ws, nominal: Design,
                   t_start: float) -> Design:
    stats = dict(chosen["stats"])
    sol = chosen["sol"] if chosen["sol"] is not None else L.Solved(w, chosen["status"], None, None)
    sol = replace(sol, w=w, status=chosen["status"])  # w: the pretension stage's
    sized = prob.sized_array(w)
    verification = pd.DataFrame(columns=["ccl", "constraint", "value", "limit", "margin", "ok", "t_s"])
    history, ok = None, False
    if opt.verify:
        try:
            verification, dep = verify(sized, opt.max_async_deg, opt.allowable_load_N, dt_s=nlp_step(prob, w) / 2,
                                       motorization=opt.motorization)
            stats.update(deployment_outcomes(dep))
            history = dep.history
            ok = bool(verification["ok"].all()) and dep.latched
        except (FloatingPointError, ValueError, RuntimeError) as exc:
            stats["verification_error"] = str(exc)
    stats["n_scenarios"] = len(prob.scenarios) - 1
    stats["nominal_stats"] = nominal.stats
    # "Nominal_Start": no scenario round was needed (the nominal optimum, with the pretension
    # stage's T0, passed the search Monte Carlo at round 0): a solved, verified design
    solved = sol.status in ROUND_OK or (sol.status == "Nominal_Start" and chosen["solved_any"])
    d = make_design(prob, sol, sized, opt, ws, verification, history, stats, t_start,
                success=solved and (ok or not opt.verify), failure=None)
    return d
