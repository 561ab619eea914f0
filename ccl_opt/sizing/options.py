"""The options of :func:`ccl_opt.sizing.size_ccl`, typed and declared once.

:class:`SizingOptions` holds the problem and the optimizer; :class:`RobustOptions` the
tolerance-robust stages (present only with ``tolerances``); :class:`Motorization` the
ECSS motorization-margin constraint. Every field is SI (angles in degrees where the name
says so). ``check()`` raises a ValueError naming the field, its value and what was
expected. The study schema (:mod:`ccl_opt.study.schema.kinds`) maps its fields onto these
and a test checks that every field here is reachable from a study file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, Callable, Literal

import numpy as np

from ccl_opt.array import Array

Mode = Literal["free", "shared", "fixed"]
#: the robust designs' verification seed: one no development step of the committed designs
#: saw (the earlier 20250101 served while the robust method was developed)
DEFAULT_VERIFICATION_SEED = 881203517
#: failures the default verification allows while still showing the target: at 0.27 %
#: that is 6,279 samples, and a design whose true failure probability is a quarter of the
#: target (what the pretension stage aims at) passes with probability 0.996 (binomial);
#: with zero failures allowed (1,109 samples) it would pass with probability 0.47
DEFAULT_VERIFICATION_FAILURES = 10
Search = Literal["global", "local"]


def _is_int(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


@dataclass(frozen=True)
class Motorization:
    """Motorization margin at every hinge, after ECSS-E-ST-33-01C (2009) Sec. 4.7.5.3
    (factors in ``docs/domain.md``), with pretension-dependent pulley friction:

        spring_factor * tau_spring,min,i  >=  margin_factor * (friction_factor * tau_f,i
                                               + other_factor * other_resistive_Nm)
                                              + 1.25 * T_D_Nm + T_L_Nm

    tau_spring,min,i is the smallest spring torque at hinge i over the deployment (Eq. 28
    is linear, so at one end: at release or at theta_i = 0). tau_f,i is the bearing
    friction of the CCL pulleys at hinge i: each pulley carries the radial load of its
    two strands, (T0 + dF) + (T0 - dF) = 2 T0, so tau_f,i = mu * r_bearing * sum 2 T0_j
    over the CCLs j with a pulley at hinge i. The model (a bearing friction torque
    proportional to the radial load) is an assumption to be replaced by measured data.
    """

    friction_coefficient: float = 0.1
    bearing_radius_m: float = 0.004
    friction_factor: float = 3.0  # ECSS: friction, theoretical 3 (measured 1.5)
    other_resistive_Nm: float = 0.0  # harness, hinge friction ... before factors
    other_factor: float = 3.0
    spring_factor: float = 0.8  # a spring's actuation counts at most 0.8x
    margin_factor: float = 2.0  # ECSS: 2 x the sum of factored resistive torques
    T_D_Nm: float = 0.0  # torque for a required acceleration (factor 1.25)
    T_L_Nm: float = 0.0  # customer output torque

    def check(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"size_ccl: field 'motorization.{f.name}' = {v!r}; expected a finite value >= 0")

    def rows(self, array: Array):
        """(A, b, tau_min): hinge i's constraint is A[i] @ T0 + b[i] <= spring_factor*tau_min[i]."""
        n, m = array.n, array.n - 1
        A = np.zeros((n, m))
        for j in range(m):  # CCL j has pulleys at hinges j and j+1
            for i in (j, j + 1):
                A[i, j] += self.margin_factor * self.friction_factor * self.friction_coefficient * self.bearing_radius_m * 2.0
        b = np.full(n, self.margin_factor * self.other_factor * self.other_resistive_Nm + 1.25 * self.T_D_Nm + self.T_L_Nm)
        tau_min = np.array([min(abs(h.stiffness_Nm_per_rad * (h.neutral_angle_rad - h.stowed_angle_rad)),
                                abs(h.stiffness_Nm_per_rad * h.neutral_angle_rad))
                            if np.sign(h.neutral_angle_rad - h.stowed_angle_rad) == np.sign(h.neutral_angle_rad) else 0.0
                            for h in array.hinges])
        return A, b, tau_min

    def margins(self, array: Array) -> np.ndarray:
        """Margin of safety per hinge, MoS = spring_factor tau_min / resistive - 1."""
        A, b, tau_min = self.rows(array)
        T0 = np.array([c.pretension_N for c in array.ccls])
        resist = A @ T0 + b
        with np.errstate(divide="ignore"):
            return np.where(resist > 0, self.spring_factor * tau_min / resist - 1.0, np.inf)


