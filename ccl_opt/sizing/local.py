"""One local solve of the sizing problem (:class:`ccl_opt.sizing.problem.SizingProblem`):
IPOPT through CasADi on node subsets, refined until the solution meets every path
constraint at every node of every scenario, on a grid fine enough for the solution's
stiffness, with the event plan (lock order) the solution's own motion has.

Why the subset refinement is sufficient: the subset problem is a relaxation of the
all-node problem; if its local solution meets the rows at every node, every
all-node-feasible point near it is subset-feasible, so it is also a local solution of the
all-node problem (the omitted rows get zero multipliers).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from ccl_opt.processes import raise_deferred, shielded
from ccl_opt.sizing.problem import LABELS, Rows, SizingProblem, scenario_array
from ccl_opt.sizing.transcription import steps_for

#: IPOPT return statuses that count as a solved problem
SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: the status of a solve whose node refinement ran out of rounds with rows still violated
NODES_NOT_CONVERGED = "Node_Refinement_Not_Converged"
#: status of a solve stopped because its objective rose above its ``objective_cap``
OBJECTIVE_ABOVE_CAP = "Objective_Above_Cap"
#: status of a solve stopped because a converged node round already needs more total
#: pretension than its ``converged_cap`` (the later node rounds only add rows)
CONVERGED_ABOVE_CAP = "Converged_Above_Cap"
#: scaled violation below which a node counts as meeting its rows
FEAS_TOL = 1e-7
#: node-refinement rounds of one solve
MAX_NODE_ROUNDS = 8
#: re-plannings of the lock order in one solve
MAX_PLAN_ROUNDS = 4
#: node rounds after the first start from the previous round's solution with its row and
#: bound multipliers (:func:`carried_multipliers`, WARM_ROUND_IPOPT) instead of a fresh
#: IPOPT run, whose adaptive barrier first pushes the pretension up (docs/findings.md).
#: Measured, default search on paper n = 3..6, warm against fresh rounds: 7.59 N both (294
#: IPOPT iterations against 438); 13.73 N against 14.29 N (1,258; 1,493); 10.88 N both
#: (931; 1,226); 15.74 N against 17.62 N (1,572; 2,376)
WARM_ROUNDS = True
#: grid headroom: a refined grid takes this much more than the solution needs
GRID_HEADROOM = 1.1


#: IPOPT's push of the start into the interior: its default (1e-2) moves a start off the
#: narrow feasible basins of this problem (a 2 % change of one stiffness moves the async
#: ratio by 2.5 % at n = 4). Measured, default search, 1e-8 against 1e-2: n = 3 7.59 N both;
#: n = 4 14.29 N against 13.25 N; n = 5 10.88 N against 11.31 N; n = 6 17.62 N verified
#: against no converged polish (a failed design). search="local" at n = 3: from the paper's
#: start 7.59 N against 16.77 N, from the cold start solved against Maximum_Iterations_Exceeded.
SMALL_PUSH = {"bound_push": 1e-8, "bound_frac": 1e-8}


def ipopt_options(opt, extra: dict | None = None) -> dict:
    d = {"hessian_approximation": "limited-memory", "tol": 1e-8, "acceptable_tol": 1e-6, "max_iter": 300,
         "print_level": 0, "sb": "yes", "nlp_scaling_method": "none",
         # many path rows: their barrier terms would swamp an O(1) objective in the first
         # iterations and push T0 away; weight the objective up
         "obj_scaling_factor": 1000.0,
         # few variables: a longer quasi-Newton memory cuts the iterations
         "limited_memory_max_history": 30,
         "constr_viol_tol": 1e-9, "acceptable_constr_viol_tol": 1e-8, **SMALL_PUSH}
    d.update(extra or {})
    d.update(opt.ipopt)
    return d


@dataclass
class Solved:
    """The outcome of one local solve: the last iterate ``w``, IPOPT's ``status``, its result
    dict ``res`` (x, f, g, lam_g, lam_x) and the row ``layout`` of the last subset problem."""

    w: np.ndarray
    status: str
    res: dict | None
    layout: dict | None
    subsets: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.status in SUCCESS


def new_stats() -> dict:
    return {"iterations": 0, "solve_s": 0.0, "node_refinements": 0, "grid_refinements": 0, "plan_changes": 0,
            "subset_sizes": [], "N_history": [], "evaluations": {}}


# -- phase durations and plans --------------------------------------------------------------
def solve_phase_duration(prob: SizingProblem, w: np.ndarray, j: int, k: int, iters: int = 40) -> np.ndarray:
    """w with scenario j's phase-k duration set so that its event residual is 0: the
    event hinge is on the stowed side before its event and past it after, so the duration
    is bracketed (doubled until the residual changes sign), then found by the Illinois
    form of regula falsi on that phase's grid; the grid is then set for the duration found
    and the root polished on it. The earlier phases stay as they are."""
    col = prob.tau_index[j][k]
    lo_b, hi_b = prob.lbw[col], prob.ubw[col]

    def f(v):
        wv = w.copy()
        wv[col] = v
        return float(prob.event_residuals(wv, j)[k])

    for rnd in range(2):
        a = float(w[col])
        fa = f(a)
        if not math.isfinite(fa):
            return w
        if abs(fa) < 1e-14:
            break
        b, fb = a, fa
        if fa > 0:  # not there yet: longer until past it
            for _ in range(12):
                a, fa = b, fb
                b = min(hi_b, b * 2.0)
                fb = f(b)
                if fb <= 0 or b >= hi_b:
                    break
        else:  # past it: shorter until not there yet
            for _ in range(40):
                b, fb = a, fa
                a = max(lo_b, a * 0.5)
                fa = f(a)
                if fa >= 0 or a <= lo_b:
                    break
        if not (fa >= 0 >= fb) or not (math.isfinite(fa) and math.isfinite(fb)):
            w = w.copy()
            w[col] = b
            return w
        side = 0
        for _ in range(iters):
            c = b - fb * (b - a) / (fb - fa) if fb != fa else 0.5 * (a + b)
            fc = f(c)
            if abs(fc) < 1e-14 or abs(b - a) <= 1e-15 * abs(b):
                a = b = c
                break
            if fc > 0:
                a, fa = c, fc
                if side == -1:
                    fb *= 0.5
                side = -1
            else:
                b, fb = c, fc
                if side == 1:
                    fa *= 0.5
                side = 1
        w = w.copy()
        w[col] = c if abs(fc) <= min(abs(fa), abs(fb)) else (a if abs(fa) < abs(fb) else b)
        # the grid for the duration found, then once more on it
        if rnd == 0 and prob.opt.n_steps is None:
            sc = prob.scenarios[j]
            h = float(np.min([t / N for t, N in zip(w[prob.tau_index[j]] * prob.ref[2], sc.steps)]))
            h_old = float(w[col] * prob.ref[2] / sc.steps[k])
            need = steps_for(float(w[col] * prob.ref[2]), min(h, h_old) if k else h_old)
            if need != sc.steps[k]:
                steps = list(sc.steps)
                steps[k] = need
                scs = list(prob.scenarios)
                scs[j] = replace(sc, steps=tuple(steps))
                prob.set_scenarios(scs)
                continue
        break
    return w


def set_plan(prob: SizingProblem, w: np.ndarray, j: int, plan: tuple, taus_s: list, h_target: float) -> np.ndarray:
    """Scenario j with ``plan`` and phase durations ``taus_s`` (s) on steps of at most
    ``h_target`` (with ``n_steps`` given: that many steps in all, shared by the phases in
    proportion to their durations); returns the w of the new layout (the other entries kept)."""
    old_idx = [list(ix) for ix in prob.tau_index]
    scs = list(prob.scenarios)
    if prob.opt.n_steps is not None:
        total = float(np.sum(taus_s))
        h_target = total / prob.opt.n_steps
    steps = tuple(steps_for(t, h_target) for t in taus_s)
    scs[j] = replace(scs[j], plan=tuple(plan), steps=steps)
    prob.set_scenarios(scs)
    w2 = np.empty(prob.nw)
    w2[: prob.nz] = w[: prob.nz]
    for jj, ix in enumerate(prob.tau_index):
        if jj == j:
            w2[ix] = np.asarray(taus_s) / prob.ref[2]
        else:
            w2[ix] = w[old_idx[jj]]
    return np.clip(w2, prob.lbw, prob.ubw)


def plan_scenario(prob: SizingProblem, w: np.ndarray, j: int, h_target: float | None = None,
                  max_events: int | None = None) -> np.ndarray:
    """Scenario j's event plan and phase durations from its own motion at the design of w:
    starting from one phase ending at the latch of hinge 1, every perfect lock that engages
    earlier (a lock hinge reaching theta = 0 before its phase ends) is inserted as an event,
    in the order the motion reaches them, each phase's duration found by secant steps on
    its event. Returns the new w (prob's scenario j updated)."""
    if h_target is None:
        h_target = prob.step_target(w, j)
    sc = prob.scenarios[j]
    Tf = float(np.sum(w[prob.tau_index[j]])) * prob.ref[2]
    plan, taus = (0,), [Tf]
    if tuple(sc.plan) != (0,) and len(prob.tau_index[j]) == len(sc.plan):
        plan, taus = tuple(sc.plan), list(w[prob.tau_index[j]] * prob.ref[2])
    max_events = prob.n if max_events is None else max_events
    for _ in range(max_events + 1):
        w = set_plan(prob, w, j, plan, taus, h_target)
        for k in range(len(plan)):
            w = solve_phase_duration(prob, w, j, k)
        ev = prob.evaluate(w, j)
        taus = list(w[prob.tau_index[j]] * prob.ref[2])
        hit = _first_crossing(prob, ev, j)
        if hit is None:
            return w
        k, h, tc = hit  # hinge h reaches 0 at time tc inside phase k
        if h in plan[k + 1:]:  # it locks earlier than planned: its old event goes, its phase joins the next
            kk = plan.index(h, k + 1)
            taus = taus[:kk] + [taus[kk] + taus[kk + 1]] + taus[kk + 2:]
            plan = plan[:kk] + plan[kk + 1:]
        start = float(np.sum(taus[:k]))
        plan = plan[:k] + (h,) + plan[k:]
        # the rest of the phase: at least a tenth of the reference time (the secant brackets it)
        rest = max(taus[k] - (tc - start), 0.1 * prob.ref[2])
        taus = taus[:k] + [tc - start, rest] + taus[k + 1:]
    return w


def _first_crossing(prob: SizingProblem, ev: dict, j: int):
    """(phase, hinge, time) of the earliest node where an unlocked lock hinge is past 0,
    before its phase's own event; None if none is."""
    if not prob.lock_hinges:
        return None
    sc = prob.scenarios[j]
    ot = prob.overtravel_values(ev["theta"], j)  # > 0 past the lock
    t = ev["t"]
    bounds = np.cumsum([0] + [N + (0 if k == 0 else 1) for k, N in enumerate(sc.steps)])
    best = None
    for r, h in enumerate(prob.lock_hinges):
        if h == 0:  # hinge 1's latch ends the deployment: always the last event
            continue
        for k in range(len(sc.plan)):
            a, b = bounds[k], bounds[k + 1]
            seg = ot[r, a:b - 1]  # the phase's nodes before its own event node
            if sc.plan[k] == h or h in sc.plan[:k]:  # its own event, or locked already
                continue
            idx = np.nonzero(seg > 0)[0]
            if idx.size:
                i = a + int(idx[0])
                # linear interpolation between the node before and this one
                v0 = ot[r, i - 1] if i > a else -1.0
                v1 = ot[r, i]
                t0 = t[i - 1] if i > 0 else 0.0
                tc = t0 + (t[i] - t0) * (-v0) / (v1 - v0) if v1 != v0 else t[i]
                if best is None or tc < best[2]:
                    best = (k, h, float(tc))
                break
    return best


# -- the solve --------------------------------------------------------------------------------
#: the initial peak windows take the node peaks of |async_i| above this fraction of the
#: limit and of |dF_i| above this fraction of its largest value (the rows that can become
#: active; every other violated peak joins in the refinement)
WINDOW_ALPHA = 0.3


class _Iterations(ca.Callback):
    """CasADi's ``iteration_callback`` of nlpsol: once per IPOPT iteration, a plain dict to
    ``SizingOptions.progress`` (iteration, objective, inf_pr the largest row violation,
    round, N, stage). Stops IPOPT on a signal (or an error of the progress function),
    which the solve raises once IPOPT returns, and, given an ``objective_cap``, once the
    objective exceeds it (``capped`` is then True)."""

    def __init__(self, prob: SizingProblem, lay: dict, stats: dict, objective_cap: float | None = None):
        ca.Callback.__init__(self)
        self.prob, self.lay, self.stats = prob, lay, stats
        self.iteration = 0
        self.objective_cap, self.capped = objective_cap, False
        self.construct("ccl_sizing_progress", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        name = ca.nlpsol_out(i)
        if name == "f":
            return ca.Sparsity.scalar()
        if name in ("x", "lam_x"):
            return ca.Sparsity.dense(self.prob.nw)
        if name in ("g", "lam_g"):
            return ca.Sparsity.dense(self.lay["ng"])
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        g = np.array(arg[ca.nlpsol_out().index("g")]).ravel()
        viol = float(np.max(np.r_[0.0, self.lay["lbg"] - g, g - self.lay["ubg"]])) if g.size else 0.0
        st = self.stats
        info = {"kind": "iteration", "iteration": self.iteration, "objective": float(arg[ca.nlpsol_out().index("f")]),
                "inf_pr": viol, "round": st["node_refinements"] + st["grid_refinements"],
                "grid": st["grid_refinements"], "nodes": st["node_refinements"],
                "N": int(sum(sum(sc.steps) for sc in self.prob.scenarios)), "stage": st.get("stage", "solve")}
        self.iteration += 1
        try:
            if self.prob.opt.progress is not None:
                self.prob.opt.progress(info)
            raise_deferred()  # a signal received during the iteration: IPOPT stops here
        except BaseException as exc:
            if self.prob.interrupted is None:
                self.prob.interrupted = exc
            return [1]
        st["objective_peak"] = max(st.get("objective_peak", -math.inf), info["objective"])
        if self.objective_cap is not None and info["objective"] > self.objective_cap:
            self.capped = True
            return [1]
        return [0]


def carried_multipliers(prev: Solved, lay: dict) -> np.ndarray:
    """The row multipliers of ``prev`` carried to the rows of layout ``lay``: an event row
    by its scenario and place, a window row by its scenario, window (signal, sign, first
    and last node) and family, a design row by its place; zero for a row ``prev`` did not
    have."""
    old, lam = prev.layout, prev.res["lam_g"]
    out = np.zeros(lay["ng"])
    for bo, bn in zip(old["blocks"], lay["blocks"]):
        if bo["n_events"] == bn["n_events"]:
            out[bn["start"]:bn["start"] + bn["n_events"]] = lam[bo["start"]:bo["start"] + bo["n_events"]]
        keyed = {}
        for r, (wi, fam) in enumerate(zip(bo["row_window"], bo["row_family"])):
            keyed[(tuple(bo["windows"][wi]), fam)] = lam[bo["path_start"] + r]
        for r, (wi, fam) in enumerate(zip(bn["row_window"], bn["row_family"])):
            out[bn["path_start"] + r] = keyed.get((tuple(bn["windows"][wi]), fam), 0.0)
    a, b = old["design"]["start"], lay["design"]["start"]
    if old["ng"] - a == lay["ng"] - b:
        out[b:] = lam[a:]
    return out


#: IPOPT options of a node round warm-started from the previous round's solution: its
#: multipliers kept, the start not pushed inside
WARM_ROUND_IPOPT = {"warm_start_init_point": "yes", "warm_start_bound_push": 1e-9, "warm_start_bound_frac": 1e-9,
                    "warm_start_mult_bound_push": 1e-9, "warm_start_slack_bound_push": 1e-9,
                    "warm_start_slack_bound_frac": 1e-9, "mu_init": 1e-6}


def _ipopt(prob: SizingProblem, w: np.ndarray, subsets: list, stats: dict, box=None, extra=None,
           objective_cap: float | None = None, prev: Solved | None = None) -> Solved:
    lay = prob.layout(subsets)
    rows = Rows(prob, lay)
    x = ca.MX.sym("w", prob.nw)
    nlp = {"x": x, "f": prob.objective_symbolic(x), "g": rows(x)}
    # show_eval_warnings off: a signal that stops a solve inside the Python rows makes CasADi
    # print an evaluation warning on the user's terminal; a genuine evaluation failure is
    # reported by IPOPT's status (Invalid_Number_Detected, a restoration failure)
    warm = prev is not None and prev.res is not None and prev.layout is not None
    opts = {"ipopt": ipopt_options(prob.opt, {**(extra or {}), **(WARM_ROUND_IPOPT if warm else {})}),
            "print_time": False, "show_eval_warnings": False}
    cb = None
    if prob.opt.progress is not None or objective_cap is not None:
        opts["iteration_callback"] = cb = _Iterations(prob, lay, stats, objective_cap)
    solver = ca.nlpsol("ccl_sizing", "ipopt", nlp, opts)
    lo, hi = box if box is not None else (prob.lbw, prob.ubw)
    lo, hi = lo[: prob.nw], hi[: prob.nw]
    t0 = time.perf_counter()
    prob.interrupted = None
    # shielded: a signal's handler defers its exception instead of raising it inside
    # CasADi's C++ code (which would print a KeyboardInterruptException warning and go on);
    # the next row evaluation finds it and stops IPOPT (Problem.stop_with), raised below
    with shielded():
        try:
            args = dict(x0=np.clip(w, lo, hi), lbx=lo, ubx=hi, lbg=lay["lbg"], ubg=lay["ubg"])
            if warm:
                args.update(lam_x0=prev.res["lam_x"], lam_g0=carried_multipliers(prev, lay))
            res = solver(**args)
        except RuntimeError:
            if prob.interrupted is None:
                raise
            res = None
        if prob.interrupted is not None:  # a signal inside a callback: out of IPOPT, raised here
            exc, prob.interrupted = prob.interrupted, None
            raise exc
    stats["solve_s"] += time.perf_counter() - t0
    st = solver.stats()
    stats["iterations"] += int(st.get("iter_count", 0))
    for key, val in st.items():
        if key.startswith("n_call_"):
            stats["evaluations"][key] = stats["evaluations"].get(key, 0) + int(val)
    stats["subset_sizes"].append(int(lay["ng"]))
    res = {k: np.array(v).ravel() for k, v in res.items()}
    # IPOPT relaxes its bounds by 1e-8 (bound_relax_factor): the design kept inside them
    x = np.clip(res["x"], lo, hi)
    status = OBJECTIVE_ABOVE_CAP if cb is not None and cb.capped else st.get("return_status", "unknown")
    if cb is not None and cb.capped:
        stats["objective_capped"] = stats.get("objective_capped", 0) + 1
    return Solved(x, status, res, lay, [np.array(S) for S in subsets])


def solve_local(prob: SizingProblem, w: np.ndarray, stats: dict | None = None, grid: bool = True,
                tol: float = FEAS_TOL, box=None, node_rounds: int = MAX_NODE_ROUNDS, ipopt: dict | None = None,
                objective_cap: float | None = None, converged_cap: float | None = None) -> Solved:
    """Solve from w (see the module docstring): node refinement until every node of every
    scenario meets its rows (each round after the first warm-started from the last, with
    WARM_ROUNDS); then, with ``grid``, the grid checked against the solution's
    stiffness (refined and re-solved if too coarse) and the lock order against its motion
    (re-planned and re-solved if it changed). ``objective_cap``: an IPOPT run whose
    objective exceeds it is stopped (status OBJECTIVE_ABOVE_CAP). ``converged_cap`` (N):
    a solve whose converged node round has a total pretension above it stops there (status
    CONVERGED_ABOVE_CAP): the node refinements only add rows, so they would not bring it
    below (a grid or lock-plan change could move it either way; the cap is a heuristic
    there). Never raises on a failed solve."""
    stats = new_stats() if stats is None else stats
    subsets = [prob.windows_at(w, j, WINDOW_ALPHA) for j in range(len(prob.scenarios))]
    sol = Solved(w, "not solved", None, None)
    for _ in range(MAX_PLAN_ROUNDS + prob.opt.max_refinements + 1):
        prev = None
        for _r in range(node_rounds):
            sol = _ipopt(prob, w, subsets, stats, _box(prob, box), ipopt, objective_cap,
                         prev if WARM_ROUNDS else None)
            prev = sol
            w = sol.w
            if not sol.ok:
                return sol
            if converged_cap is not None and float(np.sum(prob.design(w)["T0"])) > converged_cap:
                return replace(sol, status=CONVERGED_ABOVE_CAP)
            added = 0
            for j in range(len(prob.scenarios)):
                # the windows rebuilt at the new point (its peaks, the rows IPOPT held active,
                # every violated step): stale windows of the start do not pile up
                keep = _active_windows(sol, j)
                fresh = prob.windows_at(w, j, WINDOW_ALPHA)
                base = np.unique(np.vstack([fresh, keep]), axis=0) if len(keep) else fresh
                subsets[j], a = prob.add_windows(base, w, j, tol)
                added += a
            if not added:
                break
            stats["node_refinements"] += 1
        else:
            return replace(sol, status=NODES_NOT_CONVERGED)
        if not grid:
            return sol
        changed = False
        # the grid: fine enough for the solution's fastest mode (and at most what the options allow)
        for j in range(len(prob.scenarios)):
            h_need = prob.step_target(w, j)
            if prob.opt.n_steps is None and any(float(t) * prob.ref[2] / N > h_need * (1 + 1e-9)
                                                for t, N in zip(w[prob.tau_index[j]], prob.scenarios[j].steps)):
                w = set_plan(prob, w, j, prob.scenarios[j].plan, list(w[prob.tau_index[j]] * prob.ref[2]),
                             h_need / GRID_HEADROOM)
                stats["grid_refinements"] += 1
                changed = True
        # the lock order: the solution's own motion must engage no lock before its event
        if prob.lock_hinges:
            for j in range(len(prob.scenarios)):
                old = prob.scenarios[j]
                w2 = plan_scenario(prob, w, j, h_target=_phase_step(prob, w, j))
                if tuple(prob.scenarios[j].plan) != tuple(old.plan):
                    stats["plan_changes"] += 1
                    changed = True
                    w = w2
                else:  # the same plan: the solved grid and durations stay (sol's rows index them)
                    scs = list(prob.scenarios)
                    scs[j] = old
                    prob.set_scenarios(scs)
        stats["N_history"].append([tuple(sc.steps) for sc in prob.scenarios])
        if not changed:
            return sol
        subsets = [prob.windows_at(w, j, WINDOW_ALPHA) for j in range(len(prob.scenarios))]
    return replace(sol, w=w, status="Grid_Or_Plan_Not_Converged")


def _active_windows(sol: Solved, j: int, tol: float = 1e-8) -> np.ndarray:
    """The windows of scenario j whose rows had a nonzero multiplier in ``sol``."""
    b = sol.layout["blocks"][j]
    lam = sol.res["lam_g"][b["path_start"]:b["end"]]
    act = np.unique(b["row_window"][np.abs(lam) > tol])
    return b["windows"][act] if act.size else np.zeros((0, 4))


def _box(prob: SizingProblem, box):
    """Bounds of w for a solve: the problem's, narrowed on the design entries to ``box``
    ((lower, upper) of z) if given."""
    if box is None:
        return None
    lo, hi = prob.lbw.copy(), prob.ubw.copy()
    lo[: prob.nz] = np.maximum(lo[: prob.nz], box[0])
    hi[: prob.nz] = np.minimum(hi[: prob.nz], box[1])
    return lo, hi


def _phase_step(prob: SizingProblem, w: np.ndarray, j: int) -> float:
    """The step scenario j's grid was built for: its coarsest phase's step. Not the finest:
    a phase shorter than CHUNK steps of it (a lock a few ms after the one before) has a
    finer step, and a re-planning on that step multiplied every phase's steps (measured on
    the robust locked wing: 2,400 steps of a scenario became 31,500-65,100 at one re-planning,
    an NLP of 930,000 steps, 25-50 s per IPOPT iteration)."""
    taus = w[prob.tau_index[j]] * prob.ref[2]
    return float(max(t / N for t, N in zip(taus, prob.scenarios[j].steps)))


def active_table(prob: SizingProblem, sol: Solved, tol: float = 1e-6):
    """The active rows of a solved problem by name (family, CCL, scenario, time of the peak
    with the largest multiplier), then the design bounds that hold."""
    import pandas as pd

    cols = ["constraint", "ccl", "scenario", "t_s", "multiplier", "scaled_slack", "n_active_rows"]
    if sol.res is None or sol.layout is None:
        return pd.DataFrame(columns=cols)
    g, lam = sol.res["g"], sol.res["lam_g"]
    lbg, ubg = sol.layout["lbg"], sol.layout["ubg"]
    rows = []
    m = prob.m
    label = {"sync": LABELS["sync"], "slack": "slack (|dF| <= T0)", "load": "allowable load (T0 + |dF|)",
             "overtravel": LABELS["overtravel"]}
    for b in sol.layout["blocks"]:
        j = b["scenario"]
        win = b["windows"]
        t = prob.node_times(prob.rollout(sol.w, j, sens=False)[0])
        groups: dict = {}
        for r, (wi, fam) in enumerate(zip(b["row_window"], b["row_family"])):
            sig = int(win[wi, 0])
            who = (sig % m + 1) if sig < 2 * m else None
            name = label[fam] + (f" (hinge {sig - 2 * m + 1})" if fam == "overtravel" else "")
            groups.setdefault((name, who), []).append((b["path_start"] + r, wi))
        for (name, who), items in groups.items():
            idx = np.array([i for i, _ in items])
            slack = np.minimum(ubg[idx] - g[idx], g[idx] - lbg[idx])
            ll = lam[idx]
            if np.min(slack) <= tol or np.max(np.abs(ll)) > tol:
                k = int(np.argmax(np.abs(ll)))
                wi = items[k][1]
                rows.append(dict(constraint=name, ccl=who, scenario=j, t_s=float(t[int(0.5 * (win[wi, 2] + win[wi, 3]))]),
                                 multiplier=float(ll[k]), scaled_slack=float(slack[k]),
                                 n_active_rows=int(np.sum(slack <= tol))))
    de = sol.layout["design"]
    if "motor" in de:
        a, nh = de["motor"]
        for i in range(nh):
            if -g[a + i] <= tol or abs(lam[a + i]) > tol:
                rows.append(dict(constraint=f"motorization margin, hinge {i + 1}", ccl=None, scenario=None, t_s=None,
                                 multiplier=float(lam[a + i]), scaled_slack=float(-g[a + i]), n_active_rows=None))
    if "cuts" in de:
        a, hinges = de["cuts"]
        for r, hg in enumerate(hinges):
            if 1.0 - g[a + r] <= tol or abs(lam[a + r]) > tol:
                rows.append(dict(constraint=f"latch-up load <= allowable (linearized), hinge {hg}", ccl=None,
                                 scenario=None, t_s=None, multiplier=float(lam[a + r]),
                                 scaled_slack=float(1.0 - g[a + r]), n_active_rows=None))
    x, lamx = sol.res["x"], sol.res["lam_x"]
    for jv, nm in enumerate(prob.names):
        at_lo = abs(x[jv] - prob.lbz[jv]) <= tol * max(1, abs(prob.lbz[jv]))
        at_hi = abs(x[jv] - prob.ubz[jv]) <= tol * max(1, abs(prob.ubz[jv]))
        if at_lo or at_hi:
            ccl = int(nm.rsplit("CCL-", 1)[1]) if "CCL-" in nm else None
            rows.append(dict(constraint=f"bound {'lower' if at_lo else 'upper'}: {nm}", ccl=ccl, scenario=None,
                             t_s=None, multiplier=float(lamx[jv]), scaled_slack=0.0, n_active_rows=None))
    return pd.DataFrame(rows, columns=cols)


def violation_table(prob: SizingProblem, w: np.ndarray, top: int = 10):
    """The most violated rows over every node of every scenario, by name (a failed solve)."""
    import pandas as pd

    rows = []
    label = {"sync": LABELS["sync"], "slack": "slack (|dF| <= T0)", "load": "allowable load",
             "overtravel": LABELS["overtravel"]}
    for j in range(len(prob.scenarios)):
        ev = prob.evaluate(w, j)
        for k, r in enumerate(ev["events"]):
            if abs(r) > 1e-6:
                rows.append(dict(constraint=f"{LABELS['event']} (hinge {prob.scenarios[j].plan[k] + 1})", ccl=None,
                                 scenario=j, t_s=None, scaled_violation=float(abs(r))))
        for fam, v in prob.violations(w, j, ev).items():
            for c in range(v.shape[0]):
                k = int(np.argmax(v[c]))
                if v[c, k] > 0:
                    who = c + 1 if fam != "overtravel" else None
                    name = label[fam] + (f" (hinge {prob.lock_hinges[c] + 1})" if fam == "overtravel" else "")
                    rows.append(dict(constraint=name, ccl=who, scenario=j, t_s=float(ev["t"][k]),
                                     scaled_violation=float(v[c, k])))
    if prob.opt.motorization is not None:
        for i, mos in enumerate(prob.opt.motorization.margins(prob.sized_array(w))):
            if mos < 0:
                rows.append(dict(constraint=f"motorization margin, hinge {i + 1}", ccl=None, scenario=None, t_s=None,
                                 scaled_violation=float(-mos)))
    df = pd.DataFrame(rows, columns=["constraint", "ccl", "scenario", "t_s", "scaled_violation"])
    return df.sort_values("scaled_violation", ascending=False, ignore_index=True).head(top)


def scenario_arrays(prob: SizingProblem, w: np.ndarray) -> list:
    return [scenario_array(prob, w, j) for j in range(len(prob.scenarios))]
