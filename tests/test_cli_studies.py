"""Every example study of studies/ run through the command line, headless, into tmp_path:
the unequal-panel array, the Monte Carlo of the paper's n = 4 array, the tension sweep,
the sizing studies (reduced where marked: fewer samples, a smaller grid, fewer n; the
full size_unequal_panels run is marked slow), the engineering-decision studies (reduced
to n = 3: tolerance prices, the price of a failure target, the worst case). The paper_table3 and paper_table45
studies are run by their own tests (tests/test_studies_table*.py)."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from ccl_opt.cli import main
from ccl_opt.study.schema.loader import load_study
from ccl_opt.ideal import eq50_stiffness, max_sync_torque

STUDIES = Path(__file__).resolve().parents[1] / "studies"


def run(tmp_path: Path, name: str, expect: int = 0, **changes) -> Path:
    """Run studies/<name>.yaml with top-level keys changed, into tmp_path/<name>."""
    d = yaml.safe_load((STUDIES / f"{name}.yaml").read_text())
    d.update(changes)
    d["out"] = str(tmp_path / name)
    p = tmp_path / f"{name}.yaml"
    p.write_text(yaml.safe_dump(d, sort_keys=False), encoding="utf-8")
    assert main(["run", str(p)]) == expect
    return tmp_path / name


def test_unequal_panels(tmp_path):
    out = run(tmp_path, "unequal_panels")
    row = pd.read_csv(out / "summary.csv").iloc[0]
    arr, _ = load_study(STUDIES / "unequal_panels.yaml").array.build()
    assert arr.bodies[3].length_m == pytest.approx(1.89) and arr.bodies[2].length_m == pytest.approx(1.26)
    # the paper's rule applied to this array: Eq. 50 on its own CCL-1 maximum
    ex = max_sync_torque(arr, "exact")
    k = eq50_stiffness(float(ex.tau_max_Nm.iloc[0]), 0.05, 0.025, 2.5)
    assert row.k_ccl1_N_per_m == pytest.approx(k, rel=1e-9) and row.k_ccl3_N_per_m == pytest.approx(k, rel=1e-9)
    assert row.T0_ccl3_N == pytest.approx(abs(float(ex.tau_max_Nm.iloc[2])) / 0.05, rel=1e-9)
    assert row.latched and not row.slack and row.max_abs_async_deg < 2.5
    assert (out / "history.png").is_file()


def test_montecarlo_paper_n4_reduced(tmp_path):
    out = run(tmp_path, "montecarlo_paper_n4", samples=60)
    s = pd.read_csv(out / "summary.csv")
    assert len(s) == 60
    # the same seed: the committed 1000-sample run starts with these 60 samples, factors
    # and outcomes (the committed results are regenerated whenever the model changes)
    committed = STUDIES.parent / "results" / "montecarlo_paper_n4" / "summary.csv"
    full = pd.read_csv(committed).iloc[:60]
    assert list(s.columns) == list(full.columns)
    factors = [c for c in s.columns if c.startswith("f_")]
    pd.testing.assert_frame_equal(s[factors], full[factors], check_exact=True)
    # dt_s apart: a refined row's step is h f with f = 0.9 (rtol / est)^(1/4), est from the
    # difference of two runs' quantities (about 1e-3 of them), so the rounding differences
    # between CPUs (OpenBLAS picks its kernels by CPU: the fastest-mode eigenvalues differ in
    # the last bit between its Haswell and Prescott kernels on one machine) grow about 1000x
    # there: measured on an AVX2 machine against the committed rows (made on another), every
    # outcome within 8.3e-12 relative and dt_s of one refined row 1.24e-9, n_steps equal.
    outcomes = [c for c in s.columns if c not in factors and c != "dt_s"]
    pd.testing.assert_frame_equal(s[outcomes], full[outcomes], check_exact=False, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(s.dt_s, full.dt_s, rtol=1e-7, atol=0)
    probs = pd.read_csv(out / "probabilities.csv").set_index("event")
    assert probs.loc["slack", "count"] == int(s.slack.sum())
    assert probs.loc["not_latched", "count"] == 0
    nominal = pd.read_csv(out / "nominal.csv").iloc[0]
    assert nominal.k_ccl1_N_per_m == pytest.approx(34273.78, rel=1e-5)  # Eq. 50 at 2.5 deg, n = 4
    assert (out / "histograms.png").is_file()


def test_sweep_tension_reduced(tmp_path):
    d = yaml.safe_load((STUDIES / "sweep_tension.yaml").read_text())
    axes = d["axes"]
    axes[0]["values"] = [0.5, 2.0]
    axes[1]["values"]["num"] = 2
    out = run(tmp_path, "sweep_tension", axes=axes)
    s = pd.read_csv(out / "summary.csv")
    assert len(s) == 4
    assert list(s["array.pulley_scale"]) == [0.5, 0.5, 2.0, 2.0]
    assert list(s["array.cable.stiffness_N_per_m"]) == [1e4, 1e6, 1e4, 1e6]
    # pretension 'ideal' falls as 1/scale; larger pulleys: smaller async angle at the same k
    assert s.T0_ccl1_N.iloc[0] == pytest.approx(4 * s.T0_ccl1_N.iloc[2], rel=1e-9)
    assert s.max_abs_async_deg.iloc[2] < s.max_abs_async_deg.iloc[0]
    assert (s.max_tension_N >= s.max_abs_dF_N).all()
    assert (out / "sweep_map.png").is_file()


@pytest.mark.slow  # a reduced study run (11 s)
def test_paper_sizing_reduced(tmp_path):
    out = run(tmp_path, "paper_sizing", n_values=[3])
    summ = pd.read_csv(out / "summary.csv")
    assert list(summ.method) == ["paper", "nlp", "nlp_paper_pulleys"]
    assert summ.verified.all() and (summ[summ.method != "paper"].status == "Solve_Succeeded").all()
    comp = pd.read_csv(out / "comparison.csv")
    assert len(comp) == 2 and {"paper_k_N_per_m", "nlp_T0_N", "nlp_binding", "nlp_paper_pulleys_T0_N"} <= set(comp.columns)
    # the paper's design is what paper_design gives: one k for all CCLs from Eq. 50
    assert comp.paper_k_N_per_m.nunique() == 1
    assert (comp.nlp_paper_pulleys_radius_a_m == comp.paper_radius_a_m).all()
    for f in ("design_paper_n3.csv", "design_nlp_n3.csv", "verification_nlp_n3.csv", "active_nlp_n3.csv",
              "findings.md", "comparison.png", "history_paper_n3.png"):
        assert (out / f).is_file(), f
    text = (out / "findings.md").read_text()
    assert "| 3 |" in text and "Solve_Succeeded" in text


@pytest.mark.slow
def test_size_unequal_panels_full(tmp_path):
    out = run(tmp_path, "size_unequal_panels")
    row = pd.read_csv(out / "summary.csv").iloc[0]
    assert row.success and row.verified
    assert max(row[f"radius_a_ccl{i}_m"] for i in (1, 2, 3)) <= 0.06 + 1e-9  # max_radius
    v = pd.read_csv(out / "verification.csv")
    assert (v.margin >= -1e-9).all()


def test_size_reduced(tmp_path):
    """The size kind on the paper's n = 3 array (a few seconds)."""
    d = {"name": "sz", "kind": "size", "array": {"paper": {"n": 3}}, "max_async": "2.5 deg", "out": str(tmp_path / "sz")}
    p = tmp_path / "sz.yaml"
    p.write_text(yaml.safe_dump(d), encoding="utf-8")
    assert main(["run", str(p)]) == 0
    row = pd.read_csv(tmp_path / "sz" / "summary.csv").iloc[0]
    assert row.status == "Solve_Succeeded" and row.success and row.min_async_margin_deg >= 0
    meta = json.loads((tmp_path / "sz" / "meta.json").read_text())
    assert meta["summary"]["iterations"] == row.iterations
    for f in ("design.csv", "verification.csv", "active.csv", "warm_start.csv", "history.csv", "history.png"):
        assert (tmp_path / "sz" / f).is_file(), f


