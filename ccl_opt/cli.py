"""The ``ccl-opt`` command line (also ``python -m ccl_opt``).

Commands::

    ccl-opt run STUDY.yaml [--out DIR] [--scheduler tcp://HOST:PORT] [--workers N] [--resume]
                           [--quiet | --verbose] [--debug]
    ccl-opt validate STUDY.yaml [--debug]          check a study file without running it
    ccl-opt schema [--kind KIND] [--markdown]      print the study files' JSON schema (or a field reference)
    ccl-opt plot RESULT_DIR [--debug]              remake a results folder's PNGs from its CSVs
    ccl-opt report RESULT_DIR [--debug]            rebuild a results folder's report.html

Exit codes:

* 0 — success;
* 1 — the study ran (its results are written) but failed its criteria, e.g. a sizing
  that IPOPT could not solve or whose design fails its re-simulation;
* 2 — bad input: a study file that does not validate, a missing file, a results folder
  that belongs to another study, an ``out`` that cannot be written (no permission, a
  file in the way, a full disk), a scheduler that cannot be reached, a ``--resume``
  whose study differs from the checkpoint's, bad command-line usage. One line on stderr
  naming the field or path (a study file with several errors: one line for each, with
  its line number); the traceback only with ``--debug``;
* 3 — an internal error (a bug): one line, the traceback with ``--debug``;
* 128 + signal — interrupted: 130 (SIGINT, Ctrl-C), 143 (SIGTERM), 129 (SIGHUP). All
  three stop the study the same way: the worker processes are stopped, the temporary
  folder is removed, the previous results are left intact, and the finished cases of a
  many-case study are kept as a checkpoint (``results/.<name>.partial``) that
  ``--resume`` continues. One line on stderr says what was kept.

Progress (stderr; :mod:`ccl_opt.study.execution.progress`): on a terminal a tqdm line
(cases, cases/s and ETA of sweeps, Monte Carlo studies and paper_sizing; IPOPT's
iterations of a ``size`` study); off a terminal nothing, but a ``size`` study's log line
every 10 s. ``--quiet``: only errors. ``--verbose``: a log line per chunk and per IPOPT
iteration.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import traceback

from ccl_opt.processes import EXIT_CODES, handling_stop_signals  # stdlib only: nothing heavy before main()

EXIT_OK, EXIT_CRITERIA, EXIT_INPUT, EXIT_INTERNAL = 0, 1, 2, 3


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number of workers >= 1, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number of workers >= 1, got {v}")
    return v


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (and exit code 2, as argparse itself)."""

    def error(self, message: str):  # pragma: no cover - exercised through main()
        self.exit(EXIT_INPUT, f"ccl-opt: error: {message} (see '{self.prog} --help')\n")


def _parser() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", help="show full tracebacks on errors")
    ap = _Parser(
        prog="ccl-opt",
        description="Design studies for the closed cable loops (CCLs) of a solar array's deployment.",
        epilog="Exit codes: 0 success, 1 study ran but failed its criteria, 2 bad input, 3 internal error, "
               "130/143/129 interrupted by SIGINT/SIGTERM/SIGHUP.",
    )
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", required=True, parser_class=_Parser)
    run = sub.add_parser("run", parents=[common], help="run a study", description="Run a study file; "
                         "results are written atomically to its 'out' folder (default results/<name>).",
                         epilog="Exit codes: 0 passed, 1 ran but failed its criteria, 2 bad input, 3 internal error, "
                                "130/143/129 interrupted by SIGINT/SIGTERM/SIGHUP (finished cases kept for --resume).")
    run.add_argument("study", metavar="STUDY.yaml", help="study file")
    run.add_argument("--out", metavar="DIR", default=None, help="results folder (overrides the study's 'out')")
    run.add_argument("--scheduler", metavar="tcp://HOST:PORT", default=None,
                     help="run the cases on this Dask distributed scheduler (overrides execution.scheduler)")
    run.add_argument("--workers", metavar="N", type=_positive_int, default=None,
                     help="processes of the local pool (default: every core; overrides execution.workers)")
    run.add_argument("--resume", action="store_true", help="continue an interrupted run of the same study from its "
                     "checkpoint (results/.<name>.partial): only the missing cases are computed")
    loud = run.add_mutually_exclusive_group()
    loud.add_argument("--quiet", action="store_true", help="print only errors (no progress, no result line)")
    loud.add_argument("--verbose", action="store_true", help="a log line per finished chunk and per IPOPT iteration")
    val = sub.add_parser("validate", parents=[common], help="check a study file without running it",
                         description="Load and validate a study file (a sweep: every point); print what it would run.")
    val.add_argument("study", metavar="STUDY.yaml", help="study file")
    sch = sub.add_parser("schema", parents=[common], help="print the JSON schema of study files",
                         description="Print the JSON schema of study files (every kind, or one).")
    sch.add_argument("--kind", default=None, help="only this kind's schema")
    sch.add_argument("--markdown", action="store_true", help="a Markdown reference of every field with its unit "
                     "(the README's) instead of the JSON schema")
    plot = sub.add_parser("plot", parents=[common], help="remake the PNGs of a results folder from its CSVs",
                          description="Redraw the plots of a results folder (written by 'ccl-opt run') from its CSV "
                          "files and study.resolved.yaml; each PNG is replaced atomically.")
    plot.add_argument("result_dir", metavar="RESULT_DIR", help="a results folder")
    rep = sub.add_parser("report", parents=[common], help="rebuild the report.html of a results folder",
                         description="Rebuild report.html of a results folder (written by 'ccl-opt run') from its "
                         "files: self-contained, opens from disk with no server and no network.")
    rep.add_argument("result_dir", metavar="RESULT_DIR", help="a results folder")
    return ap


