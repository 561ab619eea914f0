"""The public entry point of the sizing layer, :func:`size_ccl`: the nominal sizing
(:mod:`ccl_opt.sizing.nominal`, the global search by default) and, when tolerances are
given, the tolerance-robust sizing (:mod:`ccl_opt.sizing.robust`) built on the same
problem (:mod:`ccl_opt.sizing.problem`)."""

from __future__ import annotations

from ccl_opt.array import Array
from ccl_opt.sizing import nominal, robust
from ccl_opt.sizing.design import Design
from ccl_opt.sizing.options import split_options


def size_ccl(array: Array, max_async_deg: float = 2.5, **options) -> Design:
    """Size the CCLs of ``array``: minimum total pretension such that every asynchronous
    angle stays within ``max_async_deg`` (deg) and no strand goes slack, over the whole
    flexible deployment (Eq. 21 with Eqs. 26-29, every lock impact before hinge 1 latches
    included; the paper's Eqs. 45-50 as warm start).

    ``options``: the fields of :class:`ccl_opt.sizing.options.SizingOptions` (bounds, free /
    shared / fixed variables, ``search="global"`` (default) or ``"local"``, ``workers`` ...)
    and, for a tolerance-robust design, those of :class:`ccl_opt.sizing.options.RobustOptions`
    (``tolerances`` first). The robust design is accepted only by an independent Monte
    Carlo (``Design.robustness``). An unknown option is an error naming the nearest field.

    Never raises on a failed solve: the Design carries IPOPT's status, the last iterate,
    the most violated constraints and ``failure``, what failed and what to try.
    """
    opt, ropt = split_options(max_async_deg, options)
    if ropt is None:
        return nominal.size_nominal(array, opt)
    if ropt.worst_case:
        from ccl_opt.sizing.worstcase import size_worst_case

        opt.check(array)
        ropt.check(opt.pretension)
        return size_worst_case(array, opt, ropt)
    if not ropt.tolerance_prices:
        return robust.size_robust(array, opt, ropt)
    from ccl_opt.sizing.decisions import tolerance_prices

    opt.check(array)
    ropt.check(opt.pretension)  # bad robust options refused before any solve
    nom = nominal.size_nominal(array, opt)  # one nominal sizing for the design and its re-sizes
    design = robust.size_robust(array, opt, ropt, nominal=nom)
    design.robustness.tolerance_prices = tolerance_prices(array, opt, ropt, design, nominal=nom)
    return design
