"""Checkpoints of many-case studies, so that an interrupted run resumes where it stopped.

While a study runs, every finished chunk of cases is written atomically (a temporary
file renamed into place) into a checkpoint folder next to the results target::

    results/.<name>.partial/
        study.json                  the fingerprint: the resolved study (without 'out' and
                                    'execution', which do not change any result), the
                                    design folders it reads, and the code revision (a
                                    sha256 of the ccl_opt package's .py files and the
                                    versions of ccl_opt, casadi, numpy, scipy, pandas,
                                    Python), each with its sha256
        <stage>-<first>-<last>.json one per finished chunk: its cases' results as plain
                                    data (:mod:`ccl_opt.study.execution.codec`), the
                                    sha256 of the fingerprint that wrote them and a
                                    sha256 of the chunk's content

Checkpoints are data only: reading one never runs code (no pickle), and every float
comes back bit for bit. ``ccl-opt run STUDY --resume`` loads the chunks whose stage
matches, runs only the missing cases (rechunked: the number of workers may differ from
the first run) and gives the same results as an uninterrupted run, since every case is
a deterministic function of its argument (:mod:`ccl_opt.study.execution.parallel`).

What is refused and what is computed again, each with one line on stderr saying why:

* a resume whose study differs from the checkpoint's is refused with the first changed
  field (:class:`CheckpointMismatch`, exit 2);
* a checkpoint written by another code revision, or before a design folder it reads
  changed, or whose study.json is unreadable: every case is computed again;
* a chunk that is not the form written here (truncated, not JSON, not a mapping, an
  unknown tag), that belongs to another study, revision or stage, or whose content does
  not match its sha256: its cases are computed again.

The hashes detect damage, a chunk copied from another study and an edit that did not
recompute them; they are no signature (whoever may write the results folder may write
its CSV files too). The folder is deleted when the study's results folder is in place;
it is kept when the run is interrupted or fails.

The hook that the case runners use is deliberately plain, so that a layer that must not
import the study layer (robust sizing's Monte Carlos in :mod:`ccl_opt.sizing`) can take
one: :meth:`Checkpoint.stage` returns a :class:`Stage`, whose ``done`` is a dict
``{index: result}`` of the cases already finished and whose ``save(pairs)`` records a
finished chunk (an iterable of ``(index, result)``). A function of the sizing layer can
accept ``done: Mapping[int, Any] = {}`` and ``on_chunk: Callable[[list], None] | None``
and the study layer passes ``stage.done`` and ``stage.save``.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import re
import shutil
import tempfile
from functools import lru_cache
from pathlib import Path
from typing import Any, Iterable, Mapping

from ccl_opt.study.execution.codec import DataFormError, decode, encode
from ccl_opt.study.execution.progress import log
from ccl_opt.study.schema.loader import StudyError

FINGERPRINT_FILE = "study.json"
#: what study.json and every chunk say they are
FORMAT = "ccl_opt checkpoint"
FORMAT_VERSION = 1
#: fields of the resolved study that do not change any result
_IGNORED = ("out", "execution")
_CHUNK = re.compile(r"^(?P<stage>[A-Za-z0-9_]+)-(?P<a>\d+)-(?P<b>\d+)\.json$")
#: a chunk larger than this is not read (no chunk of a study comes near it)
MAX_CHUNK_BYTES = 1 << 30


class CheckpointMismatch(StudyError):
    """--resume with a study other than the checkpoint's."""


class _BadChunk(ValueError):
    """A chunk file that is not used (the message says why)."""


def partial_folder(target: Path) -> Path:
    """The checkpoint folder of a results target: ``<parent>/.<name>.partial``."""
    target = Path(target)
    return target.parent / f".{target.name}.partial"


def sha256_of(obj: Any) -> str:
    """sha256 of a JSON value written canonically (sorted keys, no spaces, ASCII)."""
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    return hashlib.sha256(text.encode("ascii")).hexdigest()


@lru_cache(maxsize=1)
def code_revision() -> dict:
    """What a case's result depends on besides the study: a sha256 of the ccl_opt
    package's .py files (their paths and contents) and the versions of ccl_opt, casadi,
    numpy, scipy, pandas and Python."""
    import importlib.metadata

    import casadi
    import numpy
    import pandas

    from ccl_opt._version import __version__

    root = Path(__file__).resolve().parents[2]  # the ccl_opt package
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        data = f.read_bytes()
        h.update(f"{f.relative_to(root).as_posix()}\0{len(data)}\0".encode())
        h.update(data)
    try:
        scipy_v = importlib.metadata.version("scipy")
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - scipy is a dependency
        scipy_v = None
    return {"ccl_opt_sources_sha256": h.hexdigest(), "ccl_opt": __version__, "casadi": casadi.__version__,
            "numpy": numpy.__version__, "scipy": scipy_v, "pandas": pandas.__version__,
            "python": platform.python_version()}


