"""Array description: the paper's array (Tables 1-2) and every validation error."""

import math
from dataclasses import replace

import numpy as np
import pytest

import ccl_opt
from ccl_opt.array import DEG, RHDA, Array, Body


def test_paper_array_tables_1_2():
    arr = ccl_opt.paper_array(4)
    assert arr.n == 4 and len(arr.ccls) == 3
    assert arr.bodies[0] == Body(1.46, 0.05, 0.66, 0.42)
    assert all(b == Body(11.95, 1.45, 1.26, 0.63) for b in arr.bodies[1:])
    np.testing.assert_allclose(arr.stowed_angles_rad / DEG, [90, -180, 180, -180])
    # every spring drives toward 0, 0.081 N*m left at theta = 0, 0.324 N*m at release
    for h in arr.hinges:
        tau_stow = h.stiffness_Nm_per_rad * (h.neutral_angle_rad - h.stowed_angle_rad)
        tau_zero = h.stiffness_Nm_per_rad * h.neutral_angle_rad
        assert abs(tau_stow) == pytest.approx(0.324)
        assert abs(tau_zero) == pytest.approx(0.081)
        assert np.sign(tau_stow) == -np.sign(h.stowed_angle_rad) == np.sign(tau_zero)
    assert arr.hinges[0].stiffness_Nm_per_rad == pytest.approx(2.7e-3 * 180 / math.pi)
    assert arr.hinges[1].stiffness_Nm_per_rad == pytest.approx(1.35e-3 * 180 / math.pi)
    # pulleys: 100 mm diameter at the root, 50 mm at the panel hinges
    assert (arr.ccls[0].radius_a_m, arr.ccls[0].radius_b_m) == (0.05, 0.025)
    assert all((c.radius_a_m, c.radius_b_m) == (0.025, 0.025) for c in arr.ccls[1:])
    np.testing.assert_allclose(arr.sync_ratios, [1, -2, 2, -2])


def _mk(n=3, **over):
    arr = ccl_opt.paper_array(n)
    return dict(bodies=list(arr.bodies), hinges=list(arr.hinges), ccls=list(arr.ccls), rhda=arr.rhda)


@pytest.mark.parametrize(
    "where, field, bad, pattern",
    [
        ("body", "mass_kg", 0.0, r"body 2: field 'mass_kg' = 0.0 must be > 0"),
        ("body", "mass_kg", -1.0, r"body 2: field 'mass_kg' = -1.0 must be > 0"),
        ("body", "inertia_kgm2", 0.0, r"body 2: field 'inertia_kgm2' = 0.0 must be > 0"),
        ("body", "length_m", -0.5, r"body 2: field 'length_m' = -0.5 must be > 0"),
        ("body", "com_m", 1.5, r"body 2: field 'com_m' = 1.5 puts the mass centre outside the body"),
        ("body", "com_m", -0.1, r"body 2: field 'com_m' = -0.1 puts the mass centre outside"),
        ("body", "mass_kg", float("nan"), r"body 2: field 'mass_kg' = nan must be a finite number"),
        ("body", "length_m", float("inf"), r"body 2: field 'length_m' = inf must be a finite number"),
        ("body", "mass_kg", "heavy", r"body 2: field 'mass_kg' = 'heavy' is not a number"),
        ("hinge", "stiffness_Nm_per_rad", 0.0, r"hinge 2: field 'stiffness_Nm_per_rad' = 0.0 must be > 0"),
        ("hinge", "residual_torque_Nm", float("nan"), r"hinge 2: field 'residual_torque_Nm' = nan"),
        ("hinge", "damping_Nms_per_rad", -1.0, r"hinge 2: field 'damping_Nms_per_rad' = -1.0 must be >= 0"),
        ("ccl", "stiffness_N_per_m", -5.0, r"CCL-2: field 'stiffness_N_per_m' = -5.0 must be > 0"),
        ("ccl", "pretension_N", float("inf"), r"CCL-2: field 'pretension_N' = inf must be a finite"),
        ("ccl", "pretension_N", -1.0, r"CCL-2: field 'pretension_N' = -1.0 must be >= 0"),
        ("ccl", "damping_Ns_per_m", float("nan"), r"CCL-2: field 'damping_Ns_per_m' = nan"),
    ],
)
def test_field_validation_names_item_field_value(where, field, bad, pattern):
    d = _mk()
    key = {"body": "bodies", "hinge": "hinges", "ccl": "ccls"}[where]
    d[key][1] = replace(d[key][1], **{field: bad})
    with pytest.raises(ValueError, match=pattern):
        Array(tuple(d["bodies"]), tuple(d["hinges"]), tuple(d["ccls"]))


