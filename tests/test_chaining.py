"""A montecarlo study takes its design from a size study's results folder
(``design: results/<size study>``): the nominal array is the sized one, every field of it
(friction, latch stops and locks, bearing radii, the friction width) bit for bit, so its
Monte Carlo shows the friction work and the latch impulses of that design; the study may
add friction or a latch model to it; a design that failed its own criteria is refused
unless the study allows it; and bad references are refused at validation, naming the
folder."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import struct

import pandas as pd
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

import ccl_opt
from ccl_opt.array import CCL, DEG, RHDA, Array, Body, Hinge
from ccl_opt.cli import main
from ccl_opt.simulation import simulate
from ccl_opt.study.execution.cases import deployment_row
from ccl_opt.study.schema.arrayspec import array_dict, array_from_dict
from ccl_opt.study.schema.loader import StudyError, validate_study


def _bits(a: Array) -> list:
    """Every field of an Array, floats as their bits (so -0.0 and 0.0 differ)."""
    out = []
    for part in (*a.bodies, *a.hinges, *a.ccls, a.rhda):
        for f in dataclasses.fields(part):
            v = getattr(part, f.name)
            out.append((type(part).__name__, f.name, struct.pack("<d", v) if isinstance(v, float) else v))
    return out + [struct.pack("<d", a.friction_width_rad_s)]


def _yaml_round_trip(a: Array) -> Array:
    return array_from_dict(yaml.safe_load(yaml.safe_dump(array_dict(a))))


def test_array_dict_round_trip():
    arr = ccl_opt.paper_array(4).with_ccls(stiffness_N_per_m=[1e4, 2e4, 3e4], pretension_N=[5, 6, 7],
                                           damping_Ns_per_m=[0.1, 0.2, 0.3])
    assert _yaml_round_trip(arr) == arr
    with pytest.raises(ValueError, match="'ccls' missing"):
        array_from_dict({"bodies": [], "hinges": []})


def test_array_dict_writes_every_field_of_every_part():
    d = array_dict(ccl_opt.paper_array(3))
    parts = {"bodies": Body, "hinges": Hinge, "ccls": CCL, "rhda": RHDA}
    assert set(d) == {"n"} | {f.name for f in dataclasses.fields(Array)}
    for key, cls in parts.items():
        rec = d[key][0] if isinstance(d[key], list) else d[key]
        assert {f.name for f in dataclasses.fields(cls)} <= set(rec), key


@pytest.mark.parametrize("edit, match", [
    (lambda d: d["hinges"][0].pop("latch_lock"), "'latch_lock' missing .* older ccl_opt"),
    (lambda d: d["ccls"][1].pop("bearing_radius_b_m"), r"ccls\[1\]: key 'bearing_radius_b_m' missing"),
    (lambda d: d.pop("friction_width_rad_s"), "'friction_width_rad_s' missing"),
    (lambda d: d["hinges"][1].update(stowed_angle_deg=170.0), "stowed_angle_deg = 170.0 and stowed_angle_rad .* disagree"),
    (lambda d: d["hinges"][1].update(friction_torgue_Nm=0.1), "unknown key 'friction_torgue_Nm'"),
    (lambda d: d.update(n=5), "n = 5 but 3 bodies"),
])
def test_array_from_dict_refuses_an_incomplete_or_edited_dict(edit, match):
    d = array_dict(ccl_opt.paper_array(3))
    edit(d)
    with pytest.raises(ValueError, match=match):
        array_from_dict(d)


def _finite(lo, hi):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False, allow_subnormal=False)


@st.composite
def arrays(draw):
    """Arrays with every physics an Array holds: damping, hinge friction, latch stops or
    perfect locks, pulley bearing friction with bearing radii, an RHDA, a friction width."""
    n = draw(st.integers(2, 5))
    bodies = []
    for _ in range(n):
        length = draw(_finite(0.05, 3.0))
        bodies.append(Body(draw(_finite(0.1, 50.0)), draw(_finite(1e-3, 5.0)), length,
                           draw(_finite(0.0, 1.0)) * length))
    sign = draw(st.sampled_from([1.0, -1.0]))
    stowed = [sign * (-1.0) ** i * draw(_finite(5.0, 180.0)) * DEG for i in range(n)]
    hinges = []
    for i in range(n):
        latch = draw(st.sampled_from(["none", "stop", "lock"]))
        kl = draw(_finite(1.0, 1e4)) if latch == "stop" else 0.0
        cl = draw(_finite(0.0, 50.0)) if latch == "stop" else 0.0
        hinges.append(Hinge(draw(_finite(1e-3, 10.0)), draw(_finite(-1.0, 1.0)), stowed[i], draw(_finite(0.0, 1.0)),
                            draw(_finite(0.0, 0.1)), kl, cl, latch == "lock"))
    ccls = []
    for i in range(n - 1):
        ra = draw(_finite(0.005, 0.1))
        rb = -ra * stowed[i] / stowed[i + 1]
        ccls.append(CCL(ra, rb, draw(_finite(1e2, 1e7)), draw(_finite(0.0, 500.0)), draw(_finite(0.0, 10.0)),
                        draw(_finite(0.0, 1.0)), draw(_finite(0.0, 1.0)) * ra, draw(_finite(0.0, 1.0)) * rb))
    rhda = RHDA(draw(_finite(-1.0, 1.0)), draw(_finite(0.0, 1.0)))
    return Array(tuple(bodies), tuple(hinges), tuple(ccls), rhda, draw(_finite(1e-6, 1.0)))


@settings(max_examples=150, deadline=None)
@given(arrays())
def test_every_field_of_an_array_survives_array_dict_bit_for_bit(arr):
    back = _yaml_round_trip(arr)
    assert back == arr
    assert _bits(back) == _bits(arr)


def _run(tmp, d: dict, *args) -> int:
    p = tmp / f"{d['name']}.yaml"
    p.write_text(yaml.safe_dump(d), encoding="utf-8")
    return main(["run", str(p), "--quiet", *args])


@pytest.fixture(scope="module")
def size_folder(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("chain")
    d = {"name": "sz3", "kind": "size", "array": {"paper": {"n": 3}}, "max_async": "2.5 deg", "out": str(tmp / "sz3")}
    assert _run(tmp, d) == 0
    return tmp / "sz3"


#: friction at every hinge and pulley bearing, a friction width other than the default,
#: and every hinge latching as a perfect lock
PHYSICS = {"friction": {"bearing_friction": 0.004, "bearing_radius": "5 mm", "hinge_torque": "0.002 N*m",
                        "width": "2e-3 rad/s"},
           "latch": {"lock": True}}


@pytest.fixture(scope="module")
def physics_folder(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("chainf")
    d = {"name": "szf", "kind": "size", "array": {"paper": {"n": 3}, **PHYSICS}, "max_async": "2.5 deg",
         "pulley": "fixed", "history_rows": 0, "out": str(tmp / "szf")}
    assert _run(tmp, d) == 0
    return tmp / "szf"


def _sized_by_hand(folder, physics: bool) -> Array:
    """The sized array built from the paper's array, the friction and locks written out
    here and the size study's design.csv (12 digits): independent of array_dict."""
    arr = ccl_opt.paper_array(3)
    if physics:
        arr = arr.with_hinges(friction_torque_Nm=0.002, latch_lock=True).with_ccls(
            bearing_friction=0.004, bearing_radius_a_m=0.005, bearing_radius_b_m=0.005)
        arr = dataclasses.replace(arr, friction_width_rad_s=2e-3)
    d = pd.read_csv(folder / "design.csv")
    return arr.with_ccls(stiffness_N_per_m=d.k_N_per_m.values, pretension_N=d.T0_N.values,
                         radius_a_m=d.radius_a_m.values, radius_b_m=d.radius_b_m.values)


