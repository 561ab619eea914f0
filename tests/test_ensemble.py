"""The ensemble engine (ccl_opt.simulation.ensemble.simulate_rows): for every array it
decides, the summary values simulate() gives, to rounding (the same step rule applied per
array, the same compiled step, the same latch location and peak refinement); None for
what it hands back by its one rule (a strand going slack under the tension-only law, a
stop or lock reached before hinge 1, no latch); a row that depends on its array alone,
not on the rest of the batch; and the Monte Carlo API's rows, which come from it."""

import math

import numpy as np
import pytest

import ccl_opt
from ccl_opt.simulation import fastest_mode_rad_s, fastest_modes_rad_s, simulate
from ccl_opt.simulation.ensemble import simulate_rows
from ccl_opt.sizing.tolerances import Tolerances, evaluate_ensemble, factor_names, monte_carlo, perturb, sample_factors

from tests.test_default_simulate import damped_unequal, two_peak_sample
from tests.test_simulation import unequal_array

TOL = Tolerances(mass=0.03, inertia=0.05, spring=0.10, cable_stiffness=0.10, pretension=0.10)
#: every summary value within this of simulate's: the vector forms of sums and roots round
#: apart from the scalar ones (measured up to 7e-10, in dt_s: the refinement factor comes
#: from a difference of two nearly equal runs, which amplifies their rounding)
RTOL = 1e-9


def assert_rows_equal(r: dict, ref: dict, rtol: float = RTOL) -> None:
    """Every key of the ensemble's row ``r`` against simulate's ``ref``: flags, strings and
    counts identical, values within rtol (the energy error within 1e-12 absolute: it is
    measured on the linear law's energy while both strands are taut)."""
    for k, v in r.items():
        want = ref[k]
        if isinstance(want, (bool, np.bool_, str)) or isinstance(v, str):
            assert v == want, k
        elif isinstance(want, (int, np.integer)):
            assert v == want, k
        elif math.isnan(float(want)):
            assert math.isnan(float(v)), k
        elif k == "energy_rel_error":
            assert abs(float(v) - float(want)) <= 1e-12, k
        else:
            assert float(v) == pytest.approx(float(want), rel=rtol, abs=1e-12), k


def _compare(arrays, law="tension_only"):
    rows = simulate_rows(arrays, cable_law=law)
    decided = 0
    for arr, r in zip(arrays, rows):
        if r is not None:
            decided += 1
            assert_rows_equal(r, simulate(arr, cable_law=law).row())
    return rows, decided


def test_rows_equal_simulate_rows_on_perturbed_paper_n4_samples():
    nominal = ccl_opt.paper_array(4, cable_stiffness_N_per_m=3e4, pretension_N=60.0)
    arrays = [perturb(nominal, f) for f in sample_factors(TOL, 4, 12, 7).to_dict("records")] + [nominal]
    rows, decided = _compare(arrays)
    assert decided == len(arrays)  # no slack at 60 N


def test_rows_equal_simulate_rows_on_damped_unequal_friction_and_two_peak_arrays():
    base = ccl_opt.paper_array(3, cable_stiffness_N_per_m=3e4, pretension_N=60.0)
    damped = base.with_ccls(damping_Ns_per_m=20.0).with_hinges(damping_Nms_per_rad=0.05)
    friction = base.with_ccls(bearing_friction=0.005, bearing_radius_a_m=0.005,
                              bearing_radius_b_m=0.005).with_hinges(friction_torque_Nm=0.005)
    _, decided = _compare([damped, base, friction, two_peak_sample()], law="linear")
    assert decided == 4
    _, decided = _compare([unequal_array()], law="linear")
    assert decided == 1


def test_linear_law_slack_is_computed_at_the_nodes_not_handed_back():
    """Under the linear law a strand going slack is no transition of simulate (flagged at
    the nodes): the engine decides the sample, with simulate's slack columns."""
    slack = ccl_opt.paper_array(3, cable_stiffness_N_per_m=3e4, pretension_N=5.0)
    arrays = [perturb(slack, f) for f in sample_factors(TOL, 3, 4, 3).to_dict("records")]
    rows, decided = _compare(arrays, law="linear")
    assert decided == len(arrays)
    assert all(r["slack"] and r["slack_time_ccl1_s"] + r["slack_time_ccl2_s"] > 0 for r in rows)
    rows, decided = _compare([damped_unequal()], law="linear")  # cable, hinge and RHDA damping
    assert decided == 1 and rows[0]["slack"]


def test_a_row_depends_on_its_array_alone():
    nominal = ccl_opt.paper_array(3, cable_stiffness_N_per_m=3e4, pretension_N=60.0)
    arrays = [perturb(nominal, f) for f in sample_factors(TOL, 3, 5, 11).to_dict("records")]
    together = simulate_rows(arrays)
    alone = [simulate_rows([a])[0] for a in arrays]
    for a, b in zip(together, alone):
        assert (a is None) == (b is None)
        if a is not None:
            np.testing.assert_equal(a, b)  # bit for bit (NaN == NaN)


