"""The study layer: design-study files and their runs.

* :mod:`ccl_opt.study.schema`: the YAML schema (pydantic) of every kind, quantities with
  units (pint), the array forms, the loader and the generated field reference;
* :mod:`ccl_opt.study.execution`: the runners of the design kinds, the per-case
  functions, the local pool and Dask backends, and :func:`execute`;
* :mod:`ccl_opt.study.output`: results folders (atomic, with provenance) and plots;
* :mod:`ccl_opt.study.registry`: kind -> (schema model, runner, plotter).

May import the core and :mod:`ccl_opt.sizing`; never :mod:`ccl_opt.paper` or
:mod:`ccl_opt.peers` (the paper's kinds register themselves from above).
"""

from ccl_opt.study.execution import runners as _runners  # noqa: F401  (registers the design kinds)
from ccl_opt.study.execution.run import RunOutcome, execute, run_study
from ccl_opt.study.schema.base import StudyError
from ccl_opt.study.schema.loader import load_study

__all__ = ["load_study", "execute", "run_study", "RunOutcome", "StudyError"]
