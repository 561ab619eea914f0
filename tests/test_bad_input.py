"""Malformed study files, thrown at the loader on purpose: every one gives exit code 2 and
one line on stderr per error found, each naming the field (the YAML path), with no
traceback unless --debug. Hand-written cases for each class of mistake, then hypothesis: random values
put at random places of valid studies, random YAML structures and random text."""

from __future__ import annotations

import copy
import string
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ccl_opt.cli import main

SIM = "name: s\nkind: simulate\narray:\n  paper: {n: 4}\n  cable: {stiffness: 3e4 N/m, pretension: 40 N}\n"
REP = """name: r
kind: simulate
array:
  n: 4
  yoke:  {mass: 1.46 kg, inertia: 0.05 kg*m^2, length: 660 mm, com: 420 mm}
  panel: {mass: 11.95 kg, inertia: 1.45 kg*m^2, length: 1260 mm, com: 630 mm}
  root_hinge:  {spring: 2.7 N*mm/deg, residual_torque: 0.081 N*m}
  panel_hinge: {spring: 1.35 N*mm/deg, residual_torque: 0.081 N*m}
  root_pulley:  {diameter: 100 mm}
  panel_pulley: {diameter: 50 mm}
  cable: {stiffness: 3e4 N/m, pretension: 40 N}
"""
LIST = """name: l
kind: ideal
array:
  bodies:
    - {mass: 1.46 kg, inertia: 0.05 kg*m^2, length: 660 mm, com: 420 mm}
    - {mass: 11.95 kg, inertia: 1.45 kg*m^2, length: 1260 mm, com: 630 mm}
  hinges:
    - {spring: 2.7 N*mm/deg, residual_torque: -0.081 N*m, stowed: 90 deg}
    - {spring: 1.35 N*mm/deg, residual_torque: 0.081 N*m, stowed: -180 deg}
  ccls:
    - {pulley_a: {diameter: 100 mm}, pulley_b: {diameter: 50 mm}}
  cable: {stiffness: 3e4 N/m, pretension: 40 N}
"""
MC = "name: m\nkind: montecarlo\narray: {paper: {n: 4}}\n"
SWEEP = "name: w\nkind: sweep\nstudy:\n  kind: simulate\n  array: {paper: {n: 3}}\n"
SIZE = "name: z\nkind: size\narray: {paper: {n: 3}}\n"


