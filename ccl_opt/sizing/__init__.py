"""The sizing layer: the CCL sizing NLP (:mod:`ccl_opt.sizing.nlp`: minimum pretension
under the synchronization and slack constraints, the flexible model in the loop, IPOPT
through CasADi, the paper's method of Eqs. 30-50 as warm start) and the verification of
every design by re-simulation.

May import the core (``ccl_opt.array``, ``model``, ``integrator``, ``compile``, ``ideal``,
``simulation``) and nothing of the study, paper or peers layers.
"""

from ccl_opt.sizing.nlp import Design, Motorization, SizingOptions, paper_design, size_ccl, verify

__all__ = ["size_ccl", "paper_design", "verify", "Design", "SizingOptions", "Motorization"]
