"""The seed paper's reproductions: its data (``data``: Tables 2-5, errata noted), and the
study kinds ``paper_table3`` (Table 3, Figure 3), ``paper_table45`` (Tables 4-5 and the
stiffness convergence) and ``paper_sizing`` (the paper's sizing rule against the NLP),
each registered with :mod:`ccl_opt.study.registry` on import.

On top of the layers: may import the core, :mod:`ccl_opt.sizing` and
:mod:`ccl_opt.study`.
"""

from ccl_opt.paper import sizing, table3, table45  # noqa: F401  (register the kinds)