def sub(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


#: (id, study text, the YAML path the message must name, words it must contain)
CASES = [
    # missing fields
    ("missing kind", "name: s\n", "kind", ["required"]),
    ("missing name", "kind: ideal\narray: {paper: {n: 3}}\n", "name", ["required"]),
    ("missing array", "name: s\nkind: simulate\n", "array", ["required"]),
    ("missing yoke", sub(REP, "  yoke:  {mass: 1.46 kg, inertia: 0.05 kg*m^2, length: 660 mm, com: 420 mm}\n", ""),
     "array.yoke", ["required"]),
    ("missing body field", sub(REP, "mass: 11.95 kg, ", ""), "array.panel.mass", ["required"]),
    ("missing cable", sub(REP, "  cable: {stiffness: 3e4 N/m, pretension: 40 N}\n", ""), "array.cable", ["required"]),
    ("missing pretension", sub(SIM, ", pretension: 40 N", ""), "array.cable.pretension", ["required"]),
    ("missing axis values", SWEEP + "axes: [{path: array.pulley_scale}]\n", "axes[0].values", ["required"]),
    # wrong units
    ("mass in m", sub(REP, "mass: 11.95 kg", "mass: 11.95 m"), "array.panel.mass", ["'11.95 m'", "[length]", "kg"]),
    ("mass plain", sub(REP, "mass: 11.95 kg", "mass: 11.95"), "array.panel.mass", ["plain number"]),
    ("spring without angle", sub(REP, "spring: 2.7 N*mm/deg", "spring: 2.7 N*mm"), "array.root_hinge.spring",
     ["no angle unit"]),
    ("stowed plain", sub(LIST, "stowed: 90 deg", "stowed: 90"), "array.hinges[0].stowed", ["plain number"]),
    ("pulley in kg", sub(REP, "diameter: 100 mm", "diameter: 100 kg"), "array.root_pulley.diameter", ["[mass]"]),
    ("inertia in kg", sub(LIST, "inertia: 1.45 kg*m^2", "inertia: 1.45 kg"), "array.bodies[1].inertia", ["[mass]"]),
    ("limit plain", SIM + "max_async: 2.5\n", "max_async", ["plain number"]),
    ("limit in rad/s", SIM + "max_async: 2.5 rad/s\n", "max_async", ["dimension"]),
    ("step in mm", SIM + "dt: 1 mm\n", "dt", ["'1 mm'", "time"]),
    ("stiffness in N", sub(SIM, "3e4 N/m", "3e4 N"), "array.cable.stiffness", ["cable stiffness"]),
    ("undefined unit", sub(SIM, "40 N", "40 Nn"), "array.cable.pretension", ["not a number with a unit"]),
    # negative, zero, NaN, inf
    ("negative mass", sub(REP, "mass: 11.95 kg", "mass: -11.95 kg"), "array.panel.mass", ["positive"]),
    ("negative length", sub(LIST, "length: 660 mm", "length: -660 mm"), "array.bodies[0].length", ["positive"]),
    ("negative stiffness", sub(SIM, "3e4 N/m", "-3e4 N/m"), "array.cable.stiffness", ["positive"]),
    ("negative pretension", sub(SIM, "40 N", "-40 N"), "array.cable.pretension", [">= 0"]),
    ("zero stowed", sub(LIST, "stowed: 90 deg", "stowed: 0 deg"), "array.hinges[0].stowed", ["non-zero"]),
    ("negative samples", MC + "samples: -5\n", "samples", ["greater than or equal to 1"]),
    ("negative scale", sub(SIM, "  cable:", "  pulley_scale: -1\n  cable:"), "array.pulley_scale", ["greater than 0"]),
    ("negative tolerance", MC + "tolerances: {mass: -3 %}\n", "tolerances.mass", ["between 0"]),
    ("nan mass", sub(REP, "mass: 11.95 kg", "mass: .nan"), "array.panel.mass", ["finite"]),
    ("nan in string", sub(REP, "mass: 11.95 kg", "mass: nan kg"), "array.panel.mass", ["finite"]),
    ("inf scale", sub(SIM, "  cable:", "  pulley_scale: .inf\n  cable:"), "array.pulley_scale", ["finite"]),
    ("inf in string", sub(SIM, "40 N", "inf N"), "array.cable.pretension", ["finite"]),
    ("nan tolerance", MC + "tolerances: {spring: .nan}\n", "tolerances.spring", ["finite"]),
    # strings where numbers belong, booleans
    ("samples word", MC + "samples: many\n", "samples", ["'many'", "integer"]),
    ("n word", "name: s\nkind: ideal\narray: {paper: {n: four}}\n", "array.paper.n", ["'four'", "integer"]),
    ("seed word", MC + "seed: abc\n", "seed", ["integer"]),
    ("scale word", sub(SIM, "  cable:", "  pulley_scale: big\n  cable:"), "array.pulley_scale", ["'big'"]),
    ("points float", "name: s\nkind: ideal\narray: {paper: {n: 3}}\ntheta1_points: 10.5\n", "theta1_points", ["integer"]),
    ("scale bool", sub(SIM, "  cable:", "  pulley_scale: true\n  cable:"), "array.pulley_scale", ["boolean"]),
    ("samples bool", MC + "samples: true\n", "samples", ["integer"]),
    ("tolerance bool", MC + "tolerances: {mass: yes}\n", "tolerances.mass", ["fraction"]),
    ("mass as list", sub(REP, "mass: 11.95 kg", "mass: [11.95, kg]"), "array.panel.mass", ["list"]),
    # huge n, empty lists
    ("huge paper n", "name: s\nkind: ideal\narray: {paper: {n: 1000}}\n", "array.paper.n", ["less than or equal to 50"]),
    ("huge repeat n", sub(REP, "n: 4", "n: 51"), "array.n", ["less than or equal to 50"]),
    ("huge n_values", "name: p\nkind: paper_sizing\nn_values: [3, 40]\n", "n_values[1]", ["less than or equal to 8"]),
    ("huge samples", MC + "samples: 10000000\n", "samples", ["less than or equal to 100000"]),
    ("huge grid", SWEEP + "axes:\n  - {path: array.pulley_scale, values: {start: 0.5, stop: 2, num: 200}}\n"
     "  - {path: t_max, values: {start: 100 s, stop: 200 s, num: 200}}\n", "axes", ["at most 10000"]),
    ("huge list form", "name: l\nkind: ideal\narray:\n  bodies: [" + ", ".join(["{mass: 1 kg, inertia: 1 kg*m^2, "
     "length: 1 m, com: 0.5 m}"] * 60) + "]\n  hinges: []\n  ccls: []\n", "array.bodies", ["at most 50"]),
    ("empty bodies", "name: l\nkind: ideal\narray: {bodies: [], hinges: [], ccls: []}\n", "array.bodies", ["at least 2"]),
    ("empty axes", SWEEP + "axes: []\n", "axes", ["at least 1"]),
    ("empty values", SWEEP + "axes: [{path: array.pulley_scale, values: []}]\n", "axes[0].values", ["at least 1"]),
    ("empty n_values", "name: p\nkind: paper_sizing\nn_values: []\n", "n_values", ["at least 1"]),
    ("hinge count", sub(LIST, "    - {spring: 1.35 N*mm/deg, residual_torque: 0.081 N*m, stowed: -180 deg}\n",
                        "    - {spring: 1.35 N*mm/deg, residual_torque: 0.081 N*m, stowed: -180 deg}\n" * 2),
     "array.hinges", ["one per body", "got 3"]),
    ("too few hinges", sub(LIST, "    - {spring: 1.35 N*mm/deg, residual_torque: 0.081 N*m, stowed: -180 deg}\n", ""),
     "array.hinges", ["at least 2"]),
    # cable law, friction, latch stops, stop mode
    ("cable law word", SIM + "cable_law: elastic\n", "cable_law", ["'tension_only'", "'linear'"]),
    ("stop mode word", SIM + "stop: latched\n", "stop", ["'latch1'", "'settled'"]),
    ("negative mu", sub(SIM, "  cable:", "  friction: {bearing_friction: -0.1, bearing_radius: 5 mm}\n  cable:"),
     "array.friction.bearing_friction", ["greater than or equal to 0"]),
    ("mu above 1", sub(SIM, "  cable:", "  friction: {bearing_friction: 1.5, bearing_radius: 5 mm}\n  cable:"),
     "array.friction.bearing_friction", ["less than or equal to 1"]),
    ("bearing larger than pulley", sub(SIM, "  cable:", "  friction: {bearing_friction: 0.01, bearing_radius: 80 mm}\n"
                                       "  cable:"), "array", ["bearing_radius", "0.08"]),
    ("negative hinge friction", sub(SIM, "  cable:", "  friction: {hinge_torque: -1 N*m}\n  cable:"),
     "array.friction.hinge_torque", [">= 0"]),
    ("friction width 0", sub(SIM, "  cable:", "  friction: {width: 0 rad/s}\n  cable:"), "array.friction.width",
     ["> 0"]),
    ("latch stiffness negative", sub(SIM, "  cable:", "  latch: {stiffness: -5 N*m/rad}\n  cable:"),
     "array.latch.stiffness", [">= 0"]),
    ("latch damping without stiffness", sub(SIM, "  cable:", "  latch: {damping: 5 N*m*s/rad}\n  cable:"),
     "array", ["latch_damping", "stiffness"]),
    ("latch list length", sub(SIM, "  cable:", "  latch: {stiffness: [500 N*m/rad, 500 N*m/rad]}\n  cable:"),
     "array.latch.stiffness", ["2 values for 4 hinges"]),
    ("hinge friction list length", sub(SIM, "  cable:", "  friction: {hinge_torque: [1 mN*m]}\n  cable:"),
     "array.friction.hinge_torque", ["1 values for 4 hinges"]),
    ("per-hinge item", sub(SIM, "  cable:", "  latch: {stiffness: [500 N*m/rad, -1 N*m/rad, 5 N*m/rad, 5 N*m/rad]}\n"
                           "  cable:"), "array.latch.stiffness", ["item 2", ">= 0"]),
    ("settled without stops", SIM + "stop: settled\n", "stop", ["latch model", "hinge 1", "latch.lock"]),
    ("lock with a stop", sub(SIM, "  cable:", "  latch: {lock: true, stiffness: 500 N*m/rad}\n  cable:"),
     "array.latch", ["latch.stiffness", "lock"]),
    ("lock word", sub(SIM, "  cable:", "  latch: {lock: sometimes}\n  cable:"), "array.latch.lock", ["bool"]),
    # duplicate and unknown keys
    ("duplicate top key", SIM + "array: {paper: {n: 3}}\n", "array", ["duplicate key", "line 3"]),
    ("duplicate nested key", sub(REP, "mass: 11.95 kg,", "mass: 11.95 kg, mass: 12 kg,"), "array.panel.mass",
     ["duplicate key"]),
    ("duplicate override", sub(REP, "  cable:", "  overrides: [{body: 2, mass: 1 kg}, {body: 2, mass: 2 kg}]\n  cable:"),
     "array.overrides[1].body", ["each body once"]),
    ("unknown nested key", sub(REP, "mass: 11.95 kg", "masss: 11.95 kg"), "array.panel.masss", ["unknown key"]),
    ("unknown top key", SIM + "sampels: 3\n", "sampels", ["unknown key", "expected one of"]),
    ("unknown kind", "name: s\nkind: simulation\n", "kind", ["'simulation'", "'simulate'"]),
    # wrong shapes
    ("array a list", "name: s\nkind: simulate\narray: [1, 2]\n", "array", ["paper: {n: N}"]),
    ("array a word", "name: s\nkind: simulate\narray: paper\n", "array", ["a mapping"]),
    ("axes a mapping", SWEEP + "axes: {path: x}\n", "axes", ["list"]),
    ("tolerances a number", MC + "tolerances: 5\n", "tolerances", ["dictionary"]),
    ("criteria word", SIM + "criteria: [latch, speed]\n", "criteria[1]", ["'speed'"]),
    # inconsistent values
    ("pulley ratio", sub(REP, "diameter: 100 mm", "diameter: 50 mm"), "array", ["pulley ratio", "CCL-1"]),
    ("com beyond length", sub(REP, "com: 630 mm", "com: 2 m"), "array.panel.com", ["0 <= com <= length"]),
    ("override body range", sub(REP, "  cable:", "  overrides: [{body: 9, mass: 3 kg}]\n  cable:"),
     "array.overrides[0].body", ["1..n = 4"]),
    ("diameter and radius", sub(REP, "{diameter: 100 mm}", "{diameter: 100 mm, radius: 50 mm}"), "array.root_pulley",
     ["exactly one"]),
    ("no diameter", sub(REP, "{diameter: 100 mm}", "{}"), "array.root_pulley", ["exactly one"]),
    ("pretension typo", sub(SIM, "pretension: 40 N", "pretension: idael"), "array.cable.pretension", ["'ideal'"]),
    ("eq50 angle", sub(SIM, "stiffness: 3e4 N/m", "stiffness: {eq50: 2.5}"), "array.cable.stiffness.eq50",
     ["plain number"]),
    ("ideal with damping", sub(LIST, "stowed: -180 deg}", "stowed: -180 deg, damping: 0.1 N*m*s/rad}"), "array",
     ["conservative"]),
    ("tolerance 300 %", MC + "tolerances: {mass: 3}\n", "tolerances.mass", ["3 %"]),
    ("tolerance reach", MC + "tolerances: {mass: 40 %}\n", "tolerances.mass", ["tolerance * 3 < 1"]),
    ("bounds reversed", SIZE + "stiffness_bounds: [1e7 N/m, 1e3 N/m]\n", "stiffness_bounds", ["lower < upper"]),
    ("EA not shared", SIZE + "derive_k_from_EA: true\n", "derive_k_from_EA", ["shared"]),
    ("load without limit", SIM + "criteria: [latch, load]\n", "allowable_load", ["criteria has 'load'"]),
    ("bad name", "name: ../etc\nkind: ideal\narray: {paper: {n: 3}}\n", "name", ["pattern"]),
    ("bad scheduler", MC + "execution: {scheduler: localhost}\n", "execution.scheduler", ["pattern"]),
    ("workers zero", MC + "execution: {workers: 0}\n", "execution.workers", ["greater than or equal to 1"]),
    # sizing: the bounds a real cable has, manufacturable values, the motorization margin, the search
    ("min pretension negative", SIZE + "min_pretension: -1 N\n", "min_pretension", ["'-1 N'", ">= 0"]),
    ("min pretension in kg", SIZE + "min_pretension: 5 kg\n", "min_pretension", ["'5 kg'", "[mass]"]),
    ("min pretension above bound", SIZE + "min_pretension: 2e5 N\n", "min_pretension", ["below the pretension upper"]),
    ("radius step zero", SIZE + "radius_step: 0 mm\n", "radius_step", ["'0 mm'", "positive length"]),
    ("radius step negative", SIZE + "radius_step: -0.5 mm\n", "radius_step", ["'-0.5 mm'", "positive length"]),
    ("radius step plain", SIZE + "radius_step: 5\n", "radius_step", ["plain number"]),
    ("stiffness step zero", SIZE + "stiffness_step: 0 N/m\n", "stiffness_step", ["'0 N/m'", "positive"]),
    ("stiffness step in N", SIZE + "stiffness_step: 100 N\n", "stiffness_step", ["'100 N'", "cable stiffness"]),
    ("catalogue item negative", SIZE + "stiffness_catalogue: [1e3 N/m, -5 N/m]\n", "stiffness_catalogue[1]",
     ["'-5 N/m'", "positive"]),
    ("catalogue not a list", SIZE + "stiffness_catalogue: 1e3 N/m\n", "stiffness_catalogue", ["list"]),
    ("catalogue and step", SIZE + "stiffness_catalogue: [1e3 N/m]\nstiffness_step: 100 N/m\n", "",
     ["stiffness_step and stiffness_catalogue", "one of them"]),
    ("motorization mu", SIZE + "motorization: {friction_coefficient: 2}\n", "motorization.friction_coefficient",
     ["less than or equal to 1"]),
    ("motorization radius", SIZE + "motorization: {bearing_radius: -1 mm}\n", "motorization.bearing_radius",
     ["'-1 mm'", ">= 0"]),
    ("motorization typo", SIZE + "motorization: {frction_coefficient: 0.1}\n", "motorization.frction_coefficient",
     ["did you mean 'friction_coefficient'"]),
    ("motorization number", SIZE + "motorization: 3\n", "motorization", ["dictionary"]),
    ("search word", SIZE + "search: globl\n", "search", ["'globl'", "'global' or 'local'"]),
    ("search typo", SIZE + "serch: local\n", "serch", ["did you mean 'search'"]),
    ("search points zero", SIZE + "search_points: 0\n", "search_points", ["greater than or equal to 1"]),
    ("search points float", SIZE + "search_points: 1.5\n", "search_points", ["integer"]),
    ("search solves zero", SIZE + "search_solves: 0\n", "search_solves", ["greater than or equal to 1"]),
    ("search seed negative", SIZE + "search_seed: -1\n", "search_seed", ["greater than or equal to 0"]),
    ("verify rounds", SIZE + "verify_rounds: 11\n", "verify_rounds", ["less than or equal to 10"]),
    ("robust starts", SIZE + "robust_starts: 0\n", "robust_starts", ["greater than or equal to 1"]),
    ("prices without tolerances", SIZE + "tolerance_prices: true\n", "", ["tolerance_prices = True",
                                                                           "expected tolerances too"]),
    ("prices of a zero tolerance", SIZE + "tolerances: {mass: 3 %, spring: 0 %}\ntolerance_prices: [spring]\n", "",
     ["item 'spring' has tolerances.spring = 0", "tolerance > 0"]),
    ("prices unknown item", SIZE + "tolerances: {mass: 3 %}\ntolerance_prices: [length]\n", "tolerance_prices",
     ["'length'"]),
    ("prices twice", SIZE + "tolerances: {mass: 3 %}\ntolerance_prices: [mass, mass]\n", "",
     ["expected each item once"]),
    ("failure target 0", SIZE + "tolerances: {mass: 3 %}\nmax_failure_probability: 0\n", "max_failure_probability",
     ["greater than 0"]),
    ("failure target 1", SIZE + "tolerances: {mass: 3 %}\nmax_failure_probability: 1\n", "max_failure_probability",
     ["less than 1"]),
    ("scenario samples", SIZE + "scenario_samples: 0\n", "scenario_samples", ["greater than or equal to 1"]),
    ("scenarios per round", SIZE + "scenarios_per_round: 0\n", "scenarios_per_round", ["greater than or equal to 1"]),
    ("max rounds", SIZE + "max_rounds: 0\n", "max_rounds", ["greater than or equal to 1"]),
    ("search margin", SIZE + "search_margin: 60 %\n", "search_margin", ["'60 %'", "between 0 and 0.5"]),
    ("search margin half", SIZE + "search_margin: 0.5\n", "search_margin", ["less than 0.5"]),
    ("min pretension typo", SIZE + "min_pretention: 2 N\n", "min_pretention", ["did you mean 'min_pretension'"]),
    # sweeps
    ("sweep unknown path", SWEEP + "axes: [{path: array.nope, values: [1]}]\n", "axes[0].path", ["'nope'"]),
    ("sweep path outside", SWEEP + "axes: [{path: nope, values: [1]}]\n", "axes[0].path", ["path into"]),
    ("sweep bad value", SWEEP + "axes: [{path: array.cable.stiffness, values: [1e4 N/m, -1 N/m]}]\n",
     "axes[0].values[1]", ["'-1 N/m'", "positive"]),
    ("sweep value unit", SWEEP + "axes: [{path: max_async, values: [1 deg, 2 kg]}]\n", "axes[0].values[1]", ["[mass]"]),
    ("sweep index", SWEEP + "axes: [{path: 'array.overrides[3].mass', values: [1 kg]}]\n", "axes[0].path",
     ["list of 0"]),
    ("sweep twice", SWEEP + "axes: [{path: max_async, values: [1 deg]}, {path: max_async, values: [2 deg]}]\n",
     "axes[1].path", ["each path once"]),
    ("sweep zip lengths", SWEEP + "mode: zip\naxes: [{path: max_async, values: [1 deg]}, "
     "{path: t_max, values: [1 s, 2 s]}]\n", "axes", ["equal length"]),
    ("sweep in sweep", "name: w\nkind: sweep\nstudy: {kind: sweep}\naxes: [{path: x, values: [1]}]\n", "study.kind",
     ["'montecarlo'"]),
    ("sweep log range", SWEEP + "axes: [{path: array.pulley_scale, values: {start: 0, stop: 2, num: 3, spacing: log}}]\n",
     "axes[0].values", ["> 0"]),
    ("sweep range units", SWEEP + "axes: [{path: t_max, values: {start: 1 s, stop: 2 kg, num: 3}}]\n",
     "axes[0].values", ["one kind"]),
    # the file itself
    ("yaml syntax", "name: s\nkind: [simulate\n", "", ["not valid YAML"]),
    ("empty file", "", "", ["empty file"]),
    ("a list", "- 1\n- 2\n", "", ["a list"]),
    ("a scalar", "hello\n", "", ["a str"]),
    ("tab indent", "name: s\nkind: ideal\narray:\n\tpaper: {n: 3}\n", "", ["not valid YAML"]),
    ("a non-string key", "name: s\nkind: ideal\n? [1, 2]\n: 3\n", "", ["key"]),
]


def _error_lines(err: str) -> list[str]:
    """The lines of an exit-2 stderr: one per error, each 'ccl-opt: error: ...', no traceback."""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert lines and "Traceback" not in err, err
    assert all(ln.startswith("ccl-opt: error: ") for ln in lines), err
    return lines


def _check(rc: int, err: str, path: str, words: list[str]):
    assert rc == 2, err
    lines = _error_lines(err)
    if path:
        named = [ln for ln in lines if f": {path} = " in ln or f": {path}: " in ln]
        assert named, (path, err)
        line = named[0]
    else:
        assert len(lines) == 1, err
        line = lines[0]
    for w in words:
        if w.startswith("line "):
            assert f".yaml:{w.split()[1]}:" in line or w in line, (w, line)
        else:
            assert w in line, (w, line)


@pytest.mark.parametrize("text, path, words", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_exit_2_one_line_naming_the_field(tmp_path, capsys, text, path, words):
    p = tmp_path / "study.yaml"
    p.write_text(text, encoding="utf-8")
    rc = main(["validate", str(p)])
    _check(rc, capsys.readouterr().err, path, words)


@pytest.mark.parametrize("text, path, words", [c[1:] for c in CASES[::9]], ids=[c[0] for c in CASES[::9]])
def test_run_refuses_the_same_input_before_running(tmp_path, capsys, text, path, words):
    p = tmp_path / "study.yaml"
    p.write_text(text, encoding="utf-8")
    rc = main(["run", str(p), "--out", str(tmp_path / "out")])
    _check(rc, capsys.readouterr().err, path, words)
    assert not (tmp_path / "out").exists()


def test_debug_shows_the_traceback(tmp_path, capsys):
    p = tmp_path / "study.yaml"
    p.write_text(sub(REP, "mass: 11.95 kg", "mass: 11.95 m"), encoding="utf-8")
    assert main(["validate", str(p), "--debug"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" in err and err.strip().splitlines()[-1].startswith("ccl-opt: error: ")


def test_missing_and_unreadable_files(tmp_path, capsys):
    assert main(["validate", str(tmp_path / "nope.yaml")]) == 2
    assert "not found" in capsys.readouterr().err
    d = tmp_path / "dir.yaml"
    d.mkdir()
    assert main(["validate", str(d)]) == 2
    assert "cannot read" in capsys.readouterr().err
    b = tmp_path / "bin.yaml"
    b.write_bytes(b"\xff\xfe\x00name")
    assert main(["validate", str(b)]) == 2
    assert "cannot read" in capsys.readouterr().err


def test_bad_command_lines(capsys):
    for argv in ([], ["frobnicate"], ["run"], ["run", "x.yaml", "--workers", "0"], ["run", "x.yaml", "--workers", "two"],
                 ["validate", "a.yaml", "b.yaml"], ["schema", "--kind", "nope"]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert "Traceback" not in err and err.strip().splitlines()[-1].startswith(("ccl-opt: error:", "usage:")), (argv, err)


# -- hypothesis ---------------------------------------------------------------------------------
VALID = {
    "simulate_repeat": yaml.safe_load(REP),
    "ideal_list": yaml.safe_load(LIST),
    "montecarlo": yaml.safe_load(MC + "samples: 10\ntolerances: {mass: 3 %}\n"),
    "sweep": yaml.safe_load(SWEEP + "axes: [{path: array.pulley_scale, values: [0.5, 1.0]}]\n"),
    "size": yaml.safe_load(SIZE),
}


def _leaves(d, path=()):
    if isinstance(d, dict):
        for k, v in d.items():
            yield from _leaves(v, path + (k,))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            yield from _leaves(v, path + (i,))
    yield path


def _set(d, path, value):
    cur = d
    for p in path[:-1]:
        cur = cur[p]
    cur[path[-1]] = value


junk = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-10**30, 10**30), st.floats(allow_nan=True, allow_infinity=True),
              st.text(max_size=20), st.sampled_from(["1 kg", "-2 mm", "nan N", "3 %", "90 deg", "1e400 m", "ideal",
                                                     "2.7 N*mm/deg", "kg", "1 m/m", "0", "{", "1e5"])),
    lambda children: st.one_of(st.lists(children, max_size=3),
                               st.dictionaries(st.text(string.ascii_letters + "_", min_size=1, max_size=8), children,
                                               max_size=3)),
    max_leaves=6,
)


def _run(tmp_path: Path, text: str, capsys) -> tuple[int, str]:
    p = tmp_path / "h.yaml"
    p.write_text(text, encoding="utf-8")
    rc = main(["validate", str(p)])
    return rc, capsys.readouterr().err


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(which=st.sampled_from(sorted(VALID)), data=st.data(), value=junk)
def test_random_value_at_a_random_place(tmp_path, capsys, which, data, value):
    """A valid study with one value (or mapping, or list) replaced by junk: exit 0 or 2,
    never a crash; a 2 is one line per error, each naming a path."""
    d = copy.deepcopy(VALID[which])
    paths = [p for p in _leaves(d) if p]
    path = data.draw(st.sampled_from(paths))
    _set(d, path, value)
    rc, err = _run(tmp_path, yaml.safe_dump(d), capsys)
    assert rc in (0, 2), err
    if rc == 2:
        _error_lines(err)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(doc=junk, kind=st.sampled_from(["ideal", "simulate", "size", "montecarlo", "sweep", "paper_sizing",
                                       "paper_table3", "paper_table45", "other"]))
def test_random_structures(tmp_path, capsys, doc, kind):
    d = {"name": "h", "kind": kind, "array": doc} if not isinstance(doc, dict) else {"name": "h", "kind": kind, **doc}
    rc, err = _run(tmp_path, yaml.safe_dump(d), capsys)
    assert rc in (0, 2), err
    if rc == 2:
        _error_lines(err)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=st.text(alphabet=st.characters(codec="utf-8"), max_size=200))
def test_random_text(tmp_path, capsys, text):
    rc, err = _run(tmp_path, text, capsys)
    assert rc == 2, err
    _error_lines(err)


# -- every error at once ------------------------------------------------------------------------
SEVERAL = """name: bad
kind: montecarlo
array:
  paper: {n: 3}
  cable: {stifness: 3e4 N/m, pretension: 20 N}
samples: -4
seed: 1.5
tolerances: {mas: 3 %, spring: 200 %}
stop: setled
execution: {workers: 0}
zzzzzz: 1
"""


def test_every_error_is_shown_with_its_line_path_value_and_expectation(tmp_path, capsys):
    p = tmp_path / "study.yaml"
    p.write_text(SEVERAL, encoding="utf-8")
    assert main(["validate", str(p)]) == 2
    lines = _error_lines(capsys.readouterr().err)
    want = [  # (line, text): every error of the file, in the order of its lines
        (5, "array.cable.stifness = '3e4 N/m': unknown key; did you mean 'stiffness'?"),
        (5, "array.cable.stiffness: required field is missing"),
        (6, "samples = -4: expected: input should be greater than or equal to 1"),
        (7, "seed = 1.5: expected: input should be a valid integer"),
        (8, "tolerances.mas = '3 %': unknown key; did you mean 'mass'?"),
        (8, "tolerances.spring = '200 %': expected: a fraction between 0 and 0.5"),
        (9, "stop = 'setled': expected: input should be 'latch1' or 'settled'"),
        (10, "execution.workers = 0: expected: input should be greater than or equal to 1"),
        (11, "zzzzzz = 1: unknown key; expected one of: "),
    ]
    assert len(lines) == len(want), lines
    for got, (line, text) in zip(lines, want):
        assert got.startswith(f"ccl-opt: error: {p}:{line}: {text}"), (got, line, text)
    assert {"samples", "seed", "tolerances", "design"} <= set(lines[-1].split("expected one of: ")[1].split(", "))
    # --debug shows them all too, after the traceback
    assert main(["validate", str(p), "--debug"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" in err and sum("ccl-opt: error: " in ln for ln in err.splitlines()) == len(want)


@pytest.mark.parametrize("text, line", [
    (sub(REP, "mass: 11.95 kg", "masss: 11.95 kg"), "array.panel.masss = '11.95 kg': unknown key; did you mean 'mass'?"),
    (sub(LIST, "spring: 2.7 N*mm/deg", "sprin: 2.7 N*mm/deg"),
     "array.hinges[0].sprin = '2.7 N*mm/deg': unknown key; did you mean 'spring'?"),
    (MC + "sampels: 3\n", "sampels = 3: unknown key; did you mean 'samples'?"),
    (SWEEP + "axes: [{path: array.pulley_scale, values: [1]}]\n" + "execution: {worker: 1}\n",
     "execution.worker = 1: unknown key; did you mean 'workers'?"),
    (sub(SWEEP, "  array: {paper: {n: 3}}\n", "  array: {paper: {n: 3}, frction: {}}\n")
     + "axes: [{path: array.pulley_scale, values: [1]}]\n",
     "study.array.frction: unknown key; did you mean 'friction'?"),
    (SIM.replace("paper: {n: 4}", "paper: {n: 4}\n  latch: {lok: true}"),
     "array.latch.lok = True: unknown key; did you mean 'lock'?"),
])
def test_an_unknown_key_names_the_closest_allowed_key_at_its_level(tmp_path, capsys, text, line):
    p = tmp_path / "study.yaml"
    p.write_text(text, encoding="utf-8")
    assert main(["validate", str(p)]) == 2
    lines = _error_lines(capsys.readouterr().err)
    assert any(line in ln for ln in lines), lines


def test_the_allowed_keys_follow_the_unions_of_the_schema():
    from ccl_opt.study.schema.loader import allowed_keys

    assert "stiffness" in allowed_keys(("simulate", "array", "<paper>", "cable", "x"))
    assert "spring" in allowed_keys(("ideal", "array", "<list>", "hinges", 0, "x"))
    assert "workers" in allowed_keys(("sweep", "execution", "x"))
    assert "lock" in allowed_keys(("sweep", "study", "simulate", "array", "<repeat>", "latch", "x"))
    assert allowed_keys(("nope", "x")) is None


def test_stop_settled_runs_with_perfect_locks_and_its_reference_says_so(tmp_path, capsys):
    """The field reference of 'stop' states the rule the code applies: a latch model at
    every hinge, a stop (latch.stiffness > 0) or a perfect lock (latch.lock: true)."""
    from ccl_opt.study.schema.kinds import SimulateCase

    p = tmp_path / "study.yaml"
    p.write_text(SIM.replace("paper: {n: 4}", "paper: {n: 4}\n  latch: {lock: true}") + "stop: settled\n",
                 encoding="utf-8")
    assert main(["validate", str(p)]) == 0
    text = SimulateCase.model_fields["stop"].description
    assert "array.latch.stiffness > 0" in text and "array.latch.lock: true" in text
    doc = (Path(__file__).resolve().parents[1] / "docs" / "study-files.md").read_text(encoding="utf-8")
    assert "or a perfect lock (array.latch.lock: true)" in doc


def test_an_empty_stiffness_catalogue_is_refused(tmp_path, capsys):
    p = tmp_path / "study.yaml"
    p.write_text(SIZE + "stiffness_catalogue: []\n", encoding="utf-8")
    rc = main(["validate", str(p)])
    _check(rc, capsys.readouterr().err, "stiffness_catalogue", [])