def test_size_failure_is_exit_1(tmp_path, capsys):
    """An infeasible sizing (a limit no cable within the bounds can meet) exits 1 and
    still writes its results, marked as failed."""
    d = {"name": "inf", "kind": "size", "array": {"paper": {"n": 3}}, "max_async": "0.001 deg",
         "stiffness_bounds": ["1e3 N/m", "2e3 N/m"], "pulley": "fixed", "max_refinements": 0,
         "ipopt": {"max_iter": 30}, "out": str(tmp_path / "inf")}
    p = tmp_path / "inf.yaml"
    p.write_text(yaml.safe_dump(d), encoding="utf-8")
    assert main(["run", str(p)]) == 1
    assert "criterion failed" in capsys.readouterr().err
    meta = json.loads((tmp_path / "inf" / "meta.json").read_text())
    assert meta["criteria"]["passed"] is False
    row = pd.read_csv(tmp_path / "inf" / "summary.csv").iloc[0]
    assert not row.success


@pytest.mark.slow
def test_robust_sizing_reduced(tmp_path):
    """studies/robust_sizing.yaml for n = 3 at a 5 % target (fewer samples): the three
    designs, each with its failure probability on the same independent samples; the robust
    one accepted and cheaper than the paper's rule, the nominal NLP failing."""
    out = run(tmp_path, "robust_sizing", n_values=[3], max_failure_probability="5 %", pretension_samples=400,
              execution={"workers": 2})
    summ = pd.read_csv(out / "summary.csv").set_index("method")
    assert list(summ.index) == ["paper", "nlp", "nlp_robust"]
    fp = pd.read_csv(out / "failure_probabilities.csv").set_index("method")
    assert fp.samples.nunique() == 1 and fp.seed.nunique() == 1  # one shared Monte Carlo
    assert bool(summ.loc["nlp_robust", "accepted"]) and fp.loc["nlp_robust", "p_any_upper95"] <= 0.05
    assert fp.loc["nlp", "p_any"] > 0.5  # the nominal optimum fails under the tolerances
    assert summ.loc["nlp_robust", "sum_T0_N"] < summ.loc["paper", "sum_T0_N"]
    assert "Under the hardware tolerances" in (out / "findings.md").read_text()


