"""Study schema with units: pint conversion to SI, the three array forms against
ccl_opt.paper_array and the Array they build, cable values from Eq. 50 and the ideal
analysis, study.resolved.yaml loading back as the same study, the JSON schema."""

import json
import math
from pathlib import Path

import pytest
import yaml
from pydantic import TypeAdapter, ValidationError

from ccl_opt.array import DEG, paper_array
from ccl_opt.study.schema.arrayspec import ArraySpec, array_dict
from ccl_opt.study.schema.loader import load_study, resolved_dict, study_json_schema, validate_study
from ccl_opt.ideal import eq50_stiffness, max_sync_torque
from ccl_opt.study.schema.units import KINDS, fmt, fraction_value, kind_of, parse

ARRAY = TypeAdapter(ArraySpec)

PAPER_REPEAT = {
    "n": 4,
    "yoke": {"mass": "1.46 kg", "inertia": "0.05 kg*m^2", "length": "660 mm", "com": "420 mm"},
    "panel": {"mass": "11.95 kg", "inertia": "1.45 kg*m^2", "length": "1260 mm", "com": "630 mm"},
    "root_hinge": {"spring": "2.7 N*mm/deg", "residual_torque": "0.081 N*m"},
    "panel_hinge": {"spring": "1.35 N*mm/deg", "residual_torque": "0.081 N*m"},
    "root_pulley": {"diameter": "100 mm"},
    "panel_pulley": {"radius": "25 mm"},
    "cable": {"stiffness": "1e5 N/m", "pretension": "100 N"},
}


@pytest.mark.parametrize("text, kind, si", [
    ("2.7 N*mm/deg", "torsion_stiffness", 2.7e-3 / DEG),
    ("100 mm", "length", 0.1),
    ("90 deg", "angle", math.pi / 2),
    ("1.5707963267948966 rad", "angle", math.pi / 2),
    ("11.95 kg", "mass", 11.95),
    ("11950 g", "mass", 11.95),
    ("1.45 kg*m^2", "inertia", 1.45),
    ("1.45 kg m**2", "inertia", 1.45),
    ("0.081 N*m", "torque", 0.081),
    ("81 N*mm", "torque", 0.081),
    ("3.4e4 N/m", "stiffness", 3.4e4),
    ("34 N/mm", "stiffness", 3.4e4),
    ("10 lbf", "force", 44.482216152605),
    ("2 ms", "time", 2e-3),
    ("5 N*s/m", "cable_damping", 5.0),
    ("0.01 N*m*s/rad", "hinge_damping", 0.01),
])
def test_parse_to_si(text, kind, si):
    assert parse(text, kind) == pytest.approx(si, rel=1e-12)


@pytest.mark.parametrize("value, kind, words", [
    (11.95, "mass", "plain number"),
    ("90", "angle", "no angle unit"),
    ("1 m/m", "angle", "no angle unit"),
    ("0.15 N*m", "torsion_stiffness", "no angle unit"),
    ("2 N*m/rad", "torque", "angle unit"),
    ("100 kg", "length", "dimension"),
    ("x mm", "length", "not a number with a unit"),
    ("nan kg", "mass", "finite"),
    ("1e999 kg", "mass", "finite"),
    (True, "mass", "True"),
    (None, "mass", "None"),
    ([1], "mass", "list"),
])
def test_parse_refuses(value, kind, words):
    with pytest.raises(ValueError) as ei:
        parse(value, kind)
    assert words in str(ei.value)


def test_sign_checks_and_fractions():
    with pytest.raises(ValueError, match="positive"):
        parse("-1 kg", "mass", "positive")
    with pytest.raises(ValueError, match=">= 0"):
        parse("-1 N", "force", "nonnegative")
    with pytest.raises(ValueError, match="non-zero"):
        parse("0 deg", "angle", "nonzero")
    assert fraction_value("3 %") == pytest.approx(0.03)
    assert fraction_value(0.03) == 0.03
    for bad in (3, "3 kg", "-1 %", True, float("nan")):
        with pytest.raises(ValueError):
            fraction_value(bad, 0.5)


def test_fmt_round_trips():
    for kind, v in (("mass", 11.95), ("length", 0.025), ("angle", 2.5 * DEG), ("torsion_stiffness", 2.7e-3 / DEG),
                    ("stiffness", 34273.781412130105), ("force", 37.38689579690637)):
        assert parse(fmt(v, kind), kind) == pytest.approx(v, rel=1e-14)
    assert fmt(math.pi / 2, "angle") == "90.0 deg"
    assert kind_of("3 N/mm") == "stiffness" and kind_of("2 deg") == "angle" and kind_of(3.0) is None
    assert set(KINDS) >= {"mass", "length", "inertia", "angle", "torsion_stiffness", "torque", "force", "stiffness"}


