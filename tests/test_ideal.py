"""Ideal-synchronization analysis (Eqs. 30-50) against conservation laws and the joint equations."""

import math

import numpy as np
import pytest

import ccl_opt
from ccl_opt.array import DEG, CCL, Array, Body, Hinge
from ccl_opt.ideal import build_ideal, ideal_curve_arrays, eq50_stiffness, cubic_fit_extremum
from ccl_opt.model import build_model


def unequal_array(n, seed=0):
    """Unequal bodies (longer outer panel), unequal springs, pulleys matching the folds."""
    rng = np.random.default_rng(seed)
    bodies = [ccl_opt.array.PAPER_YOKE]
    for i in range(1, n):
        L = rng.uniform(0.9, 1.6) if i < n - 1 else 2.0
        bodies.append(Body(rng.uniform(5, 15), rng.uniform(0.5, 2.5), L, rng.uniform(0.3, 0.7) * L))
    th0 = ccl_opt.array.paper_stowed_angles_rad(n)
    hinges = [Hinge(rng.uniform(0.05, 0.2), -math.copysign(rng.uniform(0.03, 0.1), t), t) for t in th0]
    ccls = []
    for i in range(n - 1):
        rb = rng.uniform(0.02, 0.04)
        ra = -rb * th0[i + 1] / th0[i]
        ccls.append(CCL(ra, rb, 5e4, 50.0))
    return Array(tuple(bodies), tuple(hinges), tuple(ccls))


ARRAYS = [ccl_opt.paper_array(n) for n in range(2, 7)] + [unequal_array(n, seed=n) for n in (3, 5)]
IDS = [f"paper-n{n}" for n in range(2, 7)] + ["unequal-n3", "unequal-n5"]


def _curves(arr, npts=400):
    th = np.linspace(arr.stowed_angles_rad[0], 0.0, npts)
    return th, ideal_curve_arrays(arr, th)


@pytest.mark.parametrize("arr", ARRAYS, ids=IDS)
def test_energy_constant_along_ideal_motion(arr):
    """T + U from the full model (Eq. 17 with M of Eq. 22, Eq. 18) is constant to 1e-9."""
    th1, r = _curves(arr)
    model = build_model(arr.n)
    p = model.layout.pack(arr)
    c = arr.sync_ratios
    E = []
    for t, w in zip(th1, r["dtheta1"][0]):
        T, U = model.energy(np.r_[c * t, c * w], p)
        E.append(float(T) + float(U))
    E = np.array(E)
    assert np.max(np.abs(E - E[0])) / abs(E[0]) < 1e-9


@pytest.mark.parametrize("arr", ARRAYS, ids=IDS)
def test_ccl_torques_do_no_work_and_nth_joint_holds(arr):
    """sum_i c_i tau_i^c = 0 (Eq. 43 torques), and the n-th joint equation holds (Eqs. 44-45)."""
    _, r = _curves(arr)
    tau_c = r["tau_c"]
    scale = np.max(np.abs(tau_c))
    work = arr.sync_ratios @ tau_c
    assert np.max(np.abs(work)) / scale < 1e-9
    assert np.max(np.abs(r["residual_n"])) / scale < 1e-9


@pytest.mark.parametrize("arr", ARRAYS, ids=IDS)
def test_ccl_torques_reproduce_joint_torques(arr):
    """tau_ii and tau_{i+1,i} = 2 r dF (Eq. 29) summed per hinge give the Eq. 43 joint torques."""
    _, r = _curves(arr)
    dF = r["dF"]
    ra = np.array([c.radius_a_m for c in arr.ccls])[:, None]
    rb = np.array([c.radius_b_m for c in arr.ccls])[:, None]
    joint = np.zeros_like(r["tau_c"])
    joint[:-1] += 2 * ra * dF
    joint[1:] += 2 * rb * dF
    assert np.max(np.abs(joint - r["tau_c"])) / np.max(np.abs(r["tau_c"])) < 1e-9


