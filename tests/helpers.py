"""Shared test helpers."""

from __future__ import annotations

import dataclasses

from ccl_opt.study import registry


def patch_runner(monkeypatch, kind: str, runner) -> None:
    """Replace the runner of study ``kind`` for one test (undone by ``monkeypatch``)."""
    monkeypatch.setitem(registry._KINDS, kind, dataclasses.replace(registry.lookup(kind), runner=runner))


#: step of the central differences in the sizing problem's scaled variables (O(1) by
#: construction: log10 k/k_ref, T0/T_ref, pulley scale, tau/T_f,ref), times max(1, |w_j|).
#: Richardson's combination of the steps h and h/2 cancels the h^2 term, leaving O(h^4)
#: ~ 1e-16 of truncation; the round-off of rows evaluated through 10^2-10^3 RK4 steps is
#: ~ 1e-13 / h ~ 1e-9. Measured on the paper's n = 3 problem (worst column, relative to
#: its largest entry): 4e-6 at h = 1e-3 (truncation), 5e-9 at 1e-4, 4e-8 at 1e-5 and
#: 2e-7 at 1e-6 (round-off).
FD_STEP = 1e-4


def sizing_problem(array, dk: float = 0.0, margin: float = 0.0, **options):
    """(problem, w): the nominal sizing problem of ``array`` with ``options`` at the paper's
    warm start, every free log10 k shifted by ``dk``, its event plan and phase durations from
    its own motion (:func:`ccl_opt.sizing.local.plan_scenario`)."""
    import numpy as np

    from ccl_opt.sizing import local
    from ccl_opt.sizing.options import SizingOptions
    from ccl_opt.sizing.problem import SizingProblem, nominal_scenario
    from ccl_opt.sizing.start import references, start_design, z_of_design

    opt = SizingOptions(**options)
    refs, ws = references(array, opt)
    prob = SizingProblem(array, opt, refs, [nominal_scenario(array)], margin=margin)
    k, T0, s = start_design(array, opt, ws)
    z = z_of_design(prob.index, prob.names, prob.lbz, prob.ubz, prob.ref, array, opt, k, T0, s)
    for j in {j for j in prob.index["k"] if j is not None}:
        z[j] = max(prob.lbz[j], z[j] + dk)
    return prob, local.plan_scenario(prob, np.r_[z, 1.0], 0)


def check_rows_jacobian(prob, w, lay, tol: float, step: float = FD_STEP):
    """``prob.rows(w, lay, jac=True)``'s Jacobian against Richardson-extrapolated central
    differences of ``rows(..., jac=False)`` (step ``step`` max(1, |w_j|)): every column
    within ``tol`` of its largest entry. The rows of the Jacobian call (a rollout with
    sensitivities) equal those of the plain call (a rollout without) bit for bit. Returns (g, J)."""
    import numpy as np

    prob.set_scenarios(list(prob.scenarios))  # no cached rollout: each call below rolls out its own
    g0, none = prob.rows(w, lay, jac=False)
    g, J = prob.rows(w, lay, jac=True)  # the rollout with sensitivities
    assert none is None and np.array_equal(g, g0)
    assert J.shape == (lay["ng"], prob.nw) and np.all(np.isfinite(J))

    def central(j, h):
        e = np.zeros(prob.nw)
        e[j] = h
        return (prob.rows(w + e, lay, jac=False)[0] - prob.rows(w - e, lay, jac=False)[0]) / (2 * h)

    for j in range(prob.nw):
        h = step * max(1.0, abs(w[j]))
        fd = (4 * central(j, h / 2) - central(j, h)) / 3
        scale = max(np.max(np.abs(fd)), 1e-8)
        err = np.max(np.abs(J[:, j] - fd)) / scale
        assert err < tol, (j, prob.names[j] if j < prob.nz else f"tau {j - prob.nz}", err)
    return g, J


def assert_same_data(a, b, path: str = "$") -> None:
    """``a`` and ``b`` are the same data: the same types at every level, floats (numpy
    scalars and arrays too) bit for bit, DataFrames with the same columns, index, dtypes
    and values, dataclasses (Array, TaskFailure) equal field by field."""
    import struct

    import numpy as np
    import pandas as pd

    assert type(a) is type(b), f"{path}: {type(a).__name__} != {type(b).__name__}"
    if isinstance(a, float):
        assert struct.pack("<d", a) == struct.pack("<d", b), f"{path}: {a!r} != {b!r}"
    elif isinstance(a, (np.generic, np.ndarray)):
        assert a.dtype == b.dtype and np.shape(a) == np.shape(b) and a.tobytes() == b.tobytes(), f"{path}: {a!r} != {b!r}"
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), f"{path}: {len(a)} != {len(b)} items"
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same_data(x, y, f"{path}[{i}]")
    elif isinstance(a, dict):
        assert list(a) == list(b), f"{path}: keys {list(a)} != {list(b)}"
        for k in a:
            assert_same_data(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, pd.DataFrame):
        pd.testing.assert_frame_equal(a, b, check_exact=True, check_dtype=True, check_index_type=True,
                                      check_column_type=True)
        assert_same_data(list(a.columns), list(b.columns), f"{path}.columns")
        for c in a.columns:
            x, y = a[c].to_numpy(), b[c].to_numpy()
            if x.dtype.kind in "biufc":
                assert_same_data(x, y, f"{path}[{c!r}]")
            else:
                assert_same_data(list(x), list(y), f"{path}[{c!r}]")
    elif dataclasses.is_dataclass(a):
        for f in dataclasses.fields(a):
            assert_same_data(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}")
    else:
        assert a == b, f"{path}: {a!r} != {b!r}"
