"""Progress: size_ccl hands a plain ``progress`` callable one dict per IPOPT
iteration (iteration, objective, constraint violation, refinement round); a ``size``
study shows them (a tqdm line on a terminal, log lines with --verbose); the many-case
bars show cases/s and an ETA; --verbose logs every chunk; --quiet prints nothing."""

import pytest
import yaml

from ccl_opt.array import paper_array
from ccl_opt.cli import main
from ccl_opt.sizing import size_ccl
from ccl_opt.study.execution import progress
from tests.survive_helpers import mc_study


@pytest.fixture(autouse=True)
def _normal_verbosity():
    yield
    progress.set_verbosity(progress.NORMAL)


def test_size_ccl_reports_every_ipopt_iteration():
    seen = []
    d = size_ccl(paper_array(3), 2.5, progress=seen.append)
    assert d.status == "Solve_Succeeded"
    assert {"iteration", "objective", "inf_pr", "round", "grid", "nodes", "N"} <= set(seen[0])
    solves = len(d.stats["subset_sizes"])
    # IPOPT calls back once at its iteration 0 and once per iteration, per solve
    assert len(seen) == d.stats["iterations"] + solves
    assert [s["round"] for s in seen] == sorted(s["round"] for s in seen)
    assert max(s["round"] for s in seen) == d.stats["node_refinements"] + d.stats["grid_refinements"]
    assert seen[-1]["inf_pr"] < 1e-6 and seen[-1]["objective"] == pytest.approx(d.stats["objective"], rel=1e-9)


def test_size_study_verbose_logs_iterations_and_writes_the_gif(tmp_path, capsys):
    d = {"name": "sz", "kind": "size", "array": {"paper": {"n": 3}, "cable": {"stiffness": {"eq50": "2.5 deg"},
                                                                           "pretension": "ideal"}},
         "out": str(tmp_path / "results" / "sz")}
    p = tmp_path / "sz.yaml"
    p.write_text(yaml.safe_dump(d), encoding="utf-8")
    assert main(["run", str(p), "--verbose"]) == 0
    err = capsys.readouterr().err.splitlines()
    its = [x for x in err if x.startswith("ccl-opt: sz: IPOPT: round ")]
    assert len(its) > 10 and "iteration 0, objective " in its[0] and "constraint violation" in its[0]
    assert any(x.startswith("ccl-opt: sz: IPOPT: round 1 ") for x in its)  # the node refinement
    assert (tmp_path / "results" / "sz" / "deployment.gif").is_file()


def test_iteration_bar_on_a_terminal(capsys):
    bar = progress.IterationProgress("sz: IPOPT", progress=True)
    for k in range(3):
        bar({"iteration": k, "objective": 1.5, "inf_pr": 0.01, "round": 0, "N": 600})
    bar.bar.refresh()  # tqdm draws at most every 0.1 s
    bar.close()
    err = capsys.readouterr().err
    assert "sz: IPOPT: 3 iterations" in err and "objective 1.5" in err and "constraint violation 0.01" in err


def test_case_bar_shows_rate_and_eta(capsys):
    with progress.CaseProgress(100, "mc: samples", progress=True, initial=20) as bar:
        bar.update(10)
        bar.bar.refresh()
    err = capsys.readouterr().err
    assert "30/100" in err and "cases/s" in err and "<" in err  # [elapsed<remaining, rate]


def test_verbose_many_case_lines_and_quiet(tmp_path, capsys):
    p = mc_study(tmp_path, samples=30, name="mcv", chunk_size=10)
    assert main(["run", str(p), "--workers", "1", "--verbose"]) == 0
    err = capsys.readouterr().err.splitlines()
    chunks = [x for x in err if "chunk" in x]
    assert len(chunks) == 4 and "31/31 cases" in chunks[-1] and "cases/s" in chunks[0] and "ETA" in chunks[0]
    assert main(["run", str(p), "--workers", "1", "--quiet"]) == 0
    out = capsys.readouterr()
    assert out.out == "" and out.err == ""


def test_quiet_and_verbose_exclude_each_other(capsys):
    assert main(["run", "x.yaml", "--quiet", "--verbose"]) == 2
