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
