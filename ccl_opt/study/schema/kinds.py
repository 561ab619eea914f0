"""The design-study kinds of a study file: ``ideal``, ``simulate``, ``size``,
``montecarlo``, ``sweep`` and ``paper_sizing``.

Each kind has a *case* model (what one computation needs: ``kind``, the ``array`` and
the kind's settings) and a *study* model (the case plus ``name``, ``description``,
``out`` and, where there are many cases, ``execution``). A sweep's inner ``study`` is a
case model: any of ``ideal``, ``simulate``, ``size`` or ``montecarlo``.

Units: every dimensional field takes a string with its unit (``"2.5 deg"``, ``"2 ms"``,
``"500 N"``; see :mod:`ccl_opt.study.schema.units`); dimensionless fields (fractions, counts, scale
factors, seeds) take plain numbers; fractions also take percent (``"3 %"``).
"""

from __future__ import annotations

import copy
import itertools
import math
from typing import Annotated, Any, ClassVar, Literal, Optional, Union

from pydantic import Discriminator, Field, PrivateAttr, StrictBool, StrictInt, StrictStr, Tag, field_validator, model_validator

from ccl_opt.study.schema.arrayspec import ArraySpec, FrictionSpec, LatchSpec, read_design, with_friction, with_latch
from ccl_opt.study.schema.base import Real, StudyBase, Strict
from ccl_opt.sizing.options import DEFAULT_VERIFICATION_SEED
from ccl_opt.study.schema.units import fraction, quantity

Time = quantity("time", "positive")
AngleLimit = quantity("angle", "positive")
Load = quantity("force", "positive")
ForceNN = quantity("force", "nonnegative")
LengthNNQ = quantity("length", "nonnegative")
TorqueNNQ = quantity("torque", "nonnegative")
StiffnessQ = quantity("stiffness", "positive")
LengthQ = quantity("length", "positive")

#: Most cases a sweep may expand to, and most samples of a Monte Carlo study.
MAX_SWEEP_CASES = 10_000
MAX_SAMPLES = 100_000


class Execution(Strict):
    """Where the cases of a study run. Results do not depend on it: same cases, same
    seeds, same rows in the same order."""

    scheduler: Optional[StrictStr] = Field(
        None, pattern=r"^[a-z][a-z0-9+]*://\S+$",
        description="Address of a Dask distributed scheduler, e.g. 'tcp://10.0.0.5:8786'; the cases run on its "
        "workers. Default (null): a local process pool. The command line's --scheduler overrides it.")
    workers: Optional[Annotated[StrictInt, Field(ge=1, le=1024)]] = Field(
        None, description="Processes of the local pool (1..1024). Default (null): every core of this machine. "
        "1 runs the cases in the ccl-opt process itself. The command line's --workers overrides it.")
    chunk_size: Optional[Annotated[StrictInt, Field(ge=1, le=100_000)]] = Field(
        None, description="Cases per task sent to a worker. Default (null): about 8 tasks per worker.")


class _Sim(Strict):
    """Settings of the flexible simulation (ccl_opt.simulate)."""

    dt: Optional[Annotated[Time, Field(ge=1e-5, le=0.01)]] = Field(
        None, description="Fixed step (e.g. '1 ms'), 10 us..10 ms: an expert override, run as given with no error "
        "control. Default (null): the accuracy-driven step of ccl_opt.simulate (see 'rtol').")
    scheme: Optional[Literal["rk4", "rk6", "gl4"]] = Field(None, description=(
        "Integration scheme. Default (null): rk6 for the accuracy-driven step, rk4 with an explicit 'dt'."))
    rtol: Annotated[Real, Field(ge=1e-8, le=1e-2)] = Field(1e-4, description=(
        "Relative accuracy of the accuracy-driven step (plain number, 1e-8..1e-2): t_deploy and every max |dF| and "
        "max |async| within rtol of the converged values, by a step-halving probe. Ignored with 'dt'."))
    t_max: Annotated[Time, Field(le=3600.0)] = Field(600.0, validate_default=False, description=(
        "Give up after this time of deployment without latching (e.g. '600 s'), at most 1 h. Default 600 s."))
    cable_law: Literal["tension_only", "linear"] = Field("tension_only", description=(
        "Strand law: 'tension_only' (default; a strand never pushes, a slack CCL pulls through its taut strand "
        "alone with T0 + |dF|) or 'linear' (Eq. 29 as the paper writes it)."))
    stop: Literal["latch1", "settled"] = Field("latch1", description=(
        "End of the run: 'latch1' (default, theta_1 = 0 as in the paper) or 'settled' (through every hinge's "
        "latch-up until the motion has decayed). 'settled' needs a latch model at every hinge: a stop "
        "(array.latch.stiffness > 0, a value or one per hinge) or a perfect lock (array.latch.lock: true)."))


class _Limits(Strict):
    max_async: AngleLimit = Field(2.5 * math.pi / 180, validate_default=False, description=(
        "Limit of every CCL's asynchronous angle (e.g. '2.5 deg'). Default 2.5 deg."))
    allowable_load: Optional[Load] = Field(None, description=(
        "Allowable cable load, breaking load over the safety factor (e.g. '500 N'): T0 + max |dF| must stay below it. "
        "Default (null): not checked."))


HistoryRows = Optional[Annotated[StrictInt, Field(ge=0, le=10_000_000)]]