def _physics_columns(row) -> dict:
    cols = ["W_friction_J", "t_deploy_s", "max_abs_dF_N"] + [f"{q}_hinge{j}_{u}" for j in (1, 2, 3)
                                                             for q, u in (("latch_impulse", "Nms"), ("t_latch", "s"))]
    return {c: float(row[c]) for c in cols}


def test_montecarlo_runs_the_sized_design(size_folder, tmp_path):
    d = {"name": "mc3", "kind": "montecarlo", "design": str(size_folder), "samples": 8, "seed": 7,
         "tolerances": {"mass": "3 %", "pretension": "10 %"}, "out": str(tmp_path / "mc3")}
    assert _run(tmp_path, d, "--workers", "1") in (0, 1)  # 1: the study's failure criterion, if any
    nominal = pd.read_csv(tmp_path / "mc3" / "nominal.csv").iloc[0]
    design = pd.read_csv(size_folder / "design.csv")
    for i, r in design.iterrows():
        assert nominal[f"k_ccl{i + 1}_N_per_m"] == pytest.approx(r.k_N_per_m, rel=1e-12)
        assert nominal[f"T0_ccl{i + 1}_N"] == pytest.approx(r.T0_N, rel=1e-12)
        assert nominal[f"radius_a_ccl{i + 1}_m"] == pytest.approx(r.radius_a_m, rel=1e-12)
    assert len(pd.read_csv(tmp_path / "mc3" / "summary.csv")) == 8
    meta = json.loads((tmp_path / "mc3" / "meta.json").read_text())
    assert meta["design"]["design_from"] == ".../sz3" and meta["design"]["design_passed"] is True
    assert str(tmp_path.parent) not in json.dumps(meta)  # no absolute path of this machine


