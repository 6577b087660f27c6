"""Subcommands of the ``drake-dock`` console script, one module each.

Each module defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``; heavy
imports stay inside ``run`` so that ``drake-dock --help`` is fast. Add a module's name to
``COMMAND_MODULES`` to register it.
"""

COMMAND_MODULES = [
    "view",
    "bench",
    "demo",
    "dock",
    "campaign",
    "evaluate",
    "evaluate_pose",
    "hardware",
    "emulate",
    "replay",
]