def _design_inputs(resolved: Any) -> dict:
    """sha256 of the files each ``design:`` folder of the study supplies (a chained Monte
    Carlo reads its array there): a changed design is another computation."""
    out: dict = {}

    def walk(d):
        if isinstance(d, dict):
            if isinstance(d.get("design"), str):
                folder = Path(d["design"])
                for name in ("array.resolved.yaml", "meta.json"):
                    try:
                        out[f"{d['design']}/{name}"] = hashlib.sha256((folder / name).read_bytes()).hexdigest()
                    except OSError:
                        out[f"{d['design']}/{name}"] = None
            for v in d.values():
                walk(v)
        elif isinstance(d, list):
            for v in d:
                walk(v)

    walk(resolved)
    return out


def fingerprint(resolved: Mapping[str, Any]) -> dict:
    """What must be equal for checkpointed results to be reused, with the sha256 of its
    parts and of the whole (``sha256``, the link every chunk carries)."""
    study = json.loads(json.dumps({k: v for k, v in dict(resolved).items() if k not in _IGNORED}, default=str))
    fp = {"format": FORMAT, "format_version": FORMAT_VERSION, "study": study, "inputs": _design_inputs(study),
          "code": code_revision()}
    fp["study_sha256"] = sha256_of(study)
    fp["code_sha256"] = sha256_of(fp["code"])
    fp["sha256"] = sha256_of([fp["study_sha256"], sha256_of(fp["inputs"]), fp["code_sha256"]])
    return fp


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
        """Record a finished chunk atomically (a result with no data form is not saved:
        one line says so, and a resume computes that chunk again)."""
        pairs = sorted(((int(i), r) for i, r in pairs), key=lambda p: p[0])
        if not pairs:
            return
        a, b = pairs[0][0], pairs[-1][0]
        try:
            results = [[i, encode(r)] for i, r in pairs]
        except TypeError as exc:
            self._ckpt.note(f"{self.name}-{a}-{b}", f"not saved ({exc}); a resume computes these cases again")
            return
        fp = self._ckpt.fp["sha256"]
        doc = {"format": FORMAT, "format_version": FORMAT_VERSION, "fingerprint_sha256": fp, "stage": self.name,
               "first": a, "last": b, "payload_sha256": sha256_of([fp, self.name, a, b, results]), "results": results}
        folder = self._ckpt.ensure()
        data = json.dumps(doc, separators=(",", ":"), ensure_ascii=True, allow_nan=False).encode("ascii")
        _write_atomic(folder / f"{self.name}-{a}-{b}.json", data)
        self._ckpt.saved += len(pairs)


