"""The sizing layer: :func:`size_ccl` (``size``) over the CCL sizing NLP (``nlp``: minimum
pretension under the synchronization and slack constraints, the flexible model in the
loop, IPOPT through CasADi, the paper's method of Eqs. 30-50 as warm start, every design
verified by re-simulation), its multi-start global search (``search``), the
tolerance model and Monte Carlo of a design (``tolerances``) and the tolerance-robust
sizing by scenario refinement (``robust``).

May import the core (``ccl_opt.array``, ``model``, ``integrator``, ``compile``, ``ideal``,
``simulation``) and nothing of the study, paper or peers layers.
"""

from ccl_opt.sizing.nlp import Design, Motorization, SizingOptions, paper_design, verify
from ccl_opt.sizing.size import size_ccl
from ccl_opt.sizing.tolerances import Tolerances

__all__ = ["size_ccl", "paper_design", "verify", "Design", "SizingOptions", "Motorization", "Tolerances"]
