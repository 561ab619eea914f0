"""What an engineer decides with a robust design: the price of each tolerance.

:func:`tolerance_prices` re-sizes a robust design with one change at a time and reports
the total pretension each change saves:

- for each of the ``top`` tolerance items the attribution ranks first
  (:mod:`ccl_opt.sizing.attribution`), that one tolerance halved (e.g. the pretension
  tolerance 10 % -> 5 %, every other item as it was);
- the upper pulley-scale bound 25 % larger (a larger pulley envelope), when the pulleys
  are free or shared.

Every re-sized design is a full robust sizing (:func:`ccl_opt.sizing.robust.size_robust`)
with the same seeds and failure target, accepted or not by its own verification Monte
Carlo; a saving is reported with that acceptance beside it. The nominal sizing is shared
by the halved-tolerance re-sizes (a tolerance does not change the nominal problem).
"""

from __future__ import annotations

import math
from dataclasses import replace

import pandas as pd

from ccl_opt.array import Array
from ccl_opt.sizing.design import Design
from ccl_opt.sizing.options import RobustOptions, SizingOptions

#: factor of the upper pulley-scale bound in the envelope re-size
PULLEY_BOUND_FACTOR = 1.25
#: items re-sized with their tolerance halved
TOP_ITEMS = 3

COLUMNS = ["change", "item", "from", "to", "sum_T0_N", "saved_N", "saved_pct", "accepted", "p_any_upper95",
           "success", "wall_s"]


def _row(change: str, item: str, old, new, base: float, d: Design, wall: float) -> dict:
    s = float(d.table.T0_N.sum())
    rb = d.robustness
    return {"change": change, "item": item, "from": old, "to": new, "sum_T0_N": s, "saved_N": base - s,
            "saved_pct": 100.0 * (base - s) / base if base else math.nan,
            "accepted": bool(rb.accepted) if rb is not None else False,
            "p_any_upper95": float(rb.P_any["upper95"]) if rb is not None else math.nan,
            "success": bool(d.success), "wall_s": wall}


def tolerance_prices(array: Array, opt: SizingOptions, ropt: RobustOptions, design: Design,
                     nominal: Design | None = None, top: int = TOP_ITEMS) -> pd.DataFrame:
    """One row per change (see the module docstring): ``change``, the ``item`` changed,
    its value ``from``/``to``, the re-sized ``sum_T0_N``, ``saved_N``/``saved_pct`` against
    ``design``, and whether the re-sized design is accepted. ``design`` is the robust design
    of (array, opt, ropt); ``nominal`` its nominal sizing (sized here when not given, once
    for the halved-tolerance re-sizes: a tolerance does not change it). The items
    halved: ``ropt.tolerance_prices`` when it lists them, else the ``top`` items of the
    attribution."""
    import time

    from ccl_opt.sizing.nominal import size_nominal
    from ccl_opt.sizing.robust import size_robust

    rb = design.robustness
    if rb is None or rb.attribution_items is None:
        raise ValueError("tolerance_prices: the design has no attribution (expected a robust design whose "
                         "verification Monte Carlo has at least 1,000 samples)")
    base = float(design.table.T0_N.sum())
    tol = ropt.tolerances
    sub = replace(ropt, tolerance_prices=False)
    rows = []
    if nominal is None:
        nominal = size_nominal(array, opt)
    chosen = (list(ropt.tolerance_prices) if isinstance(ropt.tolerance_prices, (list, tuple))
              else list(rb.attribution_items["item"].head(top)))
    for item in chosen:
        old = getattr(tol, item)
        if old == 0:
            raise ValueError(f"tolerance_prices: tolerances.{item} = 0; expected a tolerance > 0 to halve")
        t0 = time.perf_counter()
        d = size_robust(array, opt, replace(sub, tolerances=replace(tol, **{item: old / 2})), nominal=nominal)
        rows.append(_row(f"{item} tolerance halved", item, f"{100 * old:g} %", f"{100 * old / 2:g} %", base, d,
                         time.perf_counter() - t0))
    if opt.pulley != "fixed":
        lo, hi = opt.pulley_scale_bounds
        t0 = time.perf_counter()
        d = size_robust(array, replace(opt, pulley_scale_bounds=(lo, hi * PULLEY_BOUND_FACTOR)), sub)
        rows.append(_row(f"pulley-scale bound x {PULLEY_BOUND_FACTOR:g}", "pulley_scale_bounds", f"{hi:g}",
                         f"{hi * PULLEY_BOUND_FACTOR:g}", base, d, time.perf_counter() - t0))
    return pd.DataFrame(rows, columns=COLUMNS)
