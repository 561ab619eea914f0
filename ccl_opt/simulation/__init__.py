"""The deployment simulator: one event-driven engine behind :func:`simulate` (one
deployment) and the ensemble engine (many at once: every Monte Carlo of the project).

Modules, one job each (lowest first):

* ``hermite``: cubic Hermite values, crossings and peaks of sampled signals;
* ``kernels``: the compiled CasADi Functions (node outputs, right-hand side, mass matrix)
  and the fastest linearized mode;
* ``events``: the switching functions, their location inside a step, the lock impact and
  the table of event kinds;
* ``loop``: the event loop of one deployment (compiled chunks to the end);
* ``outputs``: peaks, energy balance, history, slack intervals, latch rows, margins and
  the summary values;
* ``step_control``: the one accuracy-driven step rule (trial step, acceptance, refinement
  factor), applied to one run or elementwise to many;
* ``deploy``: :func:`simulate` and its result :class:`Deployment`;
* ``lockstep``: the ensemble's compiled kernel (K steps of B deployments, every summary
  quantity accumulated in the compiled code);
* ``ensemble``: many deployments in lockstep, each with its own step, rows equal to
  simulate's (the Monte Carlo API and the ``montecarlo`` study).

May import the core modules ``ccl_opt.array``, ``model``, ``integrator`` and ``compile``.
"""

from ccl_opt.simulation.deploy import (DEFAULT_CABLE_LAW, STOP_MODES, Deployment, prebuild_simulate,
                                       simulate)
from ccl_opt.simulation.events import lock_impact
from ccl_opt.simulation.kernels import (OUTPUT_NAMES, OUTPUT_SOURCES, default_step, fastest_mode_rad_s,
                                        fastest_modes_rad_s, node_expressions)
from ccl_opt.simulation.outputs import LATCH_COLUMNS, SLACK_COLUMNS, motorization_margin
from ccl_opt.simulation.step_control import (AUTO_SCHEME, DEFAULT_RTOL, REFINE_MAX, REFINE_MIN, refine_factor,
                                             trial_step)

__all__ = ["simulate", "Deployment", "prebuild_simulate", "DEFAULT_CABLE_LAW", "STOP_MODES", "lock_impact",
           "motorization_margin", "default_step", "fastest_mode_rad_s", "fastest_modes_rad_s", "node_expressions",
           "OUTPUT_NAMES", "OUTPUT_SOURCES", "LATCH_COLUMNS", "SLACK_COLUMNS", "AUTO_SCHEME", "DEFAULT_RTOL",
           "REFINE_MIN", "REFINE_MAX", "refine_factor", "trial_step"]
