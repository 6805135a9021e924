"""Target motion from a piecewise manoeuvre profile (configured in configs/*.toml).

A profile is a start state plus manoeuvres, each starting at time `at` [s]:
* speed change: move the speed to `speed` [m/s] at |accel| [m/s^2];
* turn: turn by `turn_deg` [deg] (sign = direction, + is CCW) at `yaw_rate_deg` [deg/s].
Speed and heading change at the configured rates, so the target limits hold by construction.
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Manoeuvre:
    at: float  # [s] start time
    label: str = ""
    speed: float | None = None  # [m/s] new speed to reach
    accel: float = 0.5  # [m/s^2] magnitude used to reach it
    turn_deg: float = 0.0  # [deg] total heading change, + CCW
    yaw_rate_deg: float = 5.0  # [deg/s] magnitude of the turn rate


@dataclass(frozen=True)
class TargetProfile:
    x0: float = 0.0  # [m]
    y0: float = 0.0  # [m]
    heading0_deg: float = 0.0  # [deg]
    speed0: float = 0.0  # [m/s]
    manoeuvres: tuple[Manoeuvre, ...] = ()


@dataclass
class TargetState:
    x: float
    y: float
    heading: float  # [rad]
    speed: float  # [m/s]


class Target:
    """Integrates a TargetProfile tick by tick (exact arcs at constant turn rate)."""

    def __init__(self, profile: TargetProfile) -> None:
        self.profile = profile
        self.state = TargetState(profile.x0, profile.y0, math.radians(profile.heading0_deg), profile.speed0)
        self._speed_goal = profile.speed0
        self._accel = 0.0
        self._turn_left = 0.0  # [rad] still to turn
        self._turn_rate = 0.0  # [rad/s]
        self._next = 0  # index of the next manoeuvre to start

    def step(self, t: float, dt: float) -> None:
        """Advance from t to t + dt [s]."""
        man = self.profile.manoeuvres
        while self._next < len(man) and man[self._next].at <= t + 1e-9:
            m = man[self._next]
            if m.speed is not None:
                self._speed_goal, self._accel = m.speed, abs(m.accel)
            if m.turn_deg:
                self._turn_left = math.radians(m.turn_deg)
                self._turn_rate = math.copysign(math.radians(abs(m.yaw_rate_deg)), m.turn_deg)
            self._next += 1
        s = self.state
        dv = max(-self._accel * dt, min(self._accel * dt, self._speed_goal - s.speed))
        v_new = s.speed + dv
        dpsi = 0.0
        if self._turn_left:
            dpsi = self._turn_rate * dt
            if abs(dpsi) >= abs(self._turn_left):
                dpsi, self._turn_left = self._turn_left, 0.0
            else:
                self._turn_left -= dpsi
        v_mid = 0.5 * (s.speed + v_new)
        chord = 1.0 if abs(dpsi) < 1e-12 else math.sin(dpsi / 2) / (dpsi / 2)
        mid = s.heading + dpsi / 2
        s.x += v_mid * dt * chord * math.cos(mid)
        s.y += v_mid * dt * chord * math.sin(mid)
        s.heading = math.atan2(math.sin(s.heading + dpsi), math.cos(s.heading + dpsi))
        s.speed = v_new
