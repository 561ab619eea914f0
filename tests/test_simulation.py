"""Flexible deployment on the project's own integrator: MuJoCo cross-check, energy,
measured order of accuracy, compiled versus VM paths, derivatives versus finite differences."""

import math

import casadi as ca
import numpy as np
import pytest

import ccl_opt
from ccl_opt.peers import mujoco as mujoco_peer
from ccl_opt.array import DEG, CCL, RHDA, Array, Body, Hinge
from ccl_opt.integrator import rollout, scheme_order, chunked_stepper
from ccl_opt.model import build_model
from ccl_opt.simulation import simulate


def unequal_array():
    """Yoke plus three unequal panels (the outer one longer), unequal springs and pulleys."""
    bodies = (
        Body(1.8, 0.07, 0.60, 0.35),
        Body(10.0, 1.2, 1.10, 0.50),
        Body(12.5, 1.6, 1.30, 0.70),
        Body(16.0, 3.1, 1.70, 0.90),
    )
    th0 = np.array([90, -180, 180, -180]) * DEG
    hinges = (
        Hinge(0.20, -0.10, th0[0]),
        Hinge(0.09, 0.06, th0[1]),
        Hinge(0.11, -0.05, th0[2]),
        Hinge(0.07, 0.04, th0[3]),
    )
    ccls = (CCL(0.06, 0.03, 6e4, 200.0), CCL(0.03, 0.03, 8e4, 150.0), CCL(0.02, 0.02, 1.2e5, 150.0))
    return Array(bodies, hinges, ccls)


CASES = {
    "paper-n3": ccl_opt.paper_array(3, cable_stiffness_N_per_m=1e5),
    "paper-n6": ccl_opt.paper_array(6, cable_stiffness_N_per_m=1e5),
    "unequal-n4": unequal_array(),
}


@pytest.mark.parametrize("name", list(CASES))
def test_mujoco_cross_check_time_and_max_tension(name):
    """simulate() at its defaults (rk6, rtol 1e-4) against MuJoCo's RK4 at half its step:
    deployment time and every CCL's max |dF| agree to 0.1 %."""
    arr = CASES[name]
    d = simulate(arr)
    r = d.row()
    m = mujoco_peer.simulate_to_latch(arr, d.dt_s / 2)
    assert d.latched and m["latched"]
    assert abs(r["t_deploy_s"] - m["t_latch_s"]) / m["t_latch_s"] < 1e-3
    for i in range(arr.n - 1):
        ours = r[f"max_abs_dF_ccl{i + 1}_N"]
        assert abs(ours - m["max_abs_dF_N"][i]) / m["max_abs_dF_N"][i] < 1e-3, (i, ours, m["max_abs_dF_N"][i])


@pytest.mark.parametrize("name", list(CASES))
def test_energy_error_at_default_step(name):
    d = simulate(CASES[name])
    assert d.row()["energy_rel_error"] < 1e-6


def test_damped_energy_balance_and_rhda():
    """With hinge, cable and RHDA damping plus an RHDA torque, E(t) - E(0) equals the work of
    the non-conservative forces (trapezoidal rule, so the balance closes to O(h^2)); the
    deployment time and every CCL's max |dF| agree with MuJoCo to 0.1 %.

    MuJoCo's maxima are values at its steps: at half simulate()'s step (as in the
    undamped cross-check) CCL-2's peak is sampled 0.18 % low, MuJoCo's own error. The
    reference is therefore MuJoCo at 1 ms, checked converged against 0.5 ms."""
    base = unequal_array()
    hinges = tuple(Hinge(h.stiffness_Nm_per_rad, h.residual_torque_Nm, h.stowed_angle_rad, 0.05) for h in base.hinges)
    arr = Array(base.bodies, hinges, base.ccls, RHDA(torque_Nm=-0.05, damping_Nms_per_rad=0.2)).with_ccls(damping_Ns_per_m=50.0)
    d = simulate(arr)
    assert d.latched
    r = d.row()
    assert r["energy_rel_error"] < 1e-5
    m = mujoco_peer.simulate_to_latch(arr, 1e-3)
    fine = mujoco_peer.simulate_to_latch(arr, 5e-4)
    np.testing.assert_allclose(m["max_abs_dF_N"], fine["max_abs_dF_N"], rtol=1e-5)  # the reference is converged
    assert m["latched"] and abs(r["t_deploy_s"] - m["t_latch_s"]) / m["t_latch_s"] < 1e-3
    for i in range(arr.n - 1):
        ours = r[f"max_abs_dF_ccl{i + 1}_N"]
        assert abs(ours - m["max_abs_dF_N"][i]) / m["max_abs_dF_N"][i] < 1e-3, (i, ours, m["max_abs_dF_N"][i])


