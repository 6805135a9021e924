"""Wind at each UAV: a steady wind plus Dryden turbulence (MIL-F-8785C, low altitude), seeded.

The world is 2-D, so only the horizontal gusts are modelled: u along the UAV's air velocity
(longitudinal) and v across it (lateral), each a Dryden-shaped random process,

    H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + (L_u / V) s)
    H_v(s) = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) (L_v / V) s) / (1 + (L_v / V) s)^2,

with the low-altitude scale lengths and intensities of MIL-F-8785C (h in ft):
L_u = L_v = h / (0.177 + 0.000823 h)^1.2, sigma_w = 0.1 W20, sigma_u = sigma_v =
sigma_w / (0.177 + 0.000823 h)^0.4, W20 the wind at 20 ft of the intensity class (light 15 kt,
moderate 30 kt, severe 45 kt).

Each UAV gets its own realisation (a simplification: real gusts are a field the UAVs fly
through, correlated over L ~ 260 m). Both shaping filters are discretised exactly for the
tick (the lateral one with its discrete noise covariance integrated once), so the gusts'
variance is sigma^2 at any tick length, and a seed gives the same gusts bit for bit.
Pure numpy; one call per tick for every UAV (and every run of a batch).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from agents.geometry import Array
from simworld.vehicle import VehicleState

KT = 0.514444  # [m/s] per knot
FT = 0.3048  # [m] per foot
W20 = {"none": 0.0, "light": 15.0 * KT, "moderate": 30.0 * KT, "severe": 45.0 * KT}  # [m/s] wind at 20 ft


@dataclass(frozen=True)
class WindParams:
    speed: float = 0.0  # [m/s] steady wind speed
    from_deg: float = 0.0  # [deg] where it blows from, clockwise from north (as a METAR, ArduPilot's SIM_WIND_DIR)
    turbulence: str = "none"  # MIL-F-8785C intensity: none, light, moderate, severe
    altitude: float = 100.0  # [m] above ground: sets the Dryden scale length and intensity

    @property
    def steady(self) -> Array:
        """(2,) the steady wind [m/s, world frame ENU]: it blows towards from_deg + 180."""
        b = math.radians(self.from_deg)
        return np.array([-self.speed * math.sin(b), -self.speed * math.cos(b)])

    @property
    def active(self) -> bool:
        return self.speed > 0.0 or self.turbulence != "none"


def dryden_scales(altitude: float, turbulence: str) -> tuple[float, float]:
    """(L [m] the horizontal scale length, sigma [m/s] the horizontal gust intensity), MIL-F-8785C low altitude."""
    h = min(max(altitude / FT, 10.0), 1000.0)  # [ft] the low-altitude model holds up to 1000 ft
    f = 0.177 + 0.000823 * h
    return h / f**1.2 * FT, 0.1 * W20[turbulence] / f**0.4


def _lateral_discrete(T: float, dt: float) -> tuple[Array, Array]:
    """Exact discretisation of x' = A x + B n, A = [[0, 1], [-1/T^2, -2/T]], B = [0, 1], n white of unit
    intensity: (Phi (2, 2), Q (2, 2)). A has the double eigenvalue -1/T, so e^(A s) = e^(-s/T) (I + (A + I/T) s)."""
    A = np.array([[0.0, 1.0], [-1.0 / T**2, -2.0 / T]])
    N = A + np.eye(2) / T

    def phi(s: float) -> Array:
        return math.exp(-s / T) * (np.eye(2) + N * s)

    # Q = int_0^dt e^(As) B B^T e^(A^T s) ds by Simpson's rule on a fine grid (smooth integrand: exact to ~1e-12)
    m = 64
    s = np.linspace(0.0, dt, m + 1)
    w = np.ones(m + 1)
    w[1:-1:2], w[2:-1:2] = 4.0, 2.0
    cols = np.stack([phi(si)[:, 1] for si in s])  # e^(As) B
    Q = (w[:, None, None] * cols[:, :, None] * cols[:, None, :]).sum(axis=0) * dt / (3 * m)
    return phi(dt), Q


Normal = Callable[..., Array]  # normal(*tail) -> standard normal draws of shape channels + tail


def generator_normal(rng: np.random.Generator, n: int) -> Normal:
    """Draws for n channels from one generator (the world's UAVs)."""
    return lambda *tail: rng.standard_normal((n, *tail))


class Gusts:
    """Dryden gusts for every channel (the world's UAVs, or a batch's runs x UAVs), each in its air-velocity frame."""

    def __init__(self, shape: tuple[int, ...], params: WindParams, airspeed: float, dt: float, normal: Normal) -> None:
        self.on = params.turbulence != "none"
        self.L, self.sigma = dryden_scales(params.altitude, params.turbulence)
        T = self.L / max(airspeed, 1.0)  # [s] time to fly one scale length (frozen-turbulence assumption)
        self.normal = normal
        self.a = math.exp(-dt / T)  # longitudinal: an exactly sampled first-order (Ornstein-Uhlenbeck) process
        self.u = np.zeros(shape)
        # Lateral: controllable form of (1 + sqrt(3) T s) / (1 + T s)^2, output c . x; the input intensity
        # q = sigma^2 T makes the stationary output variance sigma^2 (variance of this H with white noise: q / T).
        self.Phi, Q = _lateral_discrete(T, dt)
        Qd = Q * self.sigma**2 * T
        self.c = np.array([1.0 / T**2, math.sqrt(3.0) / T])
        self.x = np.zeros((*shape, 2))
        if self.on:  # start in the stationary distribution, not from calm air
            self.chol = np.linalg.cholesky(Qd)
            self.u = self.sigma * normal()
            self.x = normal(2) @ np.linalg.cholesky(self._stationary_covariance(Qd)).T

    def _stationary_covariance(self, Qd: Array) -> Array:
        """P = Phi P Phi^T + Qd (the discrete Lyapunov equation), by its Kronecker-form linear solve."""
        k = np.kron(self.Phi, self.Phi)
        P = np.linalg.solve(np.eye(4) - k, Qd.reshape(-1)).reshape(2, 2)
        return 0.5 * (P + P.T)

    def step(self) -> tuple[Array, Array]:
        """Advance one tick; (u, v) [m/s] longitudinal and lateral gusts of each channel."""
        if not self.on:
            return self.u, self.x[..., 0]
        z = self.normal(3)
        self.u = self.a * self.u + self.sigma * math.sqrt(1.0 - self.a**2) * z[..., 0]
        self.x = self.x @ self.Phi.T + z[..., 1:] @ self.chol.T
        return self.u, self.x @ self.c


class Wind:
    """The wind each UAV flies in: steady + gusts turned into the world frame by the UAV's air heading."""

    def __init__(self, shape: tuple[int, ...], params: WindParams, airspeed: float, dt: float, normal: Normal) -> None:
        self.base = params.steady
        self.gusts = Gusts(shape, params, airspeed, dt, normal)
        self.now = np.broadcast_to(self.base, (*shape, 2)).copy()  # [m/s, world frame]

    def ground_track(self, v: VehicleState) -> tuple[Array, Array, Array]:
        """What GPS sees of vehicles flying in this wind: (course [rad], ground speed [m/s], the wind they flew in
        [m/s, world frame]: the last tick's, or before the first tick the steady wind)."""
        w = v.wind if v.wind is not None else self.now
        g = VehicleState(v.position, v.heading, v.speed, v.yaw_rate, w).ground_velocity()
        return np.arctan2(g[..., 1], g[..., 0]), np.hypot(g[..., 0], g[..., 1]), w

    def step(self, heading: Array) -> Array:
        """The wind over the next tick at each UAV, shape + (2,) [m/s, world frame]; heading [rad] its air heading."""
        u, v = self.gusts.step()
        c, s = np.cos(heading), np.sin(heading)
        self.now = self.base + np.stack([u * c - v * s, u * s + v * c], axis=-1)
        return self.now
