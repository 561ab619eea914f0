"""The committed sizing reference values (results/benchmarks/sizing_references.json, made by
benchmarks/sizing_references.py) hold what they claim: every design is re-verified here by
re-simulation (``verify(array, 2.5, None)``, every margin >= 0), its sum T0 is the sum of
its table, and each case's best and quality target follow from its verified methods. The
slow test re-runs the black-box search on one case and gets the committed design back.

The scripts live under ``benchmarks/`` (not a package); they are loaded from their file
paths with importlib, without touching sys.path.
"""

import importlib.util
import json
import sys
from pathlib import Path

import pytest
from pytest import approx

BENCH = Path(__file__).resolve().parents[2] / "benchmarks"
REFS = Path(__file__).resolve().parents[2] / "results" / "benchmarks" / "sizing_references.json"


def _load(name):
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, BENCH / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    try:
        spec.loader.exec_module(mod)
    except BaseException:
        sys.modules.pop(name, None)
        raise
    return mod


def _cases():
    doc = json.loads(REFS.read_text())
    return [(group, key, case) for group in ("paper", "held_out") for key, case in doc.get(group, {}).items()]


def _params():
    # n >= 5: a verification of several seconds each, in the slow set
    return [pytest.param(*c, id=c[1], marks=[pytest.mark.slow] if c[1][:2] in ("n5", "n6") else [])
            for c in _cases()]


def test_reference_file_says_what_it_holds():
    """Every case the script plans is in the file, each with the methods it planned; a case
    whose methods did not all finish (the 32-start SLSQP takes about an hour per case at
    n >= 4 on 2 cores) says so with ``complete: false``, and its target is the best of the
    methods it has. Which cases are complete is pinned here, so that a regeneration that
    loses or adds a method shows up."""
    doc = json.loads(REFS.read_text())
    _load("sizing_peers")
    refs = _load("sizing_references")
    want = refs.cases()
    got = {key: case for group in ("paper", "held_out") for key, case in doc.get(group, {}).items()}
    assert set(got) == set(want)
    for key, case in got.items():
        assert set(case["methods_planned"]) == set(want[key]["methods"]), key
        assert set(case["methods"]) <= set(case["methods_planned"]), key
        assert case["complete"] is (set(case["methods"]) == set(case["methods_planned"])), key
    assert {k for k, c in got.items() if c["complete"]} == {"n3_free", "n3_fixed", "n4_free", "n4_fixed", "n5_fixed"}


@pytest.mark.parametrize("group,key,case", _params())
def test_reference_designs_verify(group, key, case):
    peers = _load("sizing_peers")
    refs = _load("sizing_references")
    base = refs.cases()[key]["build"]()
    ok = {}
    for method, r in case["methods"].items():
        if r.get("sum_T0_N") is None:
            continue
        assert sum(row["T0_N"] for row in r["table"]) == approx(r["sum_T0_N"], rel=1e-12), (key, method)
        if case["pulley"] == "fixed":
            assert all(row["pulley_scale"] == approx(1.0, abs=1e-12) for row in r["table"])
        ver = peers.verification(peers.array_of(base, r["table"]), 2.5)
        assert ver["ok"] == r["verification"]["ok"], (key, method)
        assert ver["min_margin_async_deg"] == approx(r["verification"]["min_margin_async_deg"], rel=1e-6, abs=1e-9)
        if ver["ok"]:
            assert all(row["margin"] >= 0 for row in ver["rows"]), (key, method)
            ok[method] = r["sum_T0_N"]
    assert ok, key
    best = min(ok, key=ok.get)
    assert case["best"] == {"method": best, "sum_T0_N": ok[best]}
    assert case["target_sum_T0_N"] == approx(1.005 * ok[best], rel=1e-12)


def test_summarize_takes_the_best_verified_method():
    _load("sizing_peers")
    refs = _load("sizing_references")
    case = {"methods_planned": ["a", "b", "c"],
            "methods": {"a": {"sum_T0_N": 5.0, "verification": {"ok": False}},
                        "b": {"sum_T0_N": 7.0, "verification": {"ok": True}},
                        "c": {"sum_T0_N": 6.0, "verification": {"ok": True}}}}
    refs.summarize(case)
    assert case["best"] == {"method": "c", "sum_T0_N": 6.0} and case["target_sum_T0_N"] == approx(6.03)
    assert case["complete"] is True
    del case["methods"]["b"]
    refs.summarize(case)
    assert case["complete"] is False


@pytest.mark.slow
def test_blackbox_reference_is_reproduced():
    peers = _load("sizing_peers")
    refs = _load("sizing_references")
    case = json.loads(REFS.read_text())["paper"]["n4_free"]["methods"]["blackbox"]
    r = peers.blackbox_search(refs.paper_array(4), 2.5, pulley="free", log=None, **refs.BLACKBOX)
    assert r["sum_T0_N"] == approx(case["sum_T0_N"], rel=1e-9)
    assert [row["k_N_per_m"] for row in r["table"]] == approx([row["k_N_per_m"] for row in case["table"]], rel=1e-9)
