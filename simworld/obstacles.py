"""Cylinder obstacles and the line-of-sight test (SPEC sect. 1).

2-D test: UAV i sees the target when the segment UAV -> target does not cross any
obstacle disc. Touching the disc tangentially is *not* crossing (the segment's
distance to the centre must be strictly less than the radius to block).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from agents.geometry import Array, any_last


@dataclass(frozen=True)
class Obstacle:
    center: tuple[float, float]  # [m, world frame]
    radius: float  # [m]
    height: float | None = None  # [m] only for the optional 3-D test (not used by default)


def segment_disc_distance(a: ArrayLike, b: ArrayLike, centers: ArrayLike) -> Array:
    """Distance [m] from each disc centre (k, 2) to the segment a -> b ((..., 2) each); shape (..., k)."""
    # Written by components: reductions over a last axis of length 2 cost more than the arithmetic.
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    c = np.asarray(centers, dtype=float)
    ax, ay = a[..., 0, None], a[..., 1, None]
    abx, aby = b[..., 0, None] - ax, b[..., 1, None] - ay
    cx, cy = c[:, 0] - ax, c[:, 1] - ay  # centre relative to a
    L2 = abx * abx + aby * aby
    t = np.where(L2 > 0, (cx * abx + cy * aby) / np.where(L2 > 0, L2, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    return np.hypot(cx - t * abx, cy - t * aby)


def line_of_sight(p_uav: ArrayLike, p_target: ArrayLike, obstacles: tuple[Obstacle, ...]) -> Array:
    """True where no obstacle disc is crossed by the segment UAV -> target; shape (...)."""
    p_uav = np.asarray(p_uav, dtype=float)
    if not obstacles:
        return np.ones(p_uav.shape[:-1], dtype=bool)
    centers = np.array([o.center for o in obstacles], dtype=float)
    radii = np.array([o.radius for o in obstacles], dtype=float)
    dist = segment_disc_distance(p_uav, p_target, centers)
    return ~any_last(dist < radii)
