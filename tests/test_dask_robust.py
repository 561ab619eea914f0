"""Robust sizing's Monte Carlos on a Dask cluster: the ``robust_sizing`` study kind
(paper_sizing with tolerances), reduced to n = 3 at a 5 % failure limit, run with
``--scheduler`` on a loopback LocalCluster (2 worker processes, 1 thread each) gives the
same rows as the local run (designs, verification samples, probabilities), and its
Monte Carlos ran as tasks of that cluster (more chunks than designs); the Monte Carlo API
on an executor of that cluster gives the local rows too."""

import json

import pandas as pd
import pytest

distributed = pytest.importorskip("distributed")

import ccl_opt  # noqa: E402
from ccl_opt.cli import main  # noqa: E402
from ccl_opt.executor import Executor  # noqa: E402
from ccl_opt.sizing.tolerances import Tolerances, monte_carlo  # noqa: E402
from tests.test_dask import cluster  # noqa: E402,F401  (the loopback LocalCluster fixture)

TOL = {"mass": "3 %", "inertia": "5 %", "spring": "10 %", "cable_stiffness": "10 %", "pretension": "10 %"}
#: wall-time columns: the only ones that may differ between two runs
TIMES = ("wall_s", "_s_", "ipopt_wall_s", "size_wall_s")


def _study(tmp_path, out: str) -> str:
    d = {"name": "robust_small", "kind": "paper_sizing", "n_values": [3], "max_async": "2.5 deg",
         "stiffness": "free", "pretension": "free", "pulley": "free", "compare_paper_pulleys": False,
         "tolerances": TOL, "max_failure_probability": "5 %", "pretension_samples": 300, "history_rows": 0,
         "out": str(tmp_path / out)}
    p = tmp_path / f"{out}.yaml"
    p.write_text(json.dumps(d), encoding="utf-8")
    return str(p)


def _without_times(df: pd.DataFrame) -> pd.DataFrame:
    return df[[c for c in df.columns if not (c.endswith(TIMES) or "_s_" in c or c.startswith("robust_"))]]


@pytest.mark.slow
def test_robust_sizing_study_verifies_on_the_cluster_with_the_local_rows(tmp_path, cluster):
    client = distributed.Client(cluster, set_as_default=False)
    try:
        assert main(["run", _study(tmp_path, "dask"), "--scheduler", cluster.scheduler_address, "--quiet"]) == 0
        keys = client.run_on_scheduler(
            lambda dask_scheduler: sorted({str(t[0]) for t in dask_scheduler.transition_log
                                           if str(t[0]).startswith("run_chunk")}))
    finally:
        client.close()
    assert main(["run", _study(tmp_path, "local"), "--workers", "1", "--quiet"]) == 0
    a, b = tmp_path / "dask", tmp_path / "local"
    meta = json.loads((a / "meta.json").read_text())
    assert meta["execution"]["backend"] == "dask"
    # 3 designs (paper, nlp, nlp_robust) and the robust design's Monte Carlo chunks
    assert len(keys) > 3 + 10, keys
    for f in ("verification_mc_nlp_robust_n3.csv", "failure_probabilities.csv", "design_nlp_robust_n3.csv",
              "round_history_nlp_robust_n3.csv"):
        pd.testing.assert_frame_equal(_without_times(pd.read_csv(a / f)), _without_times(pd.read_csv(b / f)),
                                      check_exact=True, obj=f)
    sa, sb = pd.read_csv(a / "summary.csv"), pd.read_csv(b / "summary.csv")
    assert "verified" in sa and "accepted" in sa and bool(sa.accepted.dropna().all())
    pd.testing.assert_frame_equal(_without_times(sa), _without_times(sb), check_exact=True)


def test_monte_carlo_on_a_cluster_executor_gives_the_local_rows(cluster):
    tol = Tolerances(mass=0.03, inertia=0.05, spring=0.10, cable_stiffness=0.10, pretension=0.10)
    arr = ccl_opt.paper_array(3).with_ccls(pretension_N=[6.0, 40.0])  # some samples slack: simulate's rows too
    local = monte_carlo(arr, tol, 150, 4, 2.5)
    with Executor(cluster.scheduler_address) as ex:
        dask = monte_carlo(arr, tol, 150, 4, 2.5, executor=ex)
        again = monte_carlo(arr, tol, 150, 4, 2.5, map=ex.map)  # robust sizing's map= spelling
    pd.testing.assert_frame_equal(local.samples, dask.samples, check_exact=True)
    pd.testing.assert_frame_equal(local.samples, again.samples, check_exact=True)
    assert set(local.samples.engine) == {"ensemble", "simulate"}
    assert local.probabilities == dask.probabilities