class IdealCase(Strict):
    """The ideal-synchronization analysis (Eqs. 30-50): every CCL's synchronous torque over
    the deployment, its maximum (exact and cubic), and Eq. 50's stiffness for ``max_async``."""

    kind: Literal["ideal"]
    array: ArraySpec = Field(description="The array (see 'array').")
    theta1_points: Annotated[StrictInt, Field(ge=11, le=100_001)] = Field(
        901, description="Points of the curves, theta_1(0) to 0 (11..100001).")
    max_async: AngleLimit = Field(2.5 * math.pi / 180, validate_default=False, description=(
        "Design asynchronous angle of the Eq. 50 stiffness column (e.g. '2.5 deg'). Default 2.5 deg."))

    @model_validator(mode="after")
    def _conservative(self):
        m = self.array.n_bodies - 1
        arr = self.array._array([1.0] * m, [0.0] * m)
        if any(h.damping_Nms_per_rad for h in arr.hinges) or arr.rhda.damping_Nms_per_rad:
            raise ValueError("array: expected no hinge or RHDA damping (the ideal analysis is conservative, Eq. 39)")
        return self


class SimulateCase(_Sim, _Limits):
    """One flexible deployment from release to latch (Eq. 21 with Eqs. 26-29)."""

    kind: Literal["simulate"]
    array: ArraySpec = Field(description="The array (see 'array').")
    criteria: list[Literal["latch", "async", "slack", "load"]] = Field(
        default_factory=lambda: ["latch"], description=(
            "What makes the study fail (exit code 1): 'latch' (theta_1 does not reach 0 within t_max), 'async' "
            "(a |async_i| above max_async), 'slack' (a |dF_i| above T0_i), 'load' (T0 + |dF| above allowable_load). "
            "Every margin is reported either way. Default [latch]."))
    history_rows: HistoryRows = Field(2000, description=(
        "At most this many rows per history CSV (every k-th node and the latch); 0: no history files; null: every node."))

    @model_validator(mode="after")
    def _load_limit(self):
        if "load" in self.criteria and self.allowable_load is None:
            raise ValueError("allowable_load: expected a value (criteria has 'load')")
        _settled_needs_stops(self)
        return self


def _settled_needs_stops(case) -> None:
    """stop = 'settled' runs through every hinge's latch-up: refused at validation, with
    the hinge named, when a hinge has no latch model (simulate() would refuse it later)."""
    if getattr(case, "stop", "latch1") != "settled":
        return
    if getattr(case, "array", None) is not None:
        arr, _ = case.array.build()
        block = "array.latch"
    elif getattr(case, "design", None) is not None:
        arr, _ = case.nominal()
        block = "latch"  # a design's latch model is replaced by the study's latch block
    else:
        return
    bad = [i + 1 for i, h in enumerate(arr.hinges) if not h.has_latch]
    if bad:
        raise ValueError(f"stop: 'settled' needs a latch model at every hinge; hinge {bad[0]} has none (expected "
                         f"{block}.stiffness > 0, a value or one per hinge, or {block}.lock: true)")


Mode = Literal["free", "shared", "fixed"]


class Tolerances(Strict):
    """Relative tolerances, one independent factor per item (body, hinge, CCL). With
    ``distribution: normal`` a tolerance is one standard deviation; with ``uniform`` the
    half-width. Plain fractions (0.03) or percent ('3 %'); 0 (the default) holds the item
    at its nominal value."""

    mass: fraction(0.5) = Field(0.0, description="Mass of each body.")
    inertia: fraction(0.5) = Field(0.0, description="Moment of inertia of each body.")
    spring: fraction(0.5) = Field(0.0, description="Each hinge spring: its rate and its residual torque scale together.")
    cable_stiffness: fraction(0.5) = Field(0.0, description="Cable stiffness of each CCL.")
    pretension: fraction(0.5) = Field(0.0, description="Pretension of each CCL.")


class HardwareSpread(Strict):
    """How the hardware varies: the distribution of every tolerance factor (the tolerance
    model of :class:`ccl_opt.sizing.tolerances.Tolerances`, shared by the ``montecarlo``
    kind and the robust ``size`` kind; its ranges are checked there, once)."""

    distribution: Literal["normal", "uniform"] = Field("normal", description="Distribution of every factor.")
    truncate_sigma: Annotated[Real, Field(gt=0, le=10)] = Field(3.0, description="Normal factors are truncated at this "
                                                                "many standard deviations (plain number, default 3).")

    def tolerance_model(self):
        """The study's tolerances as the :class:`ccl_opt.sizing.tolerances.Tolerances`
        shared with robust sizing (None: no tolerances given)."""
        from ccl_opt.sizing.tolerances import Tolerances as ToleranceModel

        t = getattr(self, "tolerances", None)
        if t is None:
            return None
        return ToleranceModel(**{name: getattr(t, name) for name in Tolerances.model_fields},
                              distribution=self.distribution, truncate_sigma=self.truncate_sigma)

    @model_validator(mode="after")
    def _positive_factors(self):
        self.tolerance_model()  # the model's own check: ValueError naming the field, value and range
        return self


class MotorizationSpec(Strict):
    """The motorization margin at every hinge, after ECSS-E-ST-33-01C (2009) Sec. 4.7.5.3:
    spring_factor x tau_spring,min >= margin_factor x (friction_factor x tau_bearing +
    other_factor x other_resistive) + 1.25 T_D + T_L, tau_bearing = mu r_bearing x 2 T0 of
    every CCL pulley at the hinge (ccl_opt.sizing.options.Motorization)."""

    friction_coefficient: Annotated[Real, Field(ge=0, le=1)] = Field(0.1, description="Bearing friction mu, 0..1.")
    bearing_radius: LengthNNQ = Field(0.004, validate_default=False, description="Bearing radius (e.g. '4 mm').")
    friction_factor: Annotated[Real, Field(ge=0, le=100)] = Field(3.0, description="ECSS factor on friction (3 "
                                                                  "theoretical, 1.5 measured).")
    other_resistive: TorqueNNQ = Field(0.0, validate_default=False, description="Other resistive torque, harness "
                                       "and hinge friction, before factors (e.g. '0.01 N*m').")
    other_factor: Annotated[Real, Field(ge=0, le=100)] = Field(3.0, description="ECSS factor on the other torque.")
    spring_factor: Annotated[Real, Field(ge=0, le=1)] = Field(0.8, description="A spring counts at most 0.8x.")
    margin_factor: Annotated[Real, Field(ge=0, le=100)] = Field(2.0, description="ECSS: 2 x the factored resistive sum.")
    T_D: TorqueNNQ = Field(0.0, validate_default=False, description="Torque for a required acceleration (factor 1.25).")
    T_L: TorqueNNQ = Field(0.0, validate_default=False, description="Customer output torque.")

    def model(self):
        from ccl_opt.sizing.options import Motorization

        return Motorization(self.friction_coefficient, self.bearing_radius, self.friction_factor, self.other_resistive,
                            self.other_factor, self.spring_factor, self.margin_factor, self.T_D, self.T_L)


