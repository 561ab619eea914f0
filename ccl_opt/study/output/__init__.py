"""Study output: results folders written atomically with their provenance (``folders``)
and the PNGs drawn from a folder's CSVs (``plots``).

May import the core and :mod:`ccl_opt.study.registry` (to find a kind's plotter).
"""
