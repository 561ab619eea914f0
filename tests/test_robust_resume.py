"""Robust sizing's Monte Carlos checkpoint their finished chunks: a robust ``size`` study
killed after its first chunks were saved, resumed with ``--resume``, computes only what
is missing (the cases it loads plus the cases it computes are the cases of an
uninterrupted run) and ends with the same design, probabilities and verification samples
as an uninterrupted run."""

from __future__ import annotations

import json
import re
import signal

import pytest

from ccl_opt.study.execution import run as run_module
from ccl_opt.study.execution.checkpoint import Checkpoint
from tests.survive_helpers import chunk_files, robust_study, start, wait_for, wait_group_gone


class _CountingCheckpoint(Checkpoint):
    """The run's checkpoint, kept so that the test can read how many cases it computed."""

    made: list = []

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        _CountingCheckpoint.made.append(self)


@pytest.mark.slow
def test_robust_size_resumes_its_monte_carlos(tmp_path, monkeypatch):
    # the uninterrupted run, in this process: how many Monte Carlo cases it computes
    ref_p = robust_study(tmp_path, "ref")
    monkeypatch.setattr(run_module, "Checkpoint", _CountingCheckpoint)
    _CountingCheckpoint.made.clear()
    run_module.execute(ref_p, progress=False)
    monkeypatch.undo()
    (ref_ckpt,) = _CountingCheckpoint.made
    total = ref_ckpt.saved
    assert ref_ckpt.loaded == 0 and total > 0
    p = robust_study(tmp_path, "rob")
    out = tmp_path / "results" / "rob"
    partial = tmp_path / "results" / ".rob.partial"
    proc = start(["run", str(p), "--quiet"])
    # wait for saved Monte Carlo chunks of robust sizing, then interrupt
    assert wait_for(lambda: any("robustmc_" in f.name for f in chunk_files(partial)), 300), "no chunk was saved"
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(60) == 143
    kept = re.search(r"(\d+) finished cases? kept", proc.stderr.read())
    assert kept, "the interruption names no kept cases"
    kept = int(kept.group(1))
    assert 0 < kept < total
    wait_group_gone(proc.pid, 10)  # raises if a process of the run is left
    saved = [f.name for f in chunk_files(partial) if "robustmc_" in f.name]
    assert saved and not out.exists()
    res = start(["run", str(p), "--resume", "--quiet"])
    assert res.wait(600) in (0, 1), res.stderr.read()
    # only what is missing: the loaded cases (at least those kept) plus the computed ones
    # are the uninterrupted run's cases
    resumed = json.loads((out / "meta.json").read_text())["resumed"]
    assert resumed["cases_from_checkpoint"] >= kept
    assert resumed["cases_from_checkpoint"] + resumed["cases_computed"] == total, (resumed, total)
    for f in ("design.csv", "robustness.csv", "verification_mc.csv", "round_history.csv"):
        a = (tmp_path / "results" / "ref" / f).read_text().splitlines()
        b = (out / f).read_text().splitlines()
        assert a == b, f