def test_montecarlo_of_a_sized_design_with_friction_and_locks_shows_its_physics(physics_folder, tmp_path):
    d = {"name": "mcf", "kind": "montecarlo", "design": str(physics_folder), "samples": 2, "seed": 3,
         "stop": "settled", "history_rows": 0, "out": str(tmp_path / "mcf")}
    assert _run(tmp_path, d, "--workers", "1") in (0, 1)
    got = _physics_columns(pd.read_csv(tmp_path / "mcf" / "nominal.csv").iloc[0])
    by_hand = _sized_by_hand(physics_folder, physics=True)
    want = _physics_columns(deployment_row(by_hand, simulate(by_hand, stop="settled"), 2.5 * DEG, None))
    assert got["W_friction_J"] < 0 and all(math.isfinite(got[f"latch_impulse_hinge{j}_Nms"]) for j in (1, 2, 3))
    for k, v in want.items():
        assert got[k] == pytest.approx(v, rel=1e-8), k
    sized = array_from_dict(yaml.safe_load((physics_folder / "array.resolved.yaml").read_text())["array"])
    assert sized.friction_width_rad_s == 2e-3 and all(h.latch_lock for h in sized.hinges)
    # the frictionless, lock-free array the design used to become deploys otherwise
    bare = dataclasses.replace(by_hand.with_hinges(friction_torque_Nm=0.0, latch_lock=False).with_ccls(
        bearing_friction=0.0), friction_width_rad_s=1e-3)
    assert simulate(bare).row()["W_friction_J"] == 0.0


def test_a_chained_study_adds_friction_and_a_latch_to_the_design(size_folder, tmp_path):
    d = {"name": "mca", "kind": "montecarlo", "design": str(size_folder), "samples": 2, "history_rows": 0,
         "stop": "settled", "out": str(tmp_path / "mca"),
         "friction": {"bearing_friction": 0.004, "bearing_radius": "5 mm"}, "latch": {"lock": True}}
    assert _run(tmp_path, d, "--workers", "1") in (0, 1)
    got = _physics_columns(pd.read_csv(tmp_path / "mca" / "nominal.csv").iloc[0])
    want_arr = _sized_by_hand(size_folder, physics=False).with_hinges(latch_lock=True).with_ccls(
        bearing_friction=0.004, bearing_radius_a_m=0.005, bearing_radius_b_m=0.005)
    want = _physics_columns(deployment_row(want_arr, simulate(want_arr, stop="settled"), 2.5 * DEG, None))
    assert got["W_friction_J"] < 0
    for k, v in want.items():
        assert got[k] == pytest.approx(v, rel=1e-8), k
    meta = json.loads((tmp_path / "mca" / "meta.json").read_text())
    added = meta["design"]["added_to_design"]
    assert set(added) == {"friction", "latch"} and added["latch"]["lock"] is True
    assert set(added["friction"]) == {"bearing_friction", "bearing_radius"}


def test_a_friction_block_changes_only_the_fields_it_gives(physics_folder):
    base = {"name": "m", "kind": "montecarlo", "design": str(physics_folder), "samples": 2}
    arr, notes = validate_study({**base, "friction": {"bearing_friction": 0.01}}).nominal()
    sized, _ = validate_study(base).nominal()
    assert [c.bearing_friction for c in arr.ccls] == [0.01, 0.01]
    assert [c.bearing_radius_a_m for c in arr.ccls] == [c.bearing_radius_a_m for c in sized.ccls] == [0.005, 0.005]
    assert arr.hinges == sized.hinges and arr.friction_width_rad_s == sized.friction_width_rad_s == 2e-3
    assert notes["added_to_design"] == {"friction": {"bearing_friction": 0.01}}
    stop, _ = validate_study({**base, "latch": {"stiffness": "500 N*m/rad"}}).nominal()  # a stop replaces the lock
    assert all(h.latch_stiffness_Nm_per_rad == 500.0 and not h.latch_lock for h in stop.hinges)


def _failed_copy(size_folder, tmp_path, criteria):
    bad = tmp_path / "failed"
    shutil.copytree(size_folder, bad)
    meta = json.loads((bad / "meta.json").read_text())
    if criteria is None:
        meta.pop("criteria")
    else:
        meta["criteria"] = criteria
    (bad / "meta.json").write_text(json.dumps(meta))
    return bad


