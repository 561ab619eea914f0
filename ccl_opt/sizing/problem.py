"""The one CCL sizing problem: nominal sizing is its one-scenario case.

Problem (per CCL i = 1..m, m = n - 1; each design variable free, shared or fixed):

    minimize    sum_i T0_i / T_ref / m  +  w_k sum_i log10(k_i / k_ref) / m     (secondary term)
    over        the design z = (log10 k_i/k_ref, T0_i/T_ref, pulley scale s_i) and, per
                scenario j and phase, the phase duration tau (scaled by T_ref)
    subject to, for every scenario j (hardware j; j = 0 the nominal array) at the nodes
                of its deployment (Eq. 21 with Eqs. 26-29 on the grid of
                :mod:`ccl_opt.sizing.transcription`):
                theta_e(end of phase) = 0 for the event e ending each phase     (events)
                |async_ij| <= max_async / (1 + eps)                              (sync)
                |dF_ij|    <= T0_i f_T0,ij (1 - loss) / (1 + eps)                (slack)
                T0_i f_T0,ij + |dF_ij| <= allowable / (1 + eps)     (load, optional)
                sign(theta_h(0)) theta_h >= 0 for every hinge h with a perfect lock
                that has not locked yet                           (no overtravel)
                and the design rows: the ECSS motorization margin (optional) and the
                linearized latch-up load rows (optional).

eps (``discretization_margin``) keeps a design feasible under the untightened limits when
it is re-simulated at a finer step (verified, not assumed). A robust problem tightens its
scenario rows by its search margin as well.

Scaling. IPOPT sees O(1) numbers: log10(k/k_ref), T0/T_ref, s, tau/T_f,ref; constraints
divided by their limit (async), by T_ref (tensions) or by the stowed angle (events).

Path constraints at node subsets. IPOPT sees the path rows at a node subset per scenario
(:meth:`SizingProblem.initial_nodes`); after each solve every node is checked and every
violating node (and the new peaks) joins its subset until none is violated
(:func:`ccl_opt.sizing.local.solve_local`). A local solution of the subset problem that is
feasible at every node is a local solution of the all-node problem (the omitted rows are
inactive, with zero multipliers).

The rows and their exact Jacobians reach IPOPT through CasADi Callbacks
(:class:`_Rows`): one rollout with sensitivities per scenario gives every row's
derivative (:mod:`ccl_opt.sizing.transcription`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ccl_opt.array import DEG, Array
from ccl_opt.model import build_model
from ccl_opt.processes import raise_deferred
from ccl_opt.sizing.options import SizingOptions
from ccl_opt.sizing.transcription import (CHUNK, OUTPUT_ENTRIES, Structure, dynamic_entries, steps_for,
                                          transcription)

#: steps per period of the fastest linearized mode: sampling a peak of that mode at nodes
#: h apart can miss it by at most 1 - cos(w h / 2) ~ (w h)^2 / 8 = 0.31 %, inside the
#: default discretization margin of 0.5 %
NLP_STEPS_PER_FASTEST_PERIOD = 40.0
#: the node subsets take every peak (and every violated node) with this many neighbours
PEAK_NEIGHBOURS = 2
#: nodes of the initial subset besides the peaks (every N / INITIAL_STRIDE_NODES-th node)
INITIAL_STRIDE_NODES = 200
#: bounds of a phase duration in units of the reference deployment time
TAU_BOUNDS = (1e-4, 5.0)
#: families of path rows, in their order inside a scenario's block
FAMILIES = ("sync", "slack+", "slack-", "load+", "load-")
LABELS = {"sync": "async angle <= limit", "slack+": "slack (|dF| <= T0), dF > 0",
          "slack-": "slack (|dF| <= T0), dF < 0", "load+": "allowable load, dF > 0",
          "load-": "allowable load, dF < 0", "event": "event theta = 0 at the end of the phase",
          "overtravel": "no overtravel before the lock engages"}


@dataclass
class Scenario:
    """One hardware case of the problem: ``p0`` the parameter vector of its (perturbed)
    array, ``log_fk`` its per-CCL log10 stiffness factor, ``cT`` its installed pretension
    factor f_T0 (1 - loss), ``fT`` its pretension factor f_T0 (load rows), ``plan`` the
    hinges (0-based) whose events end its phases (the last is hinge 1, 0), ``steps`` the
    grid steps of each phase and ``factors`` its tolerance factors (None: nominal)."""

    p0: np.ndarray
    log_fk: np.ndarray
    cT: np.ndarray
    fT: np.ndarray
    plan: tuple[int, ...]
    steps: tuple[int, ...]
    factors: dict | None = None


def nominal_scenario(array: Array, plan=(0,), steps=(CHUNK,)) -> Scenario:
    m = array.n - 1
    return Scenario(build_model(array.n).layout.pack(array), np.zeros(m), np.ones(m), np.ones(m), tuple(plan),
                    tuple(steps))


#: node peaks per signal row and sign in the initial windows (the largest; a violated
#: peak outside them joins in the refinement)
MAX_PEAK_WINDOWS = 24


def merge_windows(win: np.ndarray, phase: np.ndarray) -> np.ndarray:
    """Windows (signal, sign, first, last) with every pair of one signal and sign that
    overlaps or touches inside one phase merged into one window over both (a row is the
    largest value in its window, so the merged row holds both; fewer rows)."""
    if not len(win):
        return win.reshape(0, 4)
    win = np.unique(win, axis=0)
    out = []
    for (r, sg), grp in _groups(win):
        grp = grp[np.argsort(grp[:, 2], kind="stable")]
        cur = grp[0].copy()
        for w_ in grp[1:]:
            if w_[2] <= cur[3] + 1 and phase[int(w_[2])] == phase[int(cur[3])]:
                cur[3] = max(cur[3], w_[3])
            else:
                out.append(cur)
                cur = w_.copy()
        out.append(cur)
    return np.array(out)


def _groups(win: np.ndarray):
    keys = np.unique(win[:, :2], axis=0)
    for key in keys:
        yield (key[0], key[1]), win[(win[:, 0] == key[0]) & (win[:, 1] == key[1])]


class SizingProblem:
    """The problem for one array, option set and scenario list (see the module docstring).

    The decision vector is w = (z, tau of every phase of every scenario); ``names``,
    ``lbw``, ``ubw`` describe it, ``index`` maps the design variables ("k", "T0", "s":
    one entry per CCL, None where fixed) to positions in z.
    """

    def __init__(self, array: Array, opt: SizingOptions, refs: dict, scenarios: list[Scenario],
                 margin: float = 0.0):
        self.array, self.opt, self.refs = array, opt, dict(refs)
        self.n, self.m = array.n, array.n - 1
        self.nx = 2 * array.n
        self.margin = float(margin)
        self.lay = build_model(array.n).layout
        self._design_variables()
        self.friction = bool(array.has_friction)
        self.lock_hinges = tuple(i for i, h in enumerate(array.hinges) if h.latch_lock)
        self.damped = any(c.damping_Ns_per_m != 0.0 for c in array.ccls)
        self.entries, self.reduced = dynamic_entries(opt.cable_law, self.friction, self.damped)
        self.scenarios: list[Scenario] = []
        self.set_scenarios(scenarios)
        self.cuts: list[tuple[np.ndarray, float, int]] = []  # latch-up rows: (gradient in z, constant, hinge)
        self._cache: dict = {}

    # -- variables ---------------------------------------------------------------------
    def _design_variables(self) -> None:
        opt, array, m, refs = self.opt, self.array, self.m, self.refs
        names, lbz, ubz, index = [], [], [], {}

        def add(kind, mode, lo, hi, label):
            lo, hi = np.broadcast_to(lo, (m,)), np.broadcast_to(hi, (m,))
            if mode == "fixed":
                index[kind] = [None] * m
            elif mode == "shared":
                index[kind] = [len(names)] * m
                names.append(f"{label} (shared)")
                lbz.append(float(np.max(lo)))
                ubz.append(float(np.min(hi)))
            else:
                index[kind] = []
                for i in range(m):
                    index[kind].append(len(names))
                    names.append(f"{label}, CCL-{i + 1}")
                    lbz.append(float(lo[i]))
                    ubz.append(float(hi[i]))

        klo, khi = opt.stiffness_bounds_N_per_m
        lengths = np.array([b.length_m for b in array.bodies[:m]])
        refs["EA"] = refs["k"] * lengths[0]
        if opt.derive_k_from_EA:
            add("k", "shared", math.log10(klo * lengths.max() / refs["EA"]), math.log10(khi * lengths.min() / refs["EA"]),
                "log10 EA/EA_ref")
        else:
            add("k", opt.stiffness, math.log10(klo / refs["k"]), math.log10(khi / refs["k"]), "log10 k/k_ref")
        tlo, thi = opt.pretension_bounds_N
        tlo = max(tlo, opt.min_pretension_N)
        add("T0", opt.pretension, tlo / refs["T0"], thi / refs["T0"], "T0/T_ref")
        slo, shi = opt.pulley_scale_bounds
        ra0 = np.array([c.radius_a_m for c in array.ccls])
        rb0 = np.array([c.radius_b_m for c in array.ccls])
        shi_i = np.full(m, shi)
        if opt.max_radius_m is not None:
            shi_i = np.minimum(shi_i, opt.max_radius_m / np.maximum(ra0, rb0))
        if np.any(shi_i <= slo):
            raise ValueError(
                f"size_ccl: field 'max_radius_m' = {opt.max_radius_m!r} leaves no room above the pulley scale "
                f"lower bound {slo!r} for CCL(s) {list(np.nonzero(shi_i <= slo)[0] + 1)}")
        add("s", opt.pulley, slo, shi_i, "pulley scale")
        self.names, self.lbz, self.ubz, self.index = names, np.array(lbz), np.array(ubz), index
        self.nz = len(names)
        self.ref = np.array([refs["k"], refs["T0"], refs["Tf"], refs["EA"]])
        self._build_design_map()

    def _build_design_map(self) -> None:
        """The symbolic map from (z, scenario constants) to the physical design and to the
        dynamic entries of the parameter vector, with its Jacobian in z."""
        m, opt, ref = self.m, self.opt, self.ref
        z = ca.SX.sym("z", self.nz)
        c = ca.SX.sym("c", 8 * m)  # log fk, cT, k0, T0_0, ra0, rb0, cc0, l
        lfk, cT, k0, T00, ra0, rb0, cc0, ln = (c[i * m:(i + 1) * m] for i in range(8))
        k, T0, s = [], [], []
        for i in range(m):
            jk, jT, js = self.index["k"][i], self.index["T0"][i], self.index["s"][i]
            if opt.derive_k_from_EA:
                k.append(ref[3] * 10 ** (z[jk] + lfk[i]) / ln[i])
            elif jk is None:
                k.append(k0[i] * 10 ** lfk[i])
            else:
                k.append(ref[0] * 10 ** (z[jk] + lfk[i]))
            T0.append(T00[i] if jT is None else ref[1] * z[jT])
            s.append(1.0 if js is None else z[js])
        k, T0, s = ca.vertcat(*k), ca.vertcat(*T0), ca.vertcat(*s)
        T_inst = T0 * cT
        phys = {"kc": k, "ra": s * ra0, "rb": s * rb0, "cc": cc0, "T0": T_inst}
        if self_reduced(opt.cable_law, self.array):
            dyn = {"kc": k * s**2, "cc": cc0 * s**2, "T0": T_inst}
        else:
            dyn = phys
        entries, _ = dynamic_entries(opt.cable_law, bool(self.array.has_friction),
                                     any(cc.damping_Ns_per_m != 0.0 for cc in self.array.ccls))
        v_dyn = ca.vertcat(*[dyn[e] for e in entries])
        v_out = ca.vertcat(*[phys[e] for e in OUTPUT_ENTRIES])
        outs = [v_dyn, v_out, T0, k, s]
        self._dmap = ca.Function("design_map", [z, c], outs)
        self._dmap_jac = ca.Function("design_map_jac", [z, c], [ca.jacobian(o, z) for o in outs[:3]])
        self._z_sym, self._c_sym = z, c
        self._obj_terms = ca.Function("objective_terms", [z, c], [T0, k])

    def constants(self, sc: Scenario) -> np.ndarray:
        L = self.lay
        p0 = sc.p0
        lengths = np.array([b.length_m for b in self.array.bodies[: self.m]])
        return np.r_[sc.log_fk, sc.cT, p0[L.slices["kc"]], p0[L.slices["T0"]], p0[L.slices["ra"]], p0[L.slices["rb"]],
                     p0[L.slices["cc"]], lengths]

    def set_scenarios(self, scenarios: list[Scenario]) -> None:
        """Set the scenario list (their plans and grids); the phase durations follow z in w."""
        self.scenarios = list(scenarios)
        self.tau_index = []
        pos = self.nz
        for sc in self.scenarios:
            self.tau_index.append(list(range(pos, pos + len(sc.plan))))
            pos += len(sc.plan)
        self.nw = pos
        self.lbw = np.r_[self.lbz, np.full(self.nw - self.nz, TAU_BOUNDS[0])]
        self.ubw = np.r_[self.ubz, np.full(self.nw - self.nz, TAU_BOUNDS[1])]
        self.structures = [Structure(self.n, self.opt.cable_law, self.friction, bool(self.lock_hinges),
                                     self.entries, len(sc.plan)) for sc in self.scenarios]
        self._consts = [self.constants(sc) for sc in self.scenarios]
        self._cache = {}

    # -- the design --------------------------------------------------------------------
    def design(self, z: np.ndarray, j: int = 0) -> dict:
        """Scenario j's physical design at z: k, T0 (design), s, and the parameter vector."""
        v_dyn, v_out, T0, k, s = (np.array(v).ravel() for v in self._dmap(z[: self.nz], self._consts[j]))
        return {"k": k, "T0": T0, "s": s, "v_dyn": v_dyn, "v_out": v_out}

    def sized_array(self, w: np.ndarray) -> Array:
        """The nominal array with the design of w (pretensions clipped at 0)."""
        d = self.design(w)
        ra0 = np.array([c.radius_a_m for c in self.array.ccls])
        rb0 = np.array([c.radius_b_m for c in self.array.ccls])
        return self.array.with_ccls(stiffness_N_per_m=d["k"], pretension_N=np.maximum(d["T0"], 0.0),
                                    radius_a_m=d["s"] * ra0, radius_b_m=d["s"] * rb0)

    def objective(self, w: np.ndarray) -> float:
        T0, k = (np.array(v).ravel() for v in self._obj_terms(w[: self.nz], self._consts[0]))
        f = float(np.sum(T0)) / self.ref[1] / self.m
        if self.opt.stiffness != "fixed" and self.opt.stiffness_weight > 0:
            f += self.opt.stiffness_weight * float(np.sum(np.log10(k / self.ref[0]))) / self.m
        return f

    def objective_symbolic(self, w: ca.MX) -> ca.MX:
        T0, k = self._obj_terms(w[: self.nz], ca.DM(self._consts[0]))
        f = ca.sum1(T0) / self.ref[1] / self.m
        if self.opt.stiffness != "fixed" and self.opt.stiffness_weight > 0:
            f = f + self.opt.stiffness_weight * ca.sum1(ca.log10(k / self.ref[0])) / self.m
        return f

    def _phase_params(self, j: int, v_dyn: np.ndarray) -> list[np.ndarray]:
        """Scenario j's parameter vector of each phase: the dynamic entries set, and the
        lock mask of the hinges locked before the phase (the last event's lock included
        from the phase it engages)."""
        sc, L, m = self.scenarios[j], self.lay, self.m
        p = sc.p0.copy()
        for e_i, e in enumerate(self.entries):
            p[L.slices[e]] = v_dyn[e_i * m:(e_i + 1) * m]
        out = []
        lock = np.zeros(self.n)
        for k, ev in enumerate(sc.plan):
            q = p.copy()
            q[L.slices["lock"]] = lock
            out.append(q)
            lock = lock.copy()
            lock[ev] = 1.0
        return out

    def _out_params(self, j: int, v_out: np.ndarray) -> np.ndarray:
        p = self.scenarios[j].p0.copy()
        for e_i, e in enumerate(OUTPUT_ENTRIES):
            p[self.lay.slices[e]] = v_out[e_i * self.m:(e_i + 1) * self.m]
        return p

    # -- evaluation --------------------------------------------------------------------
    def rollout(self, w: np.ndarray, j: int, sens: bool):
        """Scenario j's rollout at w (cached for the last w), its phase parameters and the
        output parameters."""
        key = (w.tobytes(), j, sens)
        hit = self._cache.get(key) or (self._cache.get((w.tobytes(), j, True)) if not sens else None)
        if hit is not None:
            return hit
        d = self.design(w, j)
        pph = self._phase_params(j, d["v_dyn"])
        taus = w[self.tau_index[j]] * self.ref[2]
        tr = transcription(self.structures[j])
        run = tr.rollout(pph, taus, self.scenarios[j].steps, sens)
        pout = self._out_params(j, d["v_out"])
        res = (run, pph, pout, d)
        if len(self._cache) > 4 * max(1, len(self.scenarios)):
            self._cache.clear()
        self._cache[key] = res
        return res

    def node_states(self, run) -> np.ndarray:
        """The states at every node of a scenario, phases concatenated: phase 0's nodes
        1..N_0, then for each later phase its start (after the impact) and nodes 1..N_k."""
        parts = [run.X[0][:, 1:]] + [X for X in run.X[1:]]
        return np.concatenate(parts, axis=1)

    def node_times(self, run) -> np.ndarray:
        return np.concatenate([run.t[0][1:]] + [t for t in run.t[1:]])

    def _node_locks(self, j: int) -> np.ndarray:
        """(n, nodes) 1 where the hinge is locked at that node of scenario j (from the
        start of the phase after its lock engages)."""
        sc = self.scenarios[j]
        cols = []
        lock = np.zeros(self.n)
        for k, (ev, N) in enumerate(zip(sc.plan, sc.steps)):
            cols.append(np.repeat(lock[:, None], N + (0 if k == 0 else 1), axis=1))
            lock = lock.copy()
            lock[ev] = 1.0
        return np.concatenate(cols, axis=1)

    def evaluate(self, w: np.ndarray, j: int = 0, rates: bool = False) -> dict:
        """Every node of scenario j at w: ``async`` and ``dF`` (m, nodes), ``theta`` (n, nodes),
        ``Y`` all node outputs (async, dF, theta rows), ``t`` the node times, ``events`` (the
        scaled event residuals), ``T0`` (design) and, with ``rates``, ``dY`` (the outputs'
        rates, from Eq. 21's right-hand side)."""
        run, pph, pout, d = self.rollout(w, j, sens=False)
        tr = transcription(self.structures[j])
        X = self.node_states(run)
        Y = tr.outputs(X, pout)
        out = {"async": Y[: self.m], "dF": Y[self.m:2 * self.m], "theta": X[: self.n], "Y": Y,
               "t": self.node_times(run), "events": self._events(run, j), "T0": d["T0"], "X": X}
        if rates:
            phase, _ = self._phase_of_nodes(j)
            F = np.empty_like(X)
            for ph in range(len(pph)):
                sel = np.nonzero(phase == ph)[0]
                F[:, sel] = tr.rates(X[:, sel], None, pph[ph])[0]
            # the outputs are linear in the state: their rates are dy/dx times the state's rate
            Jx, _ = tr.output_jacobians(X[:, :1], pout)
            out["dY"] = Jx[0] @ F
        return out

    def event_residuals(self, w: np.ndarray, j: int = 0) -> np.ndarray:
        """Scenario j's scaled event residuals theta_e(end of phase) / theta_e(0) at w (one
        rollout, no outputs)."""
        return self._events(self.rollout(w, j, sens=False)[0], j)

    def _events(self, run, j: int) -> np.ndarray:
        st = self.scenarios[j].p0[self.lay.slices["theta_stow"]]
        return np.array([run.X[k][ev, -1] / st[ev] for k, ev in enumerate(self.scenarios[j].plan)])

    def limits(self) -> tuple[float, float]:
        opt = self.opt
        shrink = 1.0 / ((1.0 + opt.discretization_margin) * (1.0 + self.margin))
        return shrink, opt.max_async_deg * DEG * shrink

    def violations(self, w: np.ndarray, j: int = 0, ev: dict | None = None) -> dict[str, np.ndarray]:
        """(m or n, nodes) scaled violation of each tightened path constraint at every node
        of scenario j: ``sync``, ``slack``, ``load`` and ``overtravel``."""
        ev = ev if ev is not None else self.evaluate(w, j)
        sc = self.scenarios[j]
        shrink, lim = self.limits()
        T0 = ev["T0"]
        out = {"sync": np.abs(ev["async"]) / lim - 1.0,
               "slack": (np.abs(ev["dF"]) - shrink * (T0 * sc.cT)[:, None]) / self.ref[1]}
        if self.opt.allowable_load_N is not None:
            out["load"] = ((T0 * sc.fT)[:, None] + np.abs(ev["dF"])) / (self.opt.allowable_load_N * shrink) - 1.0
        if self.lock_hinges:
            out["overtravel"] = self.overtravel_values(ev["theta"], j)
        return out

    def overtravel_values(self, theta: np.ndarray, j: int) -> np.ndarray:
        """(lock hinges, nodes): -sign(theta_h(0)) theta_h / |theta_h(0)| where hinge h is not
        locked yet (must be <= 0), -inf elsewhere."""
        st = self.scenarios[j].p0[self.lay.slices["theta_stow"]]
        locks = self._node_locks(j)
        rows = []
        for h in self.lock_hinges:
            v = -np.sign(st[h]) * theta[h] / abs(st[h])
            rows.append(np.where(locks[h] > 0, -np.inf, v))
        return np.array(rows)

    # -- peaks and windows ----------------------------------------------------------------
    def _phase_of_nodes(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        """(phase, first node) of scenario j's concatenated nodes: ``phase[k]`` the phase of
        node k, ``starts[phase]`` its first node; two nodes k, k+1 of one phase are a step."""
        sc = self.scenarios[j]
        sizes = [N + (0 if k == 0 else 1) for k, N in enumerate(sc.steps)]
        phase = np.repeat(np.arange(len(sizes)), sizes)
        starts = np.r_[0, np.cumsum(sizes)[:-1]]
        return phase, starts

    def step_peaks(self, ev: dict, j: int, rows: np.ndarray, sign: np.ndarray):
        """Per signal row r (of ``rows``) with sign ``sign``: (value, s) of the largest
        sign * y over every step of scenario j (cubic Hermite of the node values and
        rates, :func:`ccl_opt.integrator.hermite_step_argmax`); steps across an impact
        get -inf. Returns (values (R, steps), s (R, steps)) over node pairs (k, k+1)."""
        from ccl_opt.simulation.hermite import hermite_step_argmax

        Y, dY, t = ev["Y"], ev["dY"], ev["t"]
        phase, _ = self._phase_of_nodes(j)
        same = (phase[1:] == phase[:-1])[: Y.shape[1] - 1]  # (a run may be cut short: its first nodes)
        h = np.diff(t)
        sg = sign[:, None]
        v, sv = hermite_step_argmax(h[None, :], sg * Y[rows, :-1], sg * Y[rows, 1:], sg * dY[rows, :-1],
                                    sg * dY[rows, 1:])
        v = np.where(same[None, :], v, -np.inf)
        return v, sv

    def peak_violations(self, w: np.ndarray, j: int, ev: dict | None = None) -> list[tuple]:
        """Every step of scenario j where a tightened path row is violated (the Hermite
        peaks between nodes included): (family, signal row, sign, step, scaled violation)."""
        ev = ev if ev is not None else self.evaluate(w, j, rates=True)
        out = []
        locks = self._node_locks(j) if self.lock_hinges else None
        for fam, rows, sign, lim_fn in self._families(j, ev["T0"]):
            for sg in ((1.0,) if fam == "overtravel" else (1.0, -1.0)):
                v, _ = self.step_peaks(ev, j, rows, sg * sign)
                if fam == "overtravel":  # only before the hinge's own lock engages
                    held = locks[rows - 2 * self.m][:, 1:] > 0
                    viol = np.where(held, -np.inf, v)
                else:
                    viol = lim_fn(v)
                r_i, k_i = np.nonzero(viol > 0)
                for r, k in zip(r_i, k_i):
                    out.append((fam, int(rows[r]), float(sg * sign[r]), int(k), float(viol[r, k])))
        return out

    def _families(self, j: int, T0: np.ndarray):
        """The path families of scenario j as (name, signal rows, base sign, scaled
        violation of a peak value v (R, steps) -> > 0 where violated)."""
        sc, m, n = self.scenarios[j], self.m, self.n
        shrink, lim = self.limits()
        fams = [("sync", np.arange(m), np.ones(m), lambda v: v / lim - 1.0)]
        Tinst = shrink * T0 * sc.cT
        fams.append(("slack", m + np.arange(m), np.ones(m), lambda v: (v - Tinst[:, None]) / self.ref[1]))
        if self.opt.allowable_load_N is not None:
            A = self.opt.allowable_load_N * shrink
            TL = T0 * sc.fT
            fams.append(("load", m + np.arange(m), np.ones(m), lambda v: (TL[:, None] + v) / A - 1.0))
        if self.lock_hinges:
            st = sc.p0[self.lay.slices["theta_stow"]]
            hs = np.array(self.lock_hinges)
            scale = -np.sign(st[hs]) / np.abs(st[hs])
            fams.append(("overtravel", 2 * m + hs, scale, None))
        return fams

    def windows_at(self, w: np.ndarray, j: int, alpha: float, ev: dict | None = None) -> np.ndarray:
        """The initial peak windows of scenario j at w: around every node-local maximum of
        |async_i| above alpha x the limit, of |dF_i| above alpha x its largest value, and of
        the approach of a lock hinge to its lock (within 2 % of its stowed angle), plus the
        largest |dF_i| and |async_i|. Rows of (signal row, sign, first node, last node)."""
        ev = ev if ev is not None else self.evaluate(w, j, rates=True)
        m = self.m
        shrink, lim = self.limits()
        Y = ev["Y"]
        phase, starts = self._phase_of_nodes(j)
        out = []
        cands = []
        for i in range(m):
            a = np.abs(Y[i])
            cands.append((i, a, alpha * lim, 1.0))
            d = np.abs(Y[m + i])
            cands.append((m + i, d, alpha * float(np.max(d)), 1.0))
        if self.lock_hinges:
            st = self.scenarios[j].p0[self.lay.slices["theta_stow"]]
            locks = self._node_locks(j)
            for hng in self.lock_hinges:
                v = -np.sign(st[hng]) * Y[2 * m + hng] / abs(st[hng])
                v = np.where(locks[hng] > 0, -np.inf, v)
                cands.append((2 * m + hng, v, -0.02, -np.sign(st[hng]) / abs(st[hng])))
        for r, a, thr, base in cands:
            left = np.r_[-np.inf, a[:-1]]
            right = np.r_[a[1:], -np.inf]
            pk = np.nonzero((a >= left) & (a >= right) & (a >= thr) & np.isfinite(a))[0]
            if pk.size > MAX_PEAK_WINDOWS:  # the largest ones (the refinement adds any other that is violated)
                pk = pk[np.argsort(-a[pk], kind="stable")[:MAX_PEAK_WINDOWS]]
            if np.isfinite(a).any():
                pk = np.union1d(pk, [int(np.nanargmax(np.where(np.isfinite(a), a, -np.inf)))])
            for k in pk:
                sgn = base if r >= 2 * m else (1.0 if Y[r, k] >= 0 else -1.0)
                out.append(self._window(r, sgn, int(k), phase, starts))
        return merge_windows(np.array(out, dtype=float).reshape(-1, 4), phase)

    def _window(self, r: int, sgn: float, k: int, phase, starts, half: int | None = None):
        half = PEAK_NEIGHBOURS if half is None else half
        ph = phase[k]
        lo = max(int(starts[ph]), k - half)
        hi_end = int(starts[ph + 1]) - 1 if ph + 1 < len(starts) else len(phase) - 1
        hi = min(hi_end, k + half)
        return (float(r), float(sgn), float(lo), float(hi))

    def add_windows(self, win: np.ndarray, w: np.ndarray, j: int, tol: float) -> tuple[np.ndarray, int]:
        """``win`` with a window at every violated step not inside a window of the same
        signal and sign; returns (windows, number added)."""
        ev = self.evaluate(w, j, rates=True)
        phase, starts = self._phase_of_nodes(j)
        new = []
        for fam, r, sg, k, viol in self.peak_violations(w, j, ev):
            if viol <= tol:
                continue
            inside = np.any((win[:, 0] == r) & (np.sign(win[:, 1]) == np.sign(sg)) & (win[:, 2] <= k)
                            & (win[:, 3] >= k + 1)) if len(win) else False
            if not inside:
                new.append(self._window(r, sg, k, phase, starts))
        if not new:
            return win, 0
        allw = merge_windows(np.vstack([win, np.array(new)]), phase)
        return allw, max(1, len(allw) - len(win))

    def peaks(self, w: np.ndarray, j: int = 0, ev: dict | None = None) -> dict:
        """Scenario j's largest |async_i| (rad) and |dF_i| (N) over the deployment, the
        cubic Hermite peaks between nodes included, and its event residuals."""
        ev = ev if ev is not None else self.evaluate(w, j, rates=True)
        m = self.m
        rows = np.arange(2 * m)
        vp, _ = self.step_peaks(ev, j, rows, np.ones(2 * m))
        vm, _ = self.step_peaks(ev, j, rows, -np.ones(2 * m))
        top = np.maximum(np.max(vp, axis=1), np.max(vm, axis=1))
        return {"async": top[:m], "dF": top[m:], "events": ev["events"], "T0": ev["T0"]}

    # -- the rows for IPOPT -------------------------------------------------------------
    def layout(self, windows: list[np.ndarray]) -> dict:
        """Row layout for peak windows (one array per scenario, rows (signal, sign, first
        node, last node)): per scenario its events, then one row per window and family
        (async windows: sync; dF windows: slack, and load with an allowable; lock-approach
        windows: overtravel); then the design rows."""
        m = self.m
        blocks, pos = [], 0
        lb, ub = [], []
        for j, win in enumerate(windows):
            win = np.asarray(win, dtype=float).reshape(-1, 4)
            ne = len(self.scenarios[j].plan)
            b = {"scenario": j, "start": pos, "n_events": ne, "windows": win}
            lb.append(np.zeros(ne))
            ub.append(np.zeros(ne))
            pos += ne
            sig = win[:, 0].astype(int)
            fam = []
            for r in sig:
                if r < m:
                    fam.append(["sync"])
                elif r < 2 * m:
                    fam.append(["slack"] + (["load"] if self.opt.allowable_load_N is not None else []))
                else:
                    fam.append(["overtravel"])
            b["row_window"], b["row_family"] = [], []
            for wi, fs in enumerate(fam):
                for f in fs:
                    b["row_window"].append(wi)
                    b["row_family"].append(f)
                    lb.append([-np.inf])
                    ub.append([1.0 if f in ("sync", "load") else 0.0])
            b["path_start"] = pos
            pos += len(b["row_window"])
            b["row_window"] = np.array(b["row_window"], dtype=int)
            b["end"] = pos
            blocks.append(b)
        design = {"start": pos}
        if self.opt.motorization is not None:
            lb.append(np.full(self.n, -np.inf))
            ub.append(np.zeros(self.n))
            design["motor"] = (pos, self.n)
            pos += self.n
        if self.cuts:
            lb.append(np.full(len(self.cuts), -np.inf))
            ub.append(np.ones(len(self.cuts)))
            design["cuts"] = (pos, [c[2] for c in self.cuts])
            pos += len(self.cuts)
        cat = (lambda L: np.concatenate([np.asarray(x, dtype=float) for x in L]) if L else np.zeros(0))
        return {"blocks": blocks, "design": design, "ng": pos, "lbg": cat(lb), "ubg": cat(ub)}

    def _window_peaks(self, win: np.ndarray, t: np.ndarray, Y: np.ndarray, dY: np.ndarray, pos: np.ndarray):
        """Per window: (value, step start node l, s, h) of the largest sign * y inside it
        (all windows at once; ``pos`` maps a node number to its column of Y and dY)."""
        from ccl_opt.simulation.hermite import hermite_step_argmax

        R = len(win)
        sig, sg = win[:, 0].astype(int), win[:, 1]
        lo, hi = win[:, 2].astype(int), win[:, 3].astype(int)
        width = int(np.max(hi - lo)) if R else 0
        if width == 0:
            return sg * Y[sig, pos[lo]], lo, np.zeros(R), np.zeros(R)
        steps = lo[:, None] + np.arange(width)[None, :]  # (R, width) step starts
        valid = steps < hi[:, None]
        a = np.where(valid, steps, lo[:, None])
        b = np.where(valid, steps + 1, lo[:, None] + 1)
        ca_, cb = pos[a], pos[b]
        h = t[b] - t[a]
        S = sg[:, None]
        rows = sig[:, None]
        v, sv = hermite_step_argmax(h, S * Y[rows, ca_], S * Y[rows, cb], S * dY[rows, ca_], S * dY[rows, cb])
        v = np.where(valid, v, -np.inf)
        i = np.argmax(v, axis=1)
        r = np.arange(R)
        return v[r, i], steps[r, i], sv[r, i], h[r, i]

    def rows(self, w: np.ndarray, lay: dict, jac: bool):
        """The scaled rows g(w) of ``lay`` and, with ``jac``, their Jacobian (ng, nw)."""
        from ccl_opt.simulation.hermite import hermite_basis

        g = np.empty(lay["ng"])
        J = np.zeros((lay["ng"], self.nw)) if jac else None
        shrink, lim = self.limits()
        Tref, m = self.ref[1], self.m
        for b in lay["blocks"]:
            j = b["scenario"]
            sc = self.scenarios[j]
            win = b["windows"]
            run, pph, pout, d = self.rollout(w, j, sens=jac)
            tr = transcription(self.structures[j])
            ne = b["n_events"]
            stow = sc.p0[self.lay.slices["theta_stow"]]
            g[b["start"]:b["start"] + ne] = self._events(run, j)
            X = self.node_states(run)
            t = self.node_times(run)
            phase, starts = self._phase_of_nodes(j)
            U = np.unique(np.concatenate([np.arange(int(lo), int(hi) + 1) for lo, hi in win[:, 2:4]])) \
                if len(win) else np.zeros(0, int)
            pos_of = np.full(len(phase), -1, dtype=int)
            pos_of[U] = np.arange(len(U))
            Xu = X[:, U]
            Su = self._node_sens(run)[:, :, U] if jac else None
            Fu = np.empty_like(Xu)
            dFu = np.empty((self.nx, self.structures[j].d, len(U))) if jac else None
            for ph in np.unique(phase[U]) if len(U) else []:
                sel = np.nonzero(phase[U] == ph)[0]
                f_, df_ = tr.rates(Xu[:, sel], Su[:, :, sel] if jac else None, pph[ph])
                Fu[:, sel] = f_
                if jac:
                    dFu[:, :, sel] = df_
            Yu = tr.outputs(Xu, pout) if len(U) else np.zeros((tr.ny, 0))
            Jx, Jp = tr.output_jacobians(Xu, pout) if len(U) else (None, None)
            dYu = np.einsum("kyx,xk->yk", Jx, Fu) if len(U) else np.zeros((tr.ny, 0))
            vals, ls, ss, hs = self._window_peaks(win, t, Yu, dYu, pos_of) \
                if len(win) else (np.zeros(0),) * 4
            T0 = d["T0"]
            rw, rf = b["row_window"], b["row_family"]
            pos = b["path_start"]
            sig = win[:, 0].astype(int) if len(win) else np.zeros(0, int)
            ccl = np.where(sig < 2 * m, sig % m if m else 0, 0)
            for r, (wi, f) in enumerate(zip(rw, rf)):
                v = vals[wi]
                c = ccl[wi]
                if f == "sync":
                    g[pos + r] = v / lim
                elif f == "slack":
                    g[pos + r] = (v - shrink * T0[c] * sc.cT[c]) / Tref
                elif f == "load":
                    g[pos + r] = (T0[c] * sc.fT[c] + v) / (self.opt.allowable_load_N * shrink)
                else:
                    g[pos + r] = v
            if not jac:
                continue
            dv_dyn, dv_out, dT0 = (np.array(v) for v in self._dmap_jac(w[: self.nz], self._consts[j]))
            dq = np.zeros((self.structures[j].d, self.nw))
            ndyn = dv_dyn.shape[0]
            dq[:ndyn, : self.nz] = dv_dyn
            for k, col in enumerate(self.tau_index[j]):
                dq[ndyn + k, col] = self.ref[2]
            for k, ev_h in enumerate(sc.plan):
                J[b["start"] + k] = (run.S[k][ev_h, :, -1] @ dq) / stow[ev_h]
            if not len(win):
                continue
            dX = np.einsum("xdk,dw->kxw", Su, dq)  # (U, nx, nw)
            dXdot = np.einsum("xdk,dw->kxw", dFu, dq)
            dY = np.einsum("kyx,kxw->kyw", Jx, dX)
            dY[:, :, : self.nz] += np.einsum("kyp,pw->kyw", Jp, dv_out)
            _, Jp_rate = tr.output_jacobians(Fu, pout)
            dYdot = np.einsum("kyx,kxw->kyw", Jx, dXdot)
            dYdot[:, :, : self.nz] += np.einsum("kyp,pw->kyw", Jp_rate, dv_out)
            dT0w = np.zeros((m, self.nw))
            dT0w[:, : self.nz] = dT0
            # d(peak)/dw at the peak's s (envelope): the Hermite basis times the node data's derivatives
            sgi, sg = win[:, 0].astype(int), win[:, 1]
            single = hs == 0.0
            a_ = pos_of[ls]
            b_ = pos_of[np.where(single, ls, ls + 1)]
            h00, h10, h01, h11 = hermite_basis(np.where(single, 0.0, ss))
            dh = np.zeros((len(win), self.nw))
            ph = phase[ls]
            cols = np.array(self.tau_index[j])[ph]
            dh[np.arange(len(win)), cols] = self.ref[2] / np.array(sc.steps)[ph]
            dv = sg[:, None] * (h00[:, None] * dY[a_, sgi] + h01[:, None] * dY[b_, sgi]
                                + h10[:, None] * (hs[:, None] * dYdot[a_, sgi] + dYu[sgi, a_][:, None] * dh)
                                + h11[:, None] * (hs[:, None] * dYdot[b_, sgi] + dYu[sgi, b_][:, None] * dh))
            for r, (wi, f) in enumerate(zip(rw, rf)):
                c = ccl[wi]
                if f == "sync":
                    J[pos + r] = dv[wi] / lim
                elif f == "slack":
                    J[pos + r] = (dv[wi] - shrink * sc.cT[c] * dT0w[c]) / Tref
                elif f == "load":
                    J[pos + r] = (sc.fT[c] * dT0w[c] + dv[wi]) / (self.opt.allowable_load_N * shrink)
                else:
                    J[pos + r] = dv[wi]
        de = lay["design"]
        if "motor" in de:
            a, nh = de["motor"]
            A_, b_, tau_min = self.opt.motorization.rows(self.array)
            sf = self.opt.motorization.spring_factor
            scale = np.maximum(sf * tau_min, 1e-12)
            T0 = self.design(w)["T0"]
            g[a:a + nh] = (A_ @ T0 + b_ - sf * tau_min) / scale
            if jac:
                dT0 = np.array(self._dmap_jac(w[: self.nz], self._consts[0])[2])
                J[a:a + nh, : self.nz] = (A_ @ dT0) / scale[:, None]
        if "cuts" in de:
            a, _ = de["cuts"]
            A_load = self.opt.allowable_load_N / (1.0 + self.opt.discretization_margin)
            for r, (G, c, _) in enumerate(self.cuts):
                g[a + r] = (G @ w[: self.nz] + c) / A_load
                if jac:
                    J[a + r, : self.nz] = G / A_load
        return g, J

    #: an exception raised inside an IPOPT callback (a signal), re-raised when IPOPT returns
    interrupted = None

    def stop_with(self, exc: BaseException, shape) -> ca.DM:
        """Keep ``exc`` (re-raised by the solve once IPOPT returns) and hand IPOPT NaNs, which
        stop it at once: an exception inside a CasADi callback is otherwise swallowed."""
        if self.interrupted is None:
            self.interrupted = exc
        return ca.DM.nan(*shape)

    def _node_sens(self, run) -> np.ndarray:
        parts = [run.S[0][:, :, 1:]] + [Sk for Sk in run.S[1:]]
        return np.concatenate(parts, axis=2)

    # -- grids ------------------------------------------------------------------------
    def step_target(self, w: np.ndarray, j: int) -> float:
        """The largest NLP step for scenario j's design at w: NLP_STEPS_PER_FASTEST_PERIOD
        steps per period of its fastest linearized mode."""
        from ccl_opt.simulation import fastest_mode_rad_s

        arr = scenario_array(self, w, j)
        return 2 * math.pi / (fastest_mode_rad_s(arr) * NLP_STEPS_PER_FASTEST_PERIOD)

    def grid_steps(self, w: np.ndarray, j: int, h_target: float) -> tuple[int, ...]:
        taus = w[self.tau_index[j]] * self.ref[2]
        return tuple(steps_for(float(t), h_target) for t in taus)


def self_reduced(cable_law: str, array: Array) -> bool:
    return cable_law == "linear"


def scenario_array(prob: SizingProblem, w: np.ndarray, j: int) -> Array:
    """Scenario j's physical array at w (its perturbed hardware with the design)."""
    from ccl_opt.sizing.tolerances import perturb

    sized = prob.sized_array(w)
    f = prob.scenarios[j].factors
    return sized if f is None else perturb(sized, f)


class _Jac(ca.Callback):
    def __init__(self, prob: SizingProblem, lay: dict, name: str, opts: dict):
        ca.Callback.__init__(self)
        self.prob, self.lay = prob, lay
        self.construct(name, opts)

    def get_n_in(self):
        return 2

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.prob.nw, 1) if i == 0 else ca.Sparsity(self.lay["ng"], 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(self.lay["ng"], self.prob.nw)

    def eval(self, arg):
        w = np.array(arg[0]).ravel()
        try:
            raise_deferred()  # a signal that arrived inside IPOPT's own code stops it here
            _, J = self.prob.rows(w, self.lay, jac=True)
        except BaseException as exc:  # a signal (or an error): kept, and IPOPT stopped by a NaN
            return [self.prob.stop_with(exc, (self.lay["ng"], self.prob.nw))]
        return [ca.DM(J)]


class Rows(ca.Callback):
    """The constraint rows g(w) of a layout as a CasADi Function with its exact Jacobian
    (for ``nlpsol``; IPOPT calls both)."""

    def __init__(self, prob: SizingProblem, lay: dict):
        ca.Callback.__init__(self)
        self.prob, self.lay = prob, lay
        self._jac = None
        self.construct("ccl_sizing_rows", {"enable_fd": False})

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.prob.nw, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(self.lay["ng"], 1)

    def eval(self, arg):
        w = np.array(arg[0]).ravel()
        try:
            raise_deferred()
            g, _ = self.prob.rows(w, self.lay, jac=False)
        except BaseException as exc:
            return [self.prob.stop_with(exc, (self.lay["ng"], 1))]
        return [ca.DM(g)]

    def has_jacobian(self):
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self._jac = _Jac(self.prob, self.lay, name, opts)
        return self._jac
