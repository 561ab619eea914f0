"""The global search of the sizing problem (ccl_opt.sizing.search) and what a user relies
on: Design.local_optima, a single local solve on request, designs that are the same bit
for bit in fresh processes and with 1 or 2 workers, on a grid fine enough, and stable
under a 1e-12 change of any one input."""

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import ccl_opt
from ccl_opt.sizing import local as L
from ccl_opt.sizing import problem as P
from ccl_opt.sizing import search as S
from ccl_opt.sizing import size_ccl
from ccl_opt.sizing.problem import nominal_scenario
from ccl_opt.sizing.search import DISTINCT_DECADES, SAME_OPTIMUM_RTOL

from tests.helpers import assert_same_data, sizing_problem
from tests.test_sizing_derivatives import locked_array

ROOT = Path(__file__).resolve().parents[1]
DESIGN = ["k_N_per_m", "T0_N", "radius_a_m", "radius_b_m", "pulley_scale"]
#: the stability and grid targets: sum T0 moves by at most this (relative)
TARGET = 0.005


# -- Design.local_optima --------------------------------------------------------------------
@pytest.mark.parametrize("which", ["paper2_design", "paper3_design"])
def test_local_optima_are_distinct_best_first_and_the_design_is_the_first_feasible(which, request):
    d = request.getfixturevalue(which)
    lo = d.local_optima
    assert d.success and d.stats["verify_rounds"] == 0  # the design is the search's own optimum
    assert {"objective", "sum_T0_N", "status", "feasible", "k_N_per_m", "T0_N", "pulley_scale"} <= set(lo.columns)
    assert len(lo) >= 2 and lo.objective.is_monotonic_increasing
    # distinct: no two rows agree in objective and in every log10 k
    for a in range(len(lo)):
        for b in range(a + 1, len(lo)):
            same_f = abs(lo.objective[a] - lo.objective[b]) <= SAME_OPTIMUM_RTOL * abs(lo.objective[a])
            same_k = np.all(np.abs(np.log10(lo.k_N_per_m[a]) - np.log10(lo.k_N_per_m[b])) < DISTINCT_DECADES)
            assert not (same_f and same_k), (a, b)
    for r in lo.itertuples():
        assert math.isclose(r.sum_T0_N, sum(r.T0_N), rel_tol=1e-12)
    first = lo[lo.feasible].iloc[0]
    assert first.objective == d.stats["objective"]
    np.testing.assert_array_equal(d.table.k_N_per_m.to_numpy(), first.k_N_per_m)
    np.testing.assert_array_equal(d.table.T0_N.to_numpy(), first.T0_N)
    np.testing.assert_array_equal(d.table.pulley_scale.to_numpy(), first.pulley_scale)


# -- a single local solve -------------------------------------------------------------------
def test_search_local_is_one_local_solve_from_the_paper_warm_start_or_from_start():
    arr = ccl_opt.paper_array(3)
    loc = size_ccl(arr, 2.5, search="local")
    assert loc.success and loc.local_optima is None and "search_points" not in loc.stats
    ws = loc.warm_start
    # the paper's warm start given as start= is the same solve, bit for bit
    start = {"k_N_per_m": ws.k_N_per_m.tolist(), "T0_N": ws.T0_N.tolist(), "pulley_scale": [1.0, 1.0]}
    given = size_ccl(arr, 2.5, search="local", start=start)
    assert_same_data(given.table, loc.table)
    assert given.stats["objective"] == loc.stats["objective"]
    # a start= is a local solve with the default search too
    other = size_ccl(arr, 2.5, start={**start, "k_N_per_m": [2e4, 2e4]})
    assert other.success and other.local_optima is None and "search_points" not in other.stats
    assert other.stats["objective"] != loc.stats["objective"]  # another start, another basin (measured 8.93 N)
    with pytest.raises(ValueError, match="field 'start'"):
        size_ccl(arr, 2.5, search="local", start={"k_N_per_m": [1e4]})


def test_stats_say_where_a_local_solve_started():
    arr = ccl_opt.paper_array(2)
    paper = size_ccl(arr, 2.5, search="local")
    cold = size_ccl(arr, 2.5, search="local", warm_start="cold")
    given = size_ccl(arr, 2.5, search="local", start={"k_N_per_m": [5e3], "T0_N": [3.0], "pulley_scale": [1.5]})
    starts = [d.stats["start"] for d in (paper, cold, given)]
    assert len({repr(s) for s in starts}) == 3, starts


