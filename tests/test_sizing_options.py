"""The typed options of size_ccl (ccl_opt.sizing.options): every new option refuses a bad
value with a ValueError naming the field, the value and what was expected, before any
solve; an unknown keyword names the nearest field; and the size study's schema reaches
every SizingOptions and RobustOptions field (the YAML side of bad input:
tests/test_bad_input.py)."""

import math

import pytest

import ccl_opt
from ccl_opt.sizing import Motorization, size_ccl
from ccl_opt.sizing.options import ROBUST_FIELDS, SIZING_FIELDS, RobustOptions, SizingOptions, split_options
from ccl_opt.sizing.tolerances import Tolerances

TOL = Tolerances(mass=0.03)

#: (field, bad value, words of the message): each refused by SizingOptions.check
SIZING_BAD = [
    ("min_pretension_N", -1.0, ["'min_pretension_N' = -1.0", "expected 0 <= value <"]),
    ("min_pretension_N", 2e5, ["'min_pretension_N' = 200000.0", "pretension upper bound 100000.0"]),
    ("min_pretension_N", math.nan, ["'min_pretension_N' = nan"]),
    ("radius_step_m", 0.0, ["'radius_step_m' = 0.0", "expected None or a value > 0"]),
    ("radius_step_m", -5e-4, ["'radius_step_m' = -0.0005"]),
    ("radius_step_m", "0.5 mm", ["'radius_step_m' = '0.5 mm'"]),
    ("stiffness_step_N_per_m", 0.0, ["'stiffness_step_N_per_m' = 0.0", "expected None or a value > 0"]),
    ("stiffness_step_N_per_m", math.inf, ["'stiffness_step_N_per_m' = inf"]),
    ("stiffness_catalogue_N_per_m", (), ["'stiffness_catalogue_N_per_m' = ()", "non-empty list"]),
    ("stiffness_catalogue_N_per_m", (1e3, -5.0), ["'stiffness_catalogue_N_per_m' = (1000.0, -5.0)", "> 0 (N/m)"]),
    ("stiffness_catalogue_N_per_m", "1e4", ["'stiffness_catalogue_N_per_m' = '1e4'"]),
    ("search", "globl", ["'search' = 'globl'", "expected 'global' or 'local'"]),
    ("search_points", 0, ["'search_points' = 0", "expected None or an integer >= 1"]),
    ("search_points", 2.5, ["'search_points' = 2.5"]),
    ("search_points", True, ["'search_points' = True"]),
    ("search_solves", 0, ["'search_solves' = 0", "expected None or an integer >= 1"]),
    ("search_seed", 1.5, ["'search_seed' = 1.5", "expected an integer"]),
    ("workers", 0, ["'workers' = 0", "expected an integer >= 1"]),
    ("workers", 1.5, ["'workers' = 1.5"]),
    ("verify_rounds", -1, ["'verify_rounds' = -1", "expected an integer 0..10"]),
    ("verify_rounds", 11, ["'verify_rounds' = 11"]),
    ("max_memory_bytes", 0, ["'max_memory_bytes' = 0", "expected None or > 0"]),
    ("max_memory_bytes", -1e9, ["'max_memory_bytes' = -1000000000.0"]),
    ("motorization", {"friction_coefficient": 0.1}, ["'motorization' = {'friction_coefficient': 0.1}",
                                                     "expected a Motorization"]),
    ("motorization", Motorization(bearing_radius_m=-0.004), ["'motorization.bearing_radius_m' = -0.004",
                                                             "expected a finite value >= 0"]),
]


@pytest.mark.parametrize("field, value, words", SIZING_BAD, ids=[f"{f}={v!r}" for f, v, _ in SIZING_BAD])
def test_a_bad_sizing_option_is_refused_naming_it(field, value, words):
    seen = []
    with pytest.raises(ValueError) as exc:
        size_ccl(ccl_opt.paper_array(3), 2.5, **{field: value, "progress": seen.append})
    assert seen == []  # refused before any stage of the sizing
    msg = str(exc.value)
    assert msg.startswith("size_ccl: field") and f"'{field}" in msg
    for w in words:
        assert w in msg, (w, msg)


