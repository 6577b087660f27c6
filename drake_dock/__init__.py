"""drake_dock: vision-based autonomous docking of a free-flying robot, as one Drake diagram.

Implements the thesis *Hybrid PBVS-IBVS Model Predictive Visual Servoing for Autonomous Docking
of a Free-Flying Robot* (see ``shared/reference/thesis.txt``); equation numbers in docstrings,
like (5.18), are the thesis's.
"""

__version__ = "0.1.0"
