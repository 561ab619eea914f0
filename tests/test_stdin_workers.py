"""A program read from standard input (``python - <<EOF``) that asks for worker processes
gets one line saying why they cannot start and what to do, at once, before any work
(its workers would run the main script '<stdin>' again and die: a bare BrokenProcessPool);
the same program saved to a file runs on its workers; a script file whose calls are not
under a main guard is told to add one."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from tests.survive_helpers import ROOT, env

POOL = "from ccl_opt.executor import process_map\nwith process_map(2) as pm:\n    print(pm(abs, [1, -2, 3]))\n"
ROBUST = """import ccl_opt
from ccl_opt.sizing import size_ccl
from ccl_opt.sizing.tolerances import Tolerances
size_ccl(ccl_opt.paper_array(3), 2.5, tolerances=Tolerances(mass=0.03), max_failure_probability=0.1, workers=2)
"""
STUDY = """from ccl_opt.study.execution.parallel import Task, run_tasks
print(run_tasks([Task(abs, -i) for i in range(8)], workers=2, chunk_size=1)[0])
"""


def _python(args, stdin, cwd):
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, *args], input=stdin, capture_output=True, text=True, cwd=cwd, env=env(),
                       timeout=300)
    return p, time.monotonic() - t0


@pytest.mark.parametrize("script", [POOL, ROBUST, STUDY], ids=["process_map", "size_ccl", "run_tasks"])
def test_workers_from_a_script_on_stdin_say_why_they_cannot_start(tmp_path, script):
    p, wall = _python(["-"], script, tmp_path)
    assert p.returncode == 1
    last = p.stderr.strip().splitlines()[-1]
    assert last.startswith("ccl_opt.processes.WorkerStartError: worker processes cannot start"), p.stderr
    assert "'<stdin>' is no file" in last and "python script.py" in last and "workers=1" in last
    assert 'if __name__ == "__main__":' in last
    assert "BrokenProcessPool" not in p.stderr
    assert wall < 120  # refused before any work (a robust sizing would take minutes)


def test_the_same_script_from_a_file_runs_on_its_workers(tmp_path):
    f = tmp_path / "script.py"
    f.write_text('if __name__ == "__main__":\n' + "".join(f"    {ln}\n" for ln in POOL.splitlines()), encoding="utf-8")
    p, _ = _python([str(f)], "", ROOT)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "[1, 2, 3]"


def test_a_script_file_without_a_main_guard_is_told_to_add_one(tmp_path):
    # each worker runs the script again: unguarded, it starts a pool inside every worker,
    # multiprocessing stops that worker, and the pool breaks; the error names the way out
    f = tmp_path / "unguarded.py"
    f.write_text(POOL, encoding="utf-8")
    p, _ = _python([str(f)], "", ROOT)
    assert p.returncode == 1
    err = [ln for ln in p.stderr.splitlines() if ln.startswith("ccl_opt.executor.ExecutionError")]
    assert len(err) == 1, p.stderr
    assert "a worker process of the local pool died" in err[0]
    assert "if 'unguarded.py' calls ccl_opt at its top level" in err[0] and 'if __name__ == "__main__":' in err[0]


def test_the_main_guard_hint_is_only_for_scripts():
    # a program given with -c is not run again by its workers: no hint
    p = subprocess.run([sys.executable, "-c", "from ccl_opt.processes import main_script_hint as h; print(repr(h()))"],
                       capture_output=True, text=True, cwd=ROOT, env=env(), timeout=120)
    assert p.returncode == 0 and p.stdout.strip() == "''", p.stderr