def test_radius_validation():
    d = _mk()
    d["ccls"][0] = replace(d["ccls"][0], radius_a_m=0.0)
    with pytest.raises(ValueError, match=r"CCL-1: field 'radius_a_m' = 0.0 must be > 0"):
        Array(tuple(d["bodies"]), tuple(d["hinges"]), tuple(d["ccls"]))


def test_stowed_angle_zero_rejected():
    d = _mk()
    d["hinges"][2] = replace(d["hinges"][2], stowed_angle_rad=0.0)
    with pytest.raises(ValueError, match=r"hinge 3: field 'stowed_angle_rad' = 0.0 must be non-zero"):
        Array(tuple(d["bodies"]), tuple(d["hinges"]), tuple(d["ccls"]))


def test_n_less_than_two_rejected():
    arr = ccl_opt.paper_array(2)
    with pytest.raises(ValueError, match=r"array: field 'bodies' has n = 1 bodies; expected n >= 2"):
        Array(arr.bodies[:1], arr.hinges[:1], ())
    with pytest.raises(ValueError, match=r"paper_array: field 'n' = 1 must be >= 2"):
        ccl_opt.paper_array(1)


def test_count_mismatch_rejected():
    arr = ccl_opt.paper_array(3)
    with pytest.raises(ValueError, match=r"field 'hinges' has 2 hinges; expected one per body, n = 3"):
        Array(arr.bodies, arr.hinges[:2], arr.ccls)
    with pytest.raises(ValueError, match=r"field 'ccls' has 1 CCLs; expected n - 1 = 2"):
        Array(arr.bodies, arr.hinges, arr.ccls[:1])


def test_pulley_ratio_contradicting_stowed_angles_rejected():
    d = _mk()
    d["ccls"][0] = replace(d["ccls"][0], radius_a_m=0.025)  # 1:1 where the 90/180 fold needs 2:1
    with pytest.raises(ValueError, match=r"CCL-1: pulley ratio radius_a_m/radius_b_m = 1.0 contradicts the stowed angles.*expected radius_a_m/radius_b_m = .*2"):
        Array(tuple(d["bodies"]), tuple(d["hinges"]), tuple(d["ccls"]))


def test_rhda_validation():
    arr = ccl_opt.paper_array(2)
    with pytest.raises(ValueError, match=r"rhda: field 'damping_Nms_per_rad' = -1.0 must be >= 0"):
        Array(arr.bodies, arr.hinges, arr.ccls, RHDA(0.0, -1.0))
    with pytest.raises(ValueError, match=r"rhda: field 'torque_Nm' = nan"):
        Array(arr.bodies, arr.hinges, arr.ccls, RHDA(float("nan"), 0.0))


def test_copies_keep_validation_and_ratio():
    arr = ccl_opt.paper_array(3)
    s = arr.scaled_pulleys([2.0, 0.5])
    assert s.ccls[0].radius_a_m == pytest.approx(0.1) and s.ccls[1].radius_b_m == pytest.approx(0.0125)
    w = arr.with_ccls(stiffness_N_per_m=[1e4, 2e4])
    assert [c.stiffness_N_per_m for c in w.ccls] == [1e4, 2e4]
    with pytest.raises(ValueError, match="CCL-2: field 'pretension_N'"):
        arr.with_ccls(pretension_N=[1.0, -1.0])