@pytest.mark.parametrize("arr", ARRAYS[:5], ids=IDS[:5])
def test_J_matches_eq34_and_eq36_written_out(arr):
    """J = c^T M c used by the code against Eqs. 34 and 36 written out term by term."""
    n = arr.n
    c = arr.sync_ratios
    d = np.cumsum(c)  # Eq. 35
    m = [b.mass_kg for b in arr.bodies]
    Jc = [b.inertia_kgm2 for b in arr.bodies]
    g = lambda i, j: arr.bodies[j].com_m if i == j else arr.bodies[j].length_m
    th1, r = _curves(arr, 50)
    for t, Jv, dJv in zip(th1, r["J"][0], r["dJ"][0]):
        J = sum(Jc[i] * d[i] ** 2 + sum(m[i] * g(i, j) ** 2 * d[j] ** 2 for j in range(i + 1)) for i in range(n))
        dJ = 0.0
        for i in range(1, n):
            for j in range(i):
                for k in range(j + 1, i + 1):
                    J += 2 * m[i] * g(i, j) * g(i, k) * d[j] * d[k] * math.cos((d[j] - d[k]) * t)
                    dJ -= 2 * m[i] * g(i, j) * g(i, k) * d[j] * d[k] * (d[j] - d[k]) * math.sin((d[j] - d[k]) * t)
        assert Jv == pytest.approx(J, rel=1e-12)
        assert dJv == pytest.approx(dJ, rel=1e-9, abs=1e-12 * abs(J))


def test_eq40_speed_is_zero_at_release_and_sign_is_deploying():
    arr = ccl_opt.paper_array(4)
    df = ccl_opt.ideal_sync_torques(arr)
    assert df["dtheta1_rad_s"].iloc[0] == 0.0
    assert (df["dtheta1_rad_s"].iloc[1:] < 0).all()
    assert list(df.columns[:3]) == ["theta1_deg", "dtheta1_rad_s", "ddtheta1_rad_s2"]
    assert {"tau_ccl3_Nm", "dF_ccl3_N"} <= set(df.columns)


