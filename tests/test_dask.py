"""The same cases on a Dask distributed cluster: a LocalCluster on loopback (2 worker
processes, 1 thread each) gives the same rows, in the same order, as the local process
pool and as the ccl-opt process alone; every worker builds its compiled Functions once;
a worker with another ccl_opt version is refused; an unreachable scheduler is bad input
(exit 2). The cluster is shut down at the end of the module."""

import json

import pandas as pd
import pytest

distributed = pytest.importorskip("distributed")

import ccl_opt  # noqa: E402
from ccl_opt import study as studies  # noqa: E402
from ccl_opt import executor  # noqa: E402
from ccl_opt.study.execution import parallel  # noqa: E402
from ccl_opt.cli import main  # noqa: E402
from ccl_opt.study.schema.loader import validate_study  # noqa: E402
from ccl_opt.study.execution.parallel import ExecutionError, Task, run_tasks  # noqa: E402
from tests.test_montecarlo import builds_per_process  # noqa: E402


@pytest.fixture(scope="module")
def cluster():
    cl = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None, silence_logs=40)
    try:
        yield cl
    finally:
        cl.close()
        assert cl.status.name == "closed"


def _mc(samples=30):
    return validate_study({
        "name": "mcd", "kind": "montecarlo",
        "array": {"paper": {"n": 4}, "cable": {"stiffness": {"eq50": "2.5 deg"}, "pretension": "ideal"}},
        "samples": samples, "seed": 11, "history_rows": 0,
        "tolerances": {"mass": "3 %", "inertia": "5 %", "spring": "10 %", "cable_stiffness": "10 %", "pretension": "10 %"},
    })


def _sweep():
    return validate_study({
        "name": "swd", "kind": "sweep",
        "study": {"kind": "simulate", "array": {"paper": {"n": 3}, "cable": {"stiffness": "3e4 N/m", "pretension": "ideal"}},
                  "history_rows": 20},
        "axes": [{"path": "array.pulley_scale", "values": [0.5, 1.0, 2.0]},
                 {"path": "array.cable.stiffness", "values": ["1e4 N/m", "1e5 N/m"]}],
    })


def test_montecarlo_identical_on_dask_local_pool_and_inline(tmp_path, cluster):
    s = _mc()
    dask = studies.execute(s, tmp_path / "dask", scheduler=cluster.scheduler_address)
    pool = studies.execute(s, tmp_path / "pool", workers=2)
    inline = studies.execute(s, tmp_path / "inline", workers=1)
    a = pd.read_csv(dask.path / "summary.csv")
    for other in (pool, inline):
        pd.testing.assert_frame_equal(a, pd.read_csv(other.path / "summary.csv"), check_exact=True)
        for f in ("statistics.csv", "probabilities.csv", "nominal.csv"):
            pd.testing.assert_frame_equal(pd.read_csv(dask.path / f), pd.read_csv(other.path / f), check_exact=True)
    meta = json.loads((dask.path / "meta.json").read_text())
    ex = meta["execution"]
    assert ex["backend"] == "dask" and ex["scheduler"] == cluster.scheduler_address and ex["workers"] == 2
    procs = ex["processes"]
    assert sum(p["cases"] for p in procs) == 31  # the nominal and 30 samples
    assert len(procs) == 2  # both worker processes took cases
    # the compiled Functions are built once per worker process, not once per case
    # (at least one process ran more cases than it built Functions, so a build per case would show)
    builds = builds_per_process(4)
    assert all(p["builds"] <= builds for p in procs), (procs, builds)
    assert max(p["cases"] for p in procs) > builds, (procs, builds)
    assert meta["command_line_execution"]["scheduler"] == cluster.scheduler_address


def test_sweep_identical_on_dask(tmp_path, cluster):
    s = _sweep()
    a = studies.execute(s, tmp_path / "a", scheduler=cluster.scheduler_address)
    b = studies.execute(s, tmp_path / "b", workers=1)
    pd.testing.assert_frame_equal(pd.read_csv(a.path / "summary.csv"), pd.read_csv(b.path / "summary.csv"),
                                  check_exact=True)
    for cid in ("case_0001", "case_0006"):
        pd.testing.assert_frame_equal(pd.read_csv(a.path / "cases" / cid / "history.csv"),
                                      pd.read_csv(b.path / "cases" / cid / "history.csv"), check_exact=True)


def test_cli_scheduler_and_study_key(tmp_path, cluster, capsys):
    p = tmp_path / "mc.yaml"
    p.write_text(json.dumps({**_mc(8).model_dump(mode="json"), "out": str(tmp_path / "r1")}), encoding="utf-8")
    assert main(["run", str(p), "--scheduler", cluster.scheduler_address]) == 0
    meta = json.loads((tmp_path / "r1" / "meta.json").read_text())
    assert meta["execution"]["backend"] == "dask"
    d = {**_mc(8).model_dump(mode="json"), "out": str(tmp_path / "r2"),
         "execution": {"scheduler": cluster.scheduler_address}}
    p.write_text(json.dumps(d), encoding="utf-8")
    assert main(["run", str(p)]) == 0
    assert json.loads((tmp_path / "r2" / "meta.json").read_text())["execution"]["backend"] == "dask"
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "r1" / "summary.csv"), pd.read_csv(tmp_path / "r2" / "summary.csv"),
                                  check_exact=True)


def _square(x):
    return x * x


def test_task_order_chunking_and_failures(cluster):
    tasks = [Task(_square, i) for i in range(23)] + [Task(_square, "x")]
    res, info = run_tasks(tasks, scheduler=cluster.scheduler_address, chunk_size=5)
    assert res[:23] == [i * i for i in range(23)]
    assert isinstance(res[23], parallel.TaskFailure) and res[23].error == "TypeError"
    assert info["chunks"] == 5 and info["chunk_size"] == 5


def test_worker_with_another_version_is_refused(cluster, monkeypatch):
    monkeypatch.setattr(executor, "expected_versions", lambda: {"ccl_opt": "0.0.0-other", "casadi": "0"})
    with pytest.raises(ExecutionError, match=f"runs ccl_opt {ccl_opt.__version__}"):
        run_tasks([Task(_square, 2)], scheduler=cluster.scheduler_address)


def test_unreachable_scheduler_is_bad_input(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(executor, "CONNECT_TIMEOUT_S", 2)
    p = tmp_path / "mc.yaml"
    p.write_text(json.dumps({**_mc(2).model_dump(mode="json"), "out": str(tmp_path / "r")}), encoding="utf-8")
    assert main(["run", str(p), "--scheduler", "tcp://127.0.0.1:9"]) == 2
    err = capsys.readouterr().err
    assert "cannot connect" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "r").exists()
