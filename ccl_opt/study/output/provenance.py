"""Provenance of a result: the git revision it was computed from (and whether the tree
was dirty), the versions of everything it depends on, the command that ran it (as a user
would type it: no absolute path of the machine), the machine and its load. Written into
every results folder's meta.json and every benchmark's JSON.
"""

from __future__ import annotations

import importlib.metadata
import os
import platform
import re
import subprocess
import sys
from functools import lru_cache
from pathlib import Path
from typing import Any

import pandas as pd


def git_revision(where: Path | None = None) -> tuple[str | None, bool | None]:
    """(commit hash, dirty) of the git checkout holding ``where`` (default: this package),
    or (None, None) when there is none. Dirty means that code differs from the commit: a
    file inside ``where`` (the package) or under ``benchmarks/``, or ``pyproject.toml``, is
    modified or untracked. Results and documents being rewritten (a run of several
    studies one after another) do not make the code dirty."""
    where = Path(where) if where is not None else Path(__file__).resolve().parents[2]  # ccl_opt/
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=where, capture_output=True, text=True, timeout=10
        )
        if rev.returncode != 0:
            return None, None
        prefix = subprocess.run(
            ["git", "rev-parse", "--show-prefix"], cwd=where, capture_output=True, text=True, timeout=10
        ).stdout.strip()
        st = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=all"],
            cwd=where, capture_output=True, text=True, timeout=10,
        )
        if st.returncode != 0:
            return rev.stdout.strip() or None, None
        code = (prefix, "benchmarks/", "pyproject.toml")
        dirty = any(line[3:].strip('"').startswith(code) for line in st.stdout.splitlines() if line.strip())
        return rev.stdout.strip() or None, dirty
    except (OSError, subprocess.SubprocessError):
        return None, None


_IPOPT_PROBE = r"""
import casadi as ca
x = ca.SX.sym("x")
s = ca.nlpsol("s", "ipopt", {"x": x, "f": (x - 1) ** 2}, {"ipopt": {"print_level": 5, "max_iter": 1}, "print_time": False})
s(x0=0)
"""


@lru_cache(maxsize=1)
def ipopt_version() -> dict[str, str | None]:
    """IPOPT's version and how it was obtained.

    CasADi has no call that returns the version of the IPOPT it bundles. The bundled
    IPOPT prints it in its banner ("This is Ipopt version 3.14.19, running with linear
    solver MUMPS 5.x"), which casadi lets through unless the option ``sb`` is set: a
    one-variable NLP is solved in a subprocess and the banner read from its stdout.
    Where that fails, the version is read from the file name of the IPOPT library in
    casadi's folder (``libipopt.so.3.14.19``).
    """
    import casadi

    try:
        out = subprocess.run([sys.executable, "-c", _IPOPT_PROBE], capture_output=True, text=True, timeout=60).stdout
        m = re.search(r"Ipopt version ([0-9][0-9.]*[0-9])(?:, running with linear solver (\S+ [0-9.]*[0-9]))?", out)
        if m:
            return {"version": m.group(1), "linear_solver": m.group(2),
                    "source": "banner of casadi's bundled IPOPT (a one-variable NLP solved in a subprocess)"}
    except (OSError, subprocess.SubprocessError):
        pass
    folder = Path(casadi.__file__).resolve().parent
    vs = sorted(re.findall(r"libipopt\.(?:so|dylib)\.(\d+\.\d+\.\d+)", " ".join(p.name for p in folder.iterdir())))
    if vs:
        return {"version": vs[-1], "linear_solver": None, "source": "file name of the IPOPT library in casadi's folder"}
    return {"version": None, "linear_solver": None, "source": "not found (no banner, no versioned library file)"}


