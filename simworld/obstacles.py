"""Cylinder obstacles and the line-of-sight test (SPEC sect. 1).

2-D test: UAV i sees the target when the segment UAV -> target does not cross any
obstacle disc. Touching the disc tangentially is *not* crossing (the segment's
distance to the centre must be strictly less than the radius to block).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from agents.geometry import Array, discs_block


@dataclass(frozen=True)
class Obstacle:
    center: tuple[float, float]  # [m, world frame]
    radius: float  # [m]
    height: float | None = None  # [m] only for the optional 3-D test (not used by default)


def line_of_sight(p_uav: ArrayLike, p_target: ArrayLike, obstacles: tuple[Obstacle, ...]) -> Array:
    """True where no obstacle disc is crossed by the segment UAV -> target; shape (...)."""
    p_uav = np.asarray(p_uav, dtype=float)
    if not obstacles:
        return np.ones(p_uav.shape[:-1], dtype=bool)
    centers = np.array([o.center for o in obstacles], dtype=float)
    radii = np.array([o.radius for o in obstacles], dtype=float)
    return ~discs_block(p_uav, p_target, centers, radii)
