"""Studies that survive interruption, with real ``python -m ccl_opt run``
subprocesses:

* fault injection: SIGINT, SIGTERM and SIGHUP at seeded random moments, on the local
  pool and inline: the exit code is 128 + signal with one line on stderr, no process of
  the run's process group (children included) outlives it by more than 5 s, no stray
  file is left next to the results, and the earlier results are byte-identical;
* resume: runs killed at several points and resumed with --resume end in a summary.csv
  byte-identical to an uninterrupted run's, having computed only the missing cases.
"""

import json
import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ccl_opt.study.execution.run import execute
from ccl_opt.study.schema.loader import load_study
from tests.survive_helpers import (_default_signals, catches, chunk_files, folder_digest, kill_and_check, mc_study,
                                   start, wait_for, wait_group_gone)

STOP_LIMIT_S = 5.0
ALLOWED_PARTIAL = re.compile(r"^(study\.json|samples-\d+-\d+\.json)$")


def _check_no_strays(results, name: str) -> None:
    names = sorted(p.name for p in results.iterdir())
    assert set(names) <= {name, f".{name}.partial"}, names
    partial = results / f".{name}.partial"
    if partial.exists():
        bad = [p.name for p in partial.iterdir() if not ALLOWED_PARTIAL.match(p.name)]
        assert not bad, bad


@pytest.mark.slow
def test_signals_at_random_moments_leave_no_process_no_stray_file_and_the_old_results(tmp_path):
    rng = random.Random(20240612)
    small = mc_study(tmp_path, samples=60, name="mc")
    execute(load_study(small), workers=1)  # the earlier results: same study name and folder
    results = tmp_path / "results"
    before = folder_digest(results / "mc")
    # overwrites the file: ~20 s of cases, so that every kill moment below (<= 6.5 s) falls
    # inside the run (1,500 samples took 5.2 s with the batched study path: a kill after
    # the run had finished met the restored default dispositions, rc -1)
    study = mc_study(tmp_path, samples=6000, name="mc")
    partial = results / ".mc.partial"
    plan = [(signal.SIGINT, 2), (signal.SIGTERM, 2), (signal.SIGHUP, 2),
            (signal.SIGTERM, 1), (signal.SIGHUP, 1), (signal.SIGINT, 1)]
    stops = []
    for sig, workers in plan:
        earlier = chunk_files(partial)  # the checkpoint of the previous iteration
        proc = start(["run", str(study), "--workers", str(workers)])
        if rng.random() < 0.5:  # a moment in time: during start-up or during the cases
            time.sleep(rng.uniform(0.2, 6.0))
        else:  # a moment in the cases: after k finished chunks
            k = rng.randint(1, 3)
            wait_for(lambda: len(chunk_files(partial)) >= k or proc.poll() is not None, 40)
            time.sleep(rng.uniform(0.0, 0.5))
        assert proc.poll() is None, proc.communicate()
        caught = catches(proc.pid, signal.SIGTERM)  # main() installed its handlers (see below)
        rc, err, stop_s = kill_and_check(proc, sig)
        stops.append(stop_s)
        what = f"{signal.Signals(sig).name} with --workers {workers}: rc {rc}, stderr {err!r}"
        if rc == -sig:  # killed before the interpreter had reached ccl-opt's main(): nothing was started
            assert not caught, what + " (the handler was installed)"
            assert chunk_files(partial) == earlier, what
        else:
            assert rc == 128 + sig, what
            # one line about the interruption (after, maybe, the note that the previous
            # iteration's checkpoint was discarded: this run has no --resume)
            lines = [x for x in err.strip().splitlines() if "discarded the checkpoint" not in x]
            assert len(lines) == 1 and lines[0].startswith(f"ccl-opt: interrupted by {signal.Signals(sig).name}: "), what
            assert "left intact" in lines[0]
            if "before the study started" in lines[0]:  # during the imports or the loading: nothing changed
                assert chunk_files(partial) == earlier, what
            elif chunk_files(partial):
                assert "--resume" in lines[0] and str(partial) in lines[0], what
        assert stop_s < STOP_LIMIT_S, what + f", stopped after {stop_s:.2f} s"
        _check_no_strays(results, "mc")
        assert folder_digest(results / "mc") == before, what
    print(f"\nstop times after the signal (s): {', '.join(f'{s:.2f}' for s in stops)}")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_the_imports_gets_its_exit_code_and_one_line(tmp_path, sig):
    """The moment ccl-opt's main() catches the signal, before the heavy imports (CasADi,
    pandas, pydantic: about 1.4 s; ``import ccl_opt`` loads none of them): exit 128 +
    signal, one line on stderr, no traceback, nothing written."""
    study = mc_study(tmp_path, samples=60, name="early")
    proc = start(["run", str(study)])
    # SIGTERM: only main() catches it (SIGINT has Python's own handler from the start)
    assert wait_for(lambda: catches(proc.pid, signal.SIGTERM) or proc.poll() is not None, 20, poll=0.001)
    assert proc.poll() is None, proc.communicate()
    maps = Path(f"/proc/{proc.pid}/maps").read_text()
    rc, err, _ = kill_and_check(proc, sig)
    what = f"rc {rc}, stderr {err!r}"
    assert "casadi" not in maps, "the handlers were installed after CasADi's import"
    assert rc == 128 + sig, what
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"ccl-opt: interrupted by {signal.Signals(sig).name}: "), what
    assert "before the study started" in lines[0] and "nothing changed" in lines[0], what
    assert "Traceback" not in err, what
    assert not (tmp_path / "results").exists()


