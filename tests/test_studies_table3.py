"""The paper_table3 study, the atomic results writer, the study loader and the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
import yaml

from ccl_opt import study as studies
from ccl_opt.paper.table3 import PaperTable3Study
from tests.helpers import patch_runner
from ccl_opt.cli import main
from ccl_opt.study.schema.loader import StudyError, load_study, study_json_schema
from ccl_opt.paper.data import table3, table4, table5
from ccl_opt.study.output.folders import ResultsConflictError, results_folder

TABLE3_COLUMNS = [
    "n", "ccl",
    "tau_paper_Nm", "theta1_paper_deg",
    "tau_exact_Nm", "theta1_exact_deg",
    "tau_cubic_Nm", "theta1_cubic_deg",
    "dev_tau_exact_vs_paper_pct", "dev_theta1_exact_vs_paper_pct",
    "dev_tau_cubic_vs_paper_pct", "dev_theta1_cubic_vs_paper_pct",
    "dev_tau_cubic_vs_exact_pct", "dev_theta1_cubic_vs_exact_pct",
]


def write_study(tmp_path: Path, text: str, name: str = "study.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def small_study(tmp_path: Path, name: str = "t3small", out: Path | None = None) -> Path:
    out = out or tmp_path / "results" / name
    return write_study(
        tmp_path,
        f"name: {name}\nkind: paper_table3\nn_values: [2, 3]\nfigure3_n: 3\nout: {out}\n",
        f"{name}.yaml",
    )


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("t3")
    out = studies.run_study(load_study(small_study(tmp)))
    return out


# -- paper data ---------------------------------------------------------------------------------
def test_paper_tables_shape_and_erratum():
    t3 = table3()
    assert len(t3) == sum(n - 1 for n in range(2, 7))
    assert t3.loc[(t3.n == 6) & (t3.ccl == 1), "tau_paper_Nm"].item() == -17.05
    t4, t5 = table4(), table5()
    assert sorted(set(t4.async_deg)) == [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0]  # erratum applied
    assert (t4.async_deg != t4.async_deg_as_printed).sum() == 4  # one row x 4 columns
    assert sorted(set(t5.async_deg)) == [0.5, 1.0, 1.5, 2.0, 2.5, 3.0]


# -- the study ----------------------------------------------------------------------------------
def test_study_writes_one_row_per_n_and_ccl(small_run):
    df = pd.read_csv(small_run / "table3.csv")
    assert list(df.columns[: len(TABLE3_COLUMNS)]) == TABLE3_COLUMNS
    assert [(r.n, r.ccl) for r in df.itertuples()] == [(2, 1), (3, 1), (3, 2)]
    assert df[TABLE3_COLUMNS].notna().all().all()
    # deviations are what they claim to be
    r = df.iloc[1]
    assert r.dev_tau_exact_vs_paper_pct == pytest.approx(100 * (r.tau_exact_Nm - r.tau_paper_Nm) / r.tau_paper_Nm)
    assert r.dev_theta1_cubic_vs_exact_pct == pytest.approx(
        100 * (r.theta1_cubic_deg - r.theta1_exact_deg) / r.theta1_exact_deg
    )
    # the paper's numbers are copied, not recomputed
    t3 = table3()
    assert r.tau_paper_Nm == t3.loc[(t3.n == 3) & (t3.ccl == 1), "tau_paper_Nm"].item()


def test_study_files_and_meta(small_run):
    for f in ("table3.csv", "figure3.png", "curves_n3.csv", "cubic_samples.csv", "meta.json", "study.resolved.yaml"):
        assert (small_run / f).is_file(), f
    assert (small_run / "figure3.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    meta = json.loads((small_run / "meta.json").read_text())
    assert meta["study"] == {"name": "t3small", "kind": "paper_table3"}
    assert set(meta["versions"]) >= {"ccl_opt", "casadi", "numpy", "pandas", "python"}
    assert "git_revision" in meta and meta["cpu_count"] >= 1 and meta["wall_time_s"] > 0
    assert meta["criteria"]["passed"] is True
    resolved = yaml.safe_load((small_run / "study.resolved.yaml").read_text())
    assert resolved["n_values"] == [2, 3] and resolved["figure3_n"] == 3 and resolved["kind"] == "paper_table3"
    curves = pd.read_csv(small_run / "curves_n3.csv")
    assert {"theta1_deg", "tau_ccl1_Nm", "tau_ccl2_Nm"} <= set(curves.columns)
    samples = pd.read_csv(small_run / "cubic_samples.csv")
    from ccl_opt.ideal import CUBIC_POINTS

    assert len(samples) == 3 * CUBIC_POINTS
    df = pd.read_csv(small_run / "table3.csv")
    ext = samples.groupby(["n", "ccl"]).theta1_ext_deg.first().to_numpy()
    assert ext == pytest.approx(df.theta1_cubic_deg.to_numpy(), rel=1e-9)
    # no temporary folders left behind
    assert not [p for p in small_run.parent.iterdir() if p.name.startswith(".")]


# -- atomic writer ------------------------------------------------------------------------------
def test_failing_runner_leaves_previous_results_intact(tmp_path, monkeypatch, small_run):
    out = tmp_path / "res"
    study = load_study(small_study(tmp_path, out=out))
    studies.run_study(study)
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def broken(study, rf):
        rf.write_csv("table3.csv", pd.DataFrame({"x": [1]}))
        raise RuntimeError("runner failed mid-way")

    patch_runner(monkeypatch, "paper_table3", broken)
    with pytest.raises(RuntimeError, match="mid-way"):
        studies.run_study(study)
    after = {p.name: p.read_bytes() for p in out.iterdir()}
    assert after == before
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_refuses_to_overwrite_a_different_study(tmp_path):
    out = tmp_path / "shared"
    with results_folder(out, "study_one", "paper_table3") as rf:
        rf.write_text("a.txt", "one")
    with pytest.raises(ResultsConflictError, match="study_one"):
        with results_folder(out, "study_two", "paper_table3") as rf:
            rf.write_text("a.txt", "two")
    assert (out / "a.txt").read_text() == "one"
    # the same study may replace its own results
    with results_folder(out, "study_one", "paper_table3") as rf:
        rf.write_text("b.txt", "new")
    assert sorted(p.name for p in out.iterdir()) == ["b.txt", "meta.json"]


def test_refuses_a_folder_that_is_not_a_results_folder(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    with pytest.raises(ResultsConflictError, match="no readable meta.json"):
        with results_folder(out, "x", "paper_table3"):
            pass
    assert (out / "notes.txt").read_text() == "keep me"


# -- loader errors --------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "text, field, words",
    [
        ("name: s\nkind: paper_table3\nn_vales: [2]\n", "n_vales", ["unknown key", "line 3"]),
        ("name: s\nkind: paper_table3\nfigure3_n: four\n", "figure3_n", ["'four'", "integer", "line 3"]),
        ("name: s\nkind: paper_table3\nn_values: [2, 3]\nn_values: [4]\n", "n_values", ["duplicate", "line 4", "first given on line 3"]),
        ("name: s\nkind: paper_table3\nn_values: [2, 3, 1]\n", "n_values[2]", ["= 1", "greater than or equal to 2", "line 3"]),
        ("name: s\nkind: paper_table3\nn_values:\n  - 2\n  - 7\n", "n_values[1]", ["= 7", "less than or equal to 6", "line 5"]),
        ("name: s\nkind: paper_tabel3\n", "kind", ["paper_tabel3", "paper_table3"]),
        ("kind: paper_table3\n", "name", ["missing"]),
        ("name: s\nkind: paper_table3\nn_values: []\n", "n_values", ["at least 1"]),
    ],
)
def test_loader_errors_name_the_field(tmp_path, text, field, words):
    p = write_study(tmp_path, text)
    with pytest.raises(StudyError) as ei:
        load_study(p)
    err = ei.value
    msg = str(err)
    assert err.path == field
    assert f"{field} " in msg or f"{field}:" in msg
    assert "\n" not in msg
    for w in words:
        if w.startswith("line "):
            assert err.line == int(w.split()[1]) or f":{w.split()[1]}:" in msg
        else:
            assert w in msg, (w, msg)


def test_loader_file_level_errors(tmp_path):
    with pytest.raises(StudyError, match="not found"):
        load_study(tmp_path / "nope.yaml")
    with pytest.raises(StudyError, match="empty file"):
        load_study(write_study(tmp_path, ""))
    with pytest.raises(StudyError, match="not valid YAML"):
        load_study(write_study(tmp_path, "name: [s\n"))


def test_defaults_and_schema():
    s = PaperTable3Study(name="x", kind="paper_table3")
    assert s.n_values == [2, 3, 4, 5, 6] and s.figure3_n == 4 and str(s.out_dir) == str(Path("results/x"))
    schema = study_json_schema()
    assert "paper_table3" in json.dumps(schema)


def test_committed_study_file_validates():
    p = Path(__file__).resolve().parents[1] / "studies" / "paper_table3.yaml"
    s = load_study(p)
    assert s.kind == "paper_table3" and s.name == "paper_table3" and s.n_values == [2, 3, 4, 5, 6]


# -- CLI ------------------------------------------------------------------------------------------
def test_cli_run_and_validate_exit_0(tmp_path, capsys):
    p = small_study(tmp_path, "cli_ok")
    assert main(["validate", str(p)]) == 0
    out = tmp_path / "elsewhere"
    assert main(["run", str(p), "--out", str(out)]) == 0
    assert (out / "table3.csv").is_file()
    assert main(["schema"]) == 0
    assert '"paper_table3"' in capsys.readouterr().out


def test_cli_bad_input_exit_2_one_line(tmp_path, capsys):
    p = write_study(tmp_path, "name: s\nkind: paper_table3\nn_values: [2, 1]\n")
    assert main(["run", str(p)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "n_values[1]" in err and "Traceback" not in err
    assert main(["validate", str(tmp_path / "missing.yaml")]) == 2
    assert main(["frobnicate"]) == 2
    # --debug shows the traceback
    assert main(["run", str(p), "--debug"]) == 2
    assert "Traceback" in capsys.readouterr().err


def test_cli_conflicting_results_folder_exit_2(tmp_path, capsys):
    out = tmp_path / "taken"
    with results_folder(out, "someone_else", "paper_table3") as rf:
        rf.write_text("x.txt", "x")
    p = small_study(tmp_path, "mine", out=out)
    assert main(["run", str(p)]) == 2
    assert "someone_else" in capsys.readouterr().err
    assert (out / "x.txt").is_file()


def test_cli_failed_criteria_exit_1(tmp_path, monkeypatch):
    def failing(study, rf):
        rf.write_text("x.txt", "x")
        return ["a criterion that failed"]

    patch_runner(monkeypatch, "paper_table3", failing)
    p = small_study(tmp_path, "crit")
    assert main(["run", str(p)]) == 1
    meta = json.loads((tmp_path / "results" / "crit" / "meta.json").read_text())
    assert meta["criteria"] == {"passed": False, "failures": ["a criterion that failed"]}
