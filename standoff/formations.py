"""Scenarios derived from a base one: n UAVs (for scaling runs and benchmarks)."""
from __future__ import annotations

import math
from dataclasses import replace

from configs.scenario import Scenario


def with_n_uavs(sc: Scenario, n: int, spread: float = 150.0) -> Scenario:
    """`sc` with n UAVs: the first as configured, the others on a ring of `spread` m around it."""
    base = sc.uavs[0]
    uavs = tuple(replace(base, id=k + 1, x=base.x + spread * math.cos(2 * math.pi * k / n),
                         y=base.y + spread * math.sin(2 * math.pi * k / n)) for k in range(n))
    return replace(sc, uavs=uavs, links={})
