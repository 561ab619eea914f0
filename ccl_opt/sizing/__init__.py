"""The sizing layer: :func:`size_ccl` (``size``) over the one sizing problem (``problem``:
minimum total pretension under the synchronization and slack constraints, the flexible
deployment in the loop, every scenario of robust sizing its own deployment; transcribed
by ``transcription``, solved by IPOPT through CasADi in ``local``), its deterministic
global search (``search``), the nominal sizing with its verification, tightening and
rounding (``nominal``, ``verify``, ``latchup``), the paper's method as warm start
(``start``), the tolerance model and Monte Carlo of a design (``tolerances``) and the
tolerance-robust stages (``robust``). Options and results are typed: ``options``,
``design``.

May import the core (``ccl_opt.array``, ``model``, ``integrator``, ``compile``, ``ideal``,
``simulation``, ``processes``) and nothing of the study, paper or peers layers.
"""

from ccl_opt.sizing.design import Design, Robustness
from ccl_opt.sizing.options import Motorization, RobustOptions, SizingOptions
from ccl_opt.sizing.size import size_ccl
from ccl_opt.sizing.start import paper_design
from ccl_opt.sizing.tolerances import Tolerances
from ccl_opt.sizing.verify import verify

__all__ = ["size_ccl", "paper_design", "verify", "Design", "Robustness", "SizingOptions", "RobustOptions",
           "Motorization", "Tolerances"]
