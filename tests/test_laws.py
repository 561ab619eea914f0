"""The force laws and the schemes as objects (ccl_opt.laws, ccl_opt.integrator): Eq. 29
written once serves the model, the switching rows and the NLP's node outputs; a new cable
law and a new scheme are one class each, registered, and simulate, its accuracy-driven
step and the ensemble engine run them."""

import math

import casadi as ca
import numpy as np
import pytest

import ccl_opt
from ccl_opt.integrator import SCHEMES, Scheme, register_scheme, scheme_order
from ccl_opt.laws import CABLE_LAWS, CableLaw, ccl_parameters, eq29, register_cable_law
from ccl_opt.model import build_model
from ccl_opt.simulation import simulate
from ccl_opt.simulation.ensemble import simulate_rows


class SoftCompressionLaw(CableLaw):
    """A toy law: a strand that pushes with eps times its stiffness when it would go slack
    (eps = 0: the tension-only law; eps = 1: the linear law with located kinks)."""

    clips = True

    def __init__(self, eps: float):
        self.eps = float(eps)
        self.name = f"soft_compression_{round(100 * eps)}"

    def clip(self, T, P):
        return (1.0 - self.eps) * ca.fmax(0, -T)

    def energy(self, stretch, P):
        s_el = -stretch
        e = 0
        for T in (P["T0"] + P["kc"] * s_el, P["T0"] - P["kc"] * s_el):
            e = e + ca.fmax(0, T) ** 2 + self.eps * ca.fmin(0, T) ** 2
        return ca.sum1((e - 2 * P["T0"] ** 2) / (2 * P["kc"]))


class Kutta3(Scheme):
    """A toy scheme: Kutta's third-order method."""

    name, order, auto_step_rad = "kutta3", 3, 0.1

    def step(self, f, x, p, h):
        k1 = f(x, p)
        k2 = f(x + h / 2 * k1, p)
        k3 = f(x - h * k1 + 2 * h * k2, p)
        return x + h / 6 * (k1 + 4 * k2 + k3)


@pytest.fixture(scope="module")
def toys():
    laws = [register_cable_law(SoftCompressionLaw(e)) for e in (0.0, 0.5)]
    scheme = register_scheme(Kutta3())
    yield laws, scheme
    for law in laws:
        CABLE_LAWS.pop(law.name, None)
    SCHEMES.pop(scheme.name, None)


def test_eq29_once_for_model_switching_rows_and_nlp_outputs():
    arr = ccl_opt.paper_array(4).with_ccls(damping_Ns_per_m=[3.0, 5.0, 7.0])
    model = build_model(4)
    p = model.layout.pack(arr)
    rng = np.random.default_rng(2)
    X = rng.standard_normal((8, 5))
    dF_model = np.column_stack([np.array(model.ccl(X[:4, j], X[4:, j], p)[0]).ravel() for j in range(5)])
    asyn_model = np.column_stack([np.array(model.ccl(X[:4, j], X[4:, j], p)[2]).ravel() for j in range(5)])
    # numpy, the simulator's switching rows (dF linear in the state: its row times X)
    P = ccl_parameters(arr)
    asyn, _, dF = eq29(X[:4], X[4:], P)
    np.testing.assert_allclose(dF, dF_model, rtol=1e-14, atol=1e-12)
    rows = CABLE_LAWS["tension_only"].strand_rows(arr)
    np.testing.assert_allclose(np.array([r.a for r in rows[::2]]) @ X, dF_model, rtol=1e-14, atol=1e-12)
    assert [r.b for r in rows] == [c.pretension_N for c in arr.ccls for _ in (1, -1)]
    assert CABLE_LAWS["linear"].strand_rows(arr) == []
    # CasADi MX matrices of nodes, as the sizing NLP calls it
    th, dth = ca.MX.sym("th", 4, 5), ca.MX.sym("dth", 4, 5)
    Pm = {k: ca.MX.sym(k, 3) for k in ("kc", "ra", "rb", "cc")}
    a_s, dF_s = CABLE_LAWS["linear"].node_outputs(th, dth, Pm)
    f = ca.Function("f", [th, dth] + list(Pm.values()), [a_s, dF_s])
    a_v, dF_v = f(X[:4], X[4:], *[P[k] for k in Pm])
    np.testing.assert_allclose(np.array(dF_v), dF_model, rtol=1e-14, atol=1e-12)
    np.testing.assert_allclose(np.array(a_v), asyn_model, rtol=1e-14, atol=1e-14)