@dataclass
class SizingOptions:
    """Options of :func:`ccl_opt.sizing.size_ccl` (SI units; angles in degrees where the name says so)."""

    #: limit of every CCL's asynchronous angle (deg), 0 < value < 45
    max_async_deg: float = 2.5
    #: each design variable free per CCL, shared by every CCL, or fixed at the array's value
    stiffness: Mode = "free"
    pretension: Mode = "free"
    pulley: Mode = "free"
    #: catalogue range of the cable stiffness k (N/m)
    stiffness_bounds_N_per_m: tuple[float, float] = (1e3, 1e7)
    #: range of the pretension T0 (N)
    pretension_bounds_N: tuple[float, float] = (0.0, 1e5)
    #: the least pretension that can be installed and kept (creep, thermal loss), N >= 0
    min_pretension_N: float = 0.0
    #: range of the pulley scale s (both pulleys of a CCL scaled, their ratio kept)
    pulley_scale_bounds: tuple[float, float] = (0.5, 2.0)
    #: largest pulley radius that fits at each hinge (m; None: no limit beyond the scale bound)
    max_radius_m: float | None = None
    #: cable EA in N; with stiffness="shared", k_i = EA/l_i (strand span = body length)
    derive_k_from_EA: bool = False
    #: allowable cable load, T0 + max |dF| <= it (N; None: not constrained)
    allowable_load_N: float | None = None
    #: optional motorization-margin constraint at every hinge (ECSS factors)
    motorization: Motorization | None = None
    #: weight of the secondary objective (least stiffness), 0..1
    stiffness_weight: float = 1e-3
    #: strand law of the NLP's deployment: "linear" (Eq. 29) or "smooth" (tension-only with a
    #: softplus of width 1e-3 T0: identical on a design that meets the slack constraint)
    cable_law: Literal["linear", "smooth"] = "linear"
    #: rounds of the latch-up load rows (with allowable_load_N and a latch model at every hinge)
    latchup_rounds: int = 6
    #: the path constraints are tightened by this fraction so that the design still meets
    #: the untightened limits when re-simulated at a finer step
    discretization_margin: float = 0.005
    #: NLP grid steps of the deployment (None: from the fastest mode, refined as needed)
    n_steps: int | None = None
    warm_start: Literal["paper", "cold"] = "paper"
    #: grid refinements after the first solve
    max_refinements: int = 3
    #: re-simulate the optimum and report its margins (a design that fails is re-solved tighter)
    verify: bool = True
    #: tightenings of the violated constraints after a failed verification, each re-solved
    verify_rounds: int = 3
    #: "global": the deterministic global search (:mod:`ccl_opt.sizing.search`); "local": one
    #: local solve from ``start`` (or the paper's warm start, scanned along a common stiffness)
    search: Search = "global"
    #: the local solve's start: a DataFrame (or dict of lists) with per-CCL columns
    #: k_N_per_m, T0_N, pulley_scale; None: the paper's warm start
    start: Any = None
    #: Sobol points of the global search's sampled stage (None: search.POINTS_PER_DIM per
    #: stiffness dimension, at least search.MIN_POINTS)
    search_points: int | None = None
    #: local solves of the global search (None: 4 + 2 per stiffness dimension)
    search_solves: int | None = None
    search_seed: int = 0
    #: processes for the global search's starts and samples (1: in this process)
    workers: int = 1
    #: manufacturable values: pulley radii rounded to this step (m) and stiffness to this step
    #: (N/m) or to the nearest value of a catalogue list (N/m); the rounded design is the one
    #: re-verified and reported (None: not rounded)
    radius_step_m: float | None = None
    stiffness_step_N_per_m: float | None = None
    stiffness_catalogue_N_per_m: tuple[float, ...] | None = None
    ipopt: dict = field(default_factory=dict)
    #: None, or a callable receiving one dict per IPOPT iteration: iteration, objective,
    #: inf_pr, round, N, and the stage of the search
    progress: Callable[[dict], None] | None = None
    #: memory the NLP's arrays may take (bytes; None: half of the machine's)
    max_memory_bytes: float | None = None

    def check(self, array: Array) -> None:
        for name in ("stiffness", "pretension", "pulley"):
            v = getattr(self, name)
            if v not in ("free", "shared", "fixed"):
                raise ValueError(f"size_ccl: field '{name}' = {v!r}; expected 'free', 'shared' or 'fixed'")
        if self.cable_law not in ("linear", "smooth"):
            raise ValueError(f"size_ccl: field 'cable_law' = {self.cable_law!r}; expected 'linear' or 'smooth' (the "
                             "NLP needs a smooth law; the exact tension-only law is the verification's)")
        if self.search not in ("global", "local"):
            raise ValueError(f"size_ccl: field 'search' = {self.search!r}; expected 'global' or 'local'")
        if not (isinstance(self.max_async_deg, (int, float)) and math.isfinite(self.max_async_deg)
                and 0 < self.max_async_deg < 45):
            raise ValueError(f"size_ccl: field 'max_async_deg' = {self.max_async_deg!r}; expected 0 < value < 45 deg")
        for name, (lo, hi) in (("stiffness_bounds_N_per_m", self.stiffness_bounds_N_per_m),
                               ("pretension_bounds_N", self.pretension_bounds_N),
                               ("pulley_scale_bounds", self.pulley_scale_bounds)):
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi):
                raise ValueError(f"size_ccl: field '{name}' = ({lo!r}, {hi!r}); expected finite 0 <= lower < upper")
        if self.stiffness_bounds_N_per_m[0] <= 0 or self.pulley_scale_bounds[0] <= 0:
            raise ValueError("size_ccl: fields 'stiffness_bounds_N_per_m' and 'pulley_scale_bounds' need lower > 0")
        if not (math.isfinite(self.min_pretension_N) and 0 <= self.min_pretension_N < self.pretension_bounds_N[1]):
            raise ValueError(f"size_ccl: field 'min_pretension_N' = {self.min_pretension_N!r}; expected 0 <= value < "
                             f"the pretension upper bound {self.pretension_bounds_N[1]!r} N")
        if self.max_radius_m is not None and not (self.max_radius_m > 0):
            raise ValueError(f"size_ccl: field 'max_radius_m' = {self.max_radius_m!r}; expected > 0")
        if self.allowable_load_N is not None and not (self.allowable_load_N > 0):
            raise ValueError(f"size_ccl: field 'allowable_load_N' = {self.allowable_load_N!r}; expected > 0")
        if not (0 <= self.discretization_margin < 0.5):
            raise ValueError(f"size_ccl: field 'discretization_margin' = {self.discretization_margin!r}; "
                             "expected 0 <= value < 0.5")
        if self.derive_k_from_EA and self.stiffness != "shared":
            raise ValueError("size_ccl: field 'derive_k_from_EA' = True needs stiffness = 'shared'")
        for name, lo, hi in (("latchup_rounds", 0, 50), ("max_refinements", 0, 10), ("verify_rounds", 0, 10)):
            v = getattr(self, name)
            if not (_is_int(v) and lo <= v <= hi):
                raise ValueError(f"size_ccl: field '{name}' = {v!r}; expected an integer {lo}..{hi}")
        if not (_is_int(self.workers) and self.workers >= 1):
            raise ValueError(f"size_ccl: field 'workers' = {self.workers!r}; expected an integer >= 1")
        for name, lo in (("search_points", 1), ("search_solves", 1), ("n_steps", 16)):
            v = getattr(self, name)
            if v is not None and not (_is_int(v) and v >= lo):
                raise ValueError(f"size_ccl: field '{name}' = {v!r}; expected None or an integer >= {lo}")
        if not _is_int(self.search_seed):
            raise ValueError(f"size_ccl: field 'search_seed' = {self.search_seed!r}; expected an integer")
        for name in ("radius_step_m", "stiffness_step_N_per_m"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"size_ccl: field '{name}' = {v!r}; expected None or a value > 0")
        cat = self.stiffness_catalogue_N_per_m
        if cat is not None:
            vals = list(cat) if isinstance(cat, (list, tuple, np.ndarray)) else None
            if not vals or not all(isinstance(v, (int, float)) and math.isfinite(v) and v > 0 for v in vals):
                raise ValueError(f"size_ccl: field 'stiffness_catalogue_N_per_m' = {cat!r}; expected a non-empty "
                                 "list of stiffnesses > 0 (N/m)")
            if self.stiffness_step_N_per_m is not None:
                raise ValueError("size_ccl: fields 'stiffness_catalogue_N_per_m' and 'stiffness_step_N_per_m' "
                                 "exclude each other; expected one of them")
        if self.motorization is not None:
            if not isinstance(self.motorization, Motorization):
                raise ValueError(f"size_ccl: field 'motorization' = {self.motorization!r}; expected a Motorization")
            self.motorization.check()
        if self.max_memory_bytes is not None and not (self.max_memory_bytes > 0):
            raise ValueError(f"size_ccl: field 'max_memory_bytes' = {self.max_memory_bytes!r}; expected None or > 0")