def versions() -> dict[str, Any]:
    """Versions of the software a result depends on (IPOPT: see :func:`ipopt_version`)."""
    import casadi
    import numpy

    try:
        from ccl_opt._version import __version__ as ccl_version
    except ImportError:  # pragma: no cover - partial package
        ccl_version = None
    out: dict[str, Any] = {
        "ccl_opt": ccl_version,
        "casadi": getattr(casadi, "__version__", None),
        "ipopt": ipopt_version()["version"],
        "numpy": numpy.__version__,
        "pandas": pd.__version__,
        "python": platform.python_version(),
    }
    for mod in ("scipy", "pydantic", "pint", "matplotlib", "dask", "distributed"):
        try:
            out[mod] = importlib.metadata.version(mod)
        except importlib.metadata.PackageNotFoundError:
            out[mod] = None
    out["ipopt_version_source"] = ipopt_version()["source"]
    out["ipopt_linear_solver"] = ipopt_version()["linear_solver"]
    return out


def json_default(o: Any):
    """``json.dumps(default=...)`` for numpy scalars, arrays and bools, tuples and paths."""
    try:
        import numpy as np

        if isinstance(o, np.bool_):
            return bool(o)
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
    except ImportError:  # pragma: no cover
        pass
    if isinstance(o, Path):
        return str(o)
    if isinstance(o, tuple):
        return list(o)
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


def display_path(path: str | Path) -> str:
    """A path as a user would type it here: as given when relative, relative to the
    working directory when it lies inside it, else ``.../<its name>`` (an absolute path
    outside names the machine, not the study)."""
    s = str(path)
    if not os.path.isabs(s):
        return s
    cwd = os.path.abspath(os.getcwd())
    full = os.path.abspath(s)
    try:
        inside = os.path.commonpath([cwd, full]) == cwd
    except ValueError:  # pragma: no cover - another drive
        inside = False
    if inside:
        return os.path.relpath(full, cwd)
    return f".../{Path(full).name}"


def typed_command(argv: list[str] | None = None) -> list[str]:
    """The command line ``argv`` (default ``sys.argv``) as a user would type it: the
    program as its name (``ccl-opt``, ``python -m ccl_opt.paper.table3_gap``,
    ``python script.py``), every absolute path as :func:`display_path` gives it."""
    argv = list(sys.argv if argv is None else argv)
    if not argv:
        return []
    prog, args = str(argv[0]), argv[1:]
    p = Path(prog)
    pkg = Path(__file__).resolve().parents[3]  # the folder that holds ccl_opt/
    if p.name == "ccl-opt" or (p.name == "__main__.py" and p.parent.name == "ccl_opt"):
        words = ["ccl-opt"]
    elif p.name == "__main__.py":
        words = ["python", "-m", p.parent.name]
    elif p.suffix == ".py" and os.path.isabs(prog) and Path(prog).resolve().is_relative_to(pkg / "ccl_opt"):
        words = ["python", "-m", ".".join(Path(prog).resolve().relative_to(pkg).with_suffix("").parts)]
    elif p.suffix == ".py" or prog in ("-", "-c"):
        words = ["python", display_path(prog)]
    else:
        words = [p.name]

    def word(a) -> str:
        a = str(a)
        if a.startswith("--") and "=" in a:
            k, v = a.split("=", 1)
            return f"{k}={display_path(v)}"
        return display_path(a)

    return words + [word(a) for a in args]


def loadavg() -> tuple[float, float, float] | None:
    """The 1, 5 and 15 minute load averages (None where the OS has none)."""
    try:
        return os.getloadavg()
    except OSError:  # pragma: no cover
        return None


def environment(*extra: str) -> dict[str, Any]:
    """Machine, revision and versions for a benchmark's JSON: :func:`versions` plus the
    git revision and dirty flag, CPU count, platform, processor, the load average now,
    and the versions of the ``extra`` distributions (e.g. ``"mujoco"``)."""
    rev, dirty = git_revision()
    out: dict[str, Any] = {"git_revision": rev, "git_dirty": dirty, "cpu_count": os.cpu_count(),
                           "platform": platform.platform(), "processor": platform.processor(), **versions()}
    for name in extra:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    out["loadavg_start"] = loadavg()
    return out