def _summary(folder):
    return (folder / "summary.csv").read_bytes()


@pytest.mark.slow
@pytest.mark.parametrize("workers, kills", [(2, [(signal.SIGTERM, 1), (signal.SIGINT, 2)]), (1, [(signal.SIGHUP, 2)])])
def test_resume_after_kills_gives_the_uninterrupted_summary(tmp_path, workers, kills):
    study = mc_study(tmp_path, samples=400, name="mcr", chunk_size=40)
    reference = execute(load_study(study), tmp_path / "reference", workers=1).path
    partial = tmp_path / "results" / ".mcr.partial"
    args = ["run", str(study), "--workers", str(workers)]
    have = 0
    for j, (sig, more) in enumerate(kills):
        proc = start(args + (["--resume"] if j else []))
        assert wait_for(lambda: len(chunk_files(partial)) >= have + more or proc.poll() is not None, 60)
        assert proc.poll() is None, proc.communicate()
        rc, err, _ = kill_and_check(proc, sig)
        assert rc == 128 + sig, err
        n = len(chunk_files(partial))
        assert n >= have + more and "--resume" in err
        have = n
    proc = start(args + ["--resume"])
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    out = tmp_path / "results" / "mcr"
    assert _summary(out) == _summary(reference)
    meta = json.loads((out / "meta.json").read_text())
    assert meta["resumed"]["cases_from_checkpoint"] >= have
    assert meta["resumed"]["cases_from_checkpoint"] + meta["resumed"]["cases_computed"] == 401
    assert not partial.exists()


@pytest.mark.slow
@pytest.mark.parametrize("mode", [pytest.param("--verbose", marks=pytest.mark.xfail(strict=True, reason=(
    "the size study's --verbose log shows no IPOPT iteration line of the global search's batched solves to wait "
    "for: the test reads the log to its end and the run has ended (measured: Restoration_Failed after 3635 "
    "iterations) before the signal"))), "--quiet"])
def test_sigterm_inside_ipopt_stops_a_size_study_at_once(tmp_path, mode):
    """IPOPT runs in C: the study's per-iteration callback lets the signal through (else
    CasADi would swallow it and IPOPT return a failed status that would be written)."""
    import yaml

    def size_study(**extra):
        d = {"name": "szi", "kind": "size", "out": str(tmp_path / "results" / "szi"),
             "array": {"paper": {"n": 3}, "cable": {"stiffness": {"eq50": "2.5 deg"}, "pretension": "ideal"}}, **extra}
        p = tmp_path / "szi.yaml"
        p.write_text(yaml.safe_dump(d, sort_keys=False), encoding="utf-8")
        return p

    execute(load_study(size_study()))
    before = folder_digest(tmp_path / "results" / "szi")
    # tol 1e-14 is never met: IPOPT iterates until it is stopped
    proc = start(["run", str(size_study(ipopt={"tol": 1e-14, "acceptable_tol": 1e-14, "max_iter": 100000})), mode])
    seen = []
    if mode == "--verbose":
        for line in proc.stderr:
            seen.append(line)
            if "IPOPT round 0" in line and "iteration " in line:  # inside IPOPT's iterations
                break
    else:  # no output to wait for: by then it is deep in IPOPT's 100000 iterations
        time.sleep(9.0)
    rc, err, stop_s = kill_and_check(proc, signal.SIGTERM)
    assert rc == 143, "".join(seen) + err
    assert err.strip().splitlines()[-1].startswith("ccl-opt: interrupted by SIGTERM")
    assert stop_s < 2.0, (err, stop_s)
    print(f"\nsize study {mode}: stopped {stop_s:.2f} s after SIGTERM")
    assert folder_digest(tmp_path / "results" / "szi") == before
    _check_no_strays(tmp_path / "results", "szi")


