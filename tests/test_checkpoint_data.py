"""Checkpoints are data, bound to the study and the code revision that wrote them: a
crafted chunk whose payload would create a file creates nothing (the pickle checkpoints
of earlier versions ran it), and a truncated, non-mapping, edited or foreign chunk is
computed again with one line saying why; every case result the runners and robust
sizing's Monte Carlos checkpoint comes back bit for bit."""

from __future__ import annotations

import json
import pathlib
import pickle
import shutil

import numpy as np
import pandas as pd
import pytest

import ccl_opt
from ccl_opt.array import DEG
from ccl_opt.cli import main
from ccl_opt.study.execution import cases as C
from ccl_opt.study.execution import checkpoint as ckmod
from ccl_opt.study.execution import interrupt
from ccl_opt.study.execution.checkpoint import Checkpoint, partial_folder, sha256_of
from ccl_opt.study.execution.codec import DataFormError, decode, encode
from ccl_opt.study.execution.parallel import TaskFailure
from ccl_opt.study.execution.run import execute
from ccl_opt.study.schema.loader import load_study
from tests.helpers import assert_same_data
from tests.survive_helpers import chunk_files, interrupt_after, mc_study


@pytest.fixture(autouse=True)
def _reset_interrupt():
    yield
    interrupt.reset()


class _Touch:
    """A pickle payload: unpickling it creates the file ``path``."""

    def __init__(self, path):
        self.path = pathlib.Path(path)

    def __reduce__(self):
        return pathlib.Path.touch, (self.path,)


def _round_trip(obj):
    return decode(json.loads(json.dumps(encode(obj), allow_nan=False)))


def _resolved(seed=7):
    return {"name": "x", "kind": "montecarlo", "seed": seed, "out": "ignored"}


# -- the codec ---------------------------------------------------------------------------
def test_every_kind_of_case_result_comes_back_bit_for_bit():
    arr = ccl_opt.paper_array(3).with_hinges(friction_torque_Nm=0.002, latch_lock=True)
    arg = dict(array=arr, dt_s=None, scheme=None, rtol=1e-4, t_max_s=600.0, max_async_rad=2.5 * DEG,
               allowable_load_N=None, history_rows=50, cable_law="tension_only", stop="settled")
    sim = C.simulate_case(arg)  # row, history/slack_intervals/latches frames, the Array, notes
    assert {"history", "slack_intervals", "latches"} <= set(sim["frames"])
    paper = C.paper_design_case(dict(n=3, max_async_deg=2.5, allowable_load_N=None, history_rows=20))
    from ccl_opt.sizing.tolerances import Tolerances, evaluate_ensemble, sample_factors

    f = sample_factors(Tolerances(mass=0.03, pretension=0.1), 3, 4, 1).to_dict("records")
    mc_rows = evaluate_ensemble((ccl_opt.paper_array(3, 3e4, 20.0), f, 0.0, 2.5, "linear"))  # robust sizing's rows
    odd = {"nan": float("nan"), "neg_zero": -0.0, "inf": float("-inf"), 3: (1, "a", None), "$key": np.float32(1.5),
           "npbool": np.bool_(True), "npint": np.int64(-3), "grid": np.arange(6.0).reshape(2, 3),
           "frame": pd.DataFrame({"a": [1.0, float("nan")], "b": ["x", None], "c": [True, False], 5: [1, 2]},
                                 index=pd.Index([10, 20], name="k")),
           "failure": TaskFailure(3, "ValueError", "boom", "traceback text")}
    for obj in (sim, paper, mc_rows, odd):
        assert_same_data(obj, _round_trip(obj))


@pytest.mark.parametrize("bad", [
    {"$pickle": "gASV"}, {"$np": "|O", "hex": ""}, {"$ndarray": "<f8", "shape": [3], "b64": "AAAA"},
    {"$float": "3ff0000000000000"}, {"$frame": {"columns": [], "index": {}, "data": []}}, {"$dict": [[[1], 2]]},
    {"$failure": {"index": "0"}}, {"$array": {"bodies": []}}, {"$tuple": 3},
])
def test_a_crafted_value_is_refused_as_data(bad):
    with pytest.raises(DataFormError):
        decode(bad)


def test_a_result_without_a_data_form_is_not_saved_and_the_run_goes_on(tmp_path, capsys):
    ck = Checkpoint(tmp_path / "r", _resolved())
    st = ck.stage("cases")
    st.save([(0, {"ok": 1.0})])
    st.save([(1, {"obj": object()})])
    assert [f.name for f in chunk_files(ck.folder)] == ["cases-0-0.json"]
    assert "cases-1-1 not saved (a result of type object has no data form)" in capsys.readouterr().err


# -- a resumed checkpoint ----------------------------------------------------------------
def _saved(tmp_path, results: dict, resolved=None, stage="cases"):
    """A checkpoint folder holding one chunk per result."""
    ck = Checkpoint(tmp_path / "r", resolved or _resolved())
    st = ck.stage(stage)
    for i, r in results.items():
        st.save([(i, r)])
    return ck.folder