def test_eq41_acceleration_is_time_derivative_of_eq40_speed():
    """d(dtheta1)/dt = d(dtheta1)/dtheta1 * dtheta1 by central differences."""
    arr = ccl_opt.paper_array(3)
    th = np.linspace(80, 1, 60) * DEG
    h = 1e-6
    r = ideal_curve_arrays(arr, th)
    rp = ideal_curve_arrays(arr, th + h)
    rm = ideal_curve_arrays(arr, th - h)
    fd = (rp["dtheta1"][0] - rm["dtheta1"][0]) / (2 * h) * r["dtheta1"][0]
    np.testing.assert_allclose(r["ddtheta1"][0], fd, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("arr", ARRAYS, ids=IDS)
def test_exact_maximum_is_a_true_extremum(arr):
    res = ccl_opt.max_sync_torque(arr, method="exact")
    fi = build_ideal(arr.n)
    p = build_model(arr.n).layout.pack(arr)
    grid = np.linspace(0.0, arr.stowed_angles_rad[0], 20001)
    tau = ideal_curve_arrays(arr, grid)["tau_cc"]
    for row in res.itertuples():
        i = row.ccl - 1
        assert row.interior
        d1, _ = fi.dtau(row.theta1_deg * DEG, p)
        assert abs(float(d1[i])) < 1e-8
        assert abs(row.tau_max_Nm) >= np.max(np.abs(tau[i])) * (1 - 1e-15)
        # the extremum is a maximum of |tau|: the neighbours 1e-3 deg away are smaller
        for dx in (-1e-3, 1e-3):
            t2 = float(fi.curve((row.theta1_deg + dx) * DEG, p)[2][i])
            assert abs(t2) < abs(row.tau_max_Nm)


def test_cubic_deviation_from_exact_is_reported():
    """The cubic method (Eqs. 46-49) is reported beside the exact one, not asserted close."""
    arr = ccl_opt.paper_array(4)
    ex = ccl_opt.max_sync_torque(arr, "exact")
    cu = ccl_opt.max_sync_torque(arr, "cubic")
    assert list(cu.columns) == ["ccl", "tau_max_Nm", "theta1_deg", "method"]
    assert (cu["method"] == "cubic").all() and len(cu) == len(ex) == 3
    # the same sign of extremum is found (a wrong root of Eq. 47 would flip curvature)
    assert (np.sign(cu["tau_max_Nm"]) == np.sign(ex["tau_max_Nm"])).all()


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_cubic_recovers_an_exact_cubic(sign):
    """Eqs. 46-49 (corrected) are exact when tau is itself a cubic: samples of a cubic with
    its |tau| maximum at a known interior angle give back that angle and value, also for a
    negative torque (the sign rule of Eq. 48), and never the other stationary point."""
    from ccl_opt.ideal import cubic_extremum

    t_max, t_min = 0.16, 0.40  # rad: tau' = c (t - t_max)(t - t_min)
    c = 7.0 * sign  # |tau| has its maximum at t_max (and a minimum at t_min) for either sign
    tau = lambda t: sign * 2.0 + c * (t**3 / 3 - (t_max + t_min) / 2 * t**2 + t_max * t_min * t)
    pts = np.linspace(0.12, 0.20, 5)  # five samples, 1.15 deg apart, around t_max
    fit = cubic_extremum(pts, tau(pts))
    assert fit["theta"] == pytest.approx(t_max, abs=1e-10)
    assert fit["tau"] == pytest.approx(tau(t_max), rel=1e-12)
    a1, a2, a3, a4 = fit["coeffs"]
    assert a1 == pytest.approx(c / 3, rel=1e-8) and a4 == pytest.approx(sign * 2.0, rel=1e-8)
    # a window holding only the other stationary point (a minimum of |tau|): no
    # interior maximum of |tau|, so the largest sample is returned, not t_min
    pts2 = np.linspace(0.36, 0.44, 5)
    fit2 = cubic_extremum(pts2, tau(pts2))
    assert fit2["theta"] in pts2 and fit2["theta"] != pytest.approx(t_min, abs=1e-6)


def test_cubic_fit_on_the_model_is_stationary():
    """On the model's torque curve the fitted cubic's extremum is stationary (a check of
    the wiring of the sampling to :func:`cubic_extremum`)."""
    arr = ccl_opt.paper_array(2)
    p = build_model(2).layout.pack(arr)
    fit = cubic_fit_extremum(arr, 0, 9.4 * DEG, p, build_ideal(2), 0.0, math.pi / 2)
    a1, a2, a3, a4 = fit["coeffs"]
    t = fit["theta"]
    assert abs(3 * a1 * t**2 + 2 * a2 * t + a3) < 1e-9 * max(abs(a3), 1)
    assert fit["samples_rad"][0] < t < fit["samples_rad"][-1]


def test_eq50_stiffness():
    # tau = 2 ra k rb dtheta  ->  k = tau / (2 ra rb dtheta)
    k = eq50_stiffness(-2.0, 0.05, 0.025, 2.5)
    assert k == pytest.approx(2.0 / (2 * 0.05 * 0.025 * 2.5 * math.pi / 180))
    with pytest.raises(ValueError, match="async_deg"):
        eq50_stiffness(1.0, 0.05, 0.025, 0.0)
    with pytest.raises(ValueError, match="radius_a_m"):
        eq50_stiffness(1.0, float("nan"), 0.025, 1.0)


def test_ideal_rejects_damped_array():
    arr = ccl_opt.paper_array(3)
    h = list(arr.hinges)
    h[1] = Hinge(h[1].stiffness_Nm_per_rad, h[1].residual_torque_Nm, h[1].stowed_angle_rad, 0.1)
    damped = Array(arr.bodies, tuple(h), arr.ccls)
    with pytest.raises(ValueError, match=r"hinge 2: field 'damping_Nms_per_rad'"):
        ccl_opt.ideal_sync_torques(damped)


def test_method_name_checked():
    with pytest.raises(ValueError, match="method"):
        ccl_opt.max_sync_torque(ccl_opt.paper_array(2), method="quartic")
