"""Image sensor + visual-inertial localisation: a noisy target state while the LOS is clear."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from protocol.messages import TargetState


@dataclass(frozen=True)
class SensorParams:
    rate_hz: float = 10.0  # [Hz] measurement rate
    sigma_pos: float = 0.0  # [m] std of position noise, per axis
    sigma_speed: float = 0.0  # [m/s] std of speed noise
    sigma_heading: float = 0.0  # [rad] std of heading noise
    dropouts: tuple[tuple[float, float], ...] = ()  # [s] (start, end) windows with no output


class Sensor:
    """One UAV's sensor. Its random generator is its own, seeded per source."""

    def __init__(self, uav: int, params: SensorParams, rng: np.random.Generator, dt: float) -> None:
        self.uav = uav
        self.params = params
        self.rng = rng
        self.every = max(1, round(1.0 / (params.rate_hz * dt)))  # ticks between samples

    def measure(self, tick: int, t: float, x: float, y: float, speed: float, heading: float, visible: bool) -> TargetState | None:
        """A measurement on sample ticks when visible and not in a dropout, else None.

        Noise is drawn on every sample tick, visible or not, so occlusions do not shift
        the random stream of later measurements (runs stay comparable across layouts).
        """
        if tick % self.every:
            return None
        p = self.params
        n = self.rng.standard_normal(4)
        if not visible or any(a <= t < b for a, b in p.dropouts):
            return None
        return TargetState(
            t=t,
            x=x + p.sigma_pos * n[0],
            y=y + p.sigma_pos * n[1],
            speed=max(0.0, speed + p.sigma_speed * n[2]),
            heading=math.atan2(math.sin(heading + p.sigma_heading * n[3]), math.cos(heading + p.sigma_heading * n[3])),
            source=self.uav,
        )
