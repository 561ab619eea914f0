"""What a sizing returns: :class:`Design` (every sizing) and :class:`Robustness` (a
tolerance-robust one). A solve never raises on non-convergence: the Design carries IPOPT's
status, the last iterate and the most violated constraints by name."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields

import numpy as np
import pandas as pd

from ccl_opt.array import Array


@dataclass
class Robustness:
    """The acceptance of a robust design by its independent verification Monte Carlo and
    the bookkeeping of its stages (:mod:`ccl_opt.sizing.robust`).

    Probabilities (``P_any``, ``P_slack``, ``P_async``, ``P_no_latch``, ``P_load``) are
    dicts with the estimate ``p``, the failures ``k``, the two-sided 95 % Clopper-Pearson
    interval ``lo``/``hi`` and the one-sided 95 % upper bound ``upper95``."""

    P_any: dict
    P_slack: dict
    P_async: dict
    P_no_latch: dict
    samples: int
    seed: int
    accepted: bool
    max_failure_probability: float
    pretension_loss: float
    tolerances: object
    scenario_seed: int
    scenario_samples: int
    search_margin: float
    search_target: float
    n_scenarios: int
    rounds: int
    allowed_failures: int
    round_history: pd.DataFrame
    failing_by_ccl: pd.DataFrame
    most_frequent_failure: str | None
    scenarios: pd.DataFrame | None
    verification_mc: pd.DataFrame
    timing: dict
    ipopt_status: str
    nominal_sum_T0_N: float
    nominal_array: Array
    pretension_stage: dict | None = None
    P_load: dict | None = None
    #: the robust global search: one row per nominal optimum the robust problem started from
    starts: pd.DataFrame | None = None
    #: the robust global search's ranking of the nominal optima (estimated sum T0 and the
    #: share of samples failing otherwise, by a small Monte Carlo each)
    candidates: pd.DataFrame | None = None
    #: which tolerance the verification Monte Carlo's near-failures come from, one row per
    #: factor (:func:`ccl_opt.sizing.attribution.attribute`: lift of the 1 % tail in each
    #: factor's worst decile) and one per tolerance item (:func:`~ccl_opt.sizing.attribution.items`)
    attribution: pd.DataFrame | None = None
    attribution_items: pd.DataFrame | None = None
    #: sum T0 saved by re-sizing with one tolerance halved or a larger pulley envelope
    #: (:func:`ccl_opt.sizing.decisions.tolerance_prices`; with ``tolerance_prices=True``)
    tolerance_prices: pd.DataFrame | None = None

    def __getitem__(self, key: str):
        """Read a field by name (``design.robustness["P_any"]``)."""
        if key not in {f.name for f in fields(self)}:
            raise KeyError(key)
        return getattr(self, key)

    def get(self, key: str, default=None):
        return getattr(self, key, default)

    def keys(self):
        return [f.name for f in fields(self)]

    def summary(self) -> dict:
        """The scalar facts (for reports and meta.json)."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, (int, float, str, bool, np.integer, np.floating)) or v is None:
                out[f.name] = v
            elif isinstance(v, dict) and all(isinstance(x, (int, float, np.integer, np.floating)) for x in v.values()):
                out[f.name] = {k: float(x) for k, x in v.items()}
        return out


@dataclass
class Design:
    """Result of :func:`ccl_opt.sizing.size_ccl`. Never raised on a failed solve: read ``status``.

    Attributes:
        table: per CCL ``ccl``, ``k_N_per_m``, ``T0_N``, ``radius_a_m``, ``radius_b_m``,
            ``pulley_scale``, ``max_abs_dF_N``, ``max_abs_async_deg``, ``binding``.
        status: IPOPT's return status (``Solve_Succeeded`` ...); ``success`` is True only
            for a solved problem whose re-simulation meets every constraint (and, robust,
            whose verification Monte Carlo accepts it).
        verification: per CCL and constraint, the value in the re-simulation, its limit and
            the margin (limit - value); ``ok`` per row.
        history: the design's deployment (re-simulation) as a DataFrame.
        active: the active (or, on failure, the most violated) constraints by name.
        stats: iterations, wall times, refinements, grid, search.
        array: the sized array (the last iterate on failure).
        warm_start: the paper's design (Eqs. 45, 50), the start of a local solve.
        multipliers: IPOPT's multipliers of the last solve.
        robustness: the robust design's acceptance (None: a nominal sizing).
        local_optima: the distinct local optima of the global search, best first (None: a
            single local solve).
        failure: on a failed design, what failed, where and what to try (None otherwise).
        worst_case: a worst-case design's evidence (:class:`ccl_opt.sizing.worstcase.WorstCase`:
            its rounds, the adversarial search's best violation, the independent check);
            None otherwise.
    """

    table: pd.DataFrame
    status: str
    success: bool
    verification: pd.DataFrame
    history: pd.DataFrame | None
    active: pd.DataFrame
    stats: dict
    array: Array
    warm_start: pd.DataFrame
    multipliers: dict
    robustness: Robustness | None = None
    local_optima: pd.DataFrame | None = None
    failure: str | None = None
    worst_case: object | None = None

    @property
    def sum_T0_N(self) -> float:
        return float(self.table.T0_N.sum())

    def to_dict(self) -> dict:
        """The scalar part (no DataFrames), for a quick look."""
        return {"status": self.status, "success": self.success, "sum_T0_N": self.sum_T0_N, "failure": self.failure,
                "table": self.table.to_dict("records")}


def robustness_from_dict(d: dict) -> Robustness:
    """A Robustness from its fields' dict (the inverse of ``dataclasses.asdict``)."""
    names = {f.name for f in fields(Robustness)}
    return Robustness(**{k: v for k, v in d.items() if k in names})


__all__ = ["Design", "Robustness", "robustness_from_dict", "asdict"]
