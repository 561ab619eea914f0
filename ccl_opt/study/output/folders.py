"""Results folders, written atomically.

A study writes everything into a temporary folder next to its target
(``results/.<name>.tmp-XXXX``) and the folder is renamed into place only at the very
end, after ``meta.json`` and ``study.resolved.yaml`` are written. The previous results
are moved aside and deleted only after the new folder is in place, so an exception or
an interrupt part-way through leaves them intact. A folder that belongs to a different
study (its ``meta.json`` names another study) or that is not a results folder at all (it
has files but no ``meta.json``) is never overwritten: :class:`ResultsConflictError`.

Usage::

    with results_folder(Path("results/paper_table3"), "paper_table3", "paper_table3",
                        resolved=study_dict) as rf:
        rf.write_csv("table3.csv", df)
        fig.savefig(rf.path("figure3.png"))
        rf.meta["summary"] = {...}
    # here results/paper_table3 holds the new files

CSV files carry units in their column names (``theta1_deg``, ``dF_ccl1_N``) and are written with
:data:`FLOAT_FORMAT`, enough digits for the 1e-6 deg of the exact maxima.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import shutil
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping

import pandas as pd
import yaml

from ccl_opt.study.output.provenance import git_revision, json_default, typed_command, versions

#: pandas float_format of every CSV: 12 significant digits.
FLOAT_FORMAT = "%.12g"
META_FILE = "meta.json"
RESOLVED_FILE = "study.resolved.yaml"


class ResultsConflictError(ValueError):
    """The target folder exists and is not this study's results folder."""


class ResultsWriteError(ValueError):
    """The results folder cannot be created or written (no such parent, a file in the
    way, no permission, a full disk). One line naming the path and the cause."""


def describe_os_error(exc: OSError, target: Path) -> str:
    """One line for an OSError met while writing the results folder ``target``."""
    import errno

    where = exc.filename if exc.filename else target
    cause = exc.strerror or errno.errorcode.get(exc.errno or 0) or str(exc) or type(exc).__name__
    hint = {errno.ENOSPC: "free some space or choose another --out",
            errno.EDQUOT: "free some space or choose another --out",
            errno.EACCES: "choose a folder you may write (--out)", errno.EPERM: "choose a folder you may write (--out)",
            errno.EROFS: "choose a writable folder (--out)",
            errno.ENOENT: "expected a path whose parent can be created (--out)",
            errno.ENOTDIR: "a file is in the way of the folder path (--out)",
            errno.EEXIST: "a file is in the way of the folder path (--out)"}.get(exc.errno, "choose another --out")
    return f"out = '{target}': cannot write '{where}' ({cause}); {hint}"