# -- reproducibility ------------------------------------------------------------------------
CHILD = """
import json, sys
import ccl_opt
from ccl_opt.sizing import size_ccl

d = size_ccl(ccl_opt.paper_array(3), 2.5, workers=int(sys.argv[1]))
hexed = lambda v: v.hex() if isinstance(v, float) else v
print(json.dumps({"objective": hexed(d.stats["objective"]), "status": d.status,
                  "table": {c: [hexed(v) for v in d.table[c].tolist()] for c in d.table.columns}}))
"""


def _fingerprint(d) -> dict:
    hexed = (lambda v: v.hex() if isinstance(v, float) else v)
    return {"objective": hexed(d.stats["objective"]), "status": d.status,
            "table": {c: [hexed(v) for v in d.table[c].tolist()] for c in d.table.columns}}


@pytest.mark.slow
def test_the_same_call_gives_the_same_design_in_fresh_processes_and_with_1_or_2_workers(paper3_design):
    """size_ccl(paper_array(3), 2.5): every column of the table and stats["objective"] bit
    for bit (float.hex) in two fresh processes with workers=1, one with workers=2, and
    this process (where the design was computed with a progress callable)."""
    runs = []
    for workers in (1, 1, 2):
        out = subprocess.run([sys.executable, "-c", CHILD, str(workers)], cwd=ROOT, capture_output=True, text=True,
                             timeout=900)
        assert out.returncode == 0, out.stderr
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    here = _fingerprint(paper3_design)
    assert here["status"] == "Solve_Succeeded"
    for r in runs:
        assert r == here


# -- the grid ---------------------------------------------------------------------------------
def test_the_design_is_grid_converged(paper3_design):
    """The default n = 3 design re-scored on the problem's own transcription (latch time,
    T0 = max |dF| over the tightened limit) with 2x and 4x the NLP's steps per period of
    the fastest mode: sum T0 and the asynchronous ratio move by far less than the 0.5 %
    target (measured: 2e-6 and 1.6e-6)."""
    d = paper3_design
    arr = ccl_opt.paper_array(3)
    out = {}
    for factor in (1, 2, 4):
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(P, "NLP_STEPS_PER_FASTEST_PERIOD", P.NLP_STEPS_PER_FASTEST_PERIOD * factor)
            prob, w = sizing_problem(arr)
            z = w[: prob.nz].copy()
            for i in range(prob.m):
                z[prob.index["k"][i]] = np.log10(d.table.k_N_per_m[i] / prob.ref[0])
                z[prob.index["s"][i]] = d.table.pulley_scale[i]
            w2, f, ratio = S.score(prob, z)
            out[factor] = (float(np.sum(prob.design(w2)["T0"])), ratio, sum(prob.scenarios[0].steps))
    assert out[2][2] >= 1.9 * out[1][2] and out[4][2] >= 1.9 * out[2][2]
    assert out[1][0] == pytest.approx(d.sum_T0_N, rel=1e-5)
    for factor in (2, 4):
        assert abs(out[factor][0] / out[1][0] - 1) < 1e-4, out
        assert abs(out[factor][1] - out[1][1]) < 1e-4, out


@pytest.mark.slow
def test_doubling_the_nlp_grid_changes_the_design_by_at_most_half_a_percent(paper3_design, monkeypatch):
    """The grid target: doubling the NLP's grid changes sum T0 by at most 0.5 %. The NLP's
    steps per period of the fastest mode doubled; the sampled stage's own grid kept (its
    steps per period are NLP_STEPS / SCAN_STEPS_PER_PERIOD of the NLP's step)."""
    monkeypatch.setattr(P, "NLP_STEPS_PER_FASTEST_PERIOD", 2 * P.NLP_STEPS_PER_FASTEST_PERIOD)
    monkeypatch.setattr(S, "NLP_STEPS", 2 * S.NLP_STEPS)
    fine = size_ccl(ccl_opt.paper_array(3), 2.5)
    assert fine.success and fine.stats["N"] >= 1.9 * paper3_design.stats["N"]
    assert abs(fine.sum_T0_N / paper3_design.sum_T0_N - 1) <= TARGET, (fine.sum_T0_N, paper3_design.sum_T0_N)


def test_n_steps_sets_the_nlp_grid():
    arr = ccl_opt.paper_array(3)
    for n in (768, 1536):
        d = size_ccl(arr, 2.5, search="local", n_steps=n)
        assert d.stats["N"] == n, (n, d.stats["N"])


def test_an_inactive_allowable_load_keeps_the_design(paper3_design):
    d = size_ccl(ccl_opt.paper_array(3), 2.5, allowable_load_N=1e4)
    assert d.success
    assert abs(d.sum_T0_N / paper3_design.sum_T0_N - 1) <= TARGET, (d.sum_T0_N, paper3_design.sum_T0_N)


