"""A montecarlo study takes its design from a size study's results folder
(``design: results/<size study>``): the nominal array is the sized one, to the digit,
and bad references are refused at validation, naming the folder."""

from __future__ import annotations

import json

import pandas as pd
import pytest
import yaml

import ccl_opt
from ccl_opt.cli import main
from ccl_opt.study.schema.arrayspec import array_dict, array_from_dict
from ccl_opt.study.schema.loader import StudyError, validate_study


def test_array_dict_round_trip():
    arr = ccl_opt.paper_array(4).with_ccls(stiffness_N_per_m=[1e4, 2e4, 3e4], pretension_N=[5, 6, 7],
                                           damping_Ns_per_m=[0.1, 0.2, 0.3])
    back = array_from_dict(yaml.safe_load(yaml.safe_dump(array_dict(arr))))
    assert back == arr
    with pytest.raises(ValueError, match="'ccls' missing"):
        array_from_dict({"bodies": [], "hinges": []})


@pytest.fixture(scope="module")
def size_folder(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("chain")
    d = {"name": "sz3", "kind": "size", "array": {"paper": {"n": 3}}, "max_async": "2.5 deg", "out": str(tmp / "sz3")}
    p = tmp / "sz3.yaml"
    p.write_text(yaml.safe_dump(d), encoding="utf-8")
    assert main(["run", str(p)]) == 0
    return tmp / "sz3"


def test_montecarlo_runs_the_sized_design(size_folder, tmp_path):
    d = {"name": "mc3", "kind": "montecarlo", "design": str(size_folder), "samples": 8, "seed": 7,
         "tolerances": {"mass": "3 %", "pretension": "10 %"}, "out": str(tmp_path / "mc3")}
    p = tmp_path / "mc3.yaml"
    p.write_text(yaml.safe_dump(d), encoding="utf-8")
    assert main(["run", str(p), "--workers", "1"]) in (0, 1)  # 1: the study's failure criterion, if any
    nominal = pd.read_csv(tmp_path / "mc3" / "nominal.csv").iloc[0]
    design = pd.read_csv(size_folder / "design.csv")
    for i, r in design.iterrows():
        assert nominal[f"k_ccl{i + 1}_N_per_m"] == pytest.approx(r.k_N_per_m, rel=1e-12)
        assert nominal[f"T0_ccl{i + 1}_N"] == pytest.approx(r.T0_N, rel=1e-12)
        assert nominal[f"radius_a_ccl{i + 1}_m"] == pytest.approx(r.radius_a_m, rel=1e-12)
    assert len(pd.read_csv(tmp_path / "mc3" / "summary.csv")) == 8
    meta = json.loads((tmp_path / "mc3" / "meta.json").read_text())
    assert str(size_folder) in json.dumps(meta)


@pytest.mark.parametrize("extra, match", [
    ({}, "give exactly one of 'array'"),
    ({"array": {"paper": {"n": 3}}, "design": "results/size_unequal_panels"}, "got both"),
    ({"design": "/nonexistent/folder"}, "no such results folder"),
    ({"design": "results/montecarlo_paper_n4"}, "'montecarlo' study; expected a 'size' study"),
])
def test_bad_design_references_are_refused(extra, match):
    d = {"name": "bad", "kind": "montecarlo", "samples": 4, **extra}
    with pytest.raises(StudyError, match=match):
        validate_study(d)
