"""Per-UAV algorithm: the decision layer (roles) and the guidance layer (vector fields).

Everything under this package is pure computation over numpy arrays and plain
dataclasses: no I/O, no clocks, no transport. The same functions run inside an
agent process, in the in-process runner and in tests.
"""
