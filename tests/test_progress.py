"""Progress: size_ccl hands a plain ``progress`` callable dicts: the stages of the sizing
(kind "stage": stage, detail, done of total, an estimate of the time left) and, for the
IPOPT solves run in the calling process, one per iteration (kind "iteration": iteration,
objective, constraint violation, refinement round); a ``size`` study shows them (a tqdm
line on a terminal, log lines with --verbose); the many-case bars show cases/s and an ETA;
--verbose logs every chunk; --quiet prints nothing."""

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


def test_size_ccl_reports_the_stages_of_the_global_search(paper3_run):
    """The default sizing (the global search, whose local solves run in worker-side
    problems without a callback) reports its stages in order, each batch with done of
    total and the time left; no IPOPT iterations."""
    d, seen = paper3_run
    assert d.success and seen
    assert {s["kind"] for s in seen} == {"stage"}
    stages = [s["stage"] for s in seen]
    order = ["start", "global search: sampled stage", "global search: local solves", "global search: polish"]
    assert [x for i, x in enumerate(stages) if i == 0 or x != stages[i - 1]] == order
    for name in order[1:]:
        ev = [s for s in seen if s["stage"] == name]
        done = [s["done"] for s in ev]
        assert done == sorted(done) and done[-1] == ev[0]["total"] > 0
        assert all(s["eta_s"] >= 0 for s in ev) and ev[-1]["eta_s"] == 0
        assert ev[0]["detail"]
    local = [s for s in seen if s["stage"] == order[2]]
    assert local[-1]["total"] == d.stats["search_solves"]  # every start of the local stage


def test_size_ccl_local_reports_every_ipopt_iteration():
    """search="local": the one local solve runs here, and reports every IPOPT iteration."""
    seen = []
    d = size_ccl(paper_array(3), 2.5, search="local", progress=seen.append)
    assert d.status == "Solve_Succeeded"
    stages = [s for s in seen if s["kind"] == "stage"]
    its = [s for s in seen if s["kind"] == "iteration"]
    assert [s["stage"] for s in stages] == ["start", "local"]
    assert {"iteration", "objective", "inf_pr", "round", "grid", "nodes", "N"} <= set(its[0])
    solves = len(d.stats["subset_sizes"])
    # IPOPT calls back once at its iteration 0 and once per iteration, per solve
    assert len(its) == d.stats["iterations"] + solves
    assert [s["round"] for s in its] == sorted(s["round"] for s in its)
    assert max(s["round"] for s in its) == d.stats["node_refinements"] + d.stats["grid_refinements"]
    assert its[-1]["inf_pr"] < 1e-6 and its[-1]["objective"] == pytest.approx(d.stats["objective"], rel=1e-9)
    assert seen.index(stages[-1]) < seen.index(its[0])  # the stage is announced before its iterations


def test_size_study_verbose_logs_stages_and_iterations_and_writes_the_gif(tmp_path, capsys):
    """A size study with search: local logs its stages and every IPOPT iteration with --verbose."""
    d = {"name": "sz", "kind": "size", "array": {"paper": {"n": 3}, "cable": {"stiffness": {"eq50": "2.5 deg"},
                                                                           "pretension": "ideal"}},
         "search": "local", "out": str(tmp_path / "results" / "sz")}
    p = tmp_path / "sz.yaml"
    p.write_text(yaml.safe_dump(d), encoding="utf-8")
    assert main(["run", str(p), "--verbose"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert "ccl-opt: sz: start: paper's warm start (Eqs. 45, 50)" in err
    assert "ccl-opt: sz: local: one local solve" in err
    assert any(x.startswith("ccl-opt: sz: estimated run time ") for x in err)
    its = [x for x in err if x.startswith("ccl-opt: sz: IPOPT round ")]
    assert len(its) > 10 and "iteration 0, objective " in its[0] and "constraint violation" in its[0]
    assert any(x.startswith("ccl-opt: sz: IPOPT round 1 ") for x in its)  # the node refinement
    assert (tmp_path / "results" / "sz" / "deployment.gif").is_file()


def test_stage_line_shows_the_time_left(capsys):
    bar = progress.IterationProgress("sz", progress=False)
    bar.enabled = True
    progress.set_verbosity(progress.VERBOSE)
    bar({"kind": "stage", "stage": "global search: sampled stage", "detail": "385 points", "done": 4, "total": 25,
         "eta_s": 125.0})
    err = capsys.readouterr().err
    assert "sz: global search: sampled stage: 385 points, 4 of 25, about 2.1 min left" in err


def test_iteration_bar_on_a_terminal(capsys):
    bar = progress.IterationProgress("sz", progress=True)
    for k in range(3):
        bar({"iteration": k, "objective": 1.5, "inf_pr": 0.01, "round": 0, "N": 600})
    bar.bar.refresh()  # tqdm draws at most every 0.1 s
    bar.close()
    err = capsys.readouterr().err
    assert "sz: 3 IPOPT iterations" in err and "objective 1.5" in err and "constraint violation 0.01" in err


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


def test_a_stage_reports_the_samples_its_monte_carlo_finishes():
    """The executor's bars of a robust stage report to that stage: samples done of total and
    the time left (the last event at done == total)."""
    from ccl_opt.executor import Executor
    from ccl_opt.sizing.stages import StageReporter

    seen = []
    rep = StageReporter(seen.append)
    rep.stage("robust: verification", "independent Monte Carlo of 5 samples")
    with Executor(workers=1, progress=rep) as ex:
        assert ex.map(abs, [-1, -2, -3, -4, -5]) == [1, 2, 3, 4, 5]
    assert seen[0] == {"kind": "stage", "stage": "robust: verification",
                       "detail": "independent Monte Carlo of 5 samples"}
    last = seen[-1]
    assert last["stage"] == "robust: verification" and last["done"] == last["total"] == 5 and last["eta_s"] == 0
    assert progress.stage_text(last) == ("robust: verification: independent Monte Carlo of 5 samples, 5 of 5 tasks, "
                                         "about 0 s left")