@pytest.mark.slow
def test_a_restriction_that_holds_the_default_optimum_finds_it(paper3_design):
    assert list(paper3_design.table.pulley_scale) == pytest.approx([2.0, 2.0], rel=1e-8)
    arr = ccl_opt.paper_array(3).scaled_pulleys(2.0)
    d = size_ccl(arr, 2.5, pulley="fixed", stiffness_bounds_N_per_m=(1e3, 1e5))
    assert d.success
    assert d.sum_T0_N <= paper3_design.sum_T0_N * (1 + TARGET), (d.sum_T0_N, paper3_design.sum_T0_N)


# -- the lock plan ------------------------------------------------------------------------------
def test_replanning_gives_the_plan_from_scratch_with_every_hinge_once():
    arr = locked_array()
    prob, w = sizing_problem(arr, dk=-0.5)
    assert prob.scenarios[0].plan == (2, 1, 3, 0)
    w = w.copy()
    w[[j for j in prob.index["k"]]] -= 0.6
    again = L.plan_scenario(prob, w, 0)
    replanned = prob.scenarios[0].plan
    fresh, _ = sizing_problem(arr)
    z = w[: prob.nz]
    fresh.set_scenarios([nominal_scenario(arr)])
    L.plan_scenario(fresh, np.r_[z, np.sum(again[prob.nz:])], 0)
    assert len(set(replanned)) == len(replanned), replanned
    assert replanned == fresh.scenarios[0].plan


def test_a_replanning_keeps_the_grid_of_a_plan_with_a_short_phase():
    """A lock a few ms after the one before makes a phase shorter than CHUNK steps, so its
    step is finer than the grid's: the re-planning after a solve (solve_local) takes the
    coarsest phase's step, the one the grid was built for, and keeps the grid's size (on
    the finest, the robust locked wing's scenarios grew from 2,400 steps to 31,500-65,100)."""
    from ccl_opt.sizing.transcription import CHUNK

    arr = locked_array()
    prob, w = sizing_problem(arr, dk=-0.5)
    plan = prob.scenarios[0].plan
    taus = list(w[prob.tau_index[0]] * prob.ref[2])
    h = min(taus) / (4 * CHUNK)  # a grid on which every phase has at least 4 CHUNK steps
    taus_short = list(taus)
    taus_short[0] = 0.5 * CHUNK * h  # but one phase, shorter than CHUNK steps of h
    w = L.set_plan(prob, w, 0, plan, taus_short, h)
    steps = prob.scenarios[0].steps
    assert steps[0] == CHUNK and taus_short[0] / steps[0] < 0.6 * h
    assert L._phase_step(prob, w, 0) == pytest.approx(max(t / N for t, N in zip(taus_short, steps)))
    assert h * 0.9 < L._phase_step(prob, w, 0) <= h
    L.set_plan(prob, w, 0, plan, taus_short, L._phase_step(prob, w, 0))
    assert sum(prob.scenarios[0].steps) <= sum(steps) + CHUNK * len(plan)


# -- stability --------------------------------------------------------------------------------
def test_a_solve_whose_objective_rises_above_its_cap_stops_there_with_its_status():
    """``objective_cap``: IPOPT is stopped at the first iteration whose objective exceeds
    it, and the solve says so (status, stats) and hands back that iterate; without a cap
    the same solve runs to its optimum."""
    from ccl_opt.sizing.nominal import local_start

    prob, w = sizing_problem(ccl_opt.paper_array(3))
    w = local_start(prob, w[: prob.nz])  # T0 from its peak tensions, as a local solve starts
    f0 = prob.objective(w)
    free = L.solve_local(prob, w, L.new_stats(), grid=False)
    assert free.ok and prob.objective(free.w) < f0
    stats = L.new_stats()
    capped = L.solve_local(prob, w, stats, grid=False, objective_cap=0.5 * f0)  # the start is above it
    assert capped.status == L.OBJECTIVE_ABOVE_CAP and not capped.ok
    assert stats["objective_capped"] == 1 and stats["iterations"] <= 1
    assert stats["objective_peak"] > 0.5 * f0
    assert np.all(np.isfinite(capped.w))


