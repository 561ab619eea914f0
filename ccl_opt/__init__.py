"""ccl_opt: design of the closed cable loops (CCLs) that synchronize a solar array's deployment.

Data flow: array (description, SI) -> model (CasADi symbolic Functions, Eqs. 1-29)
-> integrator (own fixed-step schemes) -> ideal (ideal-synchronization analysis,
Eqs. 30-50) / simulation (flexible deployment to latch) -> sizing (the NLP, IPOPT,
verified by re-simulation) -> studies and reports. The seed paper is in
``../shared/paper/``; equation numbers in docstrings refer to it.
"""

from .array import CCL, RHDA, Array, Body, Hinge, paper_array
from .ideal import eq50_stiffness, ideal_sync_torques, max_sync_torque
from .model import ParamLayout, build_model
from .simulation import Deployment, simulate
from .sizing import Design, paper_design, size_ccl

__version__ = "0.1.0"

__all__ = [
    "Array", "Body", "Hinge", "CCL", "RHDA", "paper_array",
    "build_model", "ParamLayout",
    "ideal_sync_torques", "max_sync_torque", "eq50_stiffness",
    "simulate", "Deployment",
    "size_ccl", "paper_design", "Design",
]
