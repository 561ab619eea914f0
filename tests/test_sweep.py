"""Sweeps: expansion of the grid (order, zip, ranges with units), paths into any field of
the inner study (defaults and list items included), every point validated, any kind
inside (simulate, ideal, montecarlo), one summary row per point that equals the kind
run on its own, per-case files, the sweep map."""

import json

import numpy as np
import pandas as pd
import pytest
import yaml

from ccl_opt import study as studies
from ccl_opt.array import DEG, paper_array
from ccl_opt.study.execution.cases import simulate_case
from ccl_opt.study.schema.loader import StudyError, sweep_cases, validate_study
from ccl_opt.study.schema.kinds import RangeSpec, get_path, set_path


def sweep(axes, study=None, **kw):
    d = {"name": "sw", "kind": "sweep",
         "study": study or {"kind": "simulate", "array": {"paper": {"n": 3}, "cable": {"stiffness": "3e4 N/m",
                                                                                       "pretension": "40 N"}},
                            "history_rows": 50},
         "axes": axes, **kw}
    return validate_study(d)


def test_grid_order_first_axis_slowest_and_zip():
    s = sweep([{"path": "array.pulley_scale", "values": [0.5, 1.0]},
               {"path": "array.cable.stiffness", "values": ["1e4 N/m", "2e4 N/m", "3e4 N/m"]}])
    pts = sweep_cases(s)
    assert [p["index"] for p in pts] == [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 2)]
    assert [p["study"].array.pulley_scale for p in pts] == [0.5] * 3 + [1.0] * 3
    assert [p["study"].array.cable.stiffness for p in pts] == [1e4, 2e4, 3e4] * 2
    z = sweep([{"path": "array.pulley_scale", "values": [0.5, 1.0]},
               {"path": "max_async", "values": ["1 deg", "2 deg"]}], mode="zip")
    pz = sweep_cases(z)
    assert [(p["study"].array.pulley_scale, round(p["study"].max_async / DEG, 12)) for p in pz] == [(0.5, 1.0), (1.0, 2.0)]


def test_ranges_with_units_and_log_spacing():
    assert RangeSpec(start="1e4 N/m", stop="1e6 N/m", num=3, spacing="log").values() == ["10000.0 N/m", "100000.0 N/m",
                                                                                         "1000000.0 N/m"]
    assert RangeSpec(start=0.5, stop=2.0, num=4).values() == [0.5, 1.0, 1.5, 2.0]
    assert RangeSpec(start="1 deg", stop="3 deg", num=3).values() == ["1.0 deg", "2.0 deg", "3.0 deg"]
    s = sweep([{"path": "array.cable.stiffness", "values": {"start": "10 N/mm", "stop": "30 N/mm", "num": 3}}])
    assert [p["study"].array.cable.stiffness for p in sweep_cases(s)] == pytest.approx([1e4, 2e4, 3e4])


def test_paths_into_defaults_and_list_items():
    # array.cable is left to its default in the paper form: the path still reaches it
    s = sweep([{"path": "array.cable.pretension", "values": ["10 N", "ideal"]}],
              study={"kind": "simulate", "array": {"paper": {"n": 3}}})
    pts = sweep_cases(s)
    assert pts[0]["study"].array.cable.pretension == 10.0 and pts[1]["study"].array.cable.pretension == "ideal"
    assert pts[0]["study"].array.cable.stiffness == 1e5  # the default stays
    s2 = sweep([{"path": "array.overrides[0].length", "values": ["1.5 m", "1.8 m"]}],
               study={"kind": "ideal", "array": {"paper": {"n": 3}, "overrides": [{"body": 3, "length": "1.26 m",
                                                                                    "com": "0.63 m"}]}})
    lengths = [p["study"].array.build()[0].bodies[2].length_m for p in sweep_cases(s2)]
    assert lengths == [1.5, 1.8]
    d = {"a": {"b": None}}
    set_path(d, "a.b.c", 1)
    set_path(d, "a.l", 2)
    assert d == {"a": {"b": {"c": 1}, "l": 2}}
    with pytest.raises(IndexError):
        set_path({"x": []}, "x[2]", 1)
    assert get_path(pts[0]["study"], "array.cable.pretension") == 10.0


def test_point_errors_name_the_value():
    with pytest.raises(StudyError) as ei:
        sweep([{"path": "array.cable.stiffness", "values": ["1e4 N/m", "-1 N/m"]}])
    assert ei.value.path == "axes[0].values[1]" and "'-1 N/m'" in str(ei.value)
    with pytest.raises(StudyError) as ei:
        sweep([{"path": "array.pulley_scale", "values": [1.0]}, {"path": "array.nope", "values": [1]}])
    assert ei.value.path == "axes[1].path"


