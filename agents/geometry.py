"""Plane geometry shared by guidance, decision, world and metrics.

Frame: x east, y north [m]; angles counter-clockwise from +x [rad], wrapped to (-pi, pi].
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def wrap(angle: ArrayLike) -> Array:
    """Wrap an angle [rad] to (-pi, pi]."""
    a = np.asarray(angle, dtype=float)
    w = np.mod(a + np.pi, 2.0 * np.pi) - np.pi  # [-pi, pi)
    return np.where(w == -np.pi, np.pi, w)


def range_and_los(p_uav: ArrayLike, p_target: ArrayLike) -> tuple[Array, Array]:
    """Range r [m] and LOS angle theta [rad] from the UAV to the target (SPEC sect. 1).

    theta points *from the UAV to the target*. Inputs have shape (..., 2).
    """
    d = np.asarray(p_target, dtype=float) - np.asarray(p_uav, dtype=float)
    return np.hypot(d[..., 0], d[..., 1]), np.arctan2(d[..., 1], d[..., 0])


def dead_reckon(x: float, y: float, speed: float, heading: float, dt: float) -> tuple[float, float]:
    """Position [m] after dt [s] at constant speed [m/s] and heading [rad] (scalars, hot path)."""
    return x + speed * math.cos(heading) * dt, y + speed * math.sin(heading) * dt


def unit(angle: ArrayLike) -> Array:
    """Unit vector(s) [cos a, sin a] with shape (..., 2)."""
    a = np.asarray(angle, dtype=float)
    return np.stack([np.cos(a), np.sin(a)], axis=-1)