# -- the three array forms -------------------------------------------------------------------
def test_paper_form_is_paper_array():
    arr, notes = ARRAY.validate_python({"paper": {"n": 5}}).build()
    assert arr == paper_array(5) and notes == {}


def test_repeat_form_equals_paper_array():
    arr, _ = ARRAY.validate_python(PAPER_REPEAT).build()
    ref = paper_array(4)
    assert arr.bodies == ref.bodies and arr.ccls == ref.ccls
    for h, g in zip(arr.hinges, ref.hinges):
        assert h.stiffness_Nm_per_rad == pytest.approx(g.stiffness_Nm_per_rad, rel=1e-14)
        assert h.residual_torque_Nm == g.residual_torque_Nm
        assert h.stowed_angle_rad == pytest.approx(g.stowed_angle_rad, rel=1e-15)


def test_list_form_equals_paper_array():
    ref = paper_array(3)
    d = {"bodies": [{"mass": f"{b.mass_kg} kg", "inertia": f"{b.inertia_kgm2} kg*m^2", "length": f"{b.length_m} m",
                     "com": f"{b.com_m} m"} for b in ref.bodies],
         "hinges": [{"spring": f"{h.stiffness_Nm_per_rad!r} N*m/rad", "residual_torque": f"{h.residual_torque_Nm} N*m",
                     "stowed": f"{h.stowed_angle_rad!r} rad"} for h in ref.hinges],
         "ccls": [{"pulley_a": {"radius": f"{c.radius_a_m} m"}, "pulley_b": {"diameter": f"{2 * c.radius_b_m} m"}}
                  for c in ref.ccls],
         "cable": {"stiffness": "1e5 N/m", "pretension": "100 N"}}
    arr, _ = ARRAY.validate_python(d).build()
    assert arr == ref
    # per-CCL values override the cable block
    d["ccls"][1]["stiffness"] = "2e5 N/m"
    d["ccls"][1]["pretension"] = "7 N"
    arr2, _ = ARRAY.validate_python(d).build()
    assert arr2.ccls[1].stiffness_N_per_m == 2e5 and arr2.ccls[1].pretension_N == 7.0
    assert arr2.ccls[0].stiffness_N_per_m == 1e5


def test_overrides_and_pulley_scale():
    d = dict(PAPER_REPEAT, overrides=[{"body": 4, "length": "1.89 m", "com": "945 mm", "mass": "17.925 kg"}],
             pulley_scale=1.5)
    arr, _ = ARRAY.validate_python(d).build()
    assert arr.bodies[3].length_m == 1.89 and arr.bodies[3].mass_kg == 17.925 and arr.bodies[3].inertia_kgm2 == 1.45
    assert arr.bodies[2] == paper_array(4).bodies[2]
    assert arr.ccls[0].radius_a_m == pytest.approx(0.075) and arr.ccls[2].radius_b_m == pytest.approx(0.0375)


def test_eq50_and_ideal_cable_values():
    arr, notes = ARRAY.validate_python({"paper": {"n": 4}, "cable": {"stiffness": {"eq50": "2.5 deg"},
                                                                   "pretension": "ideal"}}).build()
    ref = paper_array(4)
    ex = max_sync_torque(ref, "exact")
    k = eq50_stiffness(float(ex.tau_max_Nm.iloc[0]), 0.05, 0.025, 2.5)
    assert all(c.stiffness_N_per_m == pytest.approx(k, rel=1e-12) for c in arr.ccls)
    for i, c in enumerate(arr.ccls):
        assert c.pretension_N == pytest.approx(abs(float(ex.tau_max_Nm.iloc[i])) / (2 * ref.ccls[i].radius_a_m), rel=1e-12)
    assert "Eq. 50" in notes["stiffness"] and "ideal" in notes["pretension"]
    cu, _ = ARRAY.validate_python({"paper": {"n": 4}, "cable": {"stiffness": {"eq50": "2.5 deg", "method": "cubic"},
                                                              "pretension": "10 N"}}).build()
    k_cu = eq50_stiffness(float(max_sync_torque(ref, "cubic").tau_max_Nm.iloc[0]), 0.05, 0.025, 2.5)
    assert cu.ccls[0].stiffness_N_per_m == pytest.approx(k_cu, rel=1e-12) and cu.ccls[0].pretension_N == 10.0


def test_array_dict_keys_carry_units():
    d = array_dict(paper_array(3))
    assert set(d["bodies"][0]) == {"mass_kg", "inertia_kgm2", "length_m", "com_m"}
    assert d["hinges"][0]["stowed_angle_deg"] == pytest.approx(90.0)
    assert {"stiffness_N_per_m", "pretension_N", "radius_a_m"} <= set(d["ccls"][0])