def _no_constant(name: str):
    raise ValueError(f"{name} is not JSON")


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
        #: (file, why) of every part of an earlier checkpoint that was not used
        self.ignored: list[tuple[str, str]] = []
        self._created = False
        if self.folder.exists():
            if resume:
                self._check()
            else:
                shutil.rmtree(self.folder, ignore_errors=True)

    def note(self, what: str, why: str) -> None:
        """Keep and tell (one line) that a part of the checkpoint is not used, and why."""
        self.ignored.append((what, why))
        log(f"checkpoint '{self.folder}': {what} {why}")

    def _discard(self, why: str) -> None:
        self.note(FINGERPRINT_FILE, f"{why}: the checkpoint is discarded and every case computed again")
        shutil.rmtree(self.folder, ignore_errors=True)

    def _check(self) -> None:
        try:
            old = json.loads((self.folder / FINGERPRINT_FILE).read_text(encoding="utf-8"), parse_constant=_no_constant)
        except (OSError, ValueError, RecursionError) as exc:
            return self._discard(f"is unreadable ({type(exc).__name__})")
        if not isinstance(old, dict) or old.get("format") != FORMAT or old.get("format_version") != FORMAT_VERSION:
            return self._discard("is not a checkpoint of this format (an earlier ccl_opt wrote it, or it was edited)")
        try:
            intact = (sha256_of(old["study"]) == old["study_sha256"] and sha256_of(old["code"]) == old["code_sha256"]
                      and sha256_of([old["study_sha256"], sha256_of(old["inputs"]), old["code_sha256"]]) == old["sha256"]
                      and isinstance(old["inputs"], dict) and isinstance(old["code"], dict))
        except (KeyError, TypeError, ValueError):
            intact = False
        if not intact:
            return self._discard("does not match its sha256 (edited or damaged)")
        diff = first_difference(old["study"], self.fp["study"])
        if diff is not None:
            raise CheckpointMismatch(f"--resume: field '{diff}' of the study differs from the checkpoint in "
                                     f"'{self.folder}'; expected the study that was interrupted (run without "
                                     "--resume to start afresh)", diff)
        if old["inputs"] != self.fp["inputs"]:
            changed = next(k for k in sorted(set(old["inputs"]) | set(self.fp["inputs"]))
                           if old["inputs"].get(k) != self.fp["inputs"].get(k))
            return self._discard(f"was written before '{changed}' changed")
        if old["code"] != self.fp["code"]:
            def short(k, v):
                return f"{v[:12]}..." if k.endswith("sha256") and isinstance(v, str) else v

            what = [f"{k} {short(k, old['code'].get(k))} -> {short(k, v)}" for k, v in self.fp["code"].items()
                    if old["code"].get(k) != v]
            return self._discard("was written by another code revision (" + "; ".join(what) + ")")
        self._created = True

    def ensure(self) -> Path:
        """Create the folder and its fingerprint (once)."""
        if not self._created:
            self.folder.mkdir(parents=True, exist_ok=True)
            _write_atomic(self.folder / FINGERPRINT_FILE, (json.dumps(self.fp, indent=2) + "\n").encode())
            self._created = True
        return self.folder

    def _read_chunk(self, f: Path, stage: str, a: int, b: int) -> dict[int, Any]:
        """The {index: result} of one chunk file; raises _BadChunk saying why it is not used."""
        try:
            if f.stat().st_size > MAX_CHUNK_BYTES:
                raise _BadChunk(f"is larger than {MAX_CHUNK_BYTES} bytes")
            text = f.read_bytes().decode("utf-8")
        except OSError as exc:
            raise _BadChunk(f"is unreadable ({exc.strerror or type(exc).__name__})") from None
        except UnicodeDecodeError:
            raise _BadChunk("is not text (not a chunk of this format: an earlier ccl_opt, or damaged)") from None
        try:
            doc = json.loads(text, parse_constant=_no_constant)
        except (ValueError, RecursionError):
            raise _BadChunk("is not valid JSON (truncated or damaged)") from None
        if not isinstance(doc, dict):
            raise _BadChunk(f"holds a {type(doc).__name__}, not a chunk")
        if doc.get("format") != FORMAT or doc.get("format_version") != FORMAT_VERSION:
            raise _BadChunk("is not a chunk of this format")
        if doc.get("fingerprint_sha256") != self.fp["sha256"]:
            raise _BadChunk("was written by another study or code revision (its fingerprint sha256 differs)")
        if doc.get("stage") != stage or doc.get("first") != a or doc.get("last") != b:
            raise _BadChunk("names another stage or range than its file name")
        results = doc.get("results")
        try:
            ok = doc.get("payload_sha256") == sha256_of([self.fp["sha256"], stage, a, b, results])
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise _BadChunk("does not match its sha256 (edited or damaged)")
        if not isinstance(results, list):
            raise _BadChunk("has no list of results")
        out: dict[int, Any] = {}
        for item in results:
            if not (isinstance(item, list) and len(item) == 2 and type(item[0]) is int and a <= item[0] <= b
                    and item[0] not in out):
                raise _BadChunk(f"holds an item that is not an (index {a}..{b}, result) pair")
            try:
                out[item[0]] = decode(item[1])
            except DataFormError as exc:
                raise _BadChunk(f"case {item[0]}: {exc}") from None
        return out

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
                    done.update(self._read_chunk(f, name, int(m["a"]), int(m["b"])))
                except _BadChunk as exc:
                    self.note(f.name, f"is not used: it {exc}; its cases are computed again")
        self.loaded += len(done)
        return Stage(self, name, done)

    def exists(self) -> bool:
        return self.folder.is_dir()

    def remove(self) -> None:
        shutil.rmtree(self.folder, ignore_errors=True)