def test_resume_gives_back_every_saved_result_bit_for_bit(tmp_path):
    res = {0: {"row": {"x_N": 0.1 + 0.2, "ok": True, "s": "a"}, "frames": {}, "wall_s": 1.0},
           1: TaskFailure(1, "RuntimeError", "boom"), 2: 4}
    _saved(tmp_path, res)
    done = Checkpoint(tmp_path / "r", _resolved(), resume=True).stage("cases").done
    assert_same_data(done, res)


def _corrupt(folder, how):
    f = folder / "cases-1-1.json"
    doc = json.loads(f.read_text())
    if how == "truncated":
        f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    elif how == "list":
        f.write_text("[1, 2, 3]")
    elif how == "string":
        f.write_text('"cases"')
    elif how == "pickle":
        f.write_bytes(pickle.dumps({1: 2}))
    elif how == "edited":  # a number changed, the hashes left as they were
        doc["results"][0][1]["row"]["x_N"] = 1e9
        f.write_text(json.dumps(doc))
    elif how == "edited_and_rehashed":  # an edit whose author recomputed the content hash: bad data type
        doc["results"][0][1] = {"$pickle": "anything"}
        doc["payload_sha256"] = sha256_of([doc["fingerprint_sha256"], "cases", 1, 1, doc["results"]])
        f.write_text(json.dumps(doc))
    elif how == "renamed":  # a chunk of cases 0..0 under the name of cases 1..1
        shutil.copy(folder / "cases-0-0.json", f)
    elif how == "wrong_stage":
        doc["stage"] = "samples"
        f.write_text(json.dumps(doc))
    elif how == "nan_constant":
        f.write_text(f.read_text().replace('"x_N":2.0', '"x_N":NaN'))
    return f


REASONS = {"truncated": "not valid JSON", "list": "holds a list", "string": "holds a str", "pickle": "is not text",
           "edited": "does not match its sha256", "edited_and_rehashed": "unknown tag '$pickle'",
           "renamed": "names another stage or range", "wrong_stage": "names another stage or range",
           "nan_constant": "not valid JSON"}


@pytest.mark.parametrize("how", list(REASONS))
def test_a_bad_chunk_is_computed_again_with_one_line_saying_why(tmp_path, capsys, how):
    res = {0: {"row": {"x_N": 1.0}}, 1: {"row": {"x_N": 2.0}}, 2: {"row": {"x_N": 3.0}}}
    folder = _saved(tmp_path, res)
    capsys.readouterr()
    f = _corrupt(folder, how)
    ck = Checkpoint(tmp_path / "r", _resolved(), resume=True)
    done = ck.stage("cases").done
    assert sorted(done) == [0, 2] and done[0] == res[0]  # the others are used, this one is not
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f.name in err[0] and REASONS[how] in err[0] and "computed again" in err[0], err
    assert ck.ignored == [(f.name, err[0].split(f"{f.name} ", 1)[1])]


def test_a_chunk_of_another_study_is_not_accepted(tmp_path, capsys):
    other = _saved(tmp_path / "other", {1: {"row": {"x_N": -5.0}}}, _resolved(seed=8))
    folder = _saved(tmp_path, {0: {"row": {"x_N": 1.0}}})
    shutil.copy(other / "cases-1-1.json", folder / "cases-1-1.json")
    capsys.readouterr()
    done = Checkpoint(tmp_path / "r", _resolved(), resume=True).stage("cases").done
    assert sorted(done) == [0]
    assert "written by another study or code revision" in capsys.readouterr().err


def test_a_checkpoint_of_another_code_revision_is_discarded(tmp_path, capsys, monkeypatch):
    _saved(tmp_path, {0: {"row": {"x_N": 1.0}}})
    real = ckmod.code_revision()
    monkeypatch.setattr(ckmod, "code_revision", lambda: {**real, "ccl_opt_sources_sha256": "0" * 64})
    capsys.readouterr()
    ck = Checkpoint(tmp_path / "r", _resolved(), resume=True)
    assert ck.stage("cases").done == {} and not ck.exists()
    err = capsys.readouterr().err
    assert "another code revision (ccl_opt_sources_sha256" in err and "every case computed again" in err


def test_the_code_revision_is_a_hash_of_the_package_sources_and_versions():
    rev = ckmod.code_revision()
    assert len(rev["ccl_opt_sources_sha256"]) == 64
    assert {"ccl_opt", "casadi", "numpy", "scipy", "pandas", "python"} <= set(rev)


