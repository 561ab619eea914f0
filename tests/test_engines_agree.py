"""One engine behind every deployment the project makes: on arrays unlike the paper's
(unequal panels, bearing and hinge friction, perfect locks, strands that go slack),
simulate(), the Monte Carlo API (ccl_opt.sizing.tolerances.monte_carlo), the montecarlo
study's rows (its tasks on the executor, batched through the ensemble engine) and robust
sizing's verification Monte Carlo (map= on a pool, with its checkpoint store) give
identical flags and every value within RTOL of simulate's (the energy error within 1e-12 absolute, see ``_close``).

Where a value is not simulate's own bit for bit, the reason is the ensemble engine's
vector forms of sums and roots (tests/test_ensemble.py); samples the engine hands back
(the locks reached before hinge 1, a strand going slack under the tension-only law) are
simulate's rows exactly."""

import math

import numpy as np
import pytest

import ccl_opt
from ccl_opt.array import DEG
from ccl_opt.executor import Executor
from ccl_opt.simulation import simulate
from ccl_opt.sizing.tolerances import Tolerances, monte_carlo, perturb, sample_factors
from ccl_opt.study.execution import cases as C
from ccl_opt.study.execution.parallel import Task, TaskFailure, run_tasks

from tests.test_simulation import unequal_array

TOL = Tolerances(mass=0.03, inertia=0.05, spring=0.10, cable_stiffness=0.10, pretension=0.10)
RTOL = 1e-9
LIMIT_DEG = 2.5
SAMPLES, SEED = 6, 3


def _friction(arr):
    return arr.with_ccls(bearing_friction=0.005, bearing_radius_a_m=0.005,
                         bearing_radius_b_m=0.005).with_hinges(friction_torque_Nm=0.004)


ARRAYS = {
    "unequal-panels": unequal_array,
    "friction": lambda: _friction(ccl_opt.paper_array(4, cable_stiffness_N_per_m=3e4, pretension_N=60.0)),
    "locks": lambda: ccl_opt.paper_array(3).with_hinges(latch_lock=True),
    "slack": lambda: ccl_opt.paper_array(3).with_ccls(pretension_N=[6.0, 40.0]),
}


class DictStore:
    """robust sizing's checkpoint protocol: ``done`` and ``save(pairs)``."""

    def __init__(self):
        self.done = {}

    def save(self, pairs):
        self.done.update(pairs)


def _close(a, b, key: str = "") -> bool:
    if isinstance(b, (bool, np.bool_, str)) or isinstance(a, str):
        return a == b
    a, b = float(a), float(b)
    if math.isnan(b):
        return math.isnan(a)
    if key == "energy_rel_error":
        # the ensemble measures the energy with the linear law's expression: the same energy
        # while both strands are taut, rounded apart (1e-17 J on 1e-9 relative errors)
        return abs(a - b) <= 1e-12
    return a == b or abs(a - b) <= RTOL * abs(b) + 1e-300


@pytest.fixture(scope="module")
def pool():
    with Executor(workers=2, force_pool=True) as ex:
        yield ex


@pytest.mark.parametrize("name", list(ARRAYS))
def test_simulate_monte_carlo_study_and_verification_agree(name, pool):
    design = ARRAYS[name]()
    m = design.n - 1
    factors = sample_factors(TOL, design.n, SAMPLES, SEED).to_dict("records")
    arrays = [perturb(design, f) for f in factors]
    ref = [simulate(a).row() for a in arrays]  # tension-only law, simulate's defaults
    # the Monte Carlo API, and robust sizing's verification call (map= on a pool, a checkpoint store)
    api = monte_carlo(design, TOL, SAMPLES, SEED, LIMIT_DEG).samples
    ver = monte_carlo(design, TOL, SAMPLES, SEED, LIMIT_DEG, 0.0, map=pool.map, store=DictStore()).samples
    # the montecarlo study's tasks on the executor (chunks batched through the ensemble engine)
    arg = dict(dt_s=None, scheme=None, rtol=None, t_max_s=600.0, max_async_rad=LIMIT_DEG * DEG,
               allowable_load_N=None, history_rows=0, cable_law="tension_only", stop="latch1")
    res, _ = run_tasks([Task(C.deployment_case, {**arg, "array": a}) for a in arrays], workers=2, chunk_size=SAMPLES,
                       progress=False)
    engines = set()
    for j, (a, r) in enumerate(zip(arrays, ref)):
        want = {"latched": r["latched"], "t_deploy_s": r["t_deploy_s"]}
        for i in range(m):
            dF, asy = r[f"max_abs_dF_ccl{i + 1}_N"], r[f"max_abs_async_ccl{i + 1}_deg"]
            want.update({f"max_abs_dF_ccl{i + 1}_N": dF, f"max_abs_async_ccl{i + 1}_deg": asy,
                         f"slack_ccl{i + 1}": dF > a.ccls[i].pretension_N, f"async_ccl{i + 1}": asy > LIMIT_DEG})
        for rows in (api, ver):
            row = rows.iloc[j]
            engines.add(row["engine"])
            for k, v in want.items():
                assert _close(row[k], v), (name, j, k, row[k], v)
            assert row["slack"] == any(want[f"slack_ccl{i + 1}"] for i in range(m))
        assert not isinstance(res[j], TaskFailure), res[j]
        study_row = res[j]["row"]
        simulate_row = C.deployment_row(a, simulate(a), LIMIT_DEG * DEG, None)
        assert list(study_row) == list(simulate_row)
        for k, v in simulate_row.items():
            assert _close(study_row[k], v, k), (name, j, k, study_row[k], v)
    assert api.drop(columns="engine").equals(ver.drop(columns="engine"))
    if name == "locks":  # hinges 2 and 3 lock before hinge 1: every sample handed back to simulate
        assert engines == {"simulate"}
    elif name == "slack":  # slack samples handed back, the taut ones decided by the ensemble
        assert engines == {"simulate", "ensemble"}
    else:
        assert engines == {"ensemble"}


def test_the_refinement_factor_is_one_rule():
    """The engines share simulate's step control: the same factor bounds and the same
    accepted step on a sample that refines (paper n = 3 at k = 1e7 N/m: 3 runs' steps for
    the one kept)."""
    from ccl_opt.simulation import REFINE_MAX, REFINE_MIN
    from ccl_opt.simulation.ensemble import simulate_rows
    from ccl_opt.simulation.step_control import refine_factor

    assert (REFINE_MIN, REFINE_MAX) == (0.5, 0.75)
    assert refine_factor(1e9, 0.0, 1e-4, 1e-6, 4, 6) == REFINE_MIN  # a failed pair: at most a halving
    arr = ccl_opt.paper_array(3, cable_stiffness_N_per_m=1e7, pretension_N=1e4)
    r = simulate(arr).row()
    assert r["n_probe_steps"] > r["n_steps"] * 2.5  # it refines
    assert simulate_rows([arr])[0]["dt_s"] == pytest.approx(r["dt_s"], rel=1e-9)