class SizingFields(_Limits):
    """Options of ccl_opt.size_ccl (the sizing NLP)."""

    stiffness: Mode = Field("free", description="Cable stiffness k_i: 'free' per CCL, 'shared' (one cable for all "
                            "CCLs, as the paper), 'fixed' (the array's).")
    pretension: Mode = Field("free", description="Pretension T0_i: free, shared or fixed.")
    pulley: Mode = Field("free", description="Pulley scale s_i (both pulleys of a CCL, ratio kept): free, shared or fixed.")
    stiffness_bounds: tuple[StiffnessQ, StiffnessQ] = Field(
        (1e3, 1e7), description="Catalogue range of k, [lower, upper] (e.g. ['1e3 N/m', '1e7 N/m']).")
    pretension_bounds: tuple[ForceNN, ForceNN] = Field((0.0, 1e5), description="Range of T0, [lower, upper] (e.g. ['0 N', '1e5 N']).")
    pulley_scale_bounds: tuple[Annotated[Real, Field(gt=0, le=100)], Annotated[Real, Field(gt=0, le=100)]] = Field(
        (0.5, 2.0), description="Range of the pulley scale, [lower, upper], plain numbers.")
    max_radius: Optional[LengthQ] = Field(None, description="Largest pulley radius that fits a hinge (e.g. '60 mm'). "
                                          "Default (null): no limit beyond pulley_scale_bounds.")
    derive_k_from_EA: StrictBool = Field(False, description="With stiffness 'shared': k_i = EA/l_i, one cable EA, "
                                         "each CCL's span its body length.")
    stiffness_weight: Annotated[Real, Field(ge=0, le=1)] = Field(1e-3, description="Weight of the secondary objective "
                                                                 "(least stiffness), 0..1.")
    discretization_margin: fraction(0.5) = Field(0.005, description="Tightening of the NLP's path constraints "
                                                 "(fraction, e.g. 0.005 or '0.5 %').")
    n_steps: Optional[Annotated[StrictInt, Field(ge=10, le=1_000_000)]] = Field(
        None, description="NLP grid steps. Default (null): from the fastest mode, refined as needed.")
    warm_start: Literal["paper", "cold"] = Field("paper", description="Start IPOPT from the paper's design or cold.")
    max_refinements: Annotated[StrictInt, Field(ge=0, le=10)] = Field(3, description="Grid refinements, 0..10.")
    verify: StrictBool = Field(True, description="Re-simulate the optimum at a finer step and report its margins; "
                               "a design that fails is re-solved with its violated rows tightened.")
    verify_rounds: Annotated[StrictInt, Field(ge=0, le=10)] = Field(3, description=(
        "Re-solves with the violated rows tightened after a failed verification, 0..10; a design that still fails "
        "is reported failed, with what failed, when and what to try."))
    ipopt: dict[StrictStr, Union[StrictInt, float, StrictStr]] = Field(
        default_factory=dict, description="Extra IPOPT options, passed as they are (e.g. {max_iter: 500}).")
    search: Literal["global", "local"] = Field("global", description=(
        "'global' (default): the deterministic global search (a Sobol sampled stage, then boxed local IPOPT solves "
        "of the best starts, the best polished); 'local': one IPOPT solve from the paper's warm start."))
    search_points: Optional[Annotated[StrictInt, Field(ge=1, le=100_000)]] = Field(None, description=(
        "Sobol points of the global search's sampled stage. Default (null): 683 per free stiffness, at least "
        "1,024."))
    search_solves: Optional[Annotated[StrictInt, Field(ge=1, le=1000)]] = Field(None, description=(
        "Local solves of the global search. Default (null): 4 + 2 per free stiffness."))
    search_seed: Annotated[StrictInt, Field(ge=0, le=2**63 - 1)] = Field(0, description=(
        "Seed of the global search's Sobol points (the design is the same for the same seed)."))
    min_pretension: ForceNN = Field(0.0, validate_default=False, description=(
        "Least pretension that can be installed and kept against creep and thermal loss (e.g. '20 N'); every T0 "
        "is at least this. Default 0."))
    radius_step: Optional[LengthQ] = Field(None, description=(
        "Manufacturable pulley radii: rounded to this step (e.g. '0.5 mm'), the smaller pulley of each CCL up, the "
        "other by the fixed ratio; the rounded design is the one verified and reported. Default (null): not rounded."))
    stiffness_step: Optional[StiffnessQ] = Field(None, description=(
        "Manufacturable cable stiffness: rounded up to this step (e.g. '500 N/m'); the pretension then covers the "
        "rounded design's tension change. Default (null): not rounded."))
    stiffness_catalogue: Optional[list[StiffnessQ]] = Field(None, description=(
        "The cable stiffnesses a catalogue offers (e.g. ['2e3 N/m', '5e3 N/m', '1e4 N/m']): each k rounded up to "
        "the next one. Excludes stiffness_step. Default (null): not rounded."))
    motorization: Optional[MotorizationSpec] = Field(None, description=(
        "The ECSS-E-ST-33-01C motorization margin at every hinge as a constraint, with pretension-dependent pulley "
        "bearing friction (see MotorizationSpec). Default (null): not constrained."))

    @model_validator(mode="after")
    def _bounds(self):
        for name in ("stiffness_bounds", "pretension_bounds", "pulley_scale_bounds"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ValueError(f"{name}: expected [lower, upper] with lower < upper, got {lo!r} >= {hi!r} (SI)")
        if self.derive_k_from_EA and self.stiffness != "shared":
            raise ValueError("derive_k_from_EA = True: expected stiffness: shared with it")
        if self.stiffness_step is not None and self.stiffness_catalogue is not None:
            raise ValueError("stiffness_step and stiffness_catalogue: expected one of them (both round the stiffness)")
        if self.stiffness_catalogue is not None and not self.stiffness_catalogue:
            raise ValueError("stiffness_catalogue = []: expected at least one stiffness (e.g. ['2e3 N/m', '5e3 N/m'])")
        if self.min_pretension >= self.pretension_bounds[1]:
            raise ValueError(f"min_pretension = {self.min_pretension!r} N: expected below the pretension upper bound "
                             f"{self.pretension_bounds[1]!r} N")
        return self

    #: SizingOptions fields a study file sets elsewhere or not at all, with the reason
    NOT_IN_YAML: ClassVar[dict] = {"max_async_deg": "the study's max_async",
                   "cable_law": "the NLP's law: linear (the verification's law is tension-only)",
                   "latchup_rounds": "fixed at its default in a study", "start": "a Python API start design",
                   "progress": "the run's progress display", "workers": "the study's execution.workers",
                   "max_memory_bytes": "the machine's memory"}

    def sizing_options(self) -> dict:
        """Keyword arguments of ccl_opt.size_ccl (SI): every SizingOptions field but those of
        NOT_IN_YAML, under its own name (a test checks the mapping against SizingOptions)."""
        return dict(
            stiffness=self.stiffness, pretension=self.pretension, pulley=self.pulley,
            stiffness_bounds_N_per_m=tuple(self.stiffness_bounds), pretension_bounds_N=tuple(self.pretension_bounds),
            min_pretension_N=self.min_pretension,
            pulley_scale_bounds=tuple(self.pulley_scale_bounds), max_radius_m=self.max_radius,
            derive_k_from_EA=self.derive_k_from_EA, allowable_load_N=self.allowable_load,
            motorization=self.motorization.model() if self.motorization is not None else None,
            stiffness_weight=self.stiffness_weight, discretization_margin=self.discretization_margin,
            n_steps=self.n_steps, warm_start=self.warm_start, max_refinements=self.max_refinements,
            verify=self.verify, verify_rounds=self.verify_rounds, ipopt=dict(self.ipopt), search=self.search,
            search_points=self.search_points, search_solves=self.search_solves, search_seed=self.search_seed,
            radius_step_m=self.radius_step, stiffness_step_N_per_m=self.stiffness_step,
            stiffness_catalogue_N_per_m=tuple(self.stiffness_catalogue) if self.stiffness_catalogue else None,
        )


class RobustFields(HardwareSpread):
    """Robust sizing (ccl_opt.size_ccl with tolerances): the least total pretension whose
    probability of any failure under the tolerances is at most max_failure_probability,
    accepted only by an independent Monte Carlo (see ccl_opt.sizing.robust)."""

    tolerances: Optional[Tolerances] = Field(None, description=(
        "Hardware tolerances (as in the montecarlo kind). Given: a tolerance-robust design, accepted by an independent "
        "Monte Carlo. Default (null): the nominal design."))
    pretension_loss: fraction(0.999999) = Field(0.0, description=(
        "Fraction of the installed pretension lost to creep and thermal change (deterministic, 0 <= value < 1; e.g. "
        "'5 %'): every slack check uses T0 x factor x (1 - loss)."))
    max_failure_probability: Annotated[fraction(1.0), Field(gt=0, lt=1)] = Field(0.0027, description=(
        "Target probability of any failure (slack, async, no latch), 0 < value < 1; default 0.27 % (two-sided 3 "
        "sigma). Shown when the one-sided 95 % Clopper-Pearson upper bound of the verification is at or below it."))
    verification_samples: Optional[Annotated[StrictInt, Field(ge=1, le=MAX_SAMPLES)]] = Field(None, description=(
        "Samples of the independent verification Monte Carlo. Default (null): enough to accept up to 10 failures at "
        "the target (6,279 at 0.27 %); fewer than the zero-failure minimum (1,109 at 0.27 %) are refused."))
    verification_seed: Annotated[StrictInt, Field(ge=0, le=2**63 - 1)] = Field(DEFAULT_VERIFICATION_SEED, description=(
        "Seed of the verification Monte Carlo; never used during the solve."))
    scenario_seed: Annotated[StrictInt, Field(ge=0, le=2**63 - 1)] = Field(1, description=(
        "Seed of the scenario-search Monte Carlos."))
    pretension_seed: Annotated[StrictInt, Field(ge=0, le=2**63 - 1)] = Field(2, description=(
        "Seed of the pretension stage's Monte Carlo."))
    pretension_samples: Annotated[StrictInt, Field(ge=0, le=MAX_SAMPLES)] = Field(4000, description=(
        "Samples of the pretension stage (T0 from a Monte Carlo of the final stiffnesses and pulleys); 0: off."))
    scenario_samples: Optional[Annotated[StrictInt, Field(ge=1, le=MAX_SAMPLES)]] = Field(None, description=(
        "Samples of each scenario-search Monte Carlo. Default (null): enough to show the search target with zero "
        "failures (1,478 at 0.27 %)."))
    scenarios_per_round: Optional[Annotated[StrictInt, Field(ge=1, le=1000)]] = Field(None, description=(
        "New scenarios per round. Default (null): 2 per CCL."))
    max_rounds: Annotated[StrictInt, Field(ge=1, le=100)] = Field(12, description="Scenario rounds at most.")
    search_margin: Annotated[fraction(0.5), Field(lt=0.5)] = Field(0.05, description=(
        "Relative margin of the scenario rows over the search samples' extremes, 0 <= value < 0.5."))
    robust_starts: Annotated[StrictInt, Field(ge=1, le=32)] = Field(4, description=(
        "The robust global search: a Sobol set of stiffnesses and the nominal search's distinct optima are simulated "
        "on the first round's scenarios, the best distinct points re-ranked by a small Monte Carlo each, the scenario "
        "rounds start from this many of them, and the lightest design is verified (the best nominal basin need not "
        "be the best robust one)."))
    tolerance_prices: Union[StrictBool, list[StrictStr]] = Field(
        False, description=(
            "Also re-size with tolerances halved, one at a time (true: the three items the attribution ranks first; or "
            "a list of items, e.g. [pretension, spring], each with a tolerance > 0), and with the upper pulley-scale "
            "bound 25 % larger: the total pretension (N) each change saves, each re-size accepted or not by its own "
            "verification (tolerance_prices.csv). One more robust sizing per change."))
    worst_case: StrictBool = Field(False, description=(
        "A worst-case design instead of a probabilistic one: every limit holds at every point of the tolerance box "
        "(each factor within 1 -+ truncate_sigma x tolerance for normal tolerances, 1 -+ tolerance for uniform ones), "
        "by scenario refinement with an adversarial search, then checked on 20,000 fresh uniform samples of the box "
        "and its axis extremes (see ccl_opt.sizing.worstcase)."))
    workers: Optional[Annotated[StrictInt, Field(ge=1, le=1024)]] = Field(None, description=(
        "Local processes for the global search and the Monte Carlos. Default (null): every core."))

    @field_validator("tolerance_prices", mode="before")
    @classmethod
    def _prices(cls, v):
        from ccl_opt.sizing.tolerances import FIELDS

        if isinstance(v, bool):
            return v
        if isinstance(v, list) and v and all(isinstance(x, str) for x in v):
            bad = [x for x in v if x not in FIELDS]
            if not bad:
                return v
            raise ValueError(f"true, false or a list of tolerance items among {', '.join(FIELDS)}; {bad[0]!r} is not "
                             "one")
        raise ValueError(f"true, false or a list of tolerance items among {', '.join(FIELDS)}")

    @model_validator(mode="after")
    def _robust_seeds(self):
        if self.tolerance_prices is not False and self.tolerances is None:
            raise ValueError(f"tolerance_prices = {self.tolerance_prices!r}: expected tolerances too (a robust design "
                             "to price); got tolerances = null")
        if self.worst_case and self.tolerances is None:
            raise ValueError("worst_case = true: expected tolerances too (the box a worst-case design holds on); got "
                             "tolerances = null")
        if self.worst_case and self.tolerance_prices is not False:
            raise ValueError("worst_case and tolerance_prices are both set: expected one of them (tolerance prices "
                             "re-size the probabilistic design)")
        if isinstance(self.tolerance_prices, list):
            if len(set(self.tolerance_prices)) != len(self.tolerance_prices):
                raise ValueError(f"tolerance_prices = {self.tolerance_prices}: expected each item once")
            for x in self.tolerance_prices:
                if getattr(self.tolerances, x) == 0:
                    raise ValueError(f"tolerance_prices: item '{x}' has tolerances.{x} = 0; expected items with a "
                                     "tolerance > 0 (a zero tolerance cannot be halved)")
        if self.tolerances is not None:
            for name in ("scenario_seed", "pretension_seed"):
                if getattr(self, name) == self.verification_seed:
                    raise ValueError(f"verification_seed = {self.verification_seed}: equals {name}; expected a seed "
                                     "never used during the solve")
            if self.verification_samples is not None:
                from ccl_opt.sizing.tolerances import samples_needed

                need = samples_needed(self.max_failure_probability)
                if self.verification_samples < need:
                    raise ValueError(f"verification_samples = {self.verification_samples}: expected >= {need} (with "
                                     f"fewer, even zero failures cannot show P(failure) <= "
                                     f"{self.max_failure_probability:g} at 95 % confidence)")
        return self

    #: RobustOptions fields a study file does not set, with the reason
    NOT_IN_YAML_ROBUST: ClassVar[dict] = {"checkpoint": "the run's own checkpoint (--resume)", "map": "the run's executor"}

    def robust_options(self) -> dict:
        """Keyword arguments of ccl_opt.size_ccl for robust sizing ({} without tolerances):
        every RobustOptions field but those of NOT_IN_YAML_ROBUST (a test checks it)."""
        if self.tolerances is None:
            return {}
        return dict(tolerances=self.tolerance_model(), pretension_loss=self.pretension_loss,
                    max_failure_probability=self.max_failure_probability, verification_seed=self.verification_seed,
                    verification_samples=self.verification_samples, scenario_seed=self.scenario_seed,
                    scenario_samples=self.scenario_samples, pretension_samples=self.pretension_samples,
                    pretension_seed=self.pretension_seed, scenarios_per_round=self.scenarios_per_round,
                    max_rounds=self.max_rounds, search_margin=self.search_margin, robust_starts=self.robust_starts,
                    tolerance_prices=self.tolerance_prices, worst_case=self.worst_case)

    def worker_count(self) -> int:
        import os

        return self.workers or os.cpu_count() or 1


class SizeCase(SizingFields, RobustFields):
    """The sizing NLP (ccl_opt.size_ccl): minimum total pretension under the
    asynchronous-angle and slack constraints over the flexible deployment, verified by
    re-simulation; with ``tolerances``, the tolerance-robust design, accepted by an
    independent Monte Carlo. Fails (exit 1) when IPOPT fails, the verification does not
    pass, or a robust design misses its failure-probability target."""

    kind: Literal["size"]
    array: ArraySpec = Field(description="The array (see 'array'); its cable values are the 'fixed' ones and the "
                             "reference of the warm start.")
    history_rows: HistoryRows = Field(2000, description="Rows of the verification history CSV (see simulate).")


class MonteCarloCase(_Sim, _Limits, HardwareSpread):
    """Monte Carlo over manufacturing tolerances: the nominal design (``array``, its cable
    resolved once) with every body, hinge and CCL perturbed independently, deployed by
    the flexible simulation. Gives the distributions of the max tension, the max
    asynchronous angle and the deployment time, and the probabilities that a strand goes
    slack, the async limit is broken, the load limit is broken, or the array does not latch."""

    kind: Literal["montecarlo"]
    array: Optional[ArraySpec] = Field(None, description="The nominal array (see 'array'). Give this or 'design'.")
    design: Optional[StrictStr] = Field(None, description=(
        "Instead of 'array': the results folder of a 'size' study (e.g. 'results/size_unequal_panels'), whose "
        "sized array (array.resolved.yaml) is the nominal design, so no one retypes it. A relative path is "
        "taken from the working directory."))
    allow_failed_design: StrictBool = Field(False, description=(
        "With 'design': run the Monte Carlo even when the size study's design failed its own criteria (its "
        "meta.json says passed: false, e.g. a design that does not pass its re-simulation). Default false: such a "
        "design is refused at validation, naming the folder and the failed criterion."))
    friction: Optional[FrictionSpec] = Field(None, description=(
        "With 'design': friction added to the sized array, written as array.friction. Each field given replaces "
        "the design's value at every hinge or pulley bearing; a field not given keeps the design's. Default "
        "(null): the design's friction as sized."))
    latch: Optional[LatchSpec] = Field(None, description=(
        "With 'design': the latch model of every hinge, written as array.latch, in place of the design's (a stop "
        "with its stiffness and damping, or lock: true). Default (null): the design's latch model as sized."))
    samples: Annotated[StrictInt, Field(ge=1, le=MAX_SAMPLES)] = Field(1000, description=f"Number of samples (1..{MAX_SAMPLES}).")
    seed: Annotated[StrictInt, Field(ge=0, le=2**63 - 1)] = Field(0, description="Seed of numpy's default_rng; sample i "
                                                                  "is the same for any 'samples' > i.")
    tolerances: Tolerances = Field(default_factory=Tolerances, description="Relative tolerances.")
    max_failure_probability: Optional[fraction(1.0)] = Field(
        None, description="The study fails (exit 1) when the estimated probability of any failure (slack, async, "
        "load, no latch) exceeds this (e.g. '1 %'). Default (null): reported only.")
    history_rows: HistoryRows = Field(2000, description="Rows of the nominal and worst-case history CSVs.")

    @model_validator(mode="after")
    def _array_or_design(self):
        if (self.array is None) == (self.design is None):
            raise ValueError("give exactly one of 'array' (the nominal array) and 'design' (a size study's results "
                             f"folder); got {'both' if self.array is not None else 'neither'}")
        if self.array is not None:
            for name, where in (("friction", "array.friction"), ("latch", "array.latch"),
                                ("allow_failed_design", None)):
                if name in self.model_fields_set and getattr(self, name) not in (None, False):
                    raise ValueError(f"{name}: expected it only with 'design' (it changes a size study's design); "
                                     + (f"with 'array', write it as {where}" if where else "with 'array', leave it out"))
            _settled_needs_stops(self)
            return self
        try:
            _, notes = read_design(self.design)  # a bad folder is reported at validation, naming it
        except ValueError as exc:
            msg = str(exc)
            msg = msg[len(repr(self.design)) + 2:] if msg.startswith(f"{self.design!r}: ") else msg
            raise ValueError(f"design = {self.design!r}: {msg}") from None
        if notes["design_passed"] is not True and not self.allow_failed_design:
            why = (notes["design_failures"] or ["its meta.json does not say that it passed"])[0]
            why = why if len(why) <= 160 else why[:157] + "..."
            raise ValueError(f"design = {self.design!r}: expected a design that passed its size study's criteria; "
                             f"it failed them ({why}): size it again, or set allow_failed_design: true to run this "
                             "Monte Carlo on it anyway")
        self.nominal()  # the added friction or latch on the sized array: checked here, naming the field
        _settled_needs_stops(self)
        return self

    def nominal(self):
        """(Array, notes): the nominal design, built from 'array', or read from 'design'
        with the study's friction and latch blocks applied to it."""
        if self.array is not None:
            return self.array.build()
        arr, notes = read_design(self.design)
        added = {}
        if self.friction is not None:
            arr = with_friction(arr, self.friction, given_only=True)
            added["friction"] = self.friction.model_dump(mode="json", exclude_unset=True)
        if self.latch is not None:
            arr = with_latch(arr, self.latch)
            added["latch"] = self.latch.model_dump(mode="json")
        if added:
            notes["added_to_design"] = added
        return arr, notes


#: What a sweep may run at each point.
CaseStudy = Annotated[Union[IdealCase, SimulateCase, SizeCase, MonteCarloCase], Field(discriminator="kind")]
CASE_KINDS = ("ideal", "simulate", "size", "montecarlo")


class RangeSpec(Strict):
    """Evenly spaced sweep values from ``start`` to ``stop`` (both included)."""

    start: Union[Real, StrictStr] = Field(description="First value: a plain number or a quantity with its unit.")
    stop: Union[Real, StrictStr] = Field(description="Last value, same kind and unit system as start.")
    num: Annotated[StrictInt, Field(ge=2, le=MAX_SWEEP_CASES)] = Field(description="Number of values (>= 2).")
    spacing: Literal["linear", "log"] = Field("linear", description="'linear' or 'log' (geometric).")

    def values(self) -> list:
        from ccl_opt.study.schema.units import registry

        if isinstance(self.start, str) != isinstance(self.stop, str):
            raise ValueError("start and stop both plain numbers or both quantities with units")
        if isinstance(self.start, str):
            u = registry()
            try:
                a, b = u.Quantity(self.start), u.Quantity(self.stop)
                b = b.to(a.units)
            except Exception:
                raise ValueError(f"start and stop as two quantities of one kind, got {self.start!r} and {self.stop!r}") from None
            unit, a, b = a.units, float(a.magnitude), float(b.magnitude)
        else:
            unit, a, b = None, float(self.start), float(self.stop)
        if self.spacing == "log":
            if not (a > 0 and b > 0):
                raise ValueError("start and stop > 0 with log spacing")
            vals = [a * (b / a) ** (j / (self.num - 1)) for j in range(self.num)]
        else:
            vals = [a + (b - a) * j / (self.num - 1) for j in range(self.num)]
        vals = [float(f"{v:.12g}") for v in vals]
        return [f"{v!r} {unit:~C}" for v in vals] if unit is not None else vals


def _values_tag(v: Any) -> str | None:
    if isinstance(v, (dict, RangeSpec)):
        return "<range>"
    return "<list>" if isinstance(v, list) else None


class Axis(Strict):
    """One sweep axis: a parameter path into the inner study and its values."""

    path: StrictStr = Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*(\[\d+\])*(\.[A-Za-z_][A-Za-z0-9_]*(\[\d+\])*)*$",
                            description="Dotted path into 'study', list items by index: e.g. 'array.cable.stiffness', "
                            "'array.pulley_scale', 'array.overrides[0].length', 'tolerances.mass'.")
    values: Annotated[
        Union[Annotated[list[Any], Field(min_length=1, max_length=MAX_SWEEP_CASES), Tag("<list>")],
              Annotated[RangeSpec, Tag("<range>")]],
        Discriminator(_values_tag, custom_error_type="values_form",
                      custom_error_message="a list of values or a range {start, stop, num, spacing}"),
    ] = Field(
        description="The values, written as the field takes them (e.g. ['1e4 N/m', '3e4 N/m']), or a range "
        "{start, stop, num, spacing}.")
    label: Optional[StrictStr] = Field(None, max_length=60, description="Axis label of the plots (default: the path).")

    def value_list(self) -> list:
        return self.values.values() if isinstance(self.values, RangeSpec) else list(self.values)