@pytest.mark.slow
def test_tolerance_prices_reduced(tmp_path):
    """studies/tolerance_prices_n4.yaml for n = 3 at 5 % with the pretension tolerance
    priced alone: attribution tables and plot, tolerance_prices.csv with its two re-sizes."""
    out = run(tmp_path, "tolerance_prices_n4", array={"paper": {"n": 3}}, max_failure_probability="5 %",
              pretension_samples=400, scenario_samples=200, robust_starts=1, tolerance_prices=["pretension"],
              verification_samples=1200)
    tp = pd.read_csv(out / "tolerance_prices.csv")
    assert list(tp["item"]) == ["pretension", "pulley_scale_bounds"] and tp.accepted.all()
    items = pd.read_csv(out / "attribution_items.csv")
    assert set(items["item"]) == {"mass", "inertia", "spring", "cable_stiffness", "pretension"}
    assert (out / "attribution.png").is_file()
    assert "tolerance_prices.csv" in (out / "report.html").read_text()


@pytest.mark.slow
def test_price_of_failure_target_reduced(tmp_path):
    """studies/price_of_failure_target_n4.yaml for n = 3 at two targets: one accepted
    design per point, the tighter target the heavier (verified by its own Monte Carlo)."""
    d = yaml.safe_load((STUDIES / "price_of_failure_target_n4.yaml").read_text())
    d["study"].update(array={"paper": {"n": 3}}, pretension_samples=400, robust_starts=1)
    d["axes"] = [{"path": "max_failure_probability", "values": ["10 %", "1 %"]}]
    d["out"] = str(tmp_path / "p")
    p = tmp_path / "p.yaml"
    p.write_text(yaml.safe_dump(d, sort_keys=False), encoding="utf-8")
    assert main(["run", str(p)]) == 0
    s = pd.read_csv(tmp_path / "p" / "summary.csv")
    assert len(s) == 2 and s.accepted.all()
    assert (s.p_any_upper95 <= s.max_failure_probability).all()
    assert s.sum_T0_N.iloc[1] > s.sum_T0_N.iloc[0]