def test_a_new_cable_law_is_one_class(toys):
    """eps = 0 is the tension-only law: every place that uses a law uses the object (the
    strands, the force, the energy, the switching rows, the slack intervals), so simulate
    gives the same deployment bit for bit; eps = 0.5 is another law, simulated with its
    transitions located and its energy balanced."""
    (zero, half), _ = toys
    arr = ccl_opt.paper_array(3, cable_stiffness_N_per_m=1e5, pretension_N=10.0)  # CCL-2 goes slack
    ref = simulate(arr, cable_law="tension_only")
    d0 = simulate(arr, cable_law=zero.name)
    r0, rr = d0.row(), ref.row()
    assert rr["slack"] and rr["n_transitions"] >= 1
    for k in rr:
        if k not in ("wall_s", "cable_law"):
            assert r0[k] == rr[k] or (isinstance(rr[k], float) and math.isnan(rr[k]) and math.isnan(r0[k])), k
    assert d0.slack_intervals.equals(ref.slack_intervals)
    d5 = simulate(arr, cable_law=half.name)
    r5 = d5.row()
    assert r5["n_transitions"] >= 1 and r5["energy_rel_error"] <= 1e-6
    assert r5["max_abs_dF_ccl2_N"] != pytest.approx(rr["max_abs_dF_ccl2_N"], rel=1e-3)  # another law
    # a strand below 0 pushes with half its stiffness: T+- = (T0 +- dF) / 2 there
    h = d5.history
    pushed = 0
    for col, sg in (("T_plus_ccl2_N", 1.0), ("T_minus_ccl2_N", -1.0)):
        lin = 10.0 + sg * h["dF_ccl2_N"]
        below = lin < -1e-6
        pushed += int(below.sum())
        np.testing.assert_allclose(h.loc[below, col], 0.5 * lin[below], rtol=1e-12)
        np.testing.assert_allclose(h.loc[lin > 1e-6, col], lin[lin > 1e-6], rtol=1e-12)
    assert pushed > 0
    # the ensemble engine decides a taut sample under the new law, with simulate's row
    taut = arr.with_ccls(pretension_N=200.0)
    row = simulate_rows([taut], cable_law=half.name)[0]
    assert row is not None and row["t_deploy_s"] == pytest.approx(simulate(taut, cable_law=half.name).row()["t_deploy_s"],
                                                                  rel=1e-12)


def test_a_new_scheme_is_one_class(toys):
    """Kutta's third-order method: its order is measured (fixed steps), and the
    accuracy-driven step, from its auto step, meets rtol against a fine reference."""
    _, scheme = toys
    assert scheme_order("kutta3") == 3
    arr = ccl_opt.paper_array(3, cable_stiffness_N_per_m=1e4)
    ref = simulate(arr, dt_s=0.0025, scheme="rk6", cable_law="linear").row()
    errs = [abs(simulate(arr, dt_s=h, scheme="kutta3", cable_law="linear").row()["t_deploy_s"] - ref["t_deploy_s"])
            for h in (0.04, 0.02)]
    assert 2.6 <= math.log2(errs[0] / errs[1]) <= 3.4
    d = simulate(arr, scheme="kutta3", cable_law="linear")
    r = d.row()
    assert r["scheme"] == "kutta3" and r["step_rule"] == "auto" and r["est_rel_error"] <= 1e-4
    keys = ["t_deploy_s"] + [f"max_abs_dF_ccl{i}_N" for i in (1, 2)]
    assert max(abs(r[k] - ref[k]) / ref[k] for k in keys) <= 1e-4


def test_unknown_law_or_scheme_names_the_field():
    with pytest.raises(ValueError, match="field 'cable_law' = 'rubber'"):
        simulate(ccl_opt.paper_array(3), cable_law="rubber")
    with pytest.raises(ValueError, match="field 'scheme' = 'rk9'"):
        simulate(ccl_opt.paper_array(3), scheme="rk9")
    with pytest.raises(ValueError, match="field 'cable_law' = 'smooth'"):
        simulate(ccl_opt.paper_array(3), cable_law="smooth")
    with pytest.raises(ValueError, match="a cable law named 'linear' exists"):
        register_cable_law(type("Other", (CableLaw,), {"name": "linear"})())