class SweepCase(Strict):
    """A grid over any parameters of an inner study (ideal, simulate, size or montecarlo):
    one case per point, every point validated like a study of its own."""

    kind: Literal["sweep"]
    study: CaseStudy = Field(description="The study run at every point.")
    axes: list[Axis] = Field(min_length=1, max_length=6, description="The axes (1..6).")
    mode: Literal["grid", "zip"] = Field("grid", description="'grid': every combination (the first axis varies "
                                         "slowest); 'zip': the i-th values of every axis together (equal lengths).")
    metrics: Optional[list[StrictStr]] = Field(None, max_length=12, description="summary.csv columns drawn in the sweep "
                                               "maps. Default: the kind's main results.")

    _raw_study: Any = PrivateAttr(None)

    @model_validator(mode="wrap")
    @classmethod
    def _keep_raw(cls, data, handler):
        m = handler(data)
        if isinstance(data, dict) and isinstance(data.get("study"), dict):
            m._raw_study = copy.deepcopy(data["study"])
        return m

    @model_validator(mode="after")
    def _shape(self):
        seen = set()
        for i, a in enumerate(self.axes):
            if a.path in seen:
                raise ValueError(f"axes[{i}].path = {a.path!r}: expected each path once")
            seen.add(a.path)
            if a.path in ("kind",) or a.path.split(".")[0].split("[")[0] not in type(self.study).model_fields:
                raise ValueError(f"axes[{i}].path = {a.path!r}: expected a path into the {self.study.kind!r} study, "
                                 f"starting with one of: {', '.join(k for k in type(self.study).model_fields if k != 'kind')}")
        sizes = []
        for i, a in enumerate(self.axes):
            try:
                sizes.append(len(a.value_list()))
            except ValueError as exc:
                raise ValueError(f"axes[{i}].values: expected {exc}") from None
        if self.mode == "zip" and len(set(sizes)) > 1:
            raise ValueError(f"axes: expected axes of equal length with mode 'zip', they have {sizes} values")
        total = math.prod(sizes) if self.mode == "grid" else sizes[0]
        if total > MAX_SWEEP_CASES:
            raise ValueError(f"axes: expected at most {MAX_SWEEP_CASES} cases, the grid has {total}")
        return self

    def points(self) -> list[tuple]:
        """Index tuples (one per axis) of every case, in run order."""
        sizes = [len(a.value_list()) for a in self.axes]
        if self.mode == "zip":
            return [tuple([j] * len(sizes)) for j in range(sizes[0])]
        return list(itertools.product(*[range(s) for s in sizes]))

    def base_study_dict(self) -> dict:
        """The inner study as written, over its defaults: the validated study dumped with
        units (every default present, so a path may go into a mapping the file left to
        its default), then every value the file gives put back as written."""
        dumped = self.study.model_dump(mode="json")
        if self._raw_study is None:
            return dumped
        return _overlay(dumped, copy.deepcopy(self._raw_study))