#: the fields of SizingOptions that do not change the design (how it is computed or shown)
NOT_DESIGN = ("progress", "workers", "max_memory_bytes")


@dataclass
class RobustOptions:
    """The tolerance-robust stages of :func:`ccl_opt.sizing.size_ccl` (``tolerances`` given):
    scenario refinement, the pretension stage and the independent acceptance
    (:mod:`ccl_opt.sizing.robust`)."""

    #: the tolerance model (:class:`ccl_opt.sizing.tolerances.Tolerances`)
    tolerances: Any = None
    #: fraction of the installed pretension lost to creep and thermal change, 0 <= value < 1
    pretension_loss: float = 0.0
    #: target probability of any failure, 0 < value < 1 (default 0.27 %)
    max_failure_probability: float = 0.0027
    #: samples of the independent verification Monte Carlo (None: enough for 10 failures at the target)
    verification_samples: int | None = None
    #: seed of the verification Monte Carlo; never used while sizing
    verification_seed: int = DEFAULT_VERIFICATION_SEED
    #: seed of the scenario-search Monte Carlos (round r: scenario_seed + 1,000,003 r)
    scenario_seed: int = 1
    #: samples of each search Monte Carlo (None: enough to show the search target with 0 failures)
    scenario_samples: int | None = None
    #: samples of the pretension stage (0: no pretension stage)
    pretension_samples: int = 4000
    pretension_seed: int = 2
    #: new scenarios per round (None: 2 per CCL)
    scenarios_per_round: int | None = None
    max_rounds: int = 12
    #: relative margin of the scenario rows over the search samples' extremes, 0 <= value < 0.5
    search_margin: float = 0.05
    #: the robust global search: the scenario rounds run from this many of the best distinct
    #: points of the robust sampled stage (ccl_opt.sizing.robust, stage 2)
    robust_starts: int = 4
    #: also re-size with tolerances halved, one at a time, and with the upper pulley-scale
    #: bound 25 % larger (:func:`ccl_opt.sizing.decisions.tolerance_prices`): True for the
    #: three items the attribution ranks first, or a list of tolerance items to halve
    tolerance_prices: bool | tuple = False
    #: every limit at every point of the tolerance box (:mod:`ccl_opt.sizing.worstcase`),
    #: instead of a failure probability
    worst_case: bool = False
    #: None or a callable name -> checkpoint store (see ccl_opt.sizing.tolerances.monte_carlo)
    checkpoint: Callable | None = None
    #: optional map(fn, iterable) for the Monte Carlos (e.g. an executor's); None: a local pool of ``workers``
    map: Callable | None = None

    def check(self, pretension_mode: str) -> None:
        from ccl_opt.sizing.tolerances import Tolerances, check_pretension_loss, samples_needed

        if not isinstance(self.tolerances, Tolerances):
            raise ValueError(f"size_ccl: field 'tolerances' = {self.tolerances!r}; expected a "
                             "ccl_opt.sizing.tolerances.Tolerances or None")
        self.pretension_loss = check_pretension_loss(self.pretension_loss)
        p = self.max_failure_probability
        if not (isinstance(p, (int, float)) and math.isfinite(p) and 0 < p < 1):
            raise ValueError(f"size_ccl: field 'max_failure_probability' = {p!r}; expected 0 < value < 1")
        need = samples_needed(p)
        vs = self.verification_samples
        if vs is not None and not (_is_int(vs) and vs >= need):
            raise ValueError(f"size_ccl: field 'verification_samples' = {vs!r}; expected an integer >= {need} (with "
                             f"fewer, even zero failures cannot show P(failure) <= {p:g} at 95 % confidence)")
        for name in ("pretension_samples",):
            v = getattr(self, name)
            if not (_is_int(v) and v >= 0):
                raise ValueError(f"size_ccl: field '{name}' = {v!r}; expected an integer >= 0 (0: no pretension stage)")
        ss = self.scenario_samples
        if ss is not None and not (_is_int(ss) and ss >= 1):
            raise ValueError(f"size_ccl: field 'scenario_samples' = {ss!r}; expected an integer >= 1")
        for name in ("verification_seed", "scenario_seed", "pretension_seed"):
            if not _is_int(getattr(self, name)):
                raise ValueError(f"size_ccl: field '{name}' = {getattr(self, name)!r}; expected an integer")
        if not (isinstance(self.search_margin, (int, float)) and 0 <= self.search_margin < 0.5):
            raise ValueError(f"size_ccl: field 'search_margin' = {self.search_margin!r}; expected 0 <= value < 0.5")
        if not (_is_int(self.max_rounds) and self.max_rounds >= 1):
            raise ValueError(f"size_ccl: field 'max_rounds' = {self.max_rounds!r}; expected an integer >= 1")
        pr = self.scenarios_per_round
        if pr is not None and not (_is_int(pr) and pr >= 1):
            raise ValueError(f"size_ccl: field 'scenarios_per_round' = {pr!r}; expected None (2 per CCL) or an "
                             "integer >= 1")
        if not (_is_int(self.robust_starts) and self.robust_starts >= 1):
            raise ValueError(f"size_ccl: field 'robust_starts' = {self.robust_starts!r}; expected an integer >= 1")
        if not isinstance(self.worst_case, bool):
            raise ValueError(f"size_ccl: field 'worst_case' = {self.worst_case!r}; expected true or false")
        if self.worst_case and self.tolerance_prices is not False:
            raise ValueError("size_ccl: fields 'worst_case' and 'tolerance_prices' are both set; expected one of them "
                             "(tolerance prices re-size the probabilistic design)")
        tp = self.tolerance_prices
        if not isinstance(tp, bool):
            from ccl_opt.sizing.tolerances import FIELDS

            ok = isinstance(tp, (list, tuple)) and len(tp) > 0 and all(x in FIELDS for x in tp) and len(set(tp)) == len(tp)
            if not ok:
                raise ValueError(f"size_ccl: field 'tolerance_prices' = {tp!r}; expected true, false or a list of distinct "
                                 f"tolerance items among {list(FIELDS)}")
            for x in tp:
                if getattr(self.tolerances, x) == 0:
                    raise ValueError(f"size_ccl: field 'tolerance_prices' names '{x}', whose tolerance is 0; expected "
                                     "items with a tolerance > 0 (a zero tolerance cannot be halved)")
            self.tolerance_prices = tuple(tp)
        elif tp:
            from ccl_opt.sizing.attribution import MIN_SAMPLES
            from ccl_opt.sizing.tolerances import samples_for_failures

            nv = vs if vs is not None else samples_for_failures(p, DEFAULT_VERIFICATION_FAILURES)
            if nv < MIN_SAMPLES:
                raise ValueError(f"size_ccl: field 'tolerance_prices' = True ranks the items by the attribution, which "
                                 f"needs >= {MIN_SAMPLES} verification samples; got {nv} (max_failure_probability "
                                 f"{p:g}); expected verification_samples >= {MIN_SAMPLES}, or a list of items to halve")
        if self.checkpoint is not None and not callable(self.checkpoint):
            raise ValueError(f"size_ccl: field 'checkpoint' = {self.checkpoint!r}; expected None or a callable "
                             "name -> store (see ccl_opt.sizing.tolerances.monte_carlo)")
        if self.map is not None and not callable(self.map):
            raise ValueError(f"size_ccl: field 'map' = {self.map!r}; expected None or a callable map(fn, iterable)")