def test_a_solve_whose_converged_round_is_above_its_converged_cap_stops_after_that_round():
    """``converged_cap`` (N of total pretension): checked on converged node rounds only, so
    a cap below the optimum stops the solve after its first round, with that round's
    converged iterate, and a cap above the optimum changes nothing (same iterate, same
    status)."""
    from ccl_opt.sizing.nominal import local_start

    prob, w = sizing_problem(ccl_opt.paper_array(3))
    w = local_start(prob, w[: prob.nz])
    free_stats = L.new_stats()
    free = L.solve_local(prob, w, free_stats, grid=False)
    t_opt = float(np.sum(prob.design(free.w)["T0"]))
    assert free.ok and free_stats["node_refinements"] >= 1  # a solve with more than one round
    stats = L.new_stats()
    low = L.solve_local(prob, w, stats, grid=False, converged_cap=0.5 * t_opt)
    assert low.status == L.CONVERGED_ABOVE_CAP and not low.ok
    assert stats["node_refinements"] == 0 and 0 < stats["iterations"] < free_stats["iterations"]
    assert float(np.sum(prob.design(low.w)["T0"])) > 0.5 * t_opt
    high = L.solve_local(prob, w, L.new_stats(), grid=False, converged_cap=1.01 * t_opt)
    assert high.status == free.status
    np.testing.assert_array_equal(high.w, free.w)


def test_the_search_stops_no_quick_solve_of_a_paper_array_at_its_objective_cap(paper3_design):
    """The cap (SEARCH_OBJECTIVE_CAP x the start's objective) stops only runaways: on paper
    n = 3 no quick solve meets it, and every quick solve's peak objective is recorded."""
    lo = paper3_design.local_optima
    assert L.OBJECTIVE_ABOVE_CAP not in set(lo.status)
    assert paper3_design.stats["search_capped"] == 0


# -- warm-started node rounds ------------------------------------------------------------------
def _converged_subset_solve(n=3):
    from ccl_opt.sizing.nominal import local_start

    prob, w = sizing_problem(ccl_opt.paper_array(n))
    w = local_start(prob, w[: prob.nz])
    subsets = [prob.windows_at(w, 0, L.WINDOW_ALPHA)]
    stats = L.new_stats()
    sol = L._ipopt(prob, w, subsets, stats)
    assert sol.ok, sol.status
    return prob, subsets, sol, stats


def test_carried_multipliers_keep_every_row_by_its_window_and_family_and_start_new_rows_at_zero():
    """carried_multipliers: on the same layout the multipliers come back exactly; with a
    window added (and the rows in another order) every old row keeps its own multiplier
    and the new window's rows start at zero."""
    prob, subsets, sol, _ = _converged_subset_solve()
    lam = sol.res["lam_g"]
    assert np.array_equal(L.carried_multipliers(sol, sol.layout), lam)
    assert np.count_nonzero(np.abs(lam) > 1e-8) > 0  # some rows are active: the check has content
    win = subsets[0]
    extra = win[:1].copy()
    extra[0, 2:] = [0, 1]  # a window over the first step of the first window's signal
    assert not any(np.array_equal(extra[0], r) for r in win)
    new = np.vstack([extra, win[::-1]])
    lay = prob.layout([new])
    got = L.carried_multipliers(sol, lay)
    bo, bn = sol.layout["blocks"][0], lay["blocks"][0]
    assert np.array_equal(got[:bn["path_start"]], lam[:bo["path_start"]])  # the event rows
    old = {(tuple(bo["windows"][wi]), f): lam[bo["path_start"] + r]
           for r, (wi, f) in enumerate(zip(bo["row_window"], bo["row_family"]))}
    for r, (wi, f) in enumerate(zip(bn["row_window"], bn["row_family"])):
        key = (tuple(bn["windows"][wi]), f)
        assert got[bn["path_start"] + r] == (old[key] if key in old else 0.0)
    assert sum(key not in old for key in zip(map(tuple, bn["windows"][bn["row_window"]]), bn["row_family"])) >= 1


def test_a_warm_round_from_a_converged_subset_solve_stays_there_in_fewer_iterations_than_a_fresh_run():
    """A node round warm-started (WARM_ROUND_IPOPT, the carried multipliers) from a
    converged solve of the same rows ends at the same design in at most half the iterations
    of a fresh IPOPT run from the same point, which first moves away (its adaptive barrier)."""
    prob, subsets, sol, _ = _converged_subset_solve()
    warm_stats, fresh_stats = L.new_stats(), L.new_stats()
    warm = L._ipopt(prob, sol.w, subsets, warm_stats, prev=sol)
    fresh = L._ipopt(prob, sol.w, subsets, fresh_stats)
    assert warm.ok and fresh.ok
    # measured on paper n = 3: 5 iterations warm, 16 fresh (59 for the first solve)
    assert 2 * warm_stats["iterations"] <= fresh_stats["iterations"], (warm_stats, fresh_stats)
    assert prob.objective(warm.w) == pytest.approx(prob.objective(sol.w), rel=1e-6)


