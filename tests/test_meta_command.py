"""meta.json records the command that ran a study as a user would type it (``ccl-opt run
studies/x.yaml``, a path relative to the working directory), and no absolute path of the
machine: not the checkout, not the study file, not the results folder."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import yaml

from ccl_opt.cli import main
from ccl_opt.study.output.provenance import display_path, typed_command
from tests.survive_helpers import env

PKG = Path(__file__).resolve().parents[1] / "ccl_opt"


def test_typed_command(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    here = str(tmp_path)
    assert typed_command(["/venv/bin/ccl-opt", "run", f"{here}/studies/x.yaml", "--out", f"{here}/o"]) == \
        ["ccl-opt", "run", "studies/x.yaml", "--out", "o"]
    assert typed_command([str(PKG / "__main__.py"), "run", "studies/x.yaml"]) == ["ccl-opt", "run", "studies/x.yaml"]
    assert typed_command([str(PKG / "paper" / "table3_gap.py"), "--out=/elsewhere/gap"]) == \
        ["python", "-m", "ccl_opt.paper.table3_gap", "--out=.../gap"]
    assert typed_command(["my_script.py", "--workers", "2"]) == ["python", "my_script.py", "--workers", "2"]
    assert typed_command(["/usr/lib/python3/site-packages/pytest/__main__.py", "-q"]) == ["python", "-m", "pytest", "-q"]
    assert display_path("/somewhere/else/study.yaml") == ".../study.yaml" and display_path("a/b") == "a/b"


def _study(folder: Path) -> Path:
    (folder / "studies").mkdir()
    p = folder / "studies" / "ideal3.yaml"
    p.write_text(yaml.safe_dump({"name": "ideal3", "kind": "ideal", "array": {"paper": {"n": 3}},
                                 "theta1_points": 11}), encoding="utf-8")
    return p


def _meta(folder: Path) -> dict:
    return json.loads((folder / "meta.json").read_text(encoding="utf-8"))


def test_meta_records_the_command_as_typed_and_no_absolute_path(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    p = _study(tmp_path)
    assert main(["run", "studies/ideal3.yaml", "--quiet"]) == 0
    meta = _meta(tmp_path / "results" / "ideal3")
    assert meta["command"] == ["ccl-opt", "run", "studies/ideal3.yaml", "--quiet"]
    # given absolute paths, the command still shows them relative to the working directory
    assert main(["run", str(p), "--out", str(tmp_path / "out"), "--quiet"]) == 0
    meta = _meta(tmp_path / "out")
    assert meta["command"] == ["ccl-opt", "run", "studies/ideal3.yaml", "--out", "out", "--quiet"]
    text = json.dumps(meta)
    assert str(tmp_path) not in text and str(PKG.parent) not in text


def test_python_m_ccl_opt_is_recorded_as_ccl_opt(tmp_path):
    _study(tmp_path)
    r = subprocess.run([sys.executable, "-m", "ccl_opt", "run", "studies/ideal3.yaml", "--quiet"], cwd=tmp_path,
                       env=env(), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    meta = _meta(tmp_path / "results" / "ideal3")
    assert meta["command"] == ["ccl-opt", "run", "studies/ideal3.yaml", "--quiet"]
    assert str(tmp_path) not in json.dumps(meta) and str(PKG.parent) not in json.dumps(meta)