@pytest.mark.slow
def test_worst_case_reduced(tmp_path):
    """studies/worst_case_n4.yaml for n = 3: the worst-case design holds (no violation the
    search found, no failure among the check's fresh samples and axis extremes) and costs
    more than the probabilistic design it started from."""
    out = run(tmp_path, "worst_case_n4", array={"paper": {"n": 3}})
    s = pd.read_csv(out / "summary.csv").iloc[0]
    assert bool(s.worst_case_holds) and s.worst_case_check_failures == 0 and s.worst_case_check_axis_failures == 0
    assert s.worst_case_best_violation <= 1.0
    assert s.sum_T0_N > s.probabilistic_sum_T0_N
    box = pd.read_csv(out / "worst_case_box.csv")
    assert len(box) == 13 and box.lower.min() == pytest.approx(0.7) and box.upper.max() == pytest.approx(1.3)
    assert (out / "worst_case_history.csv").is_file()


@pytest.mark.slow
def test_size_locked_wing_regenerates_its_committed_design(tmp_path):
    """studies/size_locked_wing.yaml (a user's own 5-body wing: perfect locks, bearing
    friction, 60 mm pulleys) is a regression case: the run passes (its design verified by
    re-simulation, every margin >= 0) and regenerates the committed design. Here it does so
    to 1e-9; but this design is sensitive to rounding (a 1e-12 change of the yoke length
    gives the 55.63 N optimum: the strict xfail in tests/test_sizing_search.py), so on a CPU
    that rounds otherwise the test accepts a verified design within that measured spread
    (6.2 %, so within 7 %) and says which one it got."""
    out = run(tmp_path, "size_locked_wing")
    row = pd.read_csv(out / "summary.csv").iloc[0]
    ref = pd.read_csv(STUDIES.parent / "results" / "size_locked_wing" / "summary.csv").iloc[0]
    assert row.success and row.verified
    assert row.min_async_margin_deg >= 0 and row.min_slack_margin_N >= 0
    same = row.sum_T0_N == pytest.approx(ref.sum_T0_N, rel=1e-9) and all(
        row[f"k_ccl{i}_N_per_m"] == pytest.approx(ref[f"k_ccl{i}_N_per_m"], rel=1e-9) for i in range(1, 5))
    assert same or abs(row.sum_T0_N / ref.sum_T0_N - 1) <= 0.07, (row.sum_T0_N, ref.sum_T0_N)
    print(f"\nsize_locked_wing: {row.sum_T0_N:.4f} N ({'the committed design' if same else 'another optimum'})")


@pytest.mark.slow
def test_robust_locked_wing_reduced(tmp_path):
    """studies/robust_locked_wing.yaml reduced (a 10 % target, small Monte Carlos, one start;
    the nominal search as in the study: a smaller one left polishes of many minutes): robust sizing of an array whose lock plan changes with the
    stiffness runs through its rounds (a re-planned scenario once broke the stiffness lift)
    and its design is accepted by its own independent verification."""
    out = run(tmp_path, "robust_locked_wing", max_failure_probability="10 %", pretension_samples=400,
              scenario_samples=200, robust_starts=1, history_rows=0)
    row = pd.read_csv(out / "summary.csv").iloc[0]
    assert row.success and row.accepted
    assert row.p_any_upper95 <= 0.10
    assert row.verification_samples == 167 and (out / "verification_mc.csv").is_file()  # 10 failures allowed at 10 %