def execution_field():
    """The ``execution`` field of a many-case study."""
    return Field(default_factory=Execution, description="Where the cases run (local pool or Dask).")


class IdealStudy(StudyBase, IdealCase):
    """A study of kind 'ideal'."""


class SimulateStudy(StudyBase, SimulateCase):
    """A study of kind 'simulate'."""


class SizeStudy(StudyBase, SizeCase):
    """A study of kind 'size'."""


class MonteCarloStudy(StudyBase, MonteCarloCase):
    """A study of kind 'montecarlo'."""

    execution: Execution = execution_field()


class SweepStudy(StudyBase, SweepCase):
    """A study of kind 'sweep'."""

    execution: Execution = execution_field()


DESIGN_STUDIES = (IdealStudy, SimulateStudy, SizeStudy, MonteCarloStudy, SweepStudy)


# -- sweep expansion ---------------------------------------------------------------------------
class SweepCaseError(ValueError):
    """A sweep point that does not make a valid study.

    Attributes:
        loc: YAML path of the offending item, relative to the sweep study
            (``("axes", 0, "values", 2)`` or ``("study", "array", ...)``).
        value: the offending value.
    """

    def __init__(self, message: str, loc: tuple, value: Any = None):
        super().__init__(message)
        self.loc = loc
        self.value = value


