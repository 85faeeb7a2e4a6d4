"""The robot bee's controller of Section II-C, vectorised over many robots.

* :mod:`bee_agent.params`   -- the per-sortie parameters broadcast by the hive (eq. 15).
* :mod:`bee_agent.broadcast` -- a whole sortie broadcast as a robot receives it, and its validation.
* :mod:`bee_agent.velocity` -- the velocity field of eq. (1), plus an optional wind.
* :mod:`bee_agent.controller` -- hover/fly decisions and per-cell visit recording.
* :mod:`bee_agent.checks` -- finite-number checks of the models' settings (k_fly, dt, wind).

A library: no ROS node of its own. Both the micro model (``swarm_sim``) and the
macro model (``hive_supervisor``) use the one velocity field defined here.
"""

from .params import SortieParams, ParamsError, load_params_file, dump_params_file
from .velocity import velocity_field

__all__ = ["SortieParams", "ParamsError", "load_params_file", "dump_params_file", "velocity_field"]