SIZING_FIELDS = tuple(f.name for f in fields(SizingOptions))
ROBUST_FIELDS = tuple(f.name for f in fields(RobustOptions))


def split_options(max_async_deg: float, options: dict) -> tuple[SizingOptions, RobustOptions | None]:
    """(SizingOptions, RobustOptions or None) of size_ccl's keyword arguments; an unknown
    keyword is an error naming it and the nearest known one."""
    import difflib

    known = set(SIZING_FIELDS) | set(ROBUST_FIELDS)
    for k in options:
        if k not in known:
            near = difflib.get_close_matches(k, sorted(known), n=1)
            hint = f"; did you mean '{near[0]}'?" if near else ""
            raise ValueError(f"size_ccl: unknown option '{k}'{hint}")
    sz = {k: v for k, v in options.items() if k in SIZING_FIELDS and k != "max_async_deg"}
    rb = {k: v for k, v in options.items() if k in ROBUST_FIELDS}
    opt = SizingOptions(max_async_deg=max_async_deg, **sz)
    if rb.get("tolerances") is None:
        extra = sorted(k for k in rb if k != "tolerances")
        if extra:
            raise ValueError(f"size_ccl: field(s) {extra} need 'tolerances' (a Tolerances); got tolerances = None "
                             "(a nominal sizing)")
        return opt, None
    return opt, RobustOptions(**rb)
