"""Which tolerance a robust design's failures come from: the attribution of a Monte Carlo
of one design to its tolerance items (mass, inertia, spring, cable stiffness, pretension).

Method (:func:`attribute`), on the samples of one Monte Carlo (factors and ``score``, see
:func:`ccl_opt.sizing.tolerances.monte_carlo_result`):

- The **tail** is the set of samples nearest to failing: the ``TAIL_SHARE`` (1 %) of the
  samples with the largest score (the largest of max|dF_i| / installed T0_i and
  max|async_i| / limit; a score above 1 is a failure). A robust design fails in a few
  samples of thousands, too few to rank factors; its near-failures are many and fail the
  same way (the score is continuous).
- For every factor (one per body, hinge or CCL), its **worst side** is the direction its
  Spearman rank correlation with the score points to (low or high), and its **worst
  decile** the tenth of the samples furthest to that side.
- Its **lift** is P(tail | factor in its worst decile) / P(tail). A factor that does not
  matter has lift 1; one that alone decides the tail has lift 10 (every tail sample in
  its worst decile). The same ratio with the failures themselves (``lift_failures``) is
  reported beside it when any sample fails.
- An **item**'s index is the largest lift of its factors, with that factor named.

The lift is a conditional-probability ratio, not a variance share: it reads directly as
"among units whose pretension came out in the lowest tenth, near-failures are x times as
frequent". It needs no model of the score and holds for any distribution of the factors.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ccl_opt.sizing.tolerances import FIELDS, Tolerances, factor_names

#: share of the samples, of largest score, that make the tail
TAIL_SHARE = 0.01
#: the worst side's share of the samples
DECILE = 0.1
#: the fewest samples an attribution is made from (a tail and a decile must share samples)
MIN_SAMPLES = int(round(1 / (TAIL_SHARE * DECILE)))

#: factor name prefix -> tolerance item (a field of Tolerances)
_ITEM_OF = {"f_mass_": "mass", "f_inertia_": "inertia", "f_spring_": "spring", "f_k_": "cable_stiffness",
            "f_T0_": "pretension"}


def item_of(factor: str) -> str:
    """The tolerance item (a field of :class:`Tolerances`) of a Monte Carlo factor name."""
    for prefix, item in _ITEM_OF.items():
        if factor.startswith(prefix):
            return item
    raise ValueError(f"attribution: factor {factor!r} is not a Monte Carlo factor (expected f_mass_, f_inertia_, "
                     "f_spring_, f_k_ or f_T0_ ...)")


def _ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 0..n-1 of x (ties by order: stable)."""
    r = np.empty(len(x))
    r[np.argsort(x, kind="stable")] = np.arange(len(x))
    return r


def attribute(samples: pd.DataFrame, tol: Tolerances, n_bodies: int) -> pd.DataFrame:
    """One row per factor with a non-zero tolerance: item, factor, tolerance_pct,
    rank correlation with the score (``spearman_rho``), worst side, the tail's probability
    overall and in the worst decile, ``lift`` and ``lift_failures`` (NaN without a
    failure); sorted by lift, largest first. See the module docstring."""
    names = factor_names(n_bodies)
    tv = dict(zip(names, tol.vector(n_bodies)))
    miss = [c for c in names + ["score", "any_failure"] if c not in samples.columns]
    if miss:
        raise ValueError(f"attribution: the Monte Carlo samples lack the columns {miss}")
    n = len(samples)
    if n < MIN_SAMPLES:
        raise ValueError(f"attribution: {n} samples; expected at least {MIN_SAMPLES} (a tail of "
                         f"{TAIL_SHARE:.0%} and a decile of {DECILE:.0%} must share samples)")
    score = samples["score"].to_numpy(dtype=float)
    score = np.where(np.isfinite(score), score, np.finfo(float).max)
    n_tail = max(1, int(round(TAIL_SHARE * n)))
    tail = np.zeros(n, dtype=bool)
    tail[np.argsort(-score, kind="stable")[:n_tail]] = True
    fail = samples["any_failure"].to_numpy(dtype=bool)
    rs = _ranks(score)
    n_dec = max(1, int(round(DECILE * n)))
    rows = []
    for f in names:
        if tv[f] == 0:
            continue
        x = samples[f].to_numpy(dtype=float)
        rx = _ranks(x)
        rho = float(np.corrcoef(rx, rs)[0, 1]) if np.std(rx) > 0 and np.std(rs) > 0 else 0.0
        order = np.argsort(x, kind="stable")
        worst = order[:n_dec] if rho < 0 else order[-n_dec:]  # the side the score rises to
        inside = np.zeros(n, dtype=bool)
        inside[worst] = True
        p_tail = tail.mean()
        p_tail_w = tail[inside].mean()
        lf = (fail[inside].mean() / fail.mean()) if fail.any() else float("nan")
        rows.append({"item": item_of(f), "factor": f, "tolerance_pct": 100.0 * tv[f], "spearman_rho": rho,
                     "worst_side": "low" if rho < 0 else "high", "p_tail": float(p_tail),
                     "p_tail_worst_decile": float(p_tail_w), "lift": float(p_tail_w / p_tail),
                     "failures": int(fail.sum()), "failures_worst_decile": int(fail[inside].sum()),
                     "lift_failures": float(lf)})
    out = pd.DataFrame(rows, columns=["item", "factor", "tolerance_pct", "spearman_rho", "worst_side", "p_tail",
                                      "p_tail_worst_decile", "lift", "failures", "failures_worst_decile",
                                      "lift_failures"])
    return out.sort_values(["lift", "factor"], ascending=[False, True], kind="stable").reset_index(drop=True)


def items(factors: pd.DataFrame) -> pd.DataFrame:
    """One row per tolerance item of :func:`attribute`'s table: its largest lift and that
    factor, sorted by lift, largest first."""
    if factors.empty:
        return pd.DataFrame(columns=["item", "tolerance_pct", "lift", "top_factor", "lift_failures"])
    top = factors.sort_values(["lift", "factor"], ascending=[False, True], kind="stable").groupby("item", sort=False).head(1)
    out = top.rename(columns={"factor": "top_factor"})[["item", "tolerance_pct", "lift", "top_factor", "lift_failures"]]
    order = {k: i for i, k in enumerate(FIELDS)}
    out = out.assign(_o=out["item"].map(order)).sort_values(["lift", "_o"], ascending=[False, True], kind="stable")
    return out.drop(columns="_o").reset_index(drop=True)