def _overlay(base: Any, raw: Any) -> Any:
    """``raw`` over ``base``: mappings merged key by key, anything else taken from raw."""
    if isinstance(base, dict) and isinstance(raw, dict):
        out = dict(base)
        for k, v in raw.items():
            out[k] = _overlay(base.get(k), v) if k in base else v
        return out
    return raw


def path_tokens(path: str) -> list:
    """``'a.b[2].c'`` -> ``['a', 'b', 2, 'c']``: the keys and list indices of a dotted YAML path."""
    out: list = []
    for part in path.split("."):
        name, *idx = part.replace("]", "").split("[")
        out.append(name)
        out.extend(int(i) for i in idx)
    return out


def set_path(data: dict, path: str, value: Any) -> None:
    """Set ``value`` at the dotted ``path`` of ``data`` (nested dicts/lists), creating
    missing (or null) mappings on the way. Raises KeyError/IndexError with a message."""
    toks = path_tokens(path)
    cur: Any = data
    for j, t in enumerate(toks):
        last = j == len(toks) - 1
        if isinstance(t, int):
            if not isinstance(cur, list):
                raise KeyError(f"{path!r}: item [{t}] of something that is not a list")
            if not -len(cur) <= t < len(cur):
                raise IndexError(f"{path!r}: item [{t}] of a list of {len(cur)}")
            if last:
                cur[t] = value
            else:
                if cur[t] is None:
                    cur[t] = {}
                cur = cur[t]
        else:
            if not isinstance(cur, dict):
                raise KeyError(f"{path!r}: key {t!r} of something that is not a mapping")
            if last:
                cur[t] = value
            else:
                if cur.get(t) is None:
                    cur[t] = [] if isinstance(toks[j + 1], int) else {}
                cur = cur[t]


