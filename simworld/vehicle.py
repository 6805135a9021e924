"""Unicycle flight controller that enforces the airframe limits (SPEC sect. 1).

x' = v cos psi + w_x, y' = v sin psi + w_y, psi' = omega: v the airspeed, psi the air heading
(where the nose points), w the wind; in still air v is the ground speed and psi the course.
The vehicle, not guidance, is what makes the limits hold, and they are limits of the airframe:
whatever is commanded, airspeed stays in [v_min, v_max], |dv/dt| <= a_max and |omega| <= omega_max.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.geometry import Array, clamp, stack_last, wrap
from agents.guidance.params import Limits


@dataclass(frozen=True)
class VehicleState:
    position: Array  # (..., 2) [m, world frame]
    heading: Array  # (...) psi, air heading [rad, CCW from east]; the course in still air
    speed: Array  # (...) airspeed [m/s]; the ground speed in still air
    yaw_rate: Array  # (...) yaw rate applied over the last tick [rad/s]
    wind: Array | None = None  # (..., 2) wind over the last tick [m/s, world frame]; None: still air

    def ground_velocity(self) -> Array:
        """(..., 2) [m/s, world frame]: air velocity + wind."""
        air = self.speed[..., None] * stack_last(np.cos(self.heading), np.sin(self.heading))
        return air if self.wind is None else air + self.wind


def step_vehicle(state: VehicleState, speed_cmd: Array, yaw_rate_cmd: Array, limits: Limits, dt: float,
                 wind: Array | None = None) -> VehicleState:
    """Advance by dt [s] under constant yaw rate and constant acceleration (exact for that input), carried by
    `wind` (..., 2) [m/s, world frame], constant over the tick (None: still air)."""
    # no command (nan): hold the speed, fly straight. np.where, not np.nan_to_num: 1.4 against 6.9 us a call on
    # one UAV (timeit); an inf is clamped alike
    v_target = clamp(np.where(np.isnan(speed_cmd), state.speed, speed_cmd), limits.v_min, limits.v_max)
    dv = clamp(v_target - state.speed, -limits.a_max * dt, limits.a_max * dt)
    v_new = clamp(state.speed + dv, limits.v_min, limits.v_max)
    w = clamp(np.where(np.isnan(yaw_rate_cmd), 0.0, yaw_rate_cmd), -limits.omega_max, limits.omega_max)
    # Mean speed over the tick with constant acceleration; arc at constant turn rate.
    v_mid = 0.5 * (state.speed + v_new)
    psi0 = state.heading
    dpsi = w * dt
    small = np.abs(dpsi) < 1e-9
    safe = np.where(small, 1.0, dpsi)
    # chord factor sin(dpsi/2)/(dpsi/2) along the mean heading psi0 + dpsi/2
    chord = np.where(small, 1.0, np.sin(0.5 * safe) / (0.5 * safe))
    dist = v_mid * dt * chord
    mid = psi0 + 0.5 * dpsi
    pos = state.position + stack_last(dist * np.cos(mid), dist * np.sin(mid))
    if wind is not None:
        pos = pos + wind * dt
    return VehicleState(position=pos, heading=wrap(psi0 + dpsi), speed=v_new, yaw_rate=w, wind=wind)
