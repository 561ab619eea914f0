"""The ``ccl-opt`` command line (also ``python -m ccl_opt``).

Commands::

    ccl-opt run STUDY.yaml [--out DIR] [--debug]   run a study into its results folder
    ccl-opt validate STUDY.yaml [--debug]          check a study file without running it
    ccl-opt schema                                 print the study files' JSON schema

Exit codes:

* 0 — success;
* 1 — the study ran (its results are written) but failed its criteria;
* 2 — bad input: a study file that does not validate, a missing file, a results folder
  that belongs to another study, bad command-line usage. One line on stderr naming the
  field; the traceback only with ``--debug``;
* 3 — an internal error (a bug): one line, the traceback with ``--debug``;
* 130 — interrupted (Ctrl-C); the previous results are left intact.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import traceback

EXIT_OK, EXIT_CRITERIA, EXIT_INPUT, EXIT_INTERNAL = 0, 1, 2, 3


def _parser() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", help="show full tracebacks on errors")
    ap = argparse.ArgumentParser(
        prog="ccl-opt",
        description="Design studies for the closed cable loops (CCLs) of a solar array's deployment.",
        epilog="Exit codes: 0 success, 1 study ran but failed its criteria, 2 bad input, 3 internal error.",
    )
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", required=True)
    run = sub.add_parser("run", parents=[common], help="run a study", description="Run a study file; "
                         "results are written atomically to its 'out' folder (default results/<name>).")
    run.add_argument("study", metavar="STUDY.yaml", help="study file")
    run.add_argument("--out", metavar="DIR", default=None, help="results folder (overrides the study's 'out')")
    val = sub.add_parser("validate", parents=[common], help="check a study file without running it",
                         description="Load and validate a study file; print what it would run.")
    val.add_argument("study", metavar="STUDY.yaml", help="study file")
    sub.add_parser("schema", help="print the JSON schema of study files",
                   description="Print the JSON schema of study files.")
    return ap


def _fail(code: int, msg: str) -> int:
    print(f"ccl-opt: error: {msg}", file=sys.stderr)
    return code


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code (see module docstring)."""
    ap = _parser()
    try:
        args = ap.parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or usage error (2)
        return int(exc.code or 0) if not isinstance(exc.code, str) else EXIT_INPUT
    debug = getattr(args, "debug", False)

    from .config import StudyError, load_study, study_json_schema
    from .reports import ResultsConflictError

    try:
        if args.command == "schema":
            print(json.dumps(study_json_schema(), indent=2))
            return EXIT_OK
        study = load_study(args.study)
        if args.command == "validate":
            print(f"{args.study}: OK: study '{study.name}' (kind {study.kind}) writes to {study.out_dir}")
            return EXIT_OK
        from .studies import execute

        outcome = execute(study, args.out)
        print(f"{study.name}: results in {outcome.path}")
        if not outcome.passed:
            for f in outcome.failures:
                print(f"ccl-opt: criterion failed: {f}", file=sys.stderr)
            return EXIT_CRITERIA
        return EXIT_OK
    except (StudyError, ResultsConflictError) as exc:
        if debug:
            traceback.print_exc()
        return _fail(EXIT_INPUT, str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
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
