"""Helpers of the interruption tests: real ``python -m ccl_opt run`` subprocesses in their
own process group (so that their children can be found), a /proc scan for processes
left in that group, and a fingerprint of a results folder's files."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def env() -> dict:
    """The environment of a subprocess: this repository first on PYTHONPATH."""
    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT) + (os.pathsep + e["PYTHONPATH"] if e.get("PYTHONPATH") else "")
    e["PYTHONFAULTHANDLER"] = "1"  # a hung run shows its stacks on SIGABRT
    return e


def mc_study(tmp_path: Path, samples: int = 1500, name: str = "mc", chunk_size: int = 60, **extra) -> Path:
    d = {"name": name, "kind": "montecarlo",
         "array": {"paper": {"n": 3}, "cable": {"stiffness": {"eq50": "2.5 deg"}, "pretension": "ideal"}},
         "samples": samples, "seed": 7, "history_rows": 0,
         "tolerances": {"mass": "3 %", "inertia": "5 %", "spring": "10 %", "cable_stiffness": "10 %",
                        "pretension": "10 %"},
         "execution": {"chunk_size": chunk_size},
         "out": str(tmp_path / "results" / name), **extra}
    p = tmp_path / f"{name}.yaml"
    p.write_text(yaml.safe_dump(d, sort_keys=False), encoding="utf-8")
    return p


def robust_study(tmp_path: Path, name: str, workers: int = 1) -> Path:
    """A small robust size study (paper n = 3, 10 % target, small Monte Carlos)."""
    d = {"name": name, "kind": "size", "array": {"paper": {"n": 3}}, "max_async": "2.5 deg",
         "tolerances": {"mass": "3 %", "inertia": "5 %", "spring": "10 %", "cable_stiffness": "10 %",
                        "pretension": "10 %"},
         "max_failure_probability": "10 %", "scenario_seed": 4, "verification_seed": 99,
         "pretension_samples": 200, "workers": workers, "history_rows": 0,
         "out": str(tmp_path / "results" / name)}
    p = tmp_path / f"{name}.yaml"
    p.write_text(yaml.safe_dump(d, sort_keys=False), encoding="utf-8")
    return p


def _default_signals() -> None:
    # as a command started from a terminal: a shell without job control starts a
    # background job (``.ci/run &``, ``nohup``) with SIGINT (and SIGHUP) ignored, and the
    # child would inherit that; a signal before ccl-opt installs its handlers (during
    # the imports) would then be ignored and the run finish with exit 0
    for name in ("SIGINT", "SIGTERM", "SIGHUP"):
        signal.signal(getattr(signal, name), signal.SIG_DFL)


def start(args: list[str]) -> subprocess.Popen:
    """``python -m ccl_opt ARGS`` in a new session (its pid is its process group), with
    the default dispositions of SIGINT, SIGTERM and SIGHUP."""
    return subprocess.Popen([sys.executable, "-m", "ccl_opt", *args], cwd=ROOT, env=env(), start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_default_signals)


def group_members(pgid: int) -> list[tuple[int, str]]:
    """(pid, command) of every live process of process group ``pgid`` (a /proc scan; a
    zombie counts as gone)."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        rest = stat[stat.rindex(")") + 2:].split()
        state, pg = rest[0], int(rest[2])
        if pg == pgid and state not in ("Z", "X"):
            try:
                cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")[:120]
            except OSError:
                cmd = "?"
            out.append((int(d.name), cmd))
    return out


def wait_group_gone(pgid: int, timeout: float = 10.0) -> float:
    """Seconds until no process of the group is left (raises AssertionError after timeout)."""
    t0 = time.monotonic()
    while True:
        left = group_members(pgid)
        if not left:
            return time.monotonic() - t0
        if time.monotonic() - t0 > timeout:
            for pid, _ in left:  # do not leak them into the rest of the test session
                try:
                    os.kill(pid, 9)
                except OSError:
                    pass
            raise AssertionError(f"processes left in group {pgid} after {timeout} s: {left}")
        time.sleep(0.05)


def kill_and_check(proc: subprocess.Popen, sig: int) -> tuple[int, str, float]:
    """Send ``sig`` to the ccl-opt process; wait for it and its whole group; returns
    (exit code, stderr, seconds from the signal until no process of the group is left)."""
    t_kill = time.monotonic()
    os.kill(proc.pid, sig)
    try:
        _, err = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        os.kill(proc.pid, signal.SIGABRT)  # faulthandler (survive_helpers.env) prints every thread's stack
        try:
            _, err = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            err = "(no stack dump)"
        os.killpg(proc.pid, signal.SIGKILL)
        raise AssertionError(f"ccl-opt did not exit within 30 s of {signal.Signals(sig).name}; its threads:\n"
                             f"{err[-6000:]}")
    wait_group_gone(proc.pid, timeout=10.0)
    return proc.returncode, err, time.monotonic() - t_kill


def catches(pid: int, sig: int) -> bool:
    """Whether process ``pid`` has a handler installed for ``sig`` (/proc SigCgt)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("SigCgt:"):
                return bool(int(line.split()[1], 16) >> (int(sig) - 1) & 1)
    except OSError:
        pass
    return False


def folder_digest(folder: Path) -> dict[str, str]:
    """{relative path: sha256} of every file under ``folder``."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(Path(folder).rglob("*")) if p.is_file()}


def chunk_files(partial: Path) -> list[Path]:
    """The chunk files of a checkpoint folder (every .json but the fingerprint study.json)."""
    return sorted(f for f in partial.glob("*.json") if f.name != "study.json") if partial.is_dir() else []


def wait_for(cond, timeout: float, poll: float = 0.05) -> bool:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if cond():
            return True
        time.sleep(poll)
    return False


def interrupt_after(monkeypatch, chunks: int, signum=signal.SIGTERM) -> None:
    """In this process: make run_tasks raise Interrupted(signum) after ``chunks``
    finished chunks (as the signal handler would)."""
    from ccl_opt import executor
    from ccl_opt.study.execution import interrupt

    orig = executor._finished
    count = [0]

    def finished(rep, reports, bar, save):
        orig(rep, reports, bar, save)
        count[0] += 1
        if count[0] == chunks:
            interrupt._received = int(signum)
            raise interrupt.Interrupted(signum)

    monkeypatch.setattr(executor, "_finished", finished)