def test_history_and_summary_columns():
    arr = CASES["paper-n3"]
    d = simulate(arr)
    h = d.history
    for c in ["t_s", "theta1_deg", "theta3_deg", "dtheta2_rad_s", "dF_ccl2_N", "tau_ccl1_Nm", "async_ccl2_deg"]:
        assert c in h.columns
    assert h.theta1_deg.iloc[0] == pytest.approx(90.0) and h.theta1_deg.iloc[-1] == 0.0
    assert h.t_s.iloc[-1] == pytest.approx(d.row()["t_deploy_s"])
    # async angle in the paper's sense: (theta_{i+1}(0)/theta_i(0)) theta_i - theta_{i+1}
    np.testing.assert_allclose(h.async_ccl1_deg, -2 * h.theta1_deg - h.theta2_deg, atol=1e-9)
    np.testing.assert_allclose(h.async_ccl2_deg, -h.theta2_deg - h.theta3_deg, atol=1e-9)
    # dF = k rb async (Eq. 29) and tau_11 = 2 ra dF
    np.testing.assert_allclose(h.dF_ccl1_N, 1e5 * 0.025 * h.async_ccl1_deg * DEG, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(h.tau_ccl1_Nm, 2 * 0.05 * h.dF_ccl1_N, rtol=1e-12)
    s = d.row()
    for c in ["t_deploy_s", "max_abs_dF_ccl1_N", "t_max_dF_ccl1_s", "theta1_at_max_dF_ccl1_deg",
              "max_abs_tau_ccl2_Nm", "max_abs_async_ccl2_deg", "dtheta3_latch_rad_s", "T_latch_J",
              "energy_rel_error", "slack"]:
        assert c in s
    # kinetic energy at latch from the latch rates and M(theta_latch) of Eq. 22
    model = build_model(3)
    x = np.r_[h[[f"theta{i}_deg" for i in (1, 2, 3)]].iloc[-1].values * DEG, h[[f"dtheta{i}_rad_s" for i in (1, 2, 3)]].iloc[-1].values]
    M = np.array(model.mass_matrix(x[:3], model.layout.pack(arr)))
    assert s["T_latch_J"] == pytest.approx(0.5 * x[3:] @ M @ x[3:], rel=1e-12)
    assert s["T_latch_J"] > 0


def test_slack_is_flagged_not_hidden():
    arr = ccl_opt.paper_array(3, cable_stiffness_N_per_m=1e5, pretension_N=10.0)
    d = simulate(arr)
    assert d.row()["slack"]
    assert not d.row()["slack_ccl1"] and d.row()["slack_ccl2"]  # CCL-1 peaks near 5.8 N
    assert len(d.slack_intervals) >= 1
    iv = d.slack_intervals.iloc[0]
    assert iv.ccl == 2 and iv.t_end_s >= iv.t_start_s and iv.max_excess_N > 0
    ok = simulate(arr.with_ccls(pretension_N=100.0))
    assert not ok.row()["slack"] and ok.slack_intervals.empty


def _final_state(arr, scheme, N, Tf=3.0):
    F = rollout(arr.n, N, scheme)
    p = build_model(arr.n).layout.pack(arr)
    x0 = np.r_[arr.stowed_angles_rad, np.zeros(arr.n)]
    return np.array(F(x0, p, Tf))[:, -1]


@pytest.mark.parametrize("scheme", ["rk4", "rk6", "gl4"])
def test_measured_order_matches_theory(scheme):
    arr = ccl_opt.paper_array(3, cable_stiffness_N_per_m=2e4)
    ref = _final_state(arr, "rk6", 4800)
    Ns = [150, 300, 600] if scheme != "rk6" else [100, 200, 400]
    errs = [np.max(np.abs(_final_state(arr, scheme, N) - ref)) for N in Ns]
    orders = [math.log2(errs[i] / errs[i + 1]) for i in range(len(errs) - 1)]
    p = scheme_order(scheme)
    assert all(abs(o - p) < 0.35 for o in orders), (scheme, errs, orders)


def test_compiled_and_vm_paths_agree():
    from ccl_opt.compile import compiler, is_compiled
    arr = CASES["paper-n3"]
    vm = simulate(arr, compile_c=False)
    c = simulate(arr, compile_c=True)
    assert not is_compiled(chunked_stepper(3, "rk4", 512, False).chunk)
    if compiler() is not None:
        assert is_compiled(chunked_stepper(3, "rk4", 512, True).chunk)
    np.testing.assert_allclose(c.history.values[:, :-1].astype(float), vm.history.values[:, :-1].astype(float),
                               rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("scheme", ["rk4", "rk6", "gl4"])
def test_simulator_step_with_merged_subexpressions_is_bit_identical(scheme):
    """chunked_stepper merges common subexpressions (casadi.cse); the step it runs gives
    the same bits as step_function's (both on CasADi's VM, random states)."""
    from ccl_opt.integrator import step_function
    arr = CASES["paper-n3"]
    p = build_model(3, "tension_only").layout.pack(arr)
    ref = step_function(3, scheme, "tension_only")
    one = chunked_stepper(3, scheme, 1, False, "tension_only").chunk
    rng = np.random.default_rng(7)
    for _ in range(20):
        x = np.r_[arr.stowed_angles_rad, np.zeros(3)] + 0.3 * rng.standard_normal(6)
        h = float(rng.uniform(1e-4, 2e-2))
        assert np.array_equal(np.array(one(x, p, h)).ravel(), np.array(ref(x, p, h)).ravel())


def test_bundled_chunks_are_the_separate_chunks_bit_for_bit():
    """simulate's chunks of 128, 16 and 1 steps come from one library
    (chunked_steppers, one gcc run) and step as the separately compiled chunk of each
    length does, to the last bit."""
    from ccl_opt.compile import compiler, is_compiled
    from ccl_opt.integrator import chunked_steppers
    if compiler() is None:
        pytest.skip("no C compiler")
    arr = CASES["paper-n3"]
    p = build_model(3, "tension_only").layout.pack(arr)
    st = chunked_steppers(3, "rk6", (128, 16, 1), True, "tension_only")
    assert [s.K for s in st] == [128, 16, 1] and all(is_compiled(s.chunk) for s in st)
    x = np.r_[arr.stowed_angles_rad, np.zeros(3)]
    for s in st:
        alone = chunked_stepper(3, "rk6", s.K, True, "tension_only").chunk
        assert np.array_equal(np.array(s.chunk(x, p, 0.01)), np.array(alone(x, p, 0.01)))


def test_row_is_the_summary_row():
    """Deployment.row() (read by the Monte Carlo path without building the DataFrames)
    holds what summary.iloc[0] holds, as Python scalars; the lazy frames have their columns."""
    from ccl_opt.simulation import LATCH_COLUMNS, SLACK_COLUMNS
    d = simulate(ccl_opt.paper_array(3, cable_stiffness_N_per_m=1e5, pretension_N=10.0))  # CCL-2 slack
    r = d.row()
    ref = d.summary.iloc[0].to_dict()
    assert list(r) == list(ref)
    for k, v in ref.items():
        assert type(r[k]) is type(v) and (r[k] == v or (isinstance(v, float) and math.isnan(v) and math.isnan(r[k]))), k
    assert list(d.slack_intervals.columns) == SLACK_COLUMNS and len(d.slack_intervals) > 0
    assert list(d.latches.columns) == LATCH_COLUMNS and d.latches.hinge.tolist() == [1]
    assert r["slack"] and r["slack_time_ccl2_s"] > 0 and r["slack_time_ccl1_s"] == 0.0


def test_vm_fallback_without_compiler(monkeypatch, tmp_path):
    from ccl_opt import compile as cmod
    monkeypatch.setenv("CCL_OPT_NO_COMPILE", "1")
    f = build_model(2).rhs
    assert cmod.compiled(f) is f


def test_bad_step_rejected():
    with pytest.raises(ValueError, match="dt_s"):
        simulate(CASES["paper-n3"], dt_s=-1.0)
    with pytest.raises(ValueError, match="scheme"):
        simulate(CASES["paper-n3"], scheme="euler")


def test_not_latched_when_time_runs_out():
    d = simulate(CASES["paper-n3"], t_max_s=1.0)
    assert not d.latched and math.isnan(d.row()["t_deploy_s"])


def test_derivatives_of_tension_history_match_finite_differences():
    """d dF(t_k)/d(k, pulley scale, T_f) from CasADi AD through the whole rollout against
    central differences; the NLP differentiates exactly this graph."""
    arr = ccl_opt.paper_array(3, cable_stiffness_N_per_m=3e4)
    n, N = 3, 400
    model = build_model(n)
    lay = model.layout
    F = rollout(n, N, "rk4")
    p0 = lay.pack(arr)
    z = ca.MX.sym("z", 3)  # log10 k (all CCLs), pulley scale, T_f
    p = ca.MX(p0)
    p[lay.slices["kc"]] = 10 ** z[0]
    p[lay.slices["ra"]] = z[1] * p0[lay.slices["ra"]]
    p[lay.slices["rb"]] = z[1] * p0[lay.slices["rb"]]
    x0 = np.r_[arr.stowed_angles_rad, np.zeros(n)]
    X = F(x0, p, z[2])
    dF = ca.vertcat(*[model.ccl(X[:n, k], X[n:, k], p)[0] for k in range(0, N + 1, 20)])
    g = ca.Function("g", [z], [dF])
    Jf = ca.Function("J", [z], [ca.jacobian(dF, z)])
    z0 = np.array([math.log10(3e4), 1.2, 11.0])
    J = np.array(Jf(z0))
    for j, h in enumerate([1e-6, 1e-6, 1e-6]):
        e = np.zeros(3); e[j] = h
        fd = (np.array(g(z0 + e)) - np.array(g(z0 - e))).ravel() / (2 * h)
        scale = np.max(np.abs(fd))
        assert np.max(np.abs(J[:, j] - fd)) / scale < 1e-6, j


def test_refined_peak_beats_node_sampling():
    """The parabolic refinement of a sampled peak: error falls like h^4, the node max's like h^2."""
    from ccl_opt.simulation.outputs import refined_peak as _refined_peak
    errs_node, errs_ref = [], []
    for h in (0.2, 0.1, 0.05):
        t = np.arange(0.0, 3.0, h) + 0.37 * h  # the true peak at t = 1.5 lies between nodes
        y = np.abs(np.cos(t - 1.5))
        k = int(np.argmax(y))
        peak, tp = _refined_peak(t, y, k)
        errs_node.append(1 - y[k])
        errs_ref.append(abs(1 - peak))
        assert abs(tp - 1.5) < h
    assert all(r < e for r, e in zip(errs_ref, errs_node))
    order = math.log2(errs_ref[1] / errs_ref[2])
    assert order > 3.5, errs_ref
    assert _refined_peak(np.arange(3.0), np.array([0.0, 1.0, 2.0]), 2) == (2.0, 2.0)  # end node kept


def test_prebuild_simulate_leaves_simulate_nothing_to_compile(monkeypatch, tmp_path):
    """simulate's libraries compiled up front (prebuild_simulate, gcc side by side): on
    the cold cache the simulate after it builds no symbolic Function and gives what the
    simulate of a warm cache gives."""
    from ccl_opt import compile as cmod
    from ccl_opt import integrator, simulation
    from ccl_opt.simulation import deploy, kernels
    if cmod.compiler() is None:
        pytest.skip("no C compiler")
    arr = CASES["paper-n3"]
    ref = simulate(arr).row()
    monkeypatch.setenv("CCL_OPT_CACHE", str(tmp_path))
    monkeypatch.setattr(cmod, "_MEMO", {})
    monkeypatch.setattr(deploy, "_PREBUILT", {})
    for f in (integrator.chunked_steppers, kernels.output_functions, kernels.rhs_function,
              kernels.mass_matrix_map, kernels.fast):
        f.cache_clear()
    simulation.prebuild_simulate(arr)
    assert len(list(tmp_path.glob("*_alias_*.so"))) == 4  # chunks, outputs, rhs, mass-matrix map
    built = []
    monkeypatch.setattr(cmod, "compiled_bundle", lambda *a, **k: built.append(a) or pytest.fail("compiled again"))
    r = simulate(arr).row()
    assert not built
    assert list(r) == list(ref)
    for k, v in ref.items():
        same = r[k] == v or (isinstance(v, float) and math.isnan(v) and math.isnan(r[k]))
        assert same or k == "wall_s", k
    for f in (integrator.chunked_steppers, kernels.output_functions, kernels.rhs_function,
              kernels.mass_matrix_map, kernels.fast):
        f.cache_clear()


def test_a_located_transition_is_not_found_again_at_the_restart(monkeypatch):
    """After a located transition the run restarts a hair past it (locate's bracket), where
    the switching function is ~1e-11 h g' away from 0: recomputed there it can round to the
    old side (seen on an AVX2 machine: n = 6 at k = 1e8-1e10 N/m located the same slack
    transition 2-3 times, which made the probe's runs disagree on their transitions and
    halve the step until memory ran out at k = 1e10). The side past the crossing is
    carried instead. Forced here: the restart state replaced by the one just *before* the
    crossing (on the old side for sure); each transition is still located once, at the
    same times, and the run goes on."""
    arr = ccl_opt.paper_array(3, cable_stiffness_N_per_m=1e5, pretension_N=10.0)  # CCL-2 goes slack
    p = build_model(3, "tension_only").layout.pack(arr)
    from ccl_opt.simulation import events, loop
    ref = loop.integrate(arr, p, "rk6", 0.01, 600.0, 128, True, "tension_only")
    orig = events.locate

    def before_side(*a, **k):
        tau, x, lo, hi = orig(*a, **k)
        return (tau, x, lo, (hi[0], lo[1])) if lo is not None else (tau, x, lo, hi)

    monkeypatch.setattr(events, "locate", before_side)
    tr = loop.integrate(arr, p, "rk6", 0.01, 600.0, 128, True, "tension_only",
                      max_transitions=2 * len(ref.events) + 2)
    assert [(e["kind"], e["index"], e["strand"], e["rising"]) for e in tr.events] == \
        [(e["kind"], e["index"], e["strand"], e["rising"]) for e in ref.events]
    assert len(ref.events) >= 2  # slack, the latch
    np.testing.assert_allclose([e["t_s"] for e in tr.events], [e["t_s"] for e in ref.events], rtol=1e-9)


def test_a_refinement_that_would_not_fit_in_memory_is_refused(monkeypatch):
    """The accuracy-driven step refuses a refinement whose run (with the one it is compared
    with) would take more than AUTO_MEMORY_FRACTION of the machine's memory, with an error
    that names rtol, the steps tried and the way out (dt_s), instead of halving on until the
    memory is gone. Forced here by a budget of a few bytes: paper n = 3 refines once."""
    from ccl_opt.simulation import step_control
    arr = ccl_opt.paper_array(3, cable_stiffness_N_per_m=1e5)
    row = simulate(arr).row()
    assert row["n_probe_steps"] > 1.5 * row["n_steps"]  # it refines
    monkeypatch.setattr(step_control, "AUTO_MEMORY_FRACTION", 1e-9)
    with pytest.raises(RuntimeError, match=r"no step met rtol = 0\.0001 .*steps tried.*GB.*pass dt_s"):
        simulate(arr)
    simulate(arr, dt_s=0.01, scheme="rk6")  # a fixed step is the user's choice: not limited