@pytest.mark.parametrize("damage", ["pickle_era", "edited", "unreadable"])
def test_a_damaged_or_old_fingerprint_discards_the_checkpoint(tmp_path, capsys, damage):
    folder = _saved(tmp_path, {0: {"row": {"x_N": 1.0}}})
    fp = folder / "study.json"
    if damage == "pickle_era":  # the fingerprint an earlier version wrote beside its .pkl chunks
        fp.write_text(json.dumps({"study": _resolved(), "versions": {"ccl_opt": "0.1.0"}}))
        (folder / "cases-1-1.pkl").write_bytes(pickle.dumps({1: 2}))
    elif damage == "edited":
        d = json.loads(fp.read_text())
        d["code"]["casadi"] = "0.0"
        fp.write_text(json.dumps(d))
    else:
        fp.write_bytes(b"\xff\x00")
    capsys.readouterr()
    ck = Checkpoint(tmp_path / "r", _resolved(), resume=True)
    assert ck.stage("cases").done == {} and not ck.exists()
    assert "every case computed again" in capsys.readouterr().err


def test_a_changed_design_folder_discards_the_checkpoint(tmp_path, capsys):
    design = tmp_path / "sz"
    design.mkdir()
    (design / "array.resolved.yaml").write_text("array: 1\n")
    resolved = {**_resolved(), "design": str(design)}
    _saved(tmp_path, {0: {"row": {"x_N": 1.0}}}, resolved)
    assert Checkpoint(tmp_path / "r", resolved, resume=True).stage("cases").done  # unchanged: reused
    (design / "array.resolved.yaml").write_text("array: 2\n")
    capsys.readouterr()
    ck = Checkpoint(tmp_path / "r", resolved, resume=True)
    assert ck.stage("cases").done == {}
    assert "array.resolved.yaml' changed" in capsys.readouterr().err


# -- the whole way: ccl-opt run --resume -------------------------------------------------
def test_a_crafted_chunk_creates_no_file_and_the_resume_gives_the_uninterrupted_results(tmp_path, monkeypatch,
                                                                                         capsys):
    marker = tmp_path / "created_by_the_chunk"
    payload = pickle.dumps({40: _Touch(marker)})
    # what the pickle checkpoints of earlier versions did with a chunk: pickle.loads runs it
    pickle.loads(payload)
    assert marker.exists()
    marker.unlink()

    p = mc_study(tmp_path, samples=60, name="mcx", chunk_size=20)
    ref = execute(load_study(p), tmp_path / "ref", workers=1).path
    interrupt_after(monkeypatch, 2)
    assert main(["run", str(p), "--workers", "1"]) == 143
    monkeypatch.undo()
    part = partial_folder(tmp_path / "results" / "mcx")
    for name in ("samples-40-59.json", "samples-40-59.pkl"):
        (part / name).write_bytes(payload)
    good = json.loads((part / "samples-20-39.json").read_text())
    good["results"][0][1]["row"]["max_abs_dF_N"] = 0.0  # an edited row
    (part / "samples-20-39.json").write_text(json.dumps(good))
    capsys.readouterr()
    assert main(["run", str(p), "--workers", "1", "--resume"]) == 0
    err = capsys.readouterr().err
    assert not marker.exists()
    assert "samples-40-59.json is not used" in err and "samples-20-39.json is not used" in err
    out = tmp_path / "results" / "mcx"
    assert (out / "summary.csv").read_bytes() == (ref / "summary.csv").read_bytes()
    meta = json.loads((out / "meta.json").read_text())
    assert meta["resumed"] == {"cases_from_checkpoint": 20, "cases_computed": 41}
    assert {d["file"] for d in meta["checkpoint_ignored"]} == {"samples-20-39.json", "samples-40-59.json"}
    assert not part.exists()


def test_robust_sizing_monte_carlo_rows_resume_bit_for_bit(tmp_path):
    """The store of a Monte Carlo of robust sizing (monte_carlo(store=...), the hook
    robust.py's verification, pretension and search Monte Carlos take): the rows of a
    resumed run are those of an uninterrupted one, bit for bit, and an edited chunk is
    recomputed to the same rows."""
    from ccl_opt.sizing.tolerances import STORE_CHUNK, Tolerances, monte_carlo

    arr = ccl_opt.paper_array(3, 3e4, 20.0)
    tol = Tolerances(mass=0.03, inertia=0.05, spring=0.1, cable_stiffness=0.1, pretension=0.1)
    n = STORE_CHUNK + 40
    ref = monte_carlo(arr, tol, n, 5, 2.5, cable_law="linear")
    ck = Checkpoint(tmp_path / "r", _resolved())
    first = monte_carlo(arr, tol, n, 5, 2.5, cable_law="linear", store=ck.stage("robustmc_verification_x"))
    files = chunk_files(ck.folder)
    assert len(files) == 2
    doc = json.loads(files[1].read_text())
    doc["results"][0][1]["latched"] = False  # a forged row of the second chunk
    files[1].write_text(json.dumps(doc))
    ck2 = Checkpoint(tmp_path / "r", _resolved(), resume=True)
    st = ck2.stage("robustmc_verification_x")
    assert sorted(st.done) == list(range(STORE_CHUNK)) and ck2.ignored
    again = monte_carlo(arr, tol, n, 5, 2.5, cable_law="linear", store=st)
    for r in (first, again):
        assert_same_data(r.samples, ref.samples)
        assert r.probabilities == ref.probabilities
