"""The Monte Carlo study's row engine (ccl_opt.batch_rows.simulate_rows): for every array it
decides, the summary values simulate() gives, to rounding (the same step rule applied per
array, the same compiled step, the same latch location and peak refinement); None for
what it hands back to simulate (a strand at slack, a stop or lock reached before hinge 1,
no latch); a row that depends on its array alone, not on the rest of the batch."""

import math

import numpy as np
import pytest

import ccl_opt
from ccl_opt.batch_rows import simulate_rows
from ccl_opt.simulation import simulate
from ccl_opt.sizing.tolerances import Tolerances, perturb, sample_factors

from tests.test_batch import contact_array
from tests.test_default_simulate import damped_unequal

TOL = Tolerances(mass=0.03, inertia=0.05, spring=0.10, cable_stiffness=0.10, pretension=0.10)


def _compare(arrays, law="tension_only", rtol=1e-9):
    rows = simulate_rows(arrays, cable_law=law)
    decided = 0
    for arr, r in zip(arrays, rows):
        if r is None:
            continue
        decided += 1
        ref = simulate(arr, cable_law=law).row()
        for k, v in r.items():
            want = ref[k]
            if isinstance(want, (bool, np.bool_, str)) or isinstance(v, str):
                assert v == want, k
            elif isinstance(want, (int, np.integer)) and not isinstance(want, bool):
                assert v == want, k
            elif math.isnan(float(want)):
                assert math.isnan(float(v)), k
            elif k == "energy_rel_error":  # measured with the linear law's energy while taut: 1e-12 absolute
                assert abs(float(v) - float(want)) <= 1e-12, k
            elif k not in ("wall_s",):
                assert float(v) == pytest.approx(float(want), rel=rtol, abs=1e-12), k
    return rows, decided


def test_rows_equal_simulate_rows_on_perturbed_paper_n4_samples():
    nominal = ccl_opt.paper_array(4, cable_stiffness_N_per_m=3e4, pretension_N=60.0)
    arrays = [perturb(nominal, f) for f in sample_factors(TOL, 4, 12, 7).to_dict("records")] + [nominal]
    rows, decided = _compare(arrays)
    assert decided >= 10  # most of them are the engine's own (no slack at 60 N)


def test_rows_equal_simulate_rows_on_damped_arrays_and_the_linear_law():
    base = ccl_opt.paper_array(3, cable_stiffness_N_per_m=3e4, pretension_N=60.0)
    damped = base.with_ccls(damping_Ns_per_m=20.0).with_hinges(damping_Nms_per_rad=0.05)
    _, decided = _compare([damped, base], law="linear")
    assert decided == 2


def test_a_row_depends_on_its_array_alone():
    nominal = ccl_opt.paper_array(3, cable_stiffness_N_per_m=3e4, pretension_N=60.0)
    arrays = [perturb(nominal, f) for f in sample_factors(TOL, 3, 5, 11).to_dict("records")]
    together = simulate_rows(arrays)
    alone = [simulate_rows([a])[0] for a in arrays]
    for a, b in zip(together, alone):
        assert (a is None) == (b is None)
        if a is not None:
            np.testing.assert_equal({k: v for k, v in a.items() if k != "wall_s"},  # bit for bit (NaN == NaN)
                                    {k: v for k, v in b.items() if k != "wall_s"})


def test_first_steps_of_many_arrays_are_simulate_s():
    """The engine's trial steps come from the fastest modes of all arrays at once: the same
    values as simulate's one array at a time, bit for bit."""
    from ccl_opt.simulation import _fastest_mode_rad_s, _fastest_modes_rad_s
    nominal = ccl_opt.paper_array(4, cable_stiffness_N_per_m=3e4, pretension_N=60.0)
    arrays = [perturb(nominal, f) for f in sample_factors(TOL, 4, 9, 3).to_dict("records")]
    assert np.array_equal(_fastest_modes_rad_s(arrays), [_fastest_mode_rad_s(a) for a in arrays])
    assert len(set(_fastest_modes_rad_s(arrays))) == len(arrays)  # the samples differ


def test_hand_backs_slack_contact_and_lock():
    slack = ccl_opt.paper_array(3, cable_stiffness_N_per_m=3e4, pretension_N=1.0)  # goes slack
    assert simulate(slack).row()["slack"]
    assert simulate_rows([slack]) == [None]
    assert simulate(damped_unequal(), cable_law="linear").row()["slack"]  # slack under the linear law too
    assert simulate_rows([damped_unequal()], cable_law="linear") == [None]
    assert simulate_rows([contact_array()], cable_law="linear") == [None]  # a stop before hinge 1
    # the paper's n = 3: hinge 2 reaches theta = 0 0.8 ms before hinge 1, inside the latch step
    locked = ccl_opt.paper_array(3).with_hinges(latch_lock=True)
    assert simulate(locked).latches.set_index("hinge").t_latch_s[2] < simulate(locked).row()["t_deploy_s"]
    assert simulate_rows([locked]) == [None]


def test_bad_input_names_the_field():
    with pytest.raises(ValueError, match="field 'arrays' mixes body counts"):
        simulate_rows([ccl_opt.paper_array(3), ccl_opt.paper_array(4)])
    with pytest.raises(ValueError, match="field 'cable_law' = 'smooth'"):
        simulate_rows([ccl_opt.paper_array(3)], cable_law="smooth")
    with pytest.raises(ValueError, match="field 'arrays' mixes latch models"):
        simulate_rows([ccl_opt.paper_array(3), ccl_opt.paper_array(3).with_hinges(latch_lock=True)])
