"""Shared test helpers."""

from __future__ import annotations

import dataclasses

from ccl_opt.study import registry


def patch_runner(monkeypatch, kind: str, runner) -> None:
    """Replace the runner of study ``kind`` for one test (undone by ``monkeypatch``)."""
    monkeypatch.setitem(registry._KINDS, kind, dataclasses.replace(registry.lookup(kind), runner=runner))


def check_trajectory_jacobian(prob, z0, tol: float):
    """The NLP trajectory's Jacobian (CasADi through ``prob.traj``'s compiled jac) against
    Richardson-extrapolated central differences (error O(h^4), h = 1e-5 max(1, |z_j|)):
    every column within ``tol`` of its largest entry. Returns the Jacobian."""
    import casadi as ca
    import numpy as np

    zs = ca.MX.sym("z", z0.size)
    Yf = ca.Function("Y", [zs], [prob.traj(zs, prob.p0, prob.ref)])
    J = np.array(ca.Function("J", [zs], [ca.jacobian(Yf(zs), zs)])(z0))

    def central(j, h):
        e = np.zeros(z0.size)
        e[j] = h
        return (np.array(Yf(z0 + e)) - np.array(Yf(z0 - e))).ravel() / (2 * h)

    for j in range(z0.size):
        h = 1e-5 * max(1.0, abs(z0[j]))
        fd = (4 * central(j, h / 2) - central(j, h)) / 3
        scale = max(np.max(np.abs(fd)), 1e-8)
        assert np.max(np.abs(J[:, j] - fd)) / scale < tol, prob.names[j]
    return J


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