def _fail(code: int, msg: str) -> int:
    print(f"ccl-opt: error: {msg}", file=sys.stderr)
    return code


def _describe(study) -> str:
    extra = ""
    if study.kind == "sweep":
        from ccl_opt.study.schema.loader import sweep_cases

        pts = sweep_cases(study)
        extra = f", {len(pts)} points of {study.study.kind}"
    elif study.kind == "montecarlo":
        extra = f", {study.samples} samples, seed {study.seed}"
    elif study.kind == "paper_sizing":
        extra = f", n = {study.n_values}"
    arr = getattr(study, "array", None)
    if arr is not None:
        extra += f", n = {arr.n_bodies} bodies"
    return f"study '{study.name}' (kind {study.kind}{extra}) writes to {study.out_dir}"


def _plot(folder: str) -> int:
    from pathlib import Path

    from ccl_opt.study.schema.loader import StudyError, load_study
    from ccl_opt.study.output.plots import make_plots
    from ccl_opt.study.output.folders import RESOLVED_FILE, read_meta

    p = Path(folder)
    meta = read_meta(p)
    if meta is None:
        raise StudyError(f"RESULT_DIR = '{folder}': no readable meta.json; expected a results folder of 'ccl-opt run'")
    study = load_study(p / RESOLVED_FILE)
    made = make_plots(p, study)
    print(f"{folder}: " + (f"remade {', '.join(made)}" if made else f"no plots to remake for kind {study.kind}"))
    return EXIT_OK


def _report(folder: str) -> int:
    from pathlib import Path

    from ccl_opt.study.output.folders import RESOLVED_FILE, read_meta
    from ccl_opt.study.output.report import write_report
    from ccl_opt.study.schema.loader import StudyError, load_study

    p = Path(folder)
    meta = read_meta(p)
    if meta is None:
        raise StudyError(f"RESULT_DIR = '{folder}': no readable meta.json; expected a results folder of 'ccl-opt run'")
    study = load_study(p / RESOLVED_FILE)
    out = write_report(p, study, meta)
    print(f"{folder}: wrote {out.name}")
    return EXIT_OK


def _interrupted(exc: BaseException, signum: int | None, target, written=None, started: bool = True) -> int:
    """One line on stderr: which signal, what was kept (``written``: the results folder,
    when the signal came after it was written; ``started`` False: before the study
    started, e.g. during the imports, so nothing was changed); the exit code 128 + signal."""
    import signal as _signal

    signum = signum or int(_signal.SIGINT)
    name = _signal.Signals(signum).name
    ck = getattr(exc, "checkpoint", None)
    kept = f"previous results in {target} left intact" if target is not None else "previous results left intact"
    if written is not None:
        kept = f"after the results were written to {written}"
    elif not started:
        kept = f"before the study started: {kept}; nothing changed"
    elif ck is not None:
        n = ck.loaded + ck.saved
        kept += f"; {n} finished case{'s' if n != 1 else ''} kept in {ck.folder} (continue with --resume)"
    else:
        kept += "; nothing else kept"
    try:
        print(f"ccl-opt: interrupted by {name}: {kept}", file=sys.stderr)
    except (OSError, ValueError):  # SIGHUP: the terminal may be gone
        pass
    return EXIT_CODES.get(signum, 128 + signum)


