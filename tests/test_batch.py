"""The batch Monte Carlo engine (ccl_opt.batch): the same quantities as simulate at the
same accuracy guarantee, hand-backs for what it does not model, and the Monte Carlo
rows it feeds (tolerances.monte_carlo, engine='batch')."""

import numpy as np
import pytest

import ccl_opt
from ccl_opt.batch import deploy_batch
from ccl_opt.integrator import PEAKS_ROWWISE_NODES, hermite_peak, hermite_peaks, hermite_step_max
from ccl_opt.simulation import simulate
from ccl_opt.sizing.tolerances import Tolerances, monte_carlo, perturb, sample_factors

from tests.test_default_simulate import damped_unequal
from tests.test_simulation import unequal_array

TOL = Tolerances(mass=0.03, inertia=0.05, spring=0.10, cable_stiffness=0.10, pretension=0.10)


def _ref(arr):
    r = simulate(arr, cable_law="linear", rtol=1e-8).row()
    m = arr.n - 1
    return (r["t_deploy_s"], np.array([r[f"max_abs_dF_ccl{i + 1}_N"] for i in range(m)]),
            np.array([r[f"max_abs_async_ccl{i + 1}_deg"] for i in range(m)]))


@pytest.mark.parametrize("n,count", [(3, 6), (6, 3)])
def test_batch_within_rtol_of_a_converged_reference(n, count):
    arrs = [perturb(ccl_opt.paper_array(n), f) for f in sample_factors(TOL, n, count, 3).to_dict("records")]
    arrs.append(ccl_opt.paper_array(n))
    res = deploy_batch(arrs)
    assert not res.exact_needed.any() and res.latched.all()
    assert np.all(res.est_rel_error <= 1e-4)
    for j, arr in enumerate(arrs):
        t, dF, asy = _ref(arr)
        err = max(abs(res.t_deploy_s[j] / t - 1), np.max(np.abs(res.max_abs_dF_N[j] / dF - 1)),
                  np.max(np.abs(res.max_abs_async_deg[j] / asy - 1)))
        assert err <= 1e-4, (j, err)


def test_batch_on_damped_and_unequal_arrays_and_the_two_peak_sample():
    from tests.test_default_simulate import two_peak_sample

    arrs = [unequal_array(), damped_unequal()]
    for arrset in ([arrs[0]], [arrs[1]], [two_peak_sample()]):
        res = deploy_batch(arrset)
        t, dF, asy = _ref(arrset[0])
        assert not res.exact_needed[0]
        err = max(abs(res.t_deploy_s[0] / t - 1), np.max(np.abs(res.max_abs_dF_N[0] / dF - 1)),
                  np.max(np.abs(res.max_abs_async_deg[0] / asy - 1)))
        assert err <= 1e-4, err


def contact_array():
    """Hinge 2 stowed at -30 deg with a latch stop, a stiff hinge-2 spring and soft
    cables: panel 1 reaches its stop long before the yoke latches."""
    import math
    from dataclasses import replace

    base = ccl_opt.paper_array(3, cable_stiffness_N_per_m=5.0)
    h, c = list(base.hinges), list(base.ccls)
    h[1] = replace(h[1], stowed_angle_rad=-math.radians(30), latch_stiffness_Nm_per_rad=1e4,
                   stiffness_Nm_per_rad=h[1].stiffness_Nm_per_rad * 5)
    h[2] = replace(h[2], stowed_angle_rad=math.radians(60))
    c[0] = replace(c[0], radius_a_m=c[0].radius_b_m / 3)
    c[1] = replace(c[1], radius_a_m=c[1].radius_b_m * 2)
    return replace(base, hinges=tuple(h), ccls=tuple(c))


def test_a_contact_before_the_latch_is_handed_back():
    arr = contact_array()
    d = simulate(arr, cable_law="linear")
    assert d.row()["n_transitions"] > 0  # simulate meets the stop before the latch of hinge 1
    res = deploy_batch([arr, ccl_opt.paper_array(3)])
    assert res.exact_needed[0] and "latch stop" in res.reason[0] and not res.latched[0]
    assert not res.exact_needed[1] and res.latched[1]
    # the Monte Carlo runs it through simulate
    from ccl_opt.sizing.tolerances import evaluate_batch, factor_names

    rows = evaluate_batch((arr, [{c: 1.0 for c in factor_names(3)}], 0.0, 2.5, "linear"))
    assert rows[0]["engine"] == "simulate"
    assert rows[0]["t_deploy_s"] == pytest.approx(d.row()["t_deploy_s"], rel=1e-12)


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


def test_monte_carlo_batch_rows_match_simulate_rows():
    arr = ccl_opt.paper_array(4)
    b = monte_carlo(arr, TOL, 24, 11, 2.5, cable_law="linear")
    s = monte_carlo(arr, TOL, 24, 11, 2.5, cable_law="linear", engine="simulate")
    assert (b.samples.engine == "batch").all() and (s.samples.engine == "simulate").all()
    assert list(b.samples.columns) == list(s.samples.columns)
    for c in b.samples.columns:
        if b.samples[c].dtype == bool or c in ("error", "sample") or c.startswith("f_"):
            assert (b.samples[c] == s.samples[c]).all(), c
        elif c.startswith(("max_abs", "t_deploy")):
            rel = np.abs(b.samples[c] / s.samples[c] - 1)
            assert rel.max() <= 2e-4, (c, rel.max())  # both within 1e-4 of the converged value


def test_tension_only_slack_samples_are_run_by_simulate():
    # the nominal n = 3 optimum's T0 is far too small for the spread: most samples go slack
    arr = ccl_opt.paper_array(3).with_ccls(pretension_N=[2.0, 2.0])
    mc = monte_carlo(arr, TOL, 8, 5, 2.5)  # tension-only law by default
    slack = mc.samples["slack"]
    assert slack.any()
    assert (mc.samples.loc[slack, "engine"] == "simulate").all()
    assert (mc.samples.loc[~slack, "engine"] == "batch").all()
    ref = monte_carlo(arr, TOL, 8, 5, 2.5, engine="simulate")
    assert (ref.samples["any_failure"] == mc.samples["any_failure"]).all()
    cols = [c for c in mc.samples.columns if c.startswith("max_abs")]
    assert np.allclose(mc.samples.loc[slack, cols].to_numpy(float), ref.samples.loc[slack, cols].to_numpy(float),
                       rtol=1e-12)


def test_bad_input_names_the_field():
    with pytest.raises(ValueError, match="'arrays'"):
        deploy_batch([])
    with pytest.raises(ValueError, match="'arrays' mixes"):
        deploy_batch([ccl_opt.paper_array(3), ccl_opt.paper_array(4)])
    with pytest.raises(ValueError, match="'rtol'"):
        deploy_batch([ccl_opt.paper_array(3)], rtol=0.0)
    with pytest.raises(ValueError, match="'engine'"):
        monte_carlo(ccl_opt.paper_array(3), TOL, 2, 1, 2.5, engine="fast")
    with pytest.raises(ValueError, match="'dt_s'"):
        monte_carlo(ccl_opt.paper_array(3), TOL, 2, 1, 2.5, dt_s=1e-3, engine="batch")
