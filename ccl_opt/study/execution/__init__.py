"""Running studies: the runners of the design kinds (``runners``), one function per case
(``cases``), the local process pool and Dask backends (``parallel``), and the atomic
:func:`~ccl_opt.study.execution.run.execute` (``run``).

May import the core, :mod:`ccl_opt.sizing`, :mod:`ccl_opt.study.schema`,
:mod:`ccl_opt.study.output` and :mod:`ccl_opt.study.registry`.
"""