class _Signal(KeyboardInterrupt):
    """A signal outside the study's own handling: during the imports, the loading of the
    study file, or after the results are written."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = int(signum)


_first_signal: list[int] = []


def _raise_signal(signum, frame):  # noqa: ARG001 - signal handler signature
    if _first_signal:  # already on the way out: a second signal does not break the exit
        return
    _first_signal.append(int(signum))
    raise _Signal(signum)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code (see module docstring).

    SIGINT, SIGTERM and SIGHUP get their exit code (128 + signal) and one line on stderr
    from the first statement on, the imports included (``import ccl_opt`` loads nothing
    heavy; see :mod:`ccl_opt`); the study itself handles them in
    :mod:`ccl_opt.study.execution.interrupt`."""
    state: dict = {}
    _first_signal.clear()
    with handling_stop_signals(_raise_signal):  # also while the exit's line is printed
        try:
            return _main(argv, state)
        except _Signal as exc:
            return _interrupted(exc, exc.signum, state.get("target"), written=state.get("written"),
                                started=state.get("started", False))


def _main(argv: list[str] | None, state: dict) -> int:
    command = ["ccl-opt", *(sys.argv[1:] if argv is None else argv)]
    ap = _parser()
    try:
        args = ap.parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or usage error (2)
        return int(exc.code or 0) if not isinstance(exc.code, str) else EXIT_INPUT
    debug = getattr(args, "debug", False)

    from ccl_opt import paper as _paper  # noqa: F401  (registers the paper's study kinds)
    from ccl_opt.study.schema.loader import StudyError, load_study, study_json_schema
    from ccl_opt.study.execution.parallel import ExecutionError
    from ccl_opt.study.output.folders import ResultsConflictError, ResultsWriteError

    try:
        if args.command == "schema" and args.markdown:
            from ccl_opt.study.schema.reference import schema_markdown

            print(schema_markdown())
            return EXIT_OK
        if args.command == "schema":
            schema = study_json_schema()
            if args.kind is not None:
                from ccl_opt.study.schema.loader import study_models

                models = study_models()
                if args.kind not in models:
                    return _fail(EXIT_INPUT, f"--kind = {args.kind!r}: expected one of {', '.join(models)}")
                schema = models[args.kind].model_json_schema()
            print(json.dumps(schema, indent=2))
            return EXIT_OK
        if args.command == "plot":
            return _plot(args.result_dir)
        if args.command == "report":
            return _report(args.result_dir)
        study = load_study(args.study)
        if args.command == "validate":
            print(f"{args.study}: OK: {_describe(study)}")
            from ccl_opt.study.estimate import describe

            est = describe(study)
            if est:
                print(f"{args.study}: {est}")
            return EXIT_OK
        from ccl_opt.study.execution import interrupt, progress
        from ccl_opt.study.execution.run import execute

        progress.set_verbosity(progress.QUIET if args.quiet else progress.VERBOSE if args.verbose else progress.NORMAL)
        target = args.out or study.out_dir
        state["target"] = target
        try:
            state["started"] = True
            with interrupt.raise_on_signals():
                outcome = execute(study, args.out, scheduler=args.scheduler, workers=args.workers,
                                  progress=False if args.quiet else None, resume=args.resume, command=command)
        except BaseException as exc:
            if interrupt.received() is not None or isinstance(exc, KeyboardInterrupt):
                # a signal, even when it surfaced as another exception (e.g. through CasADi)
                if debug:
                    traceback.print_exc()
                return _interrupted(exc, interrupt.received() or getattr(exc, "signum", None), target)
            raise
        state["written"] = outcome.path
        if not args.quiet:
            print(f"{study.name}: results in {outcome.path}")
        if not outcome.passed:
            for f in outcome.failures:
                print(f"ccl-opt: criterion failed: {f}", file=sys.stderr)
            return EXIT_CRITERIA
        return EXIT_OK
    except StudyError as exc:  # every error of the study file, one line each
        if debug:
            traceback.print_exc()
        for line in (exc.errors if len(exc.errors) > 1 else [str(exc).splitlines()[0] if str(exc) else "StudyError"]):
            _fail(EXIT_INPUT, line)
        return EXIT_INPUT
    except (ResultsConflictError, ResultsWriteError, ExecutionError) as exc:
        if debug:
            traceback.print_exc()
        return _fail(EXIT_INPUT, str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
    except _Signal:
        raise
    except KeyboardInterrupt:
        return _fail(130, "interrupted; previous results left intact")
    except BrokenPipeError:  # e.g. `ccl-opt schema | head`: the reader left, nothing is wrong
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return EXIT_OK
    except Exception as exc:  # a bug, not bad input
        if debug:
            traceback.print_exc()
        first = (str(exc).splitlines() or [""])[0]
        return _fail(EXIT_INTERNAL, f"internal error: {type(exc).__name__}: {first} (rerun with --debug for the traceback)")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
