"""Checkpoints of many-case studies, so that an interrupted run resumes where it stopped.

While a study runs, every finished chunk of cases is written atomically (a temporary
file renamed into place) into a checkpoint folder next to the results target::

    results/.<name>.partial/
        study.json                 the fingerprint: the resolved study (without 'out' and
                                   'execution', which do not change any result) and the
                                   ccl_opt / casadi versions
        <stage>-<first>-<last>.pkl one per finished chunk: {task index: result}

``ccl-opt run STUDY --resume`` loads the chunk files whose stage matches, runs only the
missing cases (rechunked: the number of workers may differ from the first run) and
gives the same results as an uninterrupted run, since every case is a deterministic
function of its argument (:mod:`ccl_opt.study.execution.parallel`). A resume whose study
differs from the checkpoint's is refused with the first changed field
(:class:`CheckpointMismatch`, exit 2). The folder is deleted when the study's results
folder is in place; it is kept when the run is interrupted or fails.

The hook that the case runners use is deliberately plain, so that a layer that must not
import the study layer (robust sizing's Monte Carlos in :mod:`ccl_opt.sizing`) can take
one: :meth:`Checkpoint.stage` returns a :class:`Stage`, whose ``done`` is a dict
``{index: result}`` of the cases already finished and whose ``save(pairs)`` records a
finished chunk (an iterable of ``(index, result)``). A function of the sizing layer can
accept ``done: Mapping[int, Any] = {}`` and ``on_chunk: Callable[[list], None] | None``
and the study layer passes ``stage.done`` and ``stage.save``.
"""

from __future__ import annotations

import json
import os
import pickle
import re
import shutil
import tempfile
from pathlib import Path
from typing import Any, Iterable, Mapping

from ccl_opt.study.schema.loader import StudyError

FINGERPRINT_FILE = "study.json"
#: fields of the resolved study that do not change any result
_IGNORED = ("out", "execution")
_CHUNK = re.compile(r"^(?P<stage>[A-Za-z0-9_]+)-(?P<a>\d+)-(?P<b>\d+)\.pkl$")


class CheckpointMismatch(StudyError):
    """--resume with a study (or ccl_opt/casadi version) other than the checkpoint's."""


def partial_folder(target: Path) -> Path:
    """The checkpoint folder of a results target: ``<parent>/.<name>.partial``."""
    target = Path(target)
    return target.parent / f".{target.name}.partial"


def fingerprint(resolved: Mapping[str, Any]) -> dict:
    """What must be equal for checkpointed results to be reused."""
    from ccl_opt.executor import expected_versions as _expected_versions

    study = {k: v for k, v in dict(resolved).items() if k not in _IGNORED}
    return {"study": json.loads(json.dumps(study, default=str)), "versions": _expected_versions()}


def first_difference(old: Any, new: Any, path: str = "") -> str | None:
    """Dotted path of the first field that differs between two JSON-like values."""
    if isinstance(old, dict) and isinstance(new, dict):
        for k in list(old) + [k for k in new if k not in old]:
            if k not in old or k not in new:
                return f"{path}{k}"
            d = first_difference(old[k], new[k], f"{path}{k}.")
            if d is not None:
                return d
        return None
    if isinstance(old, list) and isinstance(new, list):
        if len(old) != len(new):
            return path.rstrip(".") or "(study)"
        for i, (a, b) in enumerate(zip(old, new)):
            d = first_difference(a, b, f"{path}{i}.")
            if d is not None:
                return d
        return None
    return None if old == new else (path.rstrip(".") or "(study)")


def _write_atomic(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


class Stage:
    """The checkpointed cases of one call of ``run_tasks`` (see the module docstring)."""

    def __init__(self, ckpt: "Checkpoint", name: str, done: dict[int, Any]):
        self._ckpt = ckpt
        self.name = name
        #: {task index: result} of the cases finished by an earlier run
        self.done = done

    def save(self, pairs: Iterable[tuple[int, Any]]) -> None:
        """Record a finished chunk atomically."""
        pairs = sorted(pairs, key=lambda p: p[0])
        if not pairs:
            return
        folder = self._ckpt.ensure()
        data = pickle.dumps(dict(pairs), protocol=pickle.HIGHEST_PROTOCOL)
        _write_atomic(folder / f"{self.name}-{pairs[0][0]}-{pairs[-1][0]}.pkl", data)
        self._ckpt.saved += len(pairs)


class Checkpoint:
    """The checkpoint folder of one run (created at the first finished chunk).

    Args:
        target: the results folder the study writes.
        resolved: the resolved study (:func:`ccl_opt.study.schema.loader.resolved_dict`).
        resume: reuse the chunks of an earlier run of the same study; else an earlier
            checkpoint is discarded.
    """

    def __init__(self, target: Path, resolved: Mapping[str, Any], resume: bool = False):
        self.folder = partial_folder(target)
        self.fp = fingerprint(resolved)
        self.resume = resume
        #: cases loaded from an earlier run, and cases saved by this run
        self.loaded = 0
        self.saved = 0
        self._created = False
        if self.folder.exists():
            if resume:
                self._check()
            else:
                shutil.rmtree(self.folder, ignore_errors=True)

    def _check(self) -> None:
        try:
            old = json.loads((self.folder / FINGERPRINT_FILE).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            raise CheckpointMismatch(f"--resume: checkpoint '{self.folder}' has no readable {FINGERPRINT_FILE}; "
                                     "remove the folder or run without --resume") from None
        if old.get("versions") != self.fp["versions"]:
            raise CheckpointMismatch(f"--resume: checkpoint '{self.folder}' was computed with {old.get('versions')}, "
                                     f"this process runs {self.fp['versions']}; expected the same versions "
                                     "(run without --resume to start afresh)")
        diff = first_difference(old.get("study"), self.fp["study"])
        if diff is not None:
            raise CheckpointMismatch(f"--resume: field '{diff}' of the study differs from the checkpoint in "
                                     f"'{self.folder}'; expected the study that was interrupted (run without "
                                     "--resume to start afresh)", diff)
        self._created = True

    def ensure(self) -> Path:
        """Create the folder and its fingerprint (once)."""
        if not self._created:
            self.folder.mkdir(parents=True, exist_ok=True)
            _write_atomic(self.folder / FINGERPRINT_FILE, (json.dumps(self.fp, indent=2) + "\n").encode())
            self._created = True
        return self.folder

    def stage(self, name: str = "cases") -> Stage:
        """The hook of one ``run_tasks`` call; ``name`` tells the calls of a study apart."""
        if not re.fullmatch(r"[A-Za-z0-9_]+", name):
            raise ValueError(f"checkpoint stage name {name!r}: expected letters, digits and '_'")
        done: dict[int, Any] = {}
        if self.resume and self.folder.is_dir():
            for f in sorted(self.folder.iterdir()):
                m = _CHUNK.match(f.name)
                if m is None or m["stage"] != name:
                    continue
                try:
                    done.update(pickle.loads(f.read_bytes()))
                except (OSError, pickle.UnpicklingError, EOFError, ValueError):
                    continue  # a damaged chunk is simply computed again
        self.loaded += len(done)
        return Stage(self, name, done)

    def exists(self) -> bool:
        return self.folder.is_dir()

    def remove(self) -> None:
        shutil.rmtree(self.folder, ignore_errors=True)
