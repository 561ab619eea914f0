"""The ccl-opt command line: --help everywhere, exit codes 0/1/2/3, run/validate/schema/plot,
the results folder (files, meta.json, study.resolved.yaml, atomic replacement, refusal
to overwrite another study's folder), quiet progress when not on a terminal."""

import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import yaml

from tests.helpers import patch_runner
from ccl_opt.cli import main

ROOT = Path(__file__).resolve().parents[1]


def sim_study(tmp_path: Path, name="sim", out=None, **extra) -> Path:
    d = {"name": name, "kind": "simulate",
         "array": {"paper": {"n": 3}, "cable": {"stiffness": {"eq50": "2.5 deg"}, "pretension": "ideal"}},
         "out": str(out or tmp_path / "results" / name), **extra}
    p = tmp_path / f"{name}.yaml"
    p.write_text(yaml.safe_dump(d, sort_keys=False), encoding="utf-8")
    return p


@pytest.mark.parametrize("argv", [["--help"], ["run", "--help"], ["validate", "--help"], ["schema", "--help"],
                                  ["plot", "--help"]])
def test_help_everywhere(argv, capsys):
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "usage: ccl-opt" in out
    if argv[0] == "run":
        assert "--scheduler" in out and "--workers" in out and "--out" in out and "--debug" in out


def test_run_writes_the_results_folder(tmp_path, capsys):
    p = sim_study(tmp_path)
    assert main(["run", str(p)]) == 0
    out = tmp_path / "results" / "sim"
    assert f"results in {out}" in capsys.readouterr().out
    for f in ("summary.csv", "history.csv", "slack_intervals.csv", "history.png", "array.resolved.yaml",
              "study.resolved.yaml", "meta.json"):
        assert (out / f).is_file(), f
    meta = json.loads((out / "meta.json").read_text())
    for key in ("ccl_opt", "casadi", "ipopt", "numpy"):
        assert meta["versions"][key], key
    assert meta["versions"]["ipopt"].count(".") == 2 and meta["versions"]["ipopt_version_source"]
    assert meta["cpu_count"] >= 1 and meta["wall_time_s"] > 0 and "git_revision" in meta
    assert meta["criteria"] == {"passed": True, "failures": []}
    assert meta["study"] == {"name": "sim", "kind": "simulate"}
    summ = pd.read_csv(out / "summary.csv")
    assert len(summ) == 1 and summ.latched.iloc[0] and summ.n.iloc[0] == 3
    resolved = yaml.safe_load((out / "study.resolved.yaml").read_text())
    assert resolved["max_async"] == "2.5 deg" and resolved["array"]["cable"]["stiffness"]["eq50"] == "2.5 deg"
    arr = yaml.safe_load((out / "array.resolved.yaml").read_text())
    assert arr["array"]["ccls"][0]["stiffness_N_per_m"] == pytest.approx(summ.k_ccl1_N_per_m.iloc[0], rel=1e-9)
    assert "Eq. 50" in arr["cable_values"]["stiffness"]
    # a rerun replaces the folder; nothing temporary is left next to it
    (out / "stale.txt").write_text("x")
    assert main(["run", str(p)]) == 0
    assert not (out / "stale.txt").exists()
    assert not [q for q in out.parent.iterdir() if q.name.startswith(".")]


def test_exit_1_when_criteria_fail_and_results_are_written(tmp_path, capsys):
    p = sim_study(tmp_path, "strict", max_async="0.01 deg", criteria=["latch", "async", "slack"])
    assert main(["run", str(p)]) == 1
    err = capsys.readouterr().err
    assert "criterion failed: async: max |async|" in err
    meta = json.loads((tmp_path / "results" / "strict" / "meta.json").read_text())
    assert meta["criteria"]["passed"] is False and "async" in meta["criteria"]["failures"][0]


def test_never_overwrites_another_studys_folder(tmp_path, capsys):
    shared = tmp_path / "shared"
    assert main(["run", str(sim_study(tmp_path, "first", out=shared))]) == 0
    before = (shared / "summary.csv").read_bytes()
    assert main(["run", str(sim_study(tmp_path, "second", out=shared))]) == 2
    assert "holds the results of study 'first'" in capsys.readouterr().err
    assert (shared / "summary.csv").read_bytes() == before
    assert main(["run", str(sim_study(tmp_path, "second")), "--out", str(shared)]) == 2


