"""The wind as a UAV can know it: ground velocity (GPS) minus air velocity (pitot airspeed along the
nose), low-pass filtered.

    w_meas = v_g [cos chi, sin chi] - v_a [cos psi, sin psi]
    w_hat <- w_hat + (1 - exp(-dt / tau)) (w_meas - w_hat)

A first-order filter with time constant tau [s]: it follows a steady wind within a few tau and
averages out pitot and heading noise and the gusts faster than tau (which guidance cannot fly
out anyway). Pure functions over numpy arrays (any leading batch dimensions).
"""
from __future__ import annotations

import math

import numpy as np

from agents.geometry import Array


def wind_measurement(ground_speed: Array, course: Array, airspeed: Array, yaw: Array) -> Array:
    """(..., 2) [m/s, world frame] ground velocity minus air velocity: the wind triangle solved for the wind."""
    return np.stack([ground_speed * np.cos(course) - airspeed * np.cos(yaw),
                     ground_speed * np.sin(course) - airspeed * np.sin(yaw)], axis=-1)


def wind_update(estimate: Array | None, measurement: Array, dt: float, tau: float) -> Array:
    """The filtered wind after one step of dt [s]; the first measurement starts it."""
    if estimate is None:
        return measurement
    return estimate + (1.0 - math.exp(-dt / tau)) * (measurement - estimate)
