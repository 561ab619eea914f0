"""The public entry point of the sizing layer, :func:`size_ccl`: the nominal NLP
(:mod:`ccl_opt.sizing.nlp`), optionally with the multi-start global search
(:mod:`ccl_opt.sizing.search`), and, when tolerances are given, the tolerance-robust
sizing (:mod:`ccl_opt.sizing.robust`) built on it.
"""

from __future__ import annotations

from functools import partial

from ccl_opt.array import Array
from ccl_opt.sizing import nlp, robust, search


def size_ccl(array: Array, max_async_deg: float = 2.5, **options) -> nlp.Design:
    """Size the CCLs of ``array``: minimum total pretension such that every asynchronous
    angle stays within ``max_async_deg`` (deg) and no strand goes slack, over the whole
    flexible deployment (Eq. 21 with Eqs. 26-29, the paper's Eqs. 45-50 as warm start).

    ``options``: the fields of :class:`ccl_opt.sizing.nlp.SizingOptions` (bounds, free /
    shared / fixed variables, ``multistart=K`` for the global search ...) and, for a
    tolerance-robust design, those of :data:`ccl_opt.sizing.robust.ROBUST_KEYS`:
    ``tolerances`` (a :class:`ccl_opt.sizing.tolerances.Tolerances`), ``pretension_loss``,
    ``max_failure_probability`` (default 0.27 %), the verification and scenario seeds and
    sample counts, ``workers`` (processes for its Monte Carlos and threads for its
    scenario rollouts; default 1). The robust design is accepted only by an independent
    Monte Carlo (``Design.robustness``).

    Never raises on a failed solve: the Design carries IPOPT's status, the last iterate
    and the most violated constraints.
    """
    robust_kw = {k: options.pop(k) for k in robust.ROBUST_KEYS if k in options}
    first = partial(search.multistart_hook, options) if options.get("multistart", 0) > 0 else None
    nominal = partial(nlp.size_nominal, first_solve=first)
    if robust_kw.get("tolerances") is not None:
        return robust.size_robust(array, max_async_deg, options, robust_kw, nominal_fn=nominal)
    extra = sorted(k for k in robust_kw if k != "tolerances")
    if extra:
        raise ValueError(f"size_ccl: field(s) {extra} need 'tolerances' (a Tolerances); "
                         "got tolerances = None (a nominal sizing)")
    return nominal(array, max_async_deg, **options)
