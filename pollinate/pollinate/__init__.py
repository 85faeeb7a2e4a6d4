"""The system composed for offline work: the ``pollinate`` CLI and everything it runs.

The one package that depends on both ``swarm_sim`` (the micro model) and
``hive_supervisor`` (the macro model, optimisers and the experiment engine); neither of
those imports the other.

* :mod:`pollinate.inprocess` -- the experiment engine's in-process transport (the
  micro model flies each broadcast): the closed loop without ROS.
* :mod:`pollinate.evaluation` -- micro-model validation of per-sortie parameters (the
  paper's 30 runs).
* :mod:`pollinate.cli` -- ``pollinate layout|evaluate|compare|optimize|reproduce|bench``.
* ``launch/`` -- ROS 2 launch files of the whole system (installed to ``share/pollinate``).
"""
