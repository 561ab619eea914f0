"""Checkpoints and interruption in-process: run_tasks skips the cases a
checkpoint holds and saves every finished chunk; an interrupted study keeps its finished
cases in results/.<name>.partial and --resume computes only the missing ones; a resume
with a changed study is refused (exit 2) naming the field; the exit codes 130/143/129
with one line on stderr; a worker process of the pool is stopped on an interrupt."""

import json
import os
import signal
import time

import pandas as pd
import pytest

from ccl_opt.cli import main
from ccl_opt import executor
from ccl_opt.study.execution import interrupt
from ccl_opt.study.execution.checkpoint import Checkpoint, CheckpointMismatch, first_difference, partial_folder
from ccl_opt.study.execution.parallel import Task, TaskFailure, run_tasks
from ccl_opt.study.execution.run import execute
from ccl_opt.study.schema.loader import load_study, resolved_dict
from tests.survive_helpers import interrupt_after, mc_study

CALLS: list = []


def square(x):
    CALLS.append(x)
    return x * x


def sleepy(x):
    time.sleep(x)
    return os.getpid()


class Store:
    def __init__(self, done):
        self.done = dict(done)
        self.saved = []

    def save(self, pairs):
        self.saved.append(sorted(i for i, _ in pairs))


def test_run_tasks_skips_checkpointed_cases_and_saves_each_chunk():
    CALLS.clear()
    store = Store({0: 0, 3: 9, 7: 49})
    res, info = run_tasks([Task(square, i) for i in range(10)], workers=1, chunk_size=3, checkpoint=store)
    assert res == [i * i for i in range(10)]
    assert sorted(CALLS) == [1, 2, 4, 5, 6, 8, 9]
    assert store.saved == [[1, 2, 4], [5, 6, 8], [9]] and info["from_checkpoint"] == 3
    CALLS.clear()
    res, info = run_tasks([Task(square, i) for i in range(3)], checkpoint=Store({0: 0, 1: 1, 2: 4}))
    assert res == [0, 1, 4] and CALLS == [] and info["backend"] == "checkpoint"


def test_first_difference_names_the_field():
    a = {"seed": 7, "tolerances": {"mass": "3 %", "spring": "10 %"}, "n_values": [3, 4]}
    assert first_difference(a, a) is None
    assert first_difference(a, {**a, "seed": 8}) == "seed"
    assert first_difference(a, {**a, "tolerances": {"mass": "4 %", "spring": "10 %"}}) == "tolerances.mass"
    assert first_difference(a, {**a, "n_values": [3, 5]}) == "n_values.1"


def test_interrupted_study_keeps_its_chunks_and_resume_completes_identically(tmp_path, monkeypatch, capsys):
    p = mc_study(tmp_path, samples=80, name="mci", chunk_size=20)
    ref = execute(load_study(p), tmp_path / "ref", workers=1).path
    interrupt_after(monkeypatch, 2, signal.SIGTERM)
    assert main(["run", str(p), "--workers", "1"]) == 143
    err = capsys.readouterr().err.strip().splitlines()
    part = partial_folder(tmp_path / "results" / "mci")
    assert len(err) == 1 and "interrupted by SIGTERM" in err[0] and "40 finished cases kept" in err[0]
    assert str(part) in err[0] and "--resume" in err[0]
    assert sorted(f.name for f in part.iterdir()) == ["samples-0-19.json", "samples-20-39.json", "study.json"]
    assert not (tmp_path / "results" / "mci").exists()
    assert not [f for f in (tmp_path / "results").iterdir() if ".tmp-" in f.name]
    monkeypatch.undo()
    CALLS.clear()
    assert main(["run", str(p), "--workers", "1", "--resume", "--quiet"]) == 0
    out = tmp_path / "results" / "mci"
    assert (out / "summary.csv").read_bytes() == (ref / "summary.csv").read_bytes()
    meta = json.loads((out / "meta.json").read_text())
    assert meta["resumed"] == {"cases_from_checkpoint": 40, "cases_computed": 41}
    assert not part.exists()


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143), (signal.SIGHUP, 129)])
def test_exit_codes_per_signal(tmp_path, monkeypatch, capsys, signum, code):
    p = mc_study(tmp_path, samples=30, name="mcs", chunk_size=10)
    interrupt_after(monkeypatch, 1, signum)
    assert main(["run", str(p), "--workers", "1"]) == code
    assert f"interrupted by {signal.Signals(signum).name}" in capsys.readouterr().err
    assert interrupt.EXIT_CODES[int(signum)] == code


def test_resume_with_a_changed_study_is_refused_naming_the_field(tmp_path, monkeypatch, capsys):
    p = mc_study(tmp_path, samples=40, name="mcc", chunk_size=10)
    interrupt_after(monkeypatch, 1)
    assert main(["run", str(p), "--workers", "1"]) == 143
    monkeypatch.undo()
    capsys.readouterr()
    p2 = mc_study(tmp_path, samples=40, name="mcc", chunk_size=10, seed=8)
    assert main(["run", str(p2), "--resume"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "field 'seed'" in err[0] and "--resume" in err[0]
    p3 = mc_study(tmp_path, samples=40, name="mcc", chunk_size=10, tolerances={"mass": "4 %"})
    with pytest.raises(CheckpointMismatch, match="tolerances.mass"):
        execute(load_study(p3), resume=True)
    # execution and out do not change any result: a resume with other workers/chunks is fine
    st = load_study(mc_study(tmp_path, samples=40, name="mcc", chunk_size=7))
    Checkpoint(st.out_dir, resolved_dict(st), resume=True)
    assert partial_folder(st.out_dir).exists()


def test_a_failed_case_is_checkpointed_as_a_failure():
    store = Store({})
    res, _ = run_tasks([Task(square, 2), Task(square, "x")], workers=1, checkpoint=store)
    assert res[0] == 4 and isinstance(res[1], TaskFailure) and "TypeError" in res[1].line()


def test_pool_workers_are_stopped_on_an_interrupt(monkeypatch):
    """The local pool: an interrupt while its workers are busy terminates them at once
    (they do not finish their chunks)."""
    pids = []
    orig = executor._stop_pool

    def spy(ex):
        pids.extend(p.pid for p in (ex._processes or {}).values())
        orig(ex)

    monkeypatch.setattr(executor, "_stop_pool", spy)
    monkeypatch.setattr(executor, "finished", lambda *a, **k: (_ for _ in ()).throw(interrupt.Interrupted(signal.SIGINT)))
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        run_tasks([Task(sleepy, 30.0) for _ in range(4)], workers=2, chunk_size=1)
    assert time.monotonic() - t0 < 10
    assert len(pids) == 2
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    interrupt.reset()


@pytest.fixture(autouse=True)
def _reset_interrupt():
    yield
    interrupt.reset()


def test_summary_frame_reports_a_failed_sample_in_its_row():
    from ccl_opt.study.execution.runners import mc_samples_frame

    f = pd.DataFrame({"f_mass_body1": [1.0, 1.1]})
    rows = mc_samples_frame(f, [{"row": {"latched": True}}, TaskFailure(1, "RuntimeError", "boom")])
    assert rows.error.tolist() == ["", "case 1: RuntimeError: boom"]