def test_stiffness_step_and_catalogue_exclude_each_other():
    with pytest.raises(ValueError, match="'stiffness_catalogue_N_per_m' and 'stiffness_step_N_per_m' exclude each other"):
        size_ccl(ccl_opt.paper_array(3), 2.5, stiffness_step_N_per_m=100.0, stiffness_catalogue_N_per_m=(1e3, 2e3))
    SizingOptions(stiffness_catalogue_N_per_m=(1e3, 2e3)).check(ccl_opt.paper_array(3))  # alone: fine
    SizingOptions(stiffness_step_N_per_m=100.0).check(ccl_opt.paper_array(3))


@pytest.mark.parametrize("value, words", [(0, ["'robust_starts' = 0", "expected an integer >= 1"]),
                                          (2.0, ["'robust_starts' = 2.0"]), (True, ["'robust_starts' = True"])])
def test_a_bad_robust_starts_is_refused_naming_it(value, words):
    with pytest.raises(ValueError) as exc:
        RobustOptions(tolerances=TOL, robust_starts=value).check("free")
    for w in words:
        assert w in str(exc.value)
    with pytest.raises(ValueError, match="robust_starts"):
        size_ccl(ccl_opt.paper_array(3), 2.5, tolerances=TOL, robust_starts=value)


@pytest.mark.parametrize("typo, near", [("serch", "search"), ("search_point", "search_points"),
                                        ("min_pretension", "min_pretension_N"), ("radius_step", "radius_step_m"),
                                        ("stiffness_catalog_N_per_m", "stiffness_catalogue_N_per_m"),
                                        ("robust_start", "robust_starts"), ("verify_round", "verify_rounds"),
                                        ("max_memory", "max_memory_bytes"), ("worker", "workers")])
def test_an_unknown_option_names_the_nearest_field(typo, near):
    with pytest.raises(ValueError, match=f"size_ccl: unknown option '{typo}'; did you mean '{near}'\\?"):
        split_options(2.5, {typo: 1})


def test_an_unknown_option_far_from_any_field_is_named_without_a_guess():
    with pytest.raises(ValueError) as exc:
        split_options(2.5, {"zzzzzzzz": 1})
    assert str(exc.value) == "size_ccl: unknown option 'zzzzzzzz'"


def test_split_options_types_the_keywords():
    opt, rob = split_options(1.5, {"search": "local", "workers": 2})
    assert isinstance(opt, SizingOptions) and rob is None
    assert (opt.max_async_deg, opt.search, opt.workers) == (1.5, "local", 2)
    opt, rob = split_options(2.5, {"tolerances": TOL, "robust_starts": 2, "min_pretension_N": 3.0})
    assert isinstance(rob, RobustOptions) and rob.robust_starts == 2 and opt.min_pretension_N == 3.0


def test_the_study_schema_reaches_every_sizing_and_robust_option():
    """SizingFields.sizing_options() and RobustFields.robust_options() with the fields they
    leave out on purpose (NOT_IN_YAML, NOT_IN_YAML_ROBUST, each with its reason) cover
    SIZING_FIELDS and ROBUST_FIELDS exactly: a new option cannot be forgotten by the
    study schema, and the schema maps no field that does not exist."""
    from ccl_opt.study.schema.kinds import RobustFields, SizeCase, SizingFields

    case = SizeCase.model_validate({"kind": "size", "array": {"paper": {"n": 3}}, "tolerances": {"mass": 0.03}})
    sz = set(case.sizing_options())
    rb = set(case.robust_options())
    skipped = set(SizingFields.NOT_IN_YAML)
    skipped_rb = set(RobustFields.NOT_IN_YAML_ROBUST)
    assert sz | skipped == set(SIZING_FIELDS) and len(SIZING_FIELDS) == len(set(SIZING_FIELDS))
    assert rb | skipped_rb == set(ROBUST_FIELDS)
    assert not (rb & skipped_rb)
    assert all(isinstance(v, str) and v for v in {**SizingFields.NOT_IN_YAML, **RobustFields.NOT_IN_YAML_ROBUST}.values())
    # what a study maps is accepted by the options it names
    opt, ropt = split_options(case.max_async, {**case.sizing_options(), **case.robust_options()})
    opt.check(ccl_opt.paper_array(3))
    ropt.check(opt.pretension)


def test_no_field_is_both_mapped_and_left_out():
    from ccl_opt.study.schema.kinds import SizeCase, SizingFields

    case = SizeCase.model_validate({"kind": "size", "array": {"paper": {"n": 3}}})
    assert not (set(case.sizing_options()) & set(SizingFields.NOT_IN_YAML))
