"""Compile hot CasADi Functions to C, cached on disk, with a fallback to CasADi's VM.

``compiled(f)`` generates C for ``f`` (``casadi.Function.generate``), compiles it with the
system C compiler into a shared library whose file name is the hash of the generated
source, and loads it with ``casadi.external``. The library is reused by later calls and
later processes. Where no compiler is present, or ``CCL_OPT_NO_COMPILE=1`` is set, or the
build fails, the original Function is returned and runs on CasADi's virtual machine.

Several Functions can share one library (``compiled_bundle``: the Functions they call are
generated and compiled once). A library can be found by a structure key (``Build``,
``compiled_build``, ``compiled_by_key``) without building its symbolic Functions, and
several can be compiled with their gcc processes side by side (``prebuild``).

Cache folder: ``$CCL_OPT_CACHE`` or ``~/.cache/ccl_opt``; compiler flags: :data:`CFLAGS`.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
import time
import warnings
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

_LOCK = threading.Lock()
_MEMO: dict[str, ca.Function] = {}
#: Optimization flags. No -ffast-math, and no contraction of a multiply and an add into an
#: FMA (-ffp-contract=off, which -march=native would otherwise allow): the same IEEE
#: operations as -O2 for the baseline x86-64, so the same values to the last bit, 15-20 %
#: faster (n = 6 rk6 chunk: 2.18 -> 1.77 us per step). -march=native makes a library
#: specific to this machine's instruction set: its key carries :func:`machine_tag`.
#: ``$CCL_OPT_CFLAGS`` replaces them (e.g. "-O3 -ffp-contract=off" for code that runs on
#: any x86-64, or under valgrind, which does not know every AVX-512 instruction).
CFLAGS = tuple(os.environ.get("CCL_OPT_CFLAGS", "-O3 -march=native -ffp-contract=off").split())


@lru_cache(maxsize=None)
def machine_tag() -> str:
    """The instruction-set extensions of this CPU (a hash of /proc/cpuinfo's ``flags``):
    part of every library key, so that a cache shared by machines of other CPUs (a cluster's
    home folder) never hands one of them code for instructions it lacks."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            flags = next((ln.split(":", 1)[1] for ln in f if ln.startswith(("flags", "Features"))), "")
    except OSError:
        import platform

        flags = platform.machine() + platform.processor()
    return hashlib.sha256(" ".join(sorted(flags.split())).encode()).hexdigest()[:12]


def _flags_key(cflags: tuple) -> str:
    return " ".join(cflags) + (" @" + machine_tag() if "-march=native" in cflags else "")


def cache_dir() -> Path:
    d = Path(os.environ.get("CCL_OPT_CACHE", Path.home() / ".cache" / "ccl_opt"))
    d.mkdir(parents=True, exist_ok=True)
    return d


def compiler() -> str | None:
    """The C compiler used, or None (then Functions run on CasADi's VM)."""
    if os.environ.get("CCL_OPT_NO_COMPILE", "") not in ("", "0"):
        return None
    for cc in (os.environ.get("CC"), "gcc", "cc", "clang"):
        if cc and shutil.which(cc):
            return cc
    return None


def _partial_jacobian(f: ca.Function, wrt: tuple[int, ...]) -> ca.Function:
    """``jac_<name>`` with CasADi's Jacobian signature whose blocks are computed only for
    the inputs in ``wrt``; the other blocks are structurally zero. For Functions whose
    remaining inputs are fixed parameters (never differentiated), this saves one AD
    direction per parameter entry."""
    ins = [ca.MX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
    outs = f.call(ins)
    nom = [ca.MX.sym("out_" + f.name_out(i), ca.Sparsity(*f.size_out(i))) for i in range(f.n_out())]
    blocks, names = [], []
    for o in range(f.n_out()):
        for i in range(f.n_in()):
            names.append(f"jac_{f.name_out(o)}_{f.name_in(i)}")
            if i in wrt:
                blocks.append(ca.jacobian(outs[o], ins[i]))
            else:
                blocks.append(ca.MX(ca.Sparsity(f.numel_out(o), f.numel_in(i))))
    return ca.Function("jac_" + f.name(), ins + nom, blocks,
                       [f.name_in(i) for i in range(f.n_in())] + ["out_" + f.name_out(i) for i in range(f.n_out())], names)


def source_fingerprint(*paths: str | Path) -> str:
    """Hash of source files (the code that writes a Function's expressions), CasADi's
    version and the compiler flags: part of a structure key for :func:`load_alias`."""
    h = hashlib.sha256()
    for p in paths:
        h.update(Path(p).read_bytes())
    h.update(ca.__version__.encode() + _flags_key(CFLAGS).encode())
    return h.hexdigest()[:20]


#: A build folder in the cache older than this (s) belongs to a build that was killed
#: (SIGKILL, or SIGTERM of a plain script: no finally runs): removed by the next build.
STALE_BUILD_S = 3600.0


def _prune_stale_builds() -> None:
    now = time.time()
    for d in cache_dir().glob("tmp*"):
        try:
            if d.is_dir() and now - d.stat().st_mtime > STALE_BUILD_S:
                shutil.rmtree(d, ignore_errors=True)
        except OSError:  # another process removed it first
            pass


def _alias_path(name: str, alias: str) -> Path:
    return cache_dir() / f"{name}_alias_{alias}.so"


def load_alias(name: str, alias: str) -> ca.Function | None:
    """The compiled Function ``name`` saved under a structure key by
    ``compiled(..., alias=alias)``, or None. Loading it skips generating the C source (and
    building the symbolic Function and its Jacobian), which for the sizing NLP's trajectory
    of n = 6 costs seconds even when the library is already compiled. The key must cover
    everything the expressions depend on (see :func:`source_fingerprint`)."""
    hit = load_bundle_alias(name, (name,), alias)
    return hit[0] if hit is not None else None


def _gcc(cc: str, cflags: tuple, c_file: Path, out: Path) -> list[str]:
    """The compiler's command line for one library."""
    return [cc, *cflags, "-fPIC", "-shared", str(c_file), "-o", str(out), "-lm"]


def compiled(f: ca.Function, jacobian: bool = False, flags: tuple[str, ...] | None = None,
             jacobian_wrt: tuple[int, ...] | None = None, alias: str | None = None,
             jacobian_fun: ca.Function | None = None) -> ca.Function:
    """C-compiled twin of ``f`` (same name, inputs, outputs), or ``f`` itself as fallback.

    With ``jacobian=True`` the library also holds ``jac_<name>`` (CasADi's
    ``f.jacobian()``), which ``casadi.external`` picks up, so the compiled Function can be
    differentiated once (e.g. inside an NLP with a quasi-Newton Hessian).
    ``jacobian_wrt`` restricts that Jacobian to the listed inputs (see
    :func:`_partial_jacobian`): derivatives with respect to the others then read as zero.
    ``alias``: also save the library under this structure key, for :func:`load_alias`.
    ``jacobian_fun``: a hand-built ``jac_<name>`` in CasADi's Jacobian signature (inputs,
    then the nominal outputs; one block per output and input), compiled in its place.
    """
    extra = []
    if jacobian_fun is not None:
        if jacobian_fun.name() != "jac_" + f.name():
            raise ValueError(f"compiled: jacobian_fun is named {jacobian_fun.name()!r}; expected 'jac_{f.name()}'")
        extra.append(jacobian_fun)
    elif jacobian:
        extra.append(f.jacobian() if jacobian_wrt is None else _partial_jacobian(f, tuple(jacobian_wrt)))
    return _compile_library([f], f.name(), extra, flags, alias)[0]


def compiled_bundle(fs: list[ca.Function], name: str, alias: str | None = None) -> list[ca.Function]:
    """C-compiled twins of several Functions in one library named ``name`` (or the
    Functions themselves as fallback). The Functions they call are generated once: the
    simulator's chunks of K, 16 and 1 steps share one step Function, which is most of
    their C (n = 6, rk6: 1.5-1.9 s of gcc each alone, about the same for all three in one
    library). ``alias``: as for :func:`compiled` (see :func:`load_bundle_alias`)."""
    names = [f.name() for f in fs]
    if len(set(names)) != len(names):
        raise ValueError(f"compiled_bundle: the Functions' names {names} must differ")
    return _compile_library(list(fs), name, [], None, alias)


def _generate(fs: list, name: str, extra: list) -> bytes:
    """The C source of one library holding ``fs`` and ``extra`` (CasADi's code generator)."""
    with tempfile.TemporaryDirectory() as tmp:
        cname = f"{name}.c"
        cg = ca.CodeGenerator(cname, {"with_header": False})
        for f in list(fs) + list(extra):
            cg.add(f)
        cg.generate(tmp + os.sep)
        return (Path(tmp) / cname).read_bytes()


def _source_key(src: bytes, cflags: tuple) -> str:
    return hashlib.sha256(src + _flags_key(cflags).encode() + ca.__version__.encode()).hexdigest()[:20]


def _compile_library(fs: list[ca.Function], name: str, extra: list, flags: tuple[str, ...] | None,
                     alias: str | None) -> list[ca.Function]:
    """Generate one C file for ``fs`` (and ``extra``, loaded by casadi.external through the
    Functions that use them), compile it into the library ``<name>_<source hash>.so`` of the
    cache, load each of ``fs`` from it."""
    cc = compiler()
    if cc is None:
        return list(fs)
    cname = f"{name}.c"
    src = _generate(fs, name, extra)
    cflags = tuple(flags) if flags is not None else CFLAGS
    key = _source_key(src, cflags)
    memo_keys = [key + ":" + f.name() for f in fs]
    with _LOCK:
        if all(k in _MEMO for k in memo_keys):
            return [_MEMO[k] for k in memo_keys]
        lib = cache_dir() / f"{name}_{key}.so"
        if not lib.exists():
            _prune_stale_builds()
            with tempfile.TemporaryDirectory(dir=cache_dir()) as tmp:
                c_file = Path(tmp) / cname
                c_file.write_bytes(src)
                out = Path(tmp) / lib.name
                try:
                    subprocess.run(_gcc(cc, cflags, c_file, out), check=True, capture_output=True, timeout=600)
                except (subprocess.CalledProcessError, subprocess.TimeoutExpired, OSError) as exc:
                    msg = getattr(exc, "stderr", b"") or b""
                    warnings.warn(f"ccl_opt: compiling {name} failed, using CasADi's VM: "
                                  f"{msg.decode(errors='replace')[:500]}", RuntimeWarning, stacklevel=3)
                    return list(fs)
                os.replace(out, lib)  # atomic: concurrent builders never see half a library
        if alias is not None and not _alias_path(name, alias).exists():
            with tempfile.TemporaryDirectory(dir=cache_dir()) as tmp:
                part = Path(tmp) / "alias.so"
                shutil.copyfile(lib, part)
                os.replace(part, _alias_path(name, alias))  # atomic as well
        out_fs = []
        for f, k in zip(fs, memo_keys):
            g = ca.external(f.name(), str(lib))
            _MEMO[k] = g
            out_fs.append(g)
        return out_fs


@lru_cache(maxsize=None)
def _fingerprint(paths: tuple[str, ...]) -> str:
    return source_fingerprint(*paths)


@dataclass(frozen=True)
class Build:
    """A library found by a structure key (:func:`compiled_by_key`): its ``name``, the
    ``names`` of its Functions, ``build()`` (-> those Functions, in that order, built only
    when the key misses), the ``sources`` that write their expressions and ``key`` (every
    argument the expressions depend on)."""

    name: str
    names: tuple
    build: Callable[[], list]
    sources: tuple
    key: str

    @property
    def alias(self) -> str:
        return (_fingerprint(tuple(str(p) for p in self.sources)) + "_"
                + hashlib.sha1((self.key + repr(tuple(self.names))).encode()).hexdigest()[:12])


def compiled_build(b: Build) -> list[ca.Function]:
    """The Functions of ``b``, from the library saved under its key if there is one (no
    symbolic build, no C generated), else built and compiled (:func:`compiled_bundle`)."""
    hit = load_bundle_alias(b.name, tuple(b.names), b.alias)
    if hit is not None:
        return hit
    fs = _checked_build(b, "compiled_by_key")
    return compiled_bundle(fs, b.name, alias=b.alias)


def _checked_build(b: Build, who: str) -> list[ca.Function]:
    fs = list(b.build())
    got = tuple(f.name() for f in fs)
    if got != tuple(b.names):
        show = (lambda v: repr(v[0]) if len(v) == 1 else repr(list(v)))
        raise ValueError(f"{who}: build() returned {show(got)}; expected {show(tuple(b.names))}")
    return fs


def compiled_by_key(name: str, build: Callable[[], ca.Function], sources: tuple, key: str) -> ca.Function:
    """``compiled(build())``, looked up first under a structure key (the source files that
    write the Function's expressions, CasADi's version, the flags, and ``key``: every
    argument the expressions depend on), so that a new process loads the library without
    building the symbolic Function or generating its C source (the simulator's Functions:
    about 0.2 s per worker process of a Monte Carlo, once per Function name and key).
    The Function ``build()`` returns must be named ``name``."""
    return compiled_build(Build(name, (name,), lambda: [build()], tuple(sources), key))[0]


def compiled_bundle_by_key(name: str, names: tuple[str, ...], build: Callable[[], list], sources: tuple,
                           key: str) -> list[ca.Function]:
    """:func:`compiled_by_key` for a bundle (:func:`compiled_bundle`): ``build()`` returns
    the Functions named ``names``, in that order; on a key hit none of them is built."""
    return compiled_build(Build(name, tuple(names), build, tuple(sources), key))


def _reap(jobs: list) -> None:
    """Stop the gcc runs nobody waited for (the process ends, or an error left them): no
    compiler process outlives its caller, no build folder is left."""
    for proc, tmp, *_ in jobs:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        tmp.cleanup()
    jobs.clear()


class Prebuilt:
    """The gcc runs started by :func:`prebuild`; :meth:`wait` finishes them (idempotent).
    Runs not waited for are stopped when the Prebuilt is collected or the process exits."""

    def __init__(self, jobs: list):
        self._jobs = jobs
        if jobs:
            weakref.finalize(self, _reap, jobs)

    def wait(self) -> None:
        jobs = list(self._jobs)
        self._jobs.clear()  # the same list the finalizer holds
        for proc, tmp, out, lib, alias_lib in jobs:
            try:
                proc.wait()
                if proc.returncode == 0 and out.exists():
                    os.replace(out, lib)  # atomic, as in compiled()
                    if not alias_lib.exists():
                        part = Path(tmp.name) / "alias.so"
                        shutil.copyfile(lib, part)
                        os.replace(part, alias_lib)
                # a failed build is left to compiled(), which warns and falls back
            finally:
                tmp.cleanup()


def prebuild(builds: list[Build], wait: bool = True) -> Prebuilt:
    """Compile the libraries of ``builds`` that are not in the cache yet, their gcc runs
    side by side (a cold cache's first simulate needs 4-5 libraries: 2.7 s one after
    the other at n = 6). The symbolic builds and the C generation run here, in the
    calling thread (CasADi), one after the other; only the gcc processes run at once.
    Afterwards :func:`compiled_build` of each finds it under its key. ``wait=False``
    returns while gcc runs (the caller can compile something else meanwhile; call
    ``wait()`` before using them). Without a compiler: nothing."""
    cc = compiler()
    jobs = []
    if cc is None:
        return Prebuilt(jobs)
    for b in builds:
        alias_lib = _alias_path(b.name, b.alias)
        if alias_lib.exists():
            continue
        fs = _checked_build(b, "prebuild")
        src = _generate(fs, b.name, [])
        lib = cache_dir() / f"{b.name}_{_source_key(src, CFLAGS)}.so"
        if lib.exists():
            continue  # compiled_build will copy it to its alias
        _prune_stale_builds()
        tmp = tempfile.TemporaryDirectory(dir=cache_dir())
        c_file = Path(tmp.name) / f"{b.name}.c"
        c_file.write_bytes(src)
        out = Path(tmp.name) / lib.name
        try:
            proc = subprocess.Popen(_gcc(cc, CFLAGS, c_file, out), stdout=subprocess.DEVNULL,
                                    stderr=subprocess.DEVNULL)
        except OSError:
            tmp.cleanup()
            continue
        jobs.append((proc, tmp, out, lib, alias_lib))
    pending = Prebuilt(jobs)
    if wait:
        pending.wait()
    return pending


def load_bundle_alias(name: str, names: tuple[str, ...], alias: str) -> list[ca.Function] | None:
    """The Functions ``names`` of the library ``name`` saved under a structure key by
    ``compiled_bundle(..., alias=alias)``, or None (see :func:`load_alias`)."""
    if compiler() is None:
        return None
    lib = _alias_path(name, alias)
    with _LOCK:
        keys = ["alias:" + str(lib) + ":" + fn for fn in names]
        if all(k in _MEMO for k in keys):
            return [_MEMO[k] for k in keys]
        if not lib.exists():
            return None
        gs = [ca.external(fn, str(lib)) for fn in names]
        _MEMO.update(zip(keys, gs))
        return gs


def is_compiled(f: ca.Function) -> bool:
    """True if ``f`` runs from a compiled shared library (not CasADi's VM)."""
    return f.class_name() == "GenericExternal" or "External" in f.class_name()


class FastCall:
    """Call a Function through CasADi's buffer API: inputs and outputs are numpy arrays
    (no DM conversion), for hot loops. Outputs are returned as fresh (copied) arrays of
    shape (cols, rows) -- i.e. the transpose of CasADi's column-major matrices, so
    ``out[k]`` is column k of the CasADi result."""

    def __init__(self, f: ca.Function):
        self.f = f
        self._buf, self._eval = f.buffer()
        self._ins = [np.zeros(f.size_in(i)[::-1]) for i in range(f.n_in())]
        self._outs = [np.zeros(f.size_out(i)[::-1]) for i in range(f.n_out())]
        for i, a in enumerate(self._ins):
            self._buf.set_arg(i, memoryview(a))
        for i, a in enumerate(self._outs):
            self._buf.set_res(i, memoryview(a))

        self._lock = threading.Lock()  # the buffers are shared: one call at a time

    def _set(self, args) -> None:
        for a, v in zip(self._ins, args):
            v = np.asarray(v, dtype=float).T
            if v.shape == a.shape or v.ndim == 0:
                a[...] = v  # the usual case: no reshape
            else:
                a[...] = np.reshape(v, a.shape)

    def __call__(self, *args) -> list[np.ndarray]:
        with self._lock:
            self._set(args)
            self._eval()
            return [o.copy() for o in self._outs]

    def call_into(self, args, sink) -> None:
        """Evaluate on ``args`` and hand the output buffers (shape (cols, rows), no copy)
        to ``sink(outs)``, which must copy what it keeps: the buffers are reused by the next
        call. For hot loops that fill preallocated arrays (no per-call copies)."""
        with self._lock:
            self._set(args)
            self._eval()
            sink(self._outs)
