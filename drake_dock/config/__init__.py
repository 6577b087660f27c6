"""Configuration dataclasses, one module per area; :mod:`drake_dock.scenario` gathers them."""
