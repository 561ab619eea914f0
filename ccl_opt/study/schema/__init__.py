"""Study-file schema: quantities with units (``units``), the array forms (``arrayspec``),
the common bases (``base``), the design-study kinds (``kinds``), the loader with
line-numbered errors (``loader``) and the generated field reference (``reference``).

May import the core, :mod:`ccl_opt.sizing` and :mod:`ccl_opt.study.registry`.
"""
