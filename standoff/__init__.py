"""standoff: cooperative standoff tracking of a ground target by fixed-wing UAVs.

This package holds what ties the layers together: configuration, the in-process runner,
metrics, reports and the command line. The algorithm lives in `agents`, the simulated
world in `simworld`, message types in `protocol`.
"""
__version__ = "0.1.0"