def read_meta(folder: Path) -> dict | None:
    """The folder's meta.json as a dict, or None when it has none (or it is unreadable)."""
    f = Path(folder) / META_FILE
    try:
        return json.loads(f.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def check_target(target: Path, study_name: str) -> None:
    """Raise ResultsConflictError unless ``target`` is absent, empty, or this study's folder."""
    target = Path(target)
    if not target.exists():
        return
    if not target.is_dir():
        raise ResultsConflictError(f"out = '{target}': exists and is not a folder; expected a results folder path")
    meta = read_meta(target)
    if meta is None:
        if any(target.iterdir()):
            raise ResultsConflictError(
                f"out = '{target}': folder has files but no readable {META_FILE}; expected an empty folder "
                f"or a results folder of study '{study_name}' (refusing to overwrite it)"
            )
        return
    other = (meta.get("study") or {}).get("name")
    if other != study_name:
        raise ResultsConflictError(
            f"out = '{target}': holds the results of study '{other}'; expected study '{study_name}' "
            "(refusing to overwrite a different study's results; choose another --out or remove the folder)"
        )


class ResultsFolder:
    """The temporary folder a study writes into (see :func:`results_folder`)."""

    def __init__(self, tmp: Path, target: Path):
        self.tmp = tmp
        self.target = target
        #: Extra entries for meta.json (a runner's summary, criteria, notes).
        self.meta: dict[str, Any] = {}
        #: Run options from the caller (scheduler, workers, progress), not part of the study.
        self.options: dict[str, Any] = {}

    def path(self, name: str) -> Path:
        """Path of a file inside the temporary folder (sub-folders are created)."""
        p = self.tmp / name
        if p.resolve().parent != self.tmp.resolve() and self.tmp.resolve() not in p.resolve().parents:
            raise ValueError(f"results file name {name!r} leaves the results folder")
        p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def write_csv(self, name: str, df: pd.DataFrame) -> Path:
        p = self.path(name)
        df.to_csv(p, index=False, float_format=FLOAT_FORMAT)
        return p

    def write_json(self, name: str, obj: Any) -> Path:
        p = self.path(name)
        p.write_text(json.dumps(obj, indent=2, sort_keys=False, default=json_default) + "\n", encoding="utf-8")
        return p

    def write_yaml(self, name: str, obj: Any) -> Path:
        p = self.path(name)
        p.write_text(yaml.safe_dump(obj, sort_keys=False, allow_unicode=True), encoding="utf-8")
        return p

    def write_text(self, name: str, text: str) -> Path:
        p = self.path(name)
        p.write_text(text, encoding="utf-8")
        return p


def write_text_atomic(path: Path, text: str) -> None:
    """Write one text file atomically: a temporary file in the same folder, renamed into
    place, so a reader never sees half a file (used by the benchmark scripts)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
            f.write(text)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


@contextmanager
def results_folder(
    target: str | Path,
    study_name: str,
    study_kind: str,
    resolved: Mapping[str, Any] | None = None,
    finalize: Callable[[Path, dict], Any] | None = None,
    finalize_files: tuple[str, ...] = (),
    command: list[str] | None = None,
) -> Iterator[ResultsFolder]:
    """Write a results folder atomically.

    Args:
        target: the results folder (created with its parents).
        study_name, study_kind: recorded in meta.json; ``study_name`` also decides
            whether an existing folder may be replaced (:func:`check_target`).
        resolved: the study as resolved, written to ``study.resolved.yaml``.
        command: the command line that runs it (default ``sys.argv``), recorded in
            meta.json as a user would type it
            (:func:`ccl_opt.study.output.provenance.typed_command`).

    On normal exit ``meta.json`` (versions, git revision, wall and CPU time, CPU count,
    study name and kind, files, and whatever the caller put in ``rf.meta``) and
    ``study.resolved.yaml`` are written, then ``finalize(tmp, meta)`` (if given: e.g. the
    report, which reads meta.json; ``finalize_files`` names the files it writes, listed in
    meta.json), then the
    folder replaces ``target``. On an exception (or a signal) the temporary folder is
    removed and ``target`` is untouched. An OSError while creating or writing the folder
    becomes :class:`ResultsWriteError` (bad input, exit 2) naming the path and the cause.
    """
    target = Path(target)
    check_target(target, study_name)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-", dir=target.parent))
    except OSError as exc:
        raise ResultsWriteError(describe_os_error(exc, target)) from None
    rf = ResultsFolder(tmp, target)
    t0, c0 = time.perf_counter(), time.process_time()
    started = _utc_now()
    rev, dirty = git_revision()  # the code that runs: the checkout as the run starts
    try:
        yield rf
        wall = time.perf_counter() - t0
        if resolved is not None:
            rf.write_yaml(RESOLVED_FILE, dict(resolved))
        meta = {
            "study": {"name": study_name, "kind": study_kind},
            "versions": versions(),
            "git_revision": rev,
            "git_dirty": dirty,
            "started_utc": started,
            "finished_utc": _utc_now(),
            "wall_time_s": wall,
            "cpu_time_s": time.process_time() - c0,
            "cpu_count": os.cpu_count(),
            "platform": platform.platform(),
            "command": typed_command(command),
        }
        if git_revision() != (rev, dirty):  # the checkout changed while the study ran
            meta["git_changed_during_run"] = True
        meta.update(rf.meta)
        later = [f for f in finalize_files if finalize is not None]
        meta["files"] = sorted([str(p.relative_to(tmp)) for p in tmp.rglob("*") if p.is_file()] + later) + [META_FILE]
        rf.write_json(META_FILE, meta)
        if finalize is not None:
            finalize(tmp, meta)
        _swap_into_place(tmp, target, study_name)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(exc, BrokenPipeError):  # the reader of stdout/stderr left: not the folder's fault
            raise
        raise ResultsWriteError(describe_os_error(exc, target)) from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _swap_into_place(tmp: Path, target: Path, study_name: str) -> None:
    """Rename ``tmp`` to ``target`` with SIGINT/SIGTERM/SIGHUP held back meanwhile (a
    signal then takes effect after the swap, never halfway)."""
    import signal
    import threading

    sigs = {getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n)}
    block = threading.current_thread() is threading.main_thread() and hasattr(signal, "pthread_sigmask")
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, sigs) if block else None
    try:
        _swap(tmp, target, study_name)
    finally:
        if block:
            signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)


def _swap(tmp: Path, target: Path, study_name: str) -> None:
    """Rename ``tmp`` to ``target``; the old ``target`` is moved aside first and deleted
    last, and put back if the rename fails."""
    check_target(target, study_name)  # again: another process may have written meanwhile
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(tmp, 0o777 & ~mask)  # mkdtemp creates 0700; give the folder the usual mode
    old = None
    if target.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
        old.rmdir()
        os.replace(target, old)
    try:
        os.replace(tmp, target)
    except BaseException:
        if old is not None:
            os.replace(old, target)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