def get_path(obj: Any, path: str) -> Any:
    """The value at ``path`` of a validated model (attributes and list items)."""
    cur = obj
    for t in path_tokens(path):
        cur = cur[t] if isinstance(t, int) else getattr(cur, t)
    return cur


def expand_sweep(sweep: SweepCase) -> list[dict]:
    """The sweep's cases in run order: dicts with ``index`` (one value index per axis),
    ``values`` (as written) and ``study`` (the validated case model). Raises
    :class:`SweepCaseError` naming the axis value (or the inner study field) that fails."""
    from pydantic import TypeAdapter, ValidationError

    adapter = TypeAdapter(CaseStudy)
    base = sweep.base_study_dict()
    values = [a.value_list() for a in sweep.axes]
    cases = []
    for idx in sweep.points():
        d = copy.deepcopy(base)
        vals = [values[k][j] for k, j in enumerate(idx)]
        for k, (a, v) in enumerate(zip(sweep.axes, vals)):
            try:
                set_path(d, a.path, copy.deepcopy(v))
            except (KeyError, IndexError) as exc:
                raise SweepCaseError(f"expected a path into the inner study: {exc.args[0]}", ("axes", k, "path"), a.path) from None
        try:
            case = adapter.validate_python(d)
        except ValidationError as exc:
            err = exc.errors()[0]
            loc = tuple(x for x in err["loc"] if not (isinstance(x, str) and (x.startswith("<") or x in CASE_KINDS)))
            msg = err["msg"]
            msg = msg[len("Value error, "):] if msg.startswith("Value error, ") else msg
            for k, a in enumerate(sweep.axes):
                at = tuple(path_tokens(a.path))
                if err["type"] == "extra_forbidden" and loc == at:
                    raise SweepCaseError(f"expected a path into the {base.get('kind')!r} study: {at[-1]!r} is not a "
                                         f"field there", ("axes", k, "path"), a.path) from None
                if loc[: len(at)] == at or (loc == at[: len(loc)] and loc):
                    where = loc[len(at):]
                    extra = f" (at {'.'.join(map(str, where))})" if where else ""
                    raise SweepCaseError(f"expected: {msg[0].lower() + msg[1:]}{extra}",
                                         ("axes", k, "values", idx[k]), vals[k]) from None
            raise SweepCaseError(
                f"with {', '.join(f'{a.path} = {v!r}' for a, v in zip(sweep.axes, vals))}: expected: "
                f"{msg[0].lower() + msg[1:]}", ("study",) + loc, err.get("input")) from None
        cases.append({"index": idx, "values": vals, "study": case})
    return cases