def test_the_robust_stage_takes_no_nominal_optimum_heavier_than_its_candidate_ratio():
    """robust._candidates: the nominal design, then the distinct feasible local optima up to
    ROBUST_CANDIDATE_RATIO x its sum T0 (a runaway quick solve's heavy optimum is left out)."""
    import pandas as pd

    from ccl_opt.sizing import robust as R

    class Nominal:
        table = pd.DataFrame({"k_N_per_m": [2e3, 3e3], "T0_N": [2.0, 3.0], "pulley_scale": [2.0, 2.0]})
        local_optima = pd.DataFrame({
            "feasible": [True, True, False, True],
            "sum_T0_N": [5.0, 40.0, 12.0, 51.0],
            "k_N_per_m": [(2e3, 3e3), (9e3, 9e3), (5e4, 5e4), (1e5, 1e5)],
            "T0_N": [(2.0, 3.0), (20.0, 20.0), (6.0, 6.0), (25.0, 26.0)],
            "pulley_scale": [(2.0, 2.0)] * 4})

    got = R._candidates(Nominal())
    assert [tuple(c[0]) for c in got] == [(2e3, 3e3), (9e3, 9e3)]  # 51 N > 10 x 5 N: left out


def _body(arr, i, **rel):
    b = arr.bodies[i]
    nb = replace(b, **{k: getattr(b, k) * (1 + v) for k, v in rel.items()})
    return replace(arr, bodies=arr.bodies[:i] + (nb,) + arr.bodies[i + 1:])


def _hinge(arr, i, **rel):
    h = arr.hinges[i]
    nh = replace(h, **{k: getattr(h, k) * (1 + v) for k, v in rel.items()})
    return replace(arr, hinges=arr.hinges[:i] + (nh,) + arr.hinges[i + 1:])


@pytest.mark.slow  # two global searches (8 s)
def test_a_1e_12_change_of_the_yoke_length_keeps_the_design(paper3_design):
    """The stability target: a 1e-12 relative change of one input moves the default design's sum T0
    by at most 0.5 % (measured on paper n = 3: 1.3e-13)."""
    d = size_ccl(_body(ccl_opt.paper_array(3), 0, length_m=1e-12), 2.5)
    assert d.success
    assert abs(d.sum_T0_N / paper3_design.sum_T0_N - 1) <= TARGET


@pytest.mark.slow
@pytest.mark.parametrize("change", ["yoke length -1e-12", "panel 2 mass", "yoke inertia", "root spring",
                                    "panel spring 2", "pulley radius"])
def test_a_1e_12_change_of_any_input_keeps_the_design(paper3_design, change):
    """The same target for more inputs (measured: every change within 6e-13)."""
    a = ccl_opt.paper_array(3)
    arr = {"yoke length -1e-12": lambda: _body(a, 0, length_m=-1e-12),
           "panel 2 mass": lambda: _body(a, 2, mass_kg=1e-12),
           "yoke inertia": lambda: _body(a, 0, inertia_kgm2=1e-12),
           "root spring": lambda: _hinge(a, 0, stiffness_Nm_per_rad=1e-12),
           "panel spring 2": lambda: _hinge(a, 1, stiffness_Nm_per_rad=1e-12),
           "pulley radius": lambda: a.scaled_pulleys(1 + 1e-12)}[change]()
    d = size_ccl(arr, 2.5)
    assert d.success
    assert abs(d.sum_T0_N / paper3_design.sum_T0_N - 1) <= TARGET


@pytest.mark.slow
def test_the_locked_wing_is_stable_under_a_1e_12_change_of_its_yoke_length():
    """studies/size_locked_wing.yaml (5 bodies, perfect locks, bearing friction, 60 mm
    pulleys): its default design is verified, and a 1e-12 relative change of the yoke
    length moves its sum T0 by at most 0.5 % (measured: 47.3432390836 N both, 5.2e-13,
    in 580 and 504 IPOPT iterations)."""
    from ccl_opt.array import DEG
    from ccl_opt.study.schema.loader import load_study

    st = load_study(ROOT / "studies" / "size_locked_wing.yaml")
    arr, _ = st.array.build()
    opts = st.sizing_options()
    base = size_ccl(arr, st.max_async / DEG, **opts)
    assert base.success, base.failure
    moved = size_ccl(_body(arr, 0, length_m=1e-12), st.max_async / DEG, **opts)
    assert moved.success, moved.failure
    assert abs(moved.sum_T0_N / base.sum_T0_N - 1) <= TARGET
