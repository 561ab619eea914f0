"""``python -m tests.signal_storm MODE ITERATIONS SEED``: a signal at a random moment into
a pool loop, ITERATIONS times, each with a fresh pool of 2 workers running 1 ms cases;
prints one JSON line: how many runs the signal interrupted and after how many of them a
pool's manager thread was still alive 5 s later (the interpreter would then hang at exit;
ccl_opt.processes names the two ways it happened: a future's lock left held by the
interrupted main thread, half a result left in the result pipe).

MODE: ``run_tasks`` (a study's local pool, one case per chunk: thousands of futures, so the
main thread spends most of its time inside ``concurrent.futures``' locks) or
``process_map`` (robust sizing's Monte Carlo pool, under ccl-opt's signal handlers) or
``process_map_api`` (the same with Python's own SIGINT handler: an API user's Ctrl-C) or
``big_results`` (as run_tasks, with 2 MB results: a worker terminated while it writes
one leaves half a message in the result pipe, and the manager thread waits for the rest).
"""

from __future__ import annotations

import json
import os
import random
import signal
import sys
import threading
import time

CASES = 3000


def tick(x):
    """A case of 1 ms of CPU."""
    t = time.perf_counter()
    while time.perf_counter() - t < 1e-3:
        pass
    return x


def big(x):
    """A case of 1 ms of CPU and a 2 MB result: its worker spends its time writing the
    result into the pipe, where a terminate() leaves half a message."""
    tick(x)
    return bytes(2_000_000)


def _managers(known: set) -> list:
    from concurrent.futures.process import _ExecutorManagerThread

    return [t for t in threading.enumerate()
            if isinstance(t, _ExecutorManagerThread) and t.is_alive() and t.ident not in known]


def _one(mode: str, delay_s: float) -> bool:
    from ccl_opt.executor import process_map
    from ccl_opt.study.execution import interrupt
    from ccl_opt.study.execution.parallel import Task, run_tasks

    from contextlib import nullcontext

    timer = threading.Timer(delay_s, os.kill, (os.getpid(), signal.SIGINT))
    try:
        with nullcontext() if mode == "process_map_api" else interrupt.raise_on_signals():
            timer.start()
            try:
                if mode in ("run_tasks", "big_results"):
                    fn, n = (tick, CASES) if mode == "run_tasks" else (big, CASES // 3)
                    run_tasks([Task(fn, i) for i in range(n)], workers=2, chunk_size=1, progress=False)
                else:
                    with process_map(2) as pmap:
                        for _ in range(40):  # many short maps: the loop is entered again and again
                            pmap(tick, range(CASES // 40))
                time.sleep(1.0)  # a signal of this run arrives here, not in the next run
            finally:
                timer.cancel()
    except KeyboardInterrupt:
        return True
    return False


def main(mode: str, iterations: int, seed: int) -> dict:
    rng = random.Random(seed)
    hit = hung = 0
    known: set = set()  # threads of earlier runs that never ended: not counted again
    for _ in range(iterations):
        hit += _one(mode, rng.uniform(0.3, 1.2))
        t0 = time.monotonic()
        while _managers(known) and time.monotonic() - t0 < 5.0:
            time.sleep(0.05)
        left = _managers(known)
        hung += bool(left)
        known |= {t.ident for t in left}
        from ccl_opt.study.execution import interrupt

        interrupt.reset()
    return {"mode": mode, "iterations": iterations, "interrupted": hit, "hung": hung}


if __name__ == "__main__":
    out = main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]))
    print(json.dumps(out), flush=True)
    os._exit(0)  # a hung manager thread would keep the interpreter from exiting
