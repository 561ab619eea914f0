"""Worst-case sizing (ccl_opt.sizing.worstcase): the box, the adversarial search on
constraints with a known maximum, bad input. The n = 3 worst-case design, checked by
fresh samples it never saw: tests/test_cli_studies.py (slow)."""

from types import SimpleNamespace

import numpy as np
import pytest

from ccl_opt.sizing.tolerances import Tolerances, factor_names
from ccl_opt.sizing.worstcase import _axis_extremes, adversarial_search, box

TOL = Tolerances(mass=0.03, inertia=0.05, spring=0.10, cable_stiffness=0.10, pretension=0.10, truncate_sigma=3)


def test_the_box_is_the_truncated_reach_of_every_factor():
    lo, hi = box(TOL, 4)
    names = factor_names(4)
    assert len(lo) == len(names) == 18
    j = names.index("f_T0_ccl2")
    assert lo[j] == pytest.approx(0.7) and hi[j] == pytest.approx(1.3)
    j = names.index("f_mass_body1")
    assert lo[j] == pytest.approx(0.91) and hi[j] == pytest.approx(1.09)
    lo_u, hi_u = box(Tolerances(spring=0.2, distribution="uniform"), 3)
    j = factor_names(3).index("f_spring_hinge3")
    assert (lo_u[j], hi_u[j]) == pytest.approx((0.8, 1.2))
    # a zero tolerance is a zero width: no axis extreme for it
    ax = _axis_extremes(lo_u, hi_u)
    assert ax.shape == (2 * 3, len(lo_u))


class _Known:
    """A stand-in for the simulated evaluator: two constraints with known maxima over the box."""

    def __init__(self, n, fns):
        self.sized = SimpleNamespace(n=n)
        self.fns = fns
        self.points = 0

    def __call__(self, F):
        F = np.atleast_2d(F)
        self.points += len(F)
        return np.array([[fn(f) for fn in self.fns] for f in F])


def test_the_search_finds_a_vertex_maximum_and_an_interior_one():
    n = 2  # one CCL: constraints slack (c = 0) and async (c = 1); 2 + 2 + 2 + 1 + 1 = 8 factors
    lo, hi = box(TOL, n)
    names = factor_names(n)
    iT, ik, isp = names.index("f_T0_ccl1"), names.index("f_k_ccl1"), names.index("f_spring_hinge2")
    # slack: linear, worst at low pretension and high spring (a vertex of the box)
    slack = lambda f: 0.8 + 0.5 * (1 - f[iT]) + 0.3 * (f[isp] - 1)  # noqa: E731
    # async: concave in the stiffness factor, largest at f_k = 0.85 (inside the box)
    asy = lambda f: 1.0 - 4.0 * (f[ik] - 0.85) ** 2 + 0.1 * (f[isp] - 1)  # noqa: E731
    ev = _Known(n, [slack, asy])
    out = adversarial_search(ev, lo, hi, seed=0)
    best_slack = 0.8 + 0.5 * 0.3 + 0.3 * 0.3
    assert out["worst"][0] == pytest.approx(best_slack, rel=1e-12)
    assert out["points"][0][iT] == pytest.approx(0.7) and out["points"][0][isp] == pytest.approx(1.3)
    best_async = 1.0 + 0.1 * 0.3
    assert out["worst"][1] == pytest.approx(best_async, abs=2e-3)
    assert out["points"][1][ik] == pytest.approx(0.85, abs=0.03)
    assert ev.points > 2 * 8 + 512  # the axis extremes and the samples, then the ascents


def test_worst_case_bad_input_names_the_field():
    import ccl_opt
    from ccl_opt.sizing import size_ccl

    with pytest.raises(ValueError, match="'worst_case' = 1; expected true or false"):
        size_ccl(ccl_opt.paper_array(3), 2.5, tolerances=TOL, worst_case=1)
    with pytest.raises(ValueError, match="'worst_case' and 'tolerance_prices' are both set"):
        size_ccl(ccl_opt.paper_array(3), 2.5, tolerances=TOL, worst_case=True, tolerance_prices=True)
    with pytest.raises(ValueError, match="need 'tolerances'"):
        size_ccl(ccl_opt.paper_array(3), 2.5, worst_case=True)

