"""ccl_opt: design of the closed cable loops (CCLs) that synchronize a solar array's deployment.

Layers (each imports only the layers above it in this list; ``tests/test_layout.py``
checks it):

* core, in this folder: ``array`` (the description, SI) -> ``model`` (CasADi symbolic
  Functions, Eqs. 1-29) -> ``integrator`` (the project's own fixed-step schemes) and
  ``compile`` -> ``ideal`` (ideal synchronization, Eqs. 30-50) and ``simulation`` (the
  flexible deployment to latch, one at a time or many at once: the engine of every Monte
  Carlo);
* :mod:`ccl_opt.sizing`: the sizing NLP (IPOPT through CasADi) and its verification;
* :mod:`ccl_opt.study`: study files (schema), their execution (runners, local pool and
  Dask) and their output (results folders, plots);
* :mod:`ccl_opt.paper` (the paper's data and its Table 3, Tables 4-5 and sizing
  studies) and :mod:`ccl_opt.peers` (MuJoCo, for validation only), on top.

This module is the public facade: the names below, plus :func:`load_study`,
:func:`execute` and :func:`run_study` for study files. Equation numbers in docstrings
refer to the seed paper (Jo, Kim, Kim, Thak, Han, "The Decision of the Maximum
Synchronous Torque During the Solar Array Deployment Using the Closed Cable Loop";
``docs/domain.md``).
"""

from ccl_opt._version import __version__


def _load() -> None:
    """Import the facade's names (and :mod:`ccl_opt.paper`, which registers the paper's
    study kinds). Done on the first use of a name, not at ``import ccl_opt``: the command
    line (:mod:`ccl_opt.cli`) installs its signal handlers before these imports (about
    1.4 s), so a Ctrl-C or SIGTERM at any moment of a run gets its exit code."""
    from ccl_opt.array import CCL, RHDA, Array, Body, Hinge, paper_array
    from ccl_opt.ideal import eq50_stiffness, ideal_sync_torques, max_sync_torque
    from ccl_opt.model import ParamLayout, build_model
    from ccl_opt.simulation import Deployment, simulate
    from ccl_opt.sizing import Design, paper_design, size_ccl
    from ccl_opt.study import RunOutcome, StudyError, execute, load_study, run_study
    from ccl_opt import paper as _paper  # noqa: F401  (registers the paper's study kinds)

    globals().update({k: v for k, v in locals().items() if k in __all__})


def __getattr__(name: str):
    import importlib
    import importlib.util

    if name in __all__ and name != "__version__":
        _load()
        return globals()[name]
    if not name.startswith("_") and importlib.util.find_spec(f"{__name__}.{name}") is not None:
        return importlib.import_module(f"{__name__}.{name}")  # ``ccl_opt.sizing`` without importing it first
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


__all__ = [
    "__version__",
    "Array", "Body", "Hinge", "CCL", "RHDA", "paper_array",
    "build_model", "ParamLayout",
    "ideal_sync_torques", "max_sync_torque", "eq50_stiffness",
    "simulate", "Deployment",
    "size_ccl", "paper_design", "Design",
    "load_study", "execute", "run_study", "RunOutcome", "StudyError",
]