@pytest.mark.parametrize("bad, words", [
    (dict(PAPER_REPEAT, root_pulley={"diameter": "50 mm"}), "pulley ratio"),
    (dict(PAPER_REPEAT, panel_pulley={"diameter": "50 mm", "radius": "25 mm"}), "exactly one"),
    (dict(PAPER_REPEAT, panel_pulley={}), "exactly one"),
    (dict(PAPER_REPEAT, overrides=[{"body": 2, "mass": "1 kg"}, {"body": 2, "mass": "2 kg"}]), "each body once"),
    (dict(PAPER_REPEAT, n=1), "greater than or equal to 2"),
])
def test_array_errors(bad, words):
    with pytest.raises(ValidationError) as ei:
        ARRAY.validate_python(bad)
    assert words in str(ei.value)


# -- study files ------------------------------------------------------------------------------
STUDIES = Path(__file__).resolve().parents[1] / "studies"
NEW = ["unequal_panels", "montecarlo_paper_n4", "sweep_tension", "paper_sizing", "size_unequal_panels"]


@pytest.mark.parametrize("name", NEW + ["paper_table3", "paper_table45"])
def test_resolved_yaml_loads_back_as_the_same_study(name, tmp_path):
    s = load_study(STUDIES / f"{name}.yaml")
    d = resolved_dict(s)
    text = yaml.safe_dump(d, sort_keys=False)
    assert list(d)[:2] == ["name", "kind"]
    s2 = validate_study(yaml.safe_load(text), "resolved")
    assert resolved_dict(s2) == d


def test_resolved_yaml_writes_every_quantity_with_its_unit():
    d = resolved_dict(load_study(STUDIES / "unequal_panels.yaml"))
    assert d["array"]["panel"]["mass"] == "11.95 kg"
    assert d["array"]["root_pulley"] == {"diameter": "0.1 m", "radius": None}
    assert d["max_async"] == "2.5 deg" and d["t_max"] == "600.0 s"
    assert d["array"]["root_hinge"]["spring"].endswith(" N*m/rad")


def test_json_schema_has_every_kind_and_units():
    schema = study_json_schema()
    text = json.dumps(schema)
    for kind in ("ideal", "simulate", "size", "montecarlo", "sweep", "paper_sizing", "paper_table3", "paper_table45"):
        assert f'"{kind}"' in text
    assert "2.7 N*mm/deg" in text and "with its unit" in text


def test_per_hinge_latch_and_friction_values_from_yaml(tmp_path):
    """latch.stiffness / latch.damping / friction.hinge_torque: one value for every hinge
    or a list, one per hinge, in SI on the array and back in the resolved YAML."""
    p = tmp_path / "s.yaml"
    p.write_text("name: s\nkind: simulate\nstop: settled\narray:\n  paper: {n: 3}\n"
                 "  cable: {stiffness: 3e4 N/m, pretension: 40 N}\n"
                 "  latch: {stiffness: [500 N*m/rad, 0.2 kN*m/rad, 300 N*m/rad], damping: 20 N*m*s/rad}\n"
                 "  friction: {hinge_torque: [1 mN*m, 2 mN*m, 0 N*m]}\n")
    st = load_study(p)
    arr, _ = st.array.build()
    assert [h.latch_stiffness_Nm_per_rad for h in arr.hinges] == pytest.approx([500.0, 200.0, 300.0], rel=1e-12)
    assert [h.latch_damping_Nms_per_rad for h in arr.hinges] == pytest.approx([20.0] * 3, rel=1e-12)
    assert [h.friction_torque_Nm for h in arr.hinges] == pytest.approx([1e-3, 2e-3, 0.0], rel=1e-12)
    res = resolved_dict(st)
    assert isinstance(res["array"]["latch"]["stiffness"], list) and len(res["array"]["latch"]["stiffness"]) == 3
    # the resolved YAML loads back to the same array
    p2 = tmp_path / "r.yaml"
    p2.write_text(yaml.safe_dump(res))
    arr2, _ = load_study(p2).array.build()
    assert [h.latch_stiffness_Nm_per_rad for h in arr2.hinges] == pytest.approx([500.0, 200.0, 300.0], rel=1e-12)


def test_latch_lock_from_yaml(tmp_path):
    """latch.lock: true makes every hinge a perfect lock; stop: settled then
    runs through every lock, and the resolved YAML keeps it."""
    p = tmp_path / "s.yaml"
    p.write_text("name: s\nkind: simulate\nstop: settled\narray:\n  paper: {n: 3}\n"
                 "  cable: {stiffness: 3e4 N/m, pretension: 40 N}\n"
                 "  latch: {lock: true}\n")
    st = load_study(p)
    arr, _ = st.array.build()
    assert all(h.latch_lock and not h.has_stop for h in arr.hinges)
    res = resolved_dict(st)
    assert res["array"]["latch"]["lock"] is True
    p2 = tmp_path / "r.yaml"
    p2.write_text(yaml.safe_dump(res))
    arr2, _ = load_study(p2).array.build()
    assert all(h.latch_lock for h in arr2.hinges)