FAILED = {"passed": False, "failures": ["the design does not pass the re-simulation (min async margin -0.549 deg, "
                                        "min slack margin -5.97 N); expected every margin >= 0"]}


@pytest.mark.parametrize("criteria, why", [(FAILED, "min async margin -0.549 deg"),
                                           (None, "its meta.json does not say that it passed")])
def test_a_failed_design_is_refused_unless_the_study_allows_it(size_folder, tmp_path, capsys, criteria, why):
    bad = _failed_copy(size_folder, tmp_path, criteria)
    d = {"name": "mcb", "kind": "montecarlo", "design": str(bad), "samples": 2, "history_rows": 0,
         "out": str(tmp_path / "mcb")}
    p = tmp_path / "mcb.yaml"
    p.write_text(yaml.safe_dump(d), encoding="utf-8")
    assert main(["validate", str(p)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(bad) in err[0] and why in err[0] and "allow_failed_design: true" in err[0], err
    assert _run(tmp_path, d) == 2
    d["allow_failed_design"] = True
    assert _run(tmp_path, d, "--workers", "1") in (0, 1)
    meta = json.loads((tmp_path / "mcb" / "meta.json").read_text())
    assert meta["design"]["design_passed"] is (False if criteria else None)


@pytest.mark.parametrize("extra, match", [
    ({"allow_failed_design": "yes"}, "allow_failed_design = 'yes': expected: input should be a valid boolean"),
    ({"friction": {"bearing_radius": "1 m"}}, "bearing_radius_a_m' = 1.0 is larger than its pulley"),
    ({"friction": {"bearing_friction": 2}}, "friction.bearing_friction = 2: expected: input should be less than or "
                                            "equal to 1"),
    ({"friction": {"bearing_fricton": 0.1}}, "friction.bearing_fricton = 0.1: unknown key"),
    ({"latch": {"lock": True, "stiffness": "5 N*m/rad"}}, "latch.stiffness = 5.0 with latch.lock = true"),
    ({"latch": {"stiffness": ["5 N*m/rad", "6 N*m/rad"]}}, "latch.stiffness: expected: 2 values for 3 hinges"),
    ({"stop": "settled"}, "stop: expected: 'settled' needs a latch model at every hinge; hinge 1 has none (expected "
                          "latch.stiffness > 0, a value or one per hinge, or latch.lock: true)"),
])
def test_bad_additions_to_a_design_are_refused(size_folder, extra, match):
    with pytest.raises(StudyError, match=match.replace("(", r"\(").replace(")", r"\)").replace("*", r"\*")):
        validate_study({"name": "bad", "kind": "montecarlo", "design": str(size_folder), "samples": 2, **extra})


@pytest.mark.parametrize("extra, match", [
    ({"friction": {"bearing_friction": 0.1}}, "friction: expected it only with 'design'.*write it as array.friction"),
    ({"latch": {"lock": True}}, "latch: expected it only with 'design'.*write it as array.latch"),
    ({"allow_failed_design": True}, "allow_failed_design: expected it only with 'design'.*leave it out"),
])
def test_design_additions_need_a_design(extra, match):
    with pytest.raises(StudyError, match=match):
        validate_study({"name": "bad", "kind": "montecarlo", "array": {"paper": {"n": 3}}, "samples": 2, **extra})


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


def test_a_design_folder_of_the_old_form_is_refused_naming_it(size_folder, tmp_path, capsys):
    """array.resolved.yaml written before every field was recorded (no friction, latch or
    bearing fields): refused, since it cannot say which physics the design had."""
    old = tmp_path / "old"
    shutil.copytree(size_folder, old)
    doc = yaml.safe_load((old / "array.resolved.yaml").read_text())
    for h in doc["array"]["hinges"]:
        for k in ("stowed_angle_rad", "friction_torque_Nm", "latch_stiffness_Nm_per_rad", "latch_damping_Nms_per_rad",
                  "latch_lock"):
            h.pop(k)
    (old / "array.resolved.yaml").write_text(yaml.safe_dump(doc))
    p = tmp_path / "mco.yaml"
    p.write_text(yaml.safe_dump({"name": "mco", "kind": "montecarlo", "samples": 2, "design": str(old)}))
    assert main(["validate", str(p)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"design = '{old}': expected an array.resolved.yaml with the whole array" in err[0]
    assert "missing" in err[0] and "re-run the study that wrote it" in err[0]
