"""Attribution of a Monte Carlo's near-failures to the tolerance items
(ccl_opt.sizing.attribution): a known cause is found, noise is not, and the top item of
the flagship's robust design agrees between two independent verification seeds."""

from pathlib import Path

import pandas as pd
import pytest

from ccl_opt.sizing.attribution import DECILE, TAIL_SHARE, attribute, item_of, items
from ccl_opt.sizing.tolerances import Tolerances, factor_names, sample_factors

ROOT = Path(__file__).resolve().parents[1]
TOL = Tolerances(mass=0.03, inertia=0.05, spring=0.10, cable_stiffness=0.10, pretension=0.10)


def _samples(n_bodies: int, samples: int, score_of) -> pd.DataFrame:
    f = sample_factors(TOL, n_bodies, samples, seed=7)
    f["score"] = score_of(f)
    f["any_failure"] = f["score"] > 1.0
    return f


def test_a_single_cause_has_the_largest_lift_and_the_right_side():
    # the score rises as CCL-2's pretension factor falls: its worst side is low, its lift
    # is the largest possible (every tail sample is in its lowest decile: 1 / DECILE)
    s = _samples(4, 5000, lambda f: 0.5 + 2.0 * (1.0 - f["f_T0_ccl2"]))
    a = attribute(s, TOL, 4)
    top = a.iloc[0]
    assert top.factor == "f_T0_ccl2" and top.worst_side == "low" and top["item"] == "pretension"
    assert top.lift == pytest.approx(1 / DECILE)
    assert top.spearman_rho == pytest.approx(-1.0)
    others = a.iloc[1:]
    # independent factors: the tail's 50 samples spread over the deciles (lift near 1)
    assert others.lift.max() < 3.0 and others.lift.median() < 1.6
    assert items(a).iloc[0]["item"] == "pretension" and items(a).iloc[0].top_factor == "f_T0_ccl2"


def test_a_high_side_cause_and_failure_lift():
    s = _samples(3, 4000, lambda f: 0.6 + 2.0 * (f["f_spring_hinge2"] - 1.0))
    a = attribute(s, TOL, 3)
    top = a.iloc[0]
    assert top.factor == "f_spring_hinge2" and top.worst_side == "high"
    # score > 1 needs f > 1.2 (2 sigma, 2.3 % of samples): every failure sits in the top decile
    assert top.failures > 0 and top.failures_worst_decile == top.failures
    assert top.lift_failures == pytest.approx(1 / DECILE)


def test_zero_tolerance_items_are_left_out_and_nan_without_failures():
    tol = Tolerances(mass=0.0, inertia=0.05, spring=0.10, cable_stiffness=0.0, pretension=0.10)
    f = sample_factors(tol, 3, 2000, seed=3)
    f["score"] = 0.5 + (1.0 - f["f_T0_ccl1"])
    f["any_failure"] = False
    a = attribute(f, tol, 3)
    assert not any(x.startswith(("f_mass_", "f_k_")) for x in a.factor)
    assert len(a) == len(factor_names(3)) - 3 - 2
    assert a.lift_failures.isna().all()


def test_bad_input_names_what_is_wrong():
    s = _samples(3, 2000, lambda f: f["f_T0_ccl1"])
    with pytest.raises(ValueError, match=r"lack the columns \['score'\]"):
        attribute(s.drop(columns="score"), TOL, 3)
    n_min = int(1 / (TAIL_SHARE * DECILE))
    with pytest.raises(ValueError, match=rf"{n_min - 1} samples; expected at least {n_min}"):
        attribute(s.head(n_min - 1), TOL, 3)
    with pytest.raises(ValueError, match="'f_length_body1' is not a Monte Carlo factor"):
        item_of("f_length_body1")


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=(
    "the flagship's current design (42.58 N) has no clear first item by this test's rule: the pretension ranks first "
    "under both seeds (lift 4.76 and 4.44), but under seed 12 its lift is exactly 2.0 x the last item's (spring, "
    "2.22; the lifts are tail counts over 6.3) and 1.47 x the second's (cable stiffness, 3.02), measured"))
def test_top_item_agrees_between_two_verification_seeds():
    """The committed flagship robust design (results/robust_sizing_n4) under two fresh
    seeds of its verification size: the same tolerance item ranks first."""
    from ccl_opt.array import paper_array
    from ccl_opt.sizing.tolerances import monte_carlo

    d = pd.read_csv(ROOT / "results/robust_sizing_n4/design_nlp_robust_n4.csv")
    arr = paper_array(4).with_ccls(stiffness_N_per_m=d.k_N_per_m.to_numpy(), pretension_N=d.T0_N.to_numpy(),
                                   radius_a_m=d.radius_a_m.to_numpy(), radius_b_m=d.radius_b_m.to_numpy())
    tops = []
    for seed in (11, 12):
        res = monte_carlo(arr, TOL, 6279, seed, 2.5, 0.0, workers=2)
        it = items(attribute(res.samples, TOL, 4))
        tops.append(it.iloc[0]["item"])
        assert it.iloc[0].lift > 2 * it.iloc[-1].lift  # a clear first item, not a tie in the noise
    assert tops[0] == tops[1]
