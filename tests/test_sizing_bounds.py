"""The bounds a real cable has: manufacturable values (pulley radii to a step, the cable
stiffness from a catalogue; the rounded design is the one verified and reported), a
minimum installable pretension, and a problem too large for the memory refused before it
is built."""

import numpy as np
import pytest

import ccl_opt
from ccl_opt.simulation import simulate
from ccl_opt.sizing import size_ccl
from ccl_opt.sizing.nominal import SizingRefused

STEP = 5e-4  # 0.5 mm
#: a catalogue of cable stiffnesses 5 % apart, 1 to 18.7 kN/m
CATALOGUE = tuple(float(1000.0 * 1.05 ** i) for i in range(61))
BASE = ccl_opt.paper_array(3)


@pytest.fixture(scope="module")
def rounded():
    return size_ccl(BASE, 2.5, radius_step_m=STEP, stiffness_catalogue_N_per_m=CATALOGUE)


def test_the_rounded_design_is_manufacturable_and_verified(rounded):
    """Radii multiples of 0.5 mm in the kinematic ratio of each CCL, k from the catalogue,
    T0 covering the rounded design's tension change; the verification table is the
    rounded design's, and a fresh re-simulation of it agrees. (Measured: the rounded
    optimum misses the async limit by 6.5 %, one tightened re-solve gives 19.0 N,
    against 7.59 N unrounded.)"""
    d = rounded
    assert d.success and d.status == "Solve_Succeeded", d.failure
    ra, rb = d.table.radius_a_m.to_numpy(), d.table.radius_b_m.to_numpy()
    for r in np.r_[ra, rb]:
        assert abs(r / STEP - round(r / STEP)) < 1e-9, r
    base_ratio = np.array([c.radius_a_m / c.radius_b_m for c in BASE.ccls])
    np.testing.assert_allclose(ra / rb, base_ratio, rtol=1e-12)
    assert set(d.table.k_N_per_m) <= set(CATALOGUE)
    # the reported array is the rounded one
    np.testing.assert_array_equal([c.radius_a_m for c in d.array.ccls], ra)
    np.testing.assert_array_equal([c.stiffness_N_per_m for c in d.array.ccls], d.table.k_N_per_m)
    # its verification: the slack limits are the reported T0, the asynchronous angles those of
    # the rounded design (a fresh simulation of d.array agrees to its accuracy)
    v = d.verification
    assert v.ok.all()
    np.testing.assert_array_equal(v[v.constraint == "max |dF| <= T0 (N)"].limit.to_numpy(), d.table.T0_N.to_numpy())
    r = simulate(d.array).row()
    for i in range(2):
        a = v[(v.ccl == i + 1) & (v.constraint == "max |async| (deg)")].value.iloc[0]
        f = v[(v.ccl == i + 1) & (v.constraint == "max |dF| <= T0 (N)")].value.iloc[0]
        assert r[f"max_abs_async_ccl{i + 1}_deg"] == pytest.approx(a, rel=1e-3)
        assert r[f"max_abs_dF_ccl{i + 1}_N"] == pytest.approx(f, rel=1e-3)
        assert r[f"max_abs_dF_ccl{i + 1}_N"] <= d.table.T0_N[i]


def test_rounded_radii_stay_within_the_pulley_scale_bounds(rounded):
    hi = 2.0  # SizingOptions().pulley_scale_bounds[1]
    for c, b in zip(rounded.array.ccls, BASE.ccls):
        assert c.radius_a_m <= hi * b.radius_a_m * (1 + 1e-12) and c.radius_b_m <= hi * b.radius_b_m * (1 + 1e-12)


@pytest.fixture(scope="module")
def min_T0():
    return size_ccl(BASE, 2.5, min_pretension_N=4.0)


def test_min_pretension_holds_every_T0_up(min_T0):
    """A 4 N least installable pretension: CCL-1's optimum (2.53 N without it) is held at
    4 N, to IPOPT's bound tolerance; the design is still verified."""
    d = min_T0
    assert d.success
    T0 = d.table.T0_N.to_numpy()
    assert np.all(T0 >= 4.0 * (1 - 1e-7)), T0
    assert T0[0] == pytest.approx(4.0, rel=1e-7)  # binding where the free optimum is lower
    assert any("T0/T_ref, CCL-1" in b for b in d.table.binding)


def test_the_reported_design_lies_within_its_bounds(min_T0):
    d = min_T0
    assert np.all(d.table.T0_N.to_numpy() >= 4.0), d.table.T0_N.tolist()
    assert np.all(d.table.pulley_scale.to_numpy() <= 2.0), d.table.pulley_scale.tolist()


def test_a_problem_too_large_for_the_memory_is_refused_before_it_is_built():
    seen = []
    with pytest.raises(SizingRefused) as exc:
        size_ccl(BASE, 2.5, max_memory_bytes=1000, progress=seen.append)
    assert isinstance(exc.value, ValueError)
    msg = str(exc.value)
    assert "max_memory_bytes" in msg and "steps" in msg and "raise max_async_deg" in msg
    assert seen == []  # before the warm start's stage: nothing was built or solved


def test_an_impossible_limit_on_the_locked_wing_ends_at_once(tmp_path):
    """studies/size_locked_wing.yaml with max_async 0.01 deg: its stiffest corner (k at the
    1e7 N/m bound, every pulley at its largest) misses the limit about tenfold, so the run
    ends with exit 1 and a message naming the least angle, in well under a minute and with
    a bounded memory (targets: 60 s, 2 GB), leaving no temporary folder."""
    import subprocess
    import sys
    import time
    from pathlib import Path

    import pandas as pd

    root = Path(__file__).resolve().parents[1]
    text = (root / "studies" / "size_locked_wing.yaml").read_text(encoding="utf-8")
    assert "\nmax_async: 2.5 deg\n" in text
    p = tmp_path / "impossible.yaml"
    p.write_text(text.replace("\nmax_async: 2.5 deg\n", "\nmax_async: 0.01 deg\n"), encoding="utf-8")
    out = tmp_path / "out"
    t0 = time.perf_counter()
    # the run inside a wrapper that reports the peak memory of its own children only
    wrap = ("import resource, subprocess, sys; r = subprocess.run(sys.argv[1:]); "
            "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss); sys.exit(r.returncode)")
    r = subprocess.run([sys.executable, "-c", wrap, sys.executable, "-m", "ccl_opt", "run", str(p), "--out", str(out),
                        "--quiet"], capture_output=True, text=True, timeout=300)
    wall = time.perf_counter() - t0
    assert r.returncode == 1, r.stderr
    assert "no start of the global search meets max_async_deg = 0.01 deg" in r.stderr, r.stderr
    assert wall < 60.0, wall
    peak_kib = int(r.stdout.strip().splitlines()[-1])
    assert 0 < peak_kib * 1024 < 2e9, peak_kib
    s = pd.read_csv(out / "summary.csv")
    assert not s.success.iloc[0]
    assert "no start of the global search meets max_async_deg = 0.01 deg" in s.failure.iloc[0]
    assert "stiffest corner" in s.failure.iloc[0] and "raise max_async_deg" in s.failure.iloc[0]
    assert not [q for q in tmp_path.rglob("*") if ".tmp" in q.name or q.name.endswith(".partial")]