def test_failed_run_leaves_previous_results(tmp_path, monkeypatch, capsys):
    p = sim_study(tmp_path, "keep")
    assert main(["run", str(p)]) == 0
    out = tmp_path / "results" / "keep"
    before = (out / "summary.csv").read_bytes()

    def boom(study, rf):
        rf.write_text("partial.txt", "x")
        raise RuntimeError("simulated bug")

    patch_runner(monkeypatch, "simulate", boom)
    assert main(["run", str(p)]) == 3
    err = capsys.readouterr().err
    assert "internal error: RuntimeError: simulated bug" in err and "Traceback" not in err
    assert (out / "summary.csv").read_bytes() == before and not (out / "partial.txt").exists()
    assert main(["run", str(p), "--debug"]) == 3
    assert "Traceback" in capsys.readouterr().err


def test_validate_schema_and_plot(tmp_path, capsys):
    for f in sorted((ROOT / "studies").glob("*.yaml")):
        assert main(["validate", str(f)]) == 0, f
        assert ": OK: study" in capsys.readouterr().out
    assert main(["schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    assert "discriminator" in json.dumps(schema)
    assert main(["schema", "--kind", "montecarlo"]) == 0
    mc = json.loads(capsys.readouterr().out)
    assert {"samples", "seed", "tolerances", "execution"} <= set(mc["properties"])

    p = sim_study(tmp_path, "pl")
    assert main(["run", str(p)]) == 0
    out = tmp_path / "results" / "pl"
    (out / "history.png").unlink()
    capsys.readouterr()
    assert main(["plot", str(out)]) == 0
    assert "remade history.png" in capsys.readouterr().out
    assert (out / "history.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["plot", str(tmp_path)]) == 2
    assert "no readable meta.json" in capsys.readouterr().err


def test_plot_remakes_the_paper_table3_figure(tmp_path, capsys):
    d = {"name": "t3", "kind": "paper_table3", "n_values": [2, 3], "figure3_n": 3, "out": str(tmp_path / "t3")}
    p = tmp_path / "t3.yaml"
    p.write_text(yaml.safe_dump(d), encoding="utf-8")
    assert main(["run", str(p)]) == 0
    (tmp_path / "t3" / "figure3.png").unlink()
    assert main(["plot", str(tmp_path / "t3")]) == 0
    assert (tmp_path / "t3" / "figure3.png").is_file()


def test_python_m_and_no_progress_bar_off_a_terminal(tmp_path):
    d = {"name": "mcq", "kind": "montecarlo", "array": {"paper": {"n": 3}}, "samples": 6, "history_rows": 0,
         "tolerances": {"mass": "3 %"}, "out": str(tmp_path / "mcq")}
    p = tmp_path / "mcq.yaml"
    p.write_text(yaml.safe_dump(d), encoding="utf-8")
    r = subprocess.run([sys.executable, "-m", "ccl_opt", "run", str(p), "--workers", "2"], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""  # tqdm stays quiet when stderr is not a terminal
    assert "results in" in r.stdout
    r = subprocess.run([sys.executable, "-m", "ccl_opt", "validate", str(tmp_path / "nope.yaml")], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "not found" in r.stderr


def test_schema_markdown_documents_every_field_with_its_unit(capsys):
    from ccl_opt.study.schema.loader import study_models
    from ccl_opt.study.schema.reference import COMMON

    assert main(["schema", "--markdown"]) == 0
    text = capsys.readouterr().out
    for kind, model in study_models().items():
        assert f"### kind: `{kind}`" in text
        for field in model.model_fields:
            assert f"| `{field}` |" in text, (kind, field)
    for field in COMMON:
        assert f"| `{field}` |" in text
    assert "| `mass` | mass [kg] > 0 |" in text
    assert "torsion-spring rate [N*m/rad] > 0" in text
    assert "| `max_async` | angle [rad] > 0 | `2.5 deg` |" in text