def _run(tmp_path, s):
    return studies.execute(s, tmp_path / s.name, workers=1)


def test_simulate_sweep_rows_are_the_single_runs(tmp_path):
    s = sweep([{"path": "array.pulley_scale", "values": [0.5, 1.5]},
               {"path": "array.cable.stiffness", "values": ["1e4 N/m", "1e5 N/m"]}])
    out = _run(tmp_path, s)
    assert out.passed, out.failures
    summ = pd.read_csv(out.path / "summary.csv")
    assert len(summ) == 4 and list(summ.case) == [1, 2, 3, 4]
    assert list(summ["array.pulley_scale"]) == [0.5, 0.5, 1.5, 1.5]
    assert list(summ["array.cable.stiffness_N_per_m"]) == [1e4, 1e5, 1e4, 1e5]
    for _, r in summ.iterrows():
        arr = paper_array(3, cable_stiffness_N_per_m=r["array.cable.stiffness_N_per_m"], pretension_N=40.0)
        ref = simulate_case(dict(array=arr.scaled_pulleys(r["array.pulley_scale"]), max_async_rad=2.5 * DEG,
                                 history_rows=0))["row"]
        assert r.max_abs_dF_N == pytest.approx(ref["max_abs_dF_N"], rel=1e-10)
        assert r.max_abs_async_deg == pytest.approx(ref["max_abs_async_deg"], rel=1e-10)
    for cid in summ.case_id:
        h = pd.read_csv(out.path / "cases" / cid / "history.csv")
        assert len(h) <= 50 and {"t_s", "dF_ccl1_N", "async_ccl2_deg"} <= set(h.columns)
    assert (out.path / "sweep_map.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    meta = json.loads((out.path / "sweep.json").read_text())
    assert [a["column"] for a in meta["axes"]] == ["array.pulley_scale", "array.cable.stiffness_N_per_m"]


def test_sweep_of_ideal_and_of_montecarlo(tmp_path):
    s = sweep([{"path": "array.paper.n", "values": [2, 3]}], study={"kind": "ideal", "array": {"paper": {"n": 2}},
                                                                   "theta1_points": 31})
    out = _run(tmp_path, s)
    summ = pd.read_csv(out.path / "summary.csv")
    assert list(summ.n) == [2, 3] and np.isnan(summ.tau_max_ccl2_Nm.iloc[0]) and summ.tau_max_ccl2_Nm.iloc[1] < 0
    assert (out.path / "cases" / "case_0002" / "curves.csv").is_file()

    mc = {"kind": "montecarlo", "array": {"paper": {"n": 3}, "cable": {"stiffness": {"eq50": "2.5 deg"},
                                                                       "pretension": "ideal"}},
          "samples": 6, "seed": 3, "history_rows": 0}
    s = sweep([{"path": "tolerances.pretension", "values": [0.0, "20 %"]}], study=mc, name="swmc")
    out = _run(tmp_path, s)
    summ = pd.read_csv(out.path / "summary.csv")
    assert list(summ["tolerances.pretension"]) == [0.0, 0.2]
    assert {"p_slack", "p_async_broken", "max_tension_N_p95", "max_abs_async_deg_mean"} <= set(summ.columns)
    s0 = pd.read_csv(out.path / "cases" / "case_0001" / "samples.csv")
    assert len(s0) == 6 and (s0.f_T0_ccl1 == 1.0).all()
    s1 = pd.read_csv(out.path / "cases" / "case_0002" / "samples.csv")
    assert not (s1.f_T0_ccl1 == 1.0).all()
    # same seed, the other factors alike: only the pretension factors differ
    assert (s0.f_mass_body2 == s1.f_mass_body2).all()


def test_failed_point_criteria_fail_the_sweep(tmp_path):
    s = sweep([{"path": "max_async", "values": ["0.01 deg", "10 deg"]}],
              study={"kind": "simulate", "array": {"paper": {"n": 3}}, "criteria": ["async"], "history_rows": 0})
    out = _run(tmp_path, s)
    assert not out.passed and len(out.failures) == 1 and "case_0001" in out.failures[0]
    summ = pd.read_csv(out.path / "summary.csv")
    assert list(summ.async_broken) == [True, False]
    res = yaml.safe_load((out.path / "study.resolved.yaml").read_text())
    assert res["axes"][0]["values"] == ["0.01 deg", "10 deg"]
