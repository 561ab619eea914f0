"""The paper_table45 study: Eq. 50's stiffness in the flexible model (Tables 4-5) and the
stiffness-convergence table, run on a reduced case; the loader's checks of its fields."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from ccl_opt import study
from ccl_opt.paper import table45 as studies
from ccl_opt.array import paper_array
from ccl_opt.cli import main
from ccl_opt.paper.table45 import DEFAULT_K_VALUES_N_PER_M, TABLE45_ASYNC_DEG, PaperTable45Study
from ccl_opt.study.schema.loader import StudyError, load_study, study_json_schema
from ccl_opt.ideal import eq50_stiffness, max_sync_torque
from ccl_opt.paper.data import table4, table5
from ccl_opt.simulation import simulate

TABLE45_COLUMNS = [
    "n", "async_design_deg", "sizing_method",
    "k_eq50_N_per_m", "k_eq50_exact_N_per_m", "k_eq50_cubic_N_per_m", "k_eq50_paper_tau_N_per_m",
    "ideal_tau_ccl1_exact_Nm", "ideal_tau_ccl1_cubic_Nm", "ideal_theta1_ccl1_exact_deg",
    "flex_max_abs_tau_ccl1_Nm", "flex_theta1_at_max_tau_ccl1_deg", "flex_t_at_max_tau_ccl1_s",
    "flex_early_max_abs_tau_ccl1_Nm", "ideal_tau_ccl1_at_release_Nm",
    "flex_late_max_abs_tau_ccl1_Nm", "flex_tau_ccl1_at_ideal_peak_Nm",
    "rel_error_pct", "abs_rel_error_pct", "rel_error_vs_cubic_pct", "late_rel_error_pct",
    "flex_max_abs_async_deg", "flex_max_abs_async_ccl", "flex_max_abs_async_ccl1_deg", "async_reached_over_design",
    "paper_table4_ideal_Nm", "paper_table4_tau_ccl1_Nm", "paper_rel_error_pct", "paper_table5_pct",
    "dev_flex_vs_paper_table4_pct",
]
PER_CCL = ["ideal_max_abs_tau_ccl{i}_Nm", "flex_max_abs_tau_ccl{i}_Nm", "flex_max_abs_async_ccl{i}_deg",
           "eq50_async_ccl{i}_deg", "slack_ccl{i}"]
CONVERGENCE_COLUMNS = [
    "n", "ccl", "k_N_per_m", "damping", "cable_damping_ratio", "c_Ns_per_m",
    "ideal_tau_max_Nm", "flex_max_abs_tau_Nm", "rel_error_pct", "abs_rel_error_pct",
    "late_max_abs_dev_Nm", "mid_max_abs_dev_Nm", "flex_max_abs_async_deg", "energy_rel_error", "dt_s",
]
K_SMALL = [1.0e5, 1.0e7, 1.0e8]


def write_study(tmp_path: Path, text: str, name: str = "study.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def small_study(tmp_path: Path, name: str = "t45small") -> Path:
    return write_study(
        tmp_path,
        f"name: {name}\nkind: paper_table45\nn_values: [3]\nasync_deg: [2.5]\n"
        f"convergence_n_values: [3]\nk_values_N_per_m: [1.0e5, 1e7, 1.0e8]\nrate_fit_min_k_N_per_m: 1e7\n"
        f"history: {{n: 3, async_deg: 2.5}}\nout: {tmp_path / 'results' / name}\n",
        f"{name}.yaml",
    )


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("t45")
    return study.execute(load_study(small_study(tmp)))


# -- the study ----------------------------------------------------------------------------------
def test_files_and_meta(small_run):
    out = small_run.path
    assert small_run.passed, small_run.failures
    for f in ("table45.csv", "convergence.csv", "convergence_rates.csv", "damping.csv", "findings.md",
              "history_n3_async2.5.csv", "history_n3_async2.5.png", "convergence.png", "meta.json",
              "study.resolved.yaml"):
        assert (out / f).is_file(), f
    for f in ("history_n3_async2.5.png", "convergence.png"):
        assert (out / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    meta = json.loads((out / "meta.json").read_text())
    assert meta["study"] == {"name": "t45small", "kind": "paper_table45"}
    assert meta["criteria"]["passed"] is True
    assert "sqrt(2 k m_eff,i)" in meta["damping_formula"]
    assert isinstance(meta["summary"]["claim_error_below_5pct_for_async_le_2p5deg_holds"], bool)
    resolved = yaml.safe_load((out / "study.resolved.yaml").read_text())
    assert resolved["k_values_N_per_m"] == K_SMALL and resolved["cable_damping_ratio"] == 0.02
    text = (out / "findings.md").read_text()
    assert "**Verdict: the claim" in text and "## Convergence with k" in text
    hist = pd.read_csv(out / "history_n3_async2.5.csv")
    assert {"t_s", "theta1_deg", "dF_ccl1_N", "async_ccl2_deg", "ideal_dF_ccl1_N", "damped_dF_ccl1_N"} <= set(hist.columns)
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]


def test_table45_columns_and_paper_values(small_run):
    df = pd.read_csv(small_run.path / "table45.csv")
    assert list(df.columns[: len(TABLE45_COLUMNS)]) == TABLE45_COLUMNS
    assert {c.format(i=i) for c in PER_CCL for i in (1, 2)} <= set(df.columns)
    assert {"damped_flex_max_abs_tau_ccl1_Nm", "damped_rel_error_pct", "ccl1_period_deployed_s",
            "ideal_pulse_fwhm_s"} <= set(df.columns)
    assert len(df) == 1
    r = df.iloc[0]
    assert (r.n, r.async_design_deg) == (3, 2.5)
    # the paper's numbers are copied, not recomputed
    t4, t5 = table4(), table5()
    assert r.paper_table4_tau_ccl1_Nm == t4[(t4.n == 3) & (t4.async_deg == 2.5)].tau_ccl1_max_abs_Nm.item()
    assert r.paper_table4_ideal_Nm == t4[(t4.n == 3) & (t4.async_deg == 0.0)].tau_ccl1_max_abs_Nm.item()
    assert r.paper_table5_pct == t5[(t5.n == 3) & (t5.async_deg == 2.5)].rel_error_pct.item()
    # errors are what they claim to be
    ideal = abs(r.ideal_tau_ccl1_exact_Nm)
    assert r.rel_error_pct == pytest.approx(100 * (r.flex_max_abs_tau_ccl1_Nm - ideal) / ideal)
    assert r.abs_rel_error_pct == pytest.approx(abs(r.rel_error_pct))
    assert r.paper_rel_error_pct == pytest.approx(100 * (r.paper_table4_tau_ccl1_Nm - r.paper_table4_ideal_Nm) / r.paper_table4_ideal_Nm)
    assert r.flex_max_abs_async_deg == pytest.approx(max(r.flex_max_abs_async_ccl1_deg, r.flex_max_abs_async_ccl2_deg))
    assert r.async_reached_over_design == pytest.approx(r.flex_max_abs_async_deg / 2.5)
    assert r.latched and r.energy_rel_error < 1e-6


def test_eq50_k_is_that_of_the_exact_max_and_the_flexible_run_is_simulate(small_run):
    r = pd.read_csv(small_run.path / "table45.csv").iloc[0]
    arr = paper_array(3)
    ra, rb = arr.ccls[0].radius_a_m, arr.ccls[0].radius_b_m
    ex = float(max_sync_torque(arr, "exact").tau_max_Nm.iloc[0])
    cu = float(max_sync_torque(arr, "cubic").tau_max_Nm.iloc[0])
    assert r.ideal_tau_ccl1_exact_Nm == pytest.approx(ex, rel=1e-10)
    assert r.k_eq50_N_per_m == pytest.approx(eq50_stiffness(ex, ra, rb, 2.5), rel=1e-10)
    assert r.k_eq50_exact_N_per_m == r.k_eq50_N_per_m
    assert r.k_eq50_cubic_N_per_m == pytest.approx(eq50_stiffness(cu, ra, rb, 2.5), rel=1e-10)
    assert r.k_eq50_paper_tau_N_per_m == pytest.approx(eq50_stiffness(r.paper_table4_ideal_Nm, ra, rb, 2.5), rel=1e-10)
    # the flexible columns are simulate(paper_array(n).with_ccls(stiffness_N_per_m=k)); T0 only sets slack flags
    scheme = yaml.safe_load((small_run.path / "study.resolved.yaml").read_text())["scheme"]
    s = simulate(arr.with_ccls(stiffness_N_per_m=r.k_eq50_N_per_m), scheme=scheme).row()
    assert r.flex_max_abs_tau_ccl1_Nm == pytest.approx(s["max_abs_tau_ccl1_Nm"], rel=1e-9)
    assert r.flex_max_abs_async_ccl2_deg == pytest.approx(s["max_abs_async_ccl2_deg"], rel=1e-9)
    assert r.t_deploy_s == pytest.approx(s["t_deploy_s"], rel=1e-10)  # CSV: 12 digits


def test_convergence_columns_and_damping(small_run):
    conv = pd.read_csv(small_run.path / "convergence.csv")
    assert set(CONVERGENCE_COLUMNS) <= set(conv.columns)
    assert len(conv) == len(K_SMALL) * 2 * 2  # k x damping x CCL
    assert sorted(conv.k_N_per_m.unique()) == K_SMALL
    assert set(conv.damping) == {"none", "zeta"}
    und = conv[conv.damping == "none"]
    assert (und.c_Ns_per_m == 0).all() and (und.energy_rel_error < 1e-6).all()
    # the damping is c_i = zeta sqrt(2 k m_eff,i)
    dmp = conv[conv.damping == "zeta"]
    for k in K_SMALL:
        c = studies.cable_damping(paper_array(3).with_ccls(stiffness_N_per_m=k), 0.02)
        assert dmp[dmp.k_N_per_m == k].sort_values("ccl").c_Ns_per_m.to_numpy() == pytest.approx(c, rel=1e-10)
    # the step adapts to the cable: k = 1e8 runs at a smaller step than 1e5
    assert und[und.k_N_per_m == 1e8].dt_s.iloc[0] < und[und.k_N_per_m == 1e5].dt_s.iloc[0]
    r = conv.iloc[0]
    assert r.rel_error_pct == pytest.approx(100 * (r.flex_max_abs_tau_Nm - abs(r.ideal_tau_max_Nm)) / abs(r.ideal_tau_max_Nm))
    rates = pd.read_csv(small_run.path / "convergence_rates.csv")
    assert {"n", "ccl", "damping", "metric", "slope_log_error_per_log_k", "r2", "points"} <= set(rates.columns)
    assert (rates.k_min_N_per_m == 1e7).all() and (rates.points == 2).all()
    damp = pd.read_csv(small_run.path / "damping.csv")
    assert {"n", "k_N_per_m", "theta1_deg", "mode", "period_s", "damping_ratio"} <= set(damp.columns)


def test_damping_ratio_is_exact_for_one_ccl():
    """n = 2 (one CCL), hinge springs left out: the single cable mode at the deployed
    configuration has exactly the damping ratio zeta and the period of ccl_period_s."""
    arr = paper_array(2).with_ccls(stiffness_N_per_m=3e5)
    arr = arr.with_ccls(damping_Ns_per_m=studies.cable_damping(arr, 0.03))
    md = studies.modal_damping(arr, 0.0)
    assert len(md) == 1
    assert md.damping_ratio.iloc[0] == pytest.approx(0.03, rel=1e-9)
    undamped_period = studies.ccl_period_s(arr, 0)
    assert md.period_s.iloc[0] == pytest.approx(undamped_period, rel=1e-9)  # 2 pi/|lambda| = 2 pi/omega_n
    assert studies.cable_periods_s(arr, 0.0) == pytest.approx([undamped_period], rel=1e-9)


def test_convergence_rate_fit_on_synthetic_data():
    ks = np.array([1e6, 1e7, 1e8, 1e9])
    rows = []
    for k in ks:
        for damping, err in (("zeta", 3e8 / k), ("none", 4.0)):
            rows.append(dict(n=3, ccl=1, damping=damping, k_N_per_m=k, abs_rel_error_pct=err,
                             late_max_abs_dev_rel_pct=err * 2))
    r = studies.convergence_rates(pd.DataFrame(rows), 1e7).set_index(["damping", "metric"])
    assert r.loc[("zeta", "abs_rel_error_pct"), "slope_log_error_per_log_k"] == pytest.approx(-1.0)
    assert r.loc[("zeta", "abs_rel_error_pct"), "points"] == 3
    assert r.loc[("none", "abs_rel_error_pct"), "slope_log_error_per_log_k"] == pytest.approx(0.0, abs=1e-12)


# -- loader ---------------------------------------------------------------------------------------
BASE = "name: s\nkind: paper_table45\n"


@pytest.mark.parametrize(
    "text, field, words",
    [
        (BASE + "async_deg: [0.5, 0]\n", "async_deg[1]", ["= 0", "greater than 0", "line 3"]),
        (BASE + "async_deg: [0.5, 12.0]\n", "async_deg[1]", ["= 12.0", "less than or equal to 10"]),
        (BASE + "async_deg: [0.5, true]\n", "async_deg[1]", ["True", "not the boolean"]),
        (BASE + "async_deg: [1.0, 1.0]\n", "async_deg", ["at most once"]),
        (BASE + "async_deg: [.nan]\n", "async_deg[0]", ["finite"]),
        (BASE + "async_deg: []\n", "async_deg", ["at least 1"]),
        (BASE + "n_values: [2, 3]\n", "n_values[0]", ["= 2", "greater than or equal to 3"]),
        (BASE + "k_values_N_per_m: [1.0e5, 1.0e4]\n", "k_values_N_per_m", ["strictly increasing"]),
        (BASE + "k_values_N_per_m: [1.0e5, 1e11]\n", "k_values_N_per_m[1]", ["'1e11'", "less than or equal to 1"]),
        (BASE + "k_values_N_per_m: [1.0e5, -3.0]\n", "k_values_N_per_m[1]", ["greater than or equal to 1000"]),
        (BASE + "k_values_N_per_m: [1.0e5, stiff]\n", "k_values_N_per_m[1]", ["'stiff'", "number"]),
        (BASE + "cable_damping_ratio: 0\n", "cable_damping_ratio", ["= 0", "greater than 0", "line 3"]),
        (BASE + "cable_damping_ratio: 0.8\n", "cable_damping_ratio", ["= 0.8", "less than or equal to 0.5"]),
        (BASE + "rate_fit_min_k_N_per_m: 1.0e12\n", "rate_fit_min_k_N_per_m", ["at least 2", "leaves 0"]),
        (BASE + "late_window_theta1_deg: 50\n", "late_window_theta1_deg", ["less than 45"]),
        (BASE + "history: {n: 7}\n", "history.n", ["= 7", "less than or equal to 6"]),
        (BASE + "history: {n: 4, angle: 2}\n", "history.angle", ["unknown key"]),
        (BASE + "sizing_method: quartic\n", "sizing_method", ["'quartic'", "'exact' or 'cubic'"]),
        (BASE + "table45_damped: yes please\n", "table45_damped", ["boolean"]),
        (BASE + "pretension_N: -5\n", "pretension_N", ["greater than 0"]),
        (BASE + "dt_s: 0.5\n", "dt_s", ["less than or equal to 0.01"]),
        (BASE + "scheme: euler\n", "scheme", ["'rk4'"]),
        (BASE + "convergence_n_values: [3, 3]\n", "convergence_n_values", ["at most once"]),
        (BASE + "k_value_N_per_m: [1.0e5]\n", "k_value_N_per_m", ["unknown key", "k_values_N_per_m"]),
    ],
)
def test_loader_errors_name_the_field(tmp_path, text, field, words):
    p = write_study(tmp_path, text)
    with pytest.raises(StudyError) as ei:
        load_study(p)
    err = ei.value
    msg = str(err)
    assert err.path == field, msg
    assert f"{field} " in msg or f"{field}:" in msg
    assert "\n" not in msg
    for w in words:
        if w.startswith("line "):
            assert err.line == int(w.split()[1]) or f":{w.split()[1]}:" in msg
        else:
            assert w in msg, (w, msg)


def test_defaults_and_schema():
    s = PaperTable45Study(name="x", kind="paper_table45")
    assert s.n_values == [3, 4, 5, 6]
    assert s.async_deg == list(TABLE45_ASYNC_DEG) == [0.5, 1.0, 1.5, 2.0, 2.5, 3.0]
    assert s.k_values_N_per_m == list(DEFAULT_K_VALUES_N_PER_M)
    assert s.k_values_N_per_m[0] == 1e4 and s.k_values_N_per_m[-1] == 1e10 and len(s.k_values_N_per_m) == 13
    assert s.sizing_method == "exact" and s.cable_damping_ratio == 0.02 and s.pretension_N is None
    assert (s.history.n, s.history.async_deg) == (4, 2.5)
    props = json.dumps(study_json_schema())
    for key in ("paper_table45", "k_values_N_per_m", "cable_damping_ratio", "async_deg"):
        assert key in props


def test_committed_study_file_validates(capsys):
    p = Path(__file__).resolve().parents[1] / "studies" / "paper_table45.yaml"
    s = load_study(p)
    assert s.kind == "paper_table45" and s.name == "paper_table45"
    assert s.n_values == [3, 4, 5, 6] and s.async_deg == [0.5, 1.0, 1.5, 2.0, 2.5, 3.0]
    assert min(s.k_values_N_per_m) == 1e4 and 1e8 in s.k_values_N_per_m
    assert set(s.convergence_n_values) >= {3, 6}
    assert main(["validate", str(p)]) == 0
    assert "paper_table45" in capsys.readouterr().out
