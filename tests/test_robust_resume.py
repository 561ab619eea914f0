"""Robust sizing's Monte Carlos checkpoint their finished chunks: a robust
``size`` study killed after its first chunks were saved, resumed with ``--resume``,
computes only what is missing and ends with the same design, probabilities and
verification samples as an uninterrupted run."""

from __future__ import annotations

import signal

import pytest
import yaml

from tests.survive_helpers import chunk_files, start, wait_for, wait_group_gone


def _study(tmp_path, name):
    d = {"name": name, "kind": "size", "array": {"paper": {"n": 3}}, "max_async": "2.5 deg",
         "tolerances": {"mass": "3 %", "inertia": "5 %", "spring": "10 %", "cable_stiffness": "10 %",
                        "pretension": "10 %"},
         "max_failure_probability": "10 %", "scenario_seed": 4, "verification_seed": 99,
         "pretension_samples": 200, "workers": 1, "history_rows": 0,
         "out": str(tmp_path / "results" / name)}
    p = tmp_path / f"{name}.yaml"
    p.write_text(yaml.safe_dump(d, sort_keys=False), encoding="utf-8")
    return p


@pytest.mark.slow
def test_robust_size_resumes_its_monte_carlos(tmp_path):
    ref_p = _study(tmp_path, "ref")
    ref = start(["run", str(ref_p), "--quiet"])
    assert ref.wait(600) in (0, 1), ref.stderr.read()
    p = _study(tmp_path, "rob")
    out = tmp_path / "results" / "rob"
    partial = tmp_path / "results" / ".rob.partial"
    proc = start(["run", str(p), "--quiet"])
    # wait for saved Monte Carlo chunks of robust sizing, then interrupt
    assert wait_for(lambda: any("robustmc_" in f.name for f in chunk_files(partial)), 300), "no chunk was saved"
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(60) == 143
    wait_group_gone(proc.pid, 10)  # raises if a process of the run is left
    saved = [f.name for f in chunk_files(partial) if "robustmc_" in f.name]
    assert saved and not out.exists()
    res = start(["run", str(p), "--resume", "--quiet"])
    assert res.wait(600) in (0, 1), res.stderr.read()
    for f in ("design.csv", "robustness.csv", "verification_mc.csv", "round_history.csv"):
        a = (tmp_path / "results" / "ref" / f).read_text().splitlines()
        b = (out / f).read_text().splitlines()
        assert a == b, f