@pytest.mark.slow
@pytest.mark.parametrize("mode, iterations", [("run_tasks", 20), ("big_results", 10), ("process_map", 8),
                                              ("process_map_api", 8)])
def test_a_signal_inside_a_pool_loop_never_leaves_the_pool_hanging(mode, iterations):
    """CI saw ``ccl-opt run`` print its interruption line and then never exit: the
    interpreter waited for ever at exit for the pool's manager thread. Two causes, both
    reproduced by ``tests.signal_storm`` (SIGINT at a random moment in a pool loop,
    ``iterations`` times; no manager thread may outlive its pool by 5 s):

    * the signal's exception left a future's lock held inside ``concurrent.futures`` and
      the manager thread blocked on it: mode run_tasks hung in 15 of 40 runs before the
      fix (20 runs pass by chance with p ~ 1e-4);
    * a worker terminated while writing its result left half a message in the result pipe
      and the manager thread waited for the rest: mode big_results hung in 8 of 10 runs.

    The process_map modes did not hang in 30 runs before the fix (fewer, larger futures)
    and check the same deferral on that path."""
    import sys

    from tests.survive_helpers import ROOT, env

    proc = subprocess.run([sys.executable, "-m", "tests.signal_storm", mode, str(iterations), "11"], cwd=ROOT,
                          env=env(), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["interrupted"] == iterations, out  # every signal landed inside a run
    assert out["hung"] == 0, out


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_a_plain_script_killed_during_a_pool_leaves_no_worker(tmp_path, sig):
    """A user's script (not the CLI: no signal handler of ccl-opt) sizing on 2 workers and
    killed while its pool works: the pool's workers, its forkserver and the resource
    tracker are gone within 5 s (each worker watches the process that started its pool)."""
    import sys

    from tests.survive_helpers import env, group_members

    script = tmp_path / "size_it.py"
    script.write_text("import ccl_opt\nfrom ccl_opt.sizing import size_ccl\n\nif __name__ == '__main__':\n"
                      "    size_ccl(ccl_opt.paper_array(4), 2.5, workers=2)\n", encoding="utf-8")
    proc = subprocess.Popen([sys.executable, str(script)], cwd=tmp_path, env=env(), start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    # wait for the pool: the script and at least its two workers
    assert wait_for(lambda: len(group_members(proc.pid)) >= 4 or proc.poll() is not None, 60)
    assert proc.poll() is None
    os.kill(proc.pid, sig)
    proc.wait(10)
    wait_group_gone(proc.pid, timeout=5.0)  # raises, naming what is left


_CTRL_C_IN_IPOPT = """
import os, signal, sys, time
from ccl_opt import paper_array, size_ccl
seen = []
def progress(info):
    if info.get("kind") == "iteration":
        seen.append(info["iteration"])
        if len(seen) == 3:  # a Ctrl-C while IPOPT iterates (handled at the next bytecode)
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
try:
    size_ccl(paper_array(3), 2.5, search="local", progress=progress)
except KeyboardInterrupt:
    print(f"interrupted after {len(seen)} iterations")
    sys.exit(0)
print(f"not interrupted: {len(seen)} iterations")
sys.exit(1)
"""


def test_an_api_users_ctrl_c_inside_ipopt_stops_the_sizing_with_no_casadi_warning():
    """A Ctrl-C lands where the main thread runs, which during a sizing is mostly inside
    CasADi and IPOPT: the solve defers it (no KeyboardInterruptException warning of CasADi,
    no swallowed interrupt and a finished design) and raises it once IPOPT has stopped."""
    # the default signal dispositions, as from a terminal (a background job's child would
    # inherit SIGINT ignored, and Python would install no Ctrl-C handler)
    r = subprocess.run([sys.executable, "-c", _CTRL_C_IN_IPOPT], capture_output=True, text=True, timeout=300,
                       preexec_fn=_default_signals)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.strip() == "interrupted after 3 iterations", r.stdout
    assert "CasADi" not in r.stderr and "KeyboardInterrupt" not in r.stderr, r.stderr
