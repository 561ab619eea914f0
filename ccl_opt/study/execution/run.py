"""Running a study: look its kind up in :mod:`ccl_opt.study.registry`, run the runner into
a temporary results folder and rename it into place atomically
(:func:`ccl_opt.study.output.folders.results_folder`).

A runner receives the validated study (:mod:`ccl_opt.study.schema.loader`) and the
temporary results folder (:class:`ccl_opt.study.output.folders.ResultsFolder`), writes
its files there, and returns the list of criteria the study failed (empty when it
passed). :func:`execute` wraps it in the atomic writer; :func:`run_study` returns just
the results folder.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ccl_opt.study import registry
from ccl_opt.study.execution import interrupt
from ccl_opt.study.execution.checkpoint import Checkpoint, partial_folder
from ccl_opt.study.execution.progress import log
from ccl_opt.study.output.folders import results_folder
from ccl_opt.study.schema.loader import StudyError, load_study, resolved_dict


@dataclass(frozen=True)
class RunOutcome:
    """What a study run produced.

    Attributes:
        path: the results folder.
        passed: True when the study met all its criteria.
        failures: one line per failed criterion.
        summary: the runner's summary (also in meta.json).
    """

    path: Path
    passed: bool
    failures: tuple[str, ...] = ()
    summary: dict = field(default_factory=dict)


def _as_study(study):
    if isinstance(study, (str, Path)):
        return load_study(study)
    return study


def execute(study, out: str | Path | None = None, *, scheduler: Any = None, workers: int | None = None,
            progress: bool | None = None, resume: bool = False, report: bool = True,
            command: list[str] | None = None) -> RunOutcome:
    """Run a study (a model from :func:`ccl_opt.study.schema.loader.load_study`, or a path
    to a study file) into ``out`` (default: the study's ``out``, i.e. ``results/<name>``).

    ``scheduler`` (a Dask scheduler address or Client) and ``workers`` (local pool size)
    override the study's ``execution``; ``progress`` shows bars (None: on a terminal).

    Many-case studies checkpoint their finished chunks next to the target
    (:mod:`ccl_opt.study.execution.checkpoint`); ``resume`` reuses an earlier run's
    checkpoint of the same study (refused, :class:`CheckpointMismatch`, when the study
    differs). The checkpoint is removed once the results folder is in place and kept
    when the run fails or is interrupted: the exception then carries it as
    ``exc.checkpoint``. ``report``: write report.html (:mod:`ccl_opt.study.output.report`).
    ``command``: the command line recorded in meta.json (default ``sys.argv``), written
    as a user would type it.
    """
    study = _as_study(study)
    kind = registry.lookup(study.kind)
    if kind is None:
        raise StudyError(f"kind = {study.kind!r}: no runner; expected one of {sorted(registry.kinds())}", "kind")
    target = Path(out) if out is not None else study.out_dir
    resolved = resolved_dict(study)
    resolved["out"] = str(target)
    had = partial_folder(target).exists()
    ckpt = Checkpoint(target, resolved, resume=resume)
    if had and not resume:
        log(f"discarded the checkpoint of an earlier run in {ckpt.folder} (use --resume to continue one)")
    finalize = None
    if report:
        def finalize(tmp, meta):
            from ccl_opt.study.output.report import write_report

            write_report(tmp, study, meta)
    try:
        with results_folder(target, study.name, study.kind, resolved, finalize=finalize,
                            finalize_files=("report.html",) if report else (), command=command) as rf:
            rf.options = {"scheduler": scheduler, "workers": workers, "progress": progress, "checkpoint": ckpt}
            failures = list(kind.runner(study, rf))
            # a signal that a C library swallowed (CasADi turns it into an IPOPT status) is
            # still an interruption: never put such results in place
            interrupt.check()
            rf.meta["criteria"] = {"passed": not failures, "failures": failures}
            if scheduler is not None or workers is not None:
                rf.meta["command_line_execution"] = {"scheduler": str(scheduler) if scheduler is not None else None,
                                                     "workers": workers}
            if ckpt.loaded:
                rf.meta["resumed"] = {"cases_from_checkpoint": ckpt.loaded, "cases_computed": ckpt.saved}
            if ckpt.ignored:  # parts of an earlier checkpoint not used, and why
                rf.meta["checkpoint_ignored"] = [{"file": f, "why": why} for f, why in ckpt.ignored]
    except BaseException as exc:
        try:
            exc.checkpoint = ckpt if ckpt.exists() else None
        except AttributeError:  # pragma: no cover - an exception type without __dict__
            pass
        raise
    ckpt.remove()
    return RunOutcome(target, not failures, tuple(failures), dict(rf.meta.get("summary", {})))


def run_study(study, out: str | Path | None = None) -> Path:
    """Run a study and return its results folder (see :func:`execute`)."""
    return execute(study, out).path
