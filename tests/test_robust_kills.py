"""A robust ``size`` study killed at random moments, with real ``python -m ccl_opt run``
subprocesses: every kill (SIGINT, SIGTERM or SIGHUP, at a seeded random moment of the
run: nominal solve, search and pretension Monte Carlos, scenario rounds, verification)
ends the run within 2 s with exit 128 + signal and one line on stderr, leaves no process
of the run and no temporary file, and ``--resume`` after the last kill ends with the
design of an uninterrupted run (the same design.csv, robustness.csv and verification
samples)."""

from __future__ import annotations

import random
import signal
import time

import pytest

from tests.survive_helpers import kill_and_check, robust_study, start

#: the target for a robust size study: stopped within 2 s of the signal
STOP_LIMIT_S = 2.0
KILLS = 10


def _strays(root):
    return [str(q) for q in root.rglob("*") if ".tmp" in q.name or q.name.endswith((".m4", ".lock"))]


@pytest.mark.slow
def test_a_robust_size_study_killed_at_random_moments_stops_at_once_and_resumes_to_the_same_design(tmp_path):
    ref = robust_study(tmp_path, "ref", workers=2)
    t0 = time.monotonic()
    proc = start(["run", str(ref), "--quiet"])
    _, err = proc.communicate(timeout=1200)
    assert proc.returncode in (0, 1), err
    wall = time.monotonic() - t0
    p = robust_study(tmp_path, "rob", workers=2)
    out = tmp_path / "results" / "rob"
    rng = random.Random(20261220)
    sigs = [signal.SIGINT, signal.SIGTERM, signal.SIGHUP]
    stops, killed = [], 0
    for j in range(KILLS):
        proc = start(["run", str(p), "--quiet"] + (["--resume"] if j else []))
        # a moment within the run: the resumed runs skip what is finished, so the later
        # kills fall into the later stages
        time.sleep(rng.uniform(1.5, max(2.5, 0.3 * wall)))
        if proc.poll() is not None:  # the resumed run had finished: nothing left to kill
            assert proc.returncode in (0, 1), proc.communicate()
            break
        sig = rng.choice(sigs)
        rc, err, stop_s = kill_and_check(proc, sig)
        what = f"kill {j + 1} ({signal.Signals(sig).name}): rc {rc}, stderr {err!r}"
        assert rc == 128 + sig, what
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"ccl-opt: interrupted by {signal.Signals(sig).name}"), what
        assert "Traceback" not in err, what
        assert stop_s < STOP_LIMIT_S, what + f", stopped after {stop_s:.2f} s"
        assert not _strays(tmp_path), _strays(tmp_path)
        assert not out.exists(), what
        stops.append(stop_s)
        killed += 1
    assert killed >= 5, f"only {killed} kills fell inside the run (uninterrupted: {wall:.1f} s)"
    if not out.exists():
        proc = start(["run", str(p), "--resume", "--quiet"])
        _, err = proc.communicate(timeout=1200)
        assert proc.returncode in (0, 1), err
    for f in ("design.csv", "robustness.csv", "verification_mc.csv"):
        a = (tmp_path / "results" / "ref" / f).read_text().splitlines()
        b = (out / f).read_text().splitlines()
        assert a == b, f
    assert not _strays(tmp_path)
    times = ", ".join(f"{s:.2f}" for s in stops)
    print(f"\nuninterrupted {wall:.1f} s; {killed} kills, stop times after the signal (s): {times}")