def test_first_steps_of_many_arrays_are_simulate_s():
    """The engine's trial steps come from the fastest modes of all arrays at once: the same
    values as simulate's one array at a time, bit for bit."""
    nominal = ccl_opt.paper_array(4, cable_stiffness_N_per_m=3e4, pretension_N=60.0)
    arrays = [perturb(nominal, f) for f in sample_factors(TOL, 4, 9, 3).to_dict("records")]
    assert np.array_equal(fastest_modes_rad_s(arrays), [fastest_mode_rad_s(a) for a in arrays])
    assert len(set(fastest_modes_rad_s(arrays))) == len(arrays)  # the samples differ


def contact_array():
    """Hinge 2 stowed at -30 deg with a latch stop, a stiff hinge-2 spring and soft
    cables: panel 1 reaches its stop long before the yoke latches."""
    from dataclasses import replace

    base = ccl_opt.paper_array(3, cable_stiffness_N_per_m=5.0)
    h, c = list(base.hinges), list(base.ccls)
    h[1] = replace(h[1], stowed_angle_rad=-math.radians(30), latch_stiffness_Nm_per_rad=1e4,
                   stiffness_Nm_per_rad=h[1].stiffness_Nm_per_rad * 5)
    h[2] = replace(h[2], stowed_angle_rad=math.radians(60))
    c[0] = replace(c[0], radius_a_m=c[0].radius_b_m / 3)
    c[1] = replace(c[1], radius_a_m=c[1].radius_b_m * 2)
    return replace(base, hinges=tuple(h), ccls=tuple(c))


def test_hand_backs_slack_contact_and_lock():
    slack = ccl_opt.paper_array(3, cable_stiffness_N_per_m=3e4, pretension_N=1.0)  # goes slack
    assert simulate(slack).row()["slack"]
    reasons = []
    assert simulate_rows([slack], reasons=reasons) == [None] and "slack" in reasons[0]
    assert simulate(contact_array(), cable_law="linear").row()["n_transitions"] > 0  # the stop before the latch
    assert simulate_rows([contact_array()], cable_law="linear", reasons=reasons) == [None]
    assert "latch stop" in reasons[0]
    # the paper's n = 3: hinge 2 reaches theta = 0 0.8 ms before hinge 1, inside the latch step
    locked = ccl_opt.paper_array(3).with_hinges(latch_lock=True)
    assert simulate(locked).latches.set_index("hinge").t_latch_s[2] < simulate(locked).row()["t_deploy_s"]
    assert simulate_rows([locked]) == [None]
    # the Monte Carlo runs a handed-back sample through simulate
    rows = evaluate_ensemble((contact_array(), [{c: 1.0 for c in factor_names(3)}], 0.0, 2.5, "linear"))
    assert rows[0]["engine"] == "simulate"
    assert rows[0]["t_deploy_s"] == simulate(contact_array(), cable_law="linear").row()["t_deploy_s"]


@pytest.mark.parametrize("law", ["linear", "tension_only"])
def test_monte_carlo_engines_give_the_same_rows(law):
    """monte_carlo's default engine (the ensemble, simulate for its hand-backs) against one
    simulate() per sample: identical flags, every value within RTOL; the slack samples of
    the tension-only law are simulate's own rows."""
    arr = ccl_opt.paper_array(3).with_ccls(pretension_N=[6.0, 40.0])  # some samples go slack
    e = monte_carlo(arr, TOL, 16, 5, 2.5, cable_law=law)
    s = monte_carlo(arr, TOL, 16, 5, 2.5, cable_law=law, engine="simulate")
    assert (s.samples.engine == "simulate").all()
    slack = e.samples["slack"]
    assert slack.any() and (~slack).any()
    if law == "tension_only":
        assert (e.samples.loc[slack, "engine"] == "simulate").all()
    assert (e.samples.loc[~slack, "engine"] == "ensemble").all()
    assert list(e.samples.columns) == list(s.samples.columns)
    for c in e.samples.columns:
        if e.samples[c].dtype == bool or c in ("error", "sample") or c.startswith("f_"):
            assert (e.samples[c] == s.samples[c]).all(), c
        elif c != "engine":
            np.testing.assert_allclose(e.samples[c].to_numpy(float), s.samples[c].to_numpy(float), rtol=RTOL,
                                       atol=0, err_msg=c)
    assert e.probabilities == s.probabilities


def test_bad_input_names_the_field():
    with pytest.raises(ValueError, match="field 'arrays' mixes body counts"):
        simulate_rows([ccl_opt.paper_array(3), ccl_opt.paper_array(4)])
    with pytest.raises(ValueError, match="field 'cable_law' = 'smooth'"):
        simulate_rows([ccl_opt.paper_array(3)], cable_law="smooth")
    with pytest.raises(ValueError, match="field 'arrays' mixes latch models"):
        simulate_rows([ccl_opt.paper_array(3), ccl_opt.paper_array(3).with_hinges(latch_lock=True)])
    with pytest.raises(ValueError, match="field 'rtol'"):
        simulate_rows([ccl_opt.paper_array(3)], rtol=0.0)
    with pytest.raises(ValueError, match="'engine'"):
        monte_carlo(ccl_opt.paper_array(3), TOL, 2, 1, 2.5, engine="fast")
    with pytest.raises(ValueError, match="'dt_s'"):
        monte_carlo(ccl_opt.paper_array(3), TOL, 2, 1, 2.5, dt_s=1e-3, engine="ensemble")
