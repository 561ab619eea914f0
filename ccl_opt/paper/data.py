"""The seed paper's published numbers, as data (the paper: ``docs/domain.md``).

* :func:`table3` — Table 3, "Characteristics of the synchronous torque": for each
  number of bodies n (the paper's "number of panels (including yoke)") and each CCL, the
  maximum of the ideal synchronous torque tau_ii (Eq. 49, signed, N*m) and the yoke angle
  theta_1 where it occurs (deg).
* :func:`table4` — Table 4, "The maximum synchronous torque with the asynchronous
  angle": the maximum torque of CCL-1 (N*m, printed without sign) of the flexible model
  whose cable stiffness is set by Eq. 50 for a given asynchronous angle; the 0.0 deg row
  is the ideal value of Eq. 49.
* :func:`table5` — Table 5, the relative error (%) of Table 4's rows against its 0.0
  deg row.

Erratum (``docs/domain.md``): the first column of Tables 4 and 5 reads 0.0, 0.5, 2.0, 1.5, 2.0,
2.5, 3.0 (Table 5 without the 0.0 row). The first "2.0" is evidently 1.0: the column is
otherwise an ascending 0.5-deg ladder, and the rows' values fall monotonically. Both
tables carry the corrected angle in ``async_deg`` and the printed one in
``async_deg_as_printed``.

Other observations, recorded and not corrected: Table 4's 0.0-deg row gives 11.600 N*m
for n = 5, where Table 3 gives -11.66 N*m; the others agree with Table 3 to its rounding
(2.461/-2.46, 3.128/-3.13, 17.050/-17.05).

All functions return fresh DataFrames (callers may modify them). Nothing here is used
to tune the model: these numbers are only ever reported next to computed ones.
"""

from __future__ import annotations

import pandas as pd

#: Table 3 as printed: (n, ccl, tau_ii max in N*m, theta_1 at the maximum in deg).
TABLE3_ROWS: tuple[tuple[int, int, float, float], ...] = (
    (2, 1, 0.83, 12.0),
    (3, 1, -2.46, 8.4),
    (3, 2, -1.50, 8.1),
    (4, 1, -3.13, 6.6),
    (4, 2, -1.40, 6.9),
    (4, 3, 1.40, 6.6),
    (5, 1, -11.66, 5.6),
    (5, 2, -4.92, 5.9),
    (5, 3, -0.84, 5.5),
    (5, 4, -2.94, 5.7),
    (6, 1, -17.05, 5.0),
    (6, 2, -6.53, 5.1),
    (6, 3, -0.97, 4.6),
    (6, 4, -3.23, 5.1),
    (6, 5, 2.43, 5.0),
)

#: Numbers of bodies n that Table 3 covers.
TABLE3_N: tuple[int, ...] = tuple(sorted({r[0] for r in TABLE3_ROWS}))

#: Tables 4-5 first column: (as printed, corrected). Only the third entry differs.
ASYNC_DEG_ROWS: tuple[tuple[float, float], ...] = (
    (0.0, 0.0),
    (0.5, 0.5),
    (2.0, 1.0),  # erratum: printed 2.0, evidently 1.0
    (1.5, 1.5),
    (2.0, 2.0),
    (2.5, 2.5),
    (3.0, 3.0),
)

#: Table 4 columns: number of bodies n.
TABLE4_N: tuple[int, ...] = (3, 4, 5, 6)

#: Table 4 values (N*m, |tau_11| max), one row per ASYNC_DEG_ROWS entry, columns TABLE4_N.
TABLE4_VALUES: tuple[tuple[float, ...], ...] = (
    (2.461, 3.128, 11.600, 17.050),
    (2.449, 3.113, 11.562, 17.010),
    (2.434, 3.097, 11.526, 16.962),
    (2.418, 3.078, 11.484, 16.905),
    (2.399, 3.057, 11.413, 16.812),
    (2.350, 3.003, 11.227, 16.600),
    (2.224, 2.853, 10.840, 16.100),
)

#: Table 5 values (%), one row per ASYNC_DEG_ROWS entry except the 0.0 row.
TABLE5_VALUES: tuple[tuple[float, ...], ...] = (
    (0.5, 0.5, 0.3, 0.2),
    (1.1, 1.0, 0.6, 0.5),
    (1.7, 1.6, 1.0, 0.9),
    (2.5, 2.3, 1.6, 1.4),
    (4.5, 4.0, 3.2, 2.6),
    (9.6, 8.8, 6.6, 5.6),
)


def table3() -> pd.DataFrame:
    """Table 3: columns ``n``, ``ccl``, ``tau_paper_Nm`` (signed), ``theta1_paper_deg``."""
    return pd.DataFrame(TABLE3_ROWS, columns=["n", "ccl", "tau_paper_Nm", "theta1_paper_deg"])





def table4() -> pd.DataFrame:
    """Table 4 in long form: ``async_deg`` (corrected), ``async_deg_as_printed``, ``n``,
    ``tau_ccl1_max_abs_Nm`` (the paper prints magnitudes)."""
    rows = []
    for (printed, corrected), vals in zip(ASYNC_DEG_ROWS, TABLE4_VALUES):
        for n, v in zip(TABLE4_N, vals):
            rows.append((corrected, printed, n, v))
    return pd.DataFrame(rows, columns=["async_deg", "async_deg_as_printed", "n", "tau_ccl1_max_abs_Nm"])


def table5() -> pd.DataFrame:
    """Table 5 in long form: ``async_deg`` (corrected), ``async_deg_as_printed``, ``n``,
    ``rel_error_pct`` (Table 4's row against its 0.0-deg row)."""
    rows = []
    for (printed, corrected), vals in zip(ASYNC_DEG_ROWS[1:], TABLE5_VALUES):
        for n, v in zip(TABLE4_N, vals):
            rows.append((corrected, printed, n, v))
    return pd.DataFrame(rows, columns=["async_deg", "async_deg_as_printed", "n", "rel_error_pct"])
