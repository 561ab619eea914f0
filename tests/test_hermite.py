"""The cubic Hermite helpers (ccl_opt.simulation.hermite): every step is searched for a
peak, the all-rows pass equals the row-by-row search bit for bit, and the elementwise
crossing equals the scalar one."""

import numpy as np
import pytest

from ccl_opt.simulation.hermite import (PEAKS_ROWWISE_NODES, hermite_crossing, hermite_crossing_vec, hermite_peak,
                                        hermite_peaks, hermite_step_max)


def test_hermite_peak_searches_every_step():
    # two bumps: the one centred on a node is lower than the one between two nodes
    t = np.linspace(0.0, 10.0, 101)
    def y(tt):
        return np.exp(-((tt - 3.0) / 0.25) ** 2) + 1.02 * np.exp(-((tt - 7.05) / 0.25) ** 2)
    def dy(tt):
        return (-2 * (tt - 3.0) / 0.25**2 * np.exp(-((tt - 3.0) / 0.25) ** 2)
                - 1.02 * 2 * (tt - 7.05) / 0.25**2 * np.exp(-((tt - 7.05) / 0.25) ** 2))
    yy = y(t)
    assert np.argmax(np.abs(yy)) == 30  # the largest node is on the lower bump
    v, tp, _ = hermite_peak(t, yy, dy(t))
    assert abs(v - 1.02) < 2e-3 and abs(tp - 7.05) < 5e-3
    v_local = hermite_peak(t, yy, dy(t), k=30)[0]
    assert v_local < 1.001  # the local rule stays on the lower bump
    # vector form: the interior extremum of a cubic with known values and slopes
    val, s = hermite_step_max(1.0, 0.0, 0.0, 1.0, -1.0)  # p(s) = s - s^2, peak 1/4 at s = 1/2
    assert abs(float(val) - 0.25) < 1e-15 and abs(float(s) - 0.5) < 1e-15


@pytest.mark.parametrize("N", [2, 3, 40, 1500, PEAKS_ROWWISE_NODES + 1])
def test_hermite_peaks_is_hermite_peak_row_by_row(N):
    """simulate's peaks of all rows in one pass: bit for bit the per-row search (steps of
    zero length, plateaus, many candidate steps and few)."""
    rng = np.random.default_rng(N)
    for trial in range(20):
        t = np.sort(np.cumsum(rng.uniform(0.0, 1.0, N)))
        if trial % 3 == 0 and N > 2:
            t[N // 2] = t[N // 2 - 1]  # a node pair at one time, as at a located transition
        Y = np.cumsum(rng.standard_normal((5, N)), axis=1)
        dY = 3.0 * rng.standard_normal((5, N))
        if trial % 4 == 0:  # smooth rows: few candidate steps around the top nodes
            s = np.linspace(0.0, 20.0, N)
            Y, dY = np.outer(rng.uniform(0.5, 2.0, 5), np.sin(s)), np.outer(rng.uniform(0.5, 2.0, 5), np.cos(s))
        if trial % 5 == 0:
            Y[1], dY[1] = 0.0, 0.0  # a row that never moves (the latch force of a free hinge)
        assert hermite_peaks(t, Y, dY) == [hermite_peak(t, y, dy) for y, dy in zip(Y, dY)]


def test_the_elementwise_crossing_is_the_scalar_crossing():
    rng = np.random.default_rng(5)
    h = rng.uniform(0.01, 1.0, 200)
    y0, y1 = rng.uniform(0.1, 2.0, 200), -rng.uniform(0.1, 2.0, 200)
    d0, d1 = rng.uniform(-3, 0, 200), rng.uniform(-3, 0, 200)
    vec = hermite_crossing_vec(h, y0, y1, d0, d1)
    ref = np.array([hermite_crossing(0.0, hh, a, b, c, d) for hh, a, b, c, d in zip(h, y0, y1, d0, d1)])
    assert np.all(np.abs(vec - ref) <= 4e-16 * h)
    assert hermite_crossing_vec(0.5, 1.0, 0.0, -1.0, -1.0) == 0.5  # y1 = 0: the step's end
