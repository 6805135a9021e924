"""Constant-velocity target model: pure functions, vectorised over leading dimensions.

State x = [px, py, vx, vy] (..., 4) [m, m/s, world frame]; covariance P (..., 4, 4).
Process noise: white acceleration of power spectral density q [m^2/s^3] per axis.
Measurements are positions (H = [I 0]): the sensor's speed and heading are biased near
standstill (speed is clipped at 0), so velocity comes from the track, and the measured
velocity only seeds a new track.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.geometry import Array

MODELS = ("raw", "cv", "ct", "imm")


@dataclass(frozen=True)
class FilterParams:
    """[target_filter]: how an agent turns measurements and peers' shares into the state it steers on."""

    model: str = "raw"  # raw: the newest measurement dead-reckoned (the paper); cv, ct (agents/estimation/ct.py), imm (both)
    accel_psd: float = 0.02  # [m^2/s^3] q, white-acceleration noise of the target model
    sigma_pos: float = 1.0  # [m] measurement noise per axis the filter assumes
    sigma_vel0: float = 3.0  # [m/s] std of the velocity a new track starts with
    gate: float = 100.0  # [-] squared Mahalanobis distance of a measurement beyond which the track restarts
    # ct and imm (agents/estimation/ct.py, imm.py); defaults tuned on S5's canopy C (DESIGN.md)
    turn_psd: float = 1e-5  # [rad^2/s^3] q_w, random walk of the turn rate within a turn
    mode_accel_psd: float = 0.002  # [m^2/s^3] ct and both imm modes: white acceleration (the turn rate and the
    # mode switches explain the manoeuvres, so it is small: a turn's start then shows as a turn, not as noise)
    sigma_turn0: float = 0.05  # [rad/s] spread of the turn rates a target may turn at (a new track, the CV mode)
    sojourn_cv: float = 10.0  # [s] imm: mean time the target keeps going straight before it turns
    sojourn_ct: float = 60.0  # [s] imm: mean time a turn lasts
    measure_heading: bool | None = None  # also update on the sensor's speed and heading; None: yes for ct and
    # imm (a turn shows in the heading seconds before it shows in the positions), no for cv
    sigma_speed: float = 1.0  # [m/s] speed noise the filter assumes (with measure_heading)
    sigma_heading: float = 0.07  # [rad] heading noise the filter assumes (with measure_heading)

    @property
    def filtered(self) -> bool:
        return self.model != "raw"

    @property
    def uses_heading(self) -> bool:
        """Whether the filter updates on the measured speed and heading (measure_heading, or the model's default)."""
        return self.model in ("ct", "imm") if self.measure_heading is None else self.measure_heading

    @property
    def modes(self) -> tuple[str, ...]:
        """The motion models of the track: one for cv and ct, both (mixed) for imm."""
        return {"raw": ("cv",), "cv": ("cv",), "ct": ("ct",), "imm": ("cv", "ct")}[self.model]  # raw: unused

    @property
    def dim(self) -> int:
        """State dimension: [px, py, vx, vy] for cv, with the turn rate omega for ct and imm."""
        return 5 if self.model in ("ct", "imm") else 4


_SHIFT = np.zeros((4, 4))
_SHIFT[0, 2] = _SHIFT[1, 3] = 1.0  # F = I + dt _SHIFT
_Q3 = np.diag([1.0, 1.0, 0.0, 0.0]) / 3.0  # Q = q (dt^3 _Q3 + dt^2 _Q2 + dt _Q1)
_Q2 = (_SHIFT + _SHIFT.T) / 2.0
_Q1 = np.diag([0.0, 0.0, 1.0, 1.0])
_EYE4 = np.eye(4)


def cv_predict(x: Array, P: Array, dt: Array, q: float) -> tuple[Array, Array]:
    """Predict (x, P) forward by dt [s] (..., broadcast); dt = 0 leaves them unchanged."""
    d = np.asarray(dt, dtype=float)[..., None, None]
    F = _EYE4 + d * _SHIFT
    xp = np.einsum("...ij,...j->...i", F, x)
    return xp, F @ P @ np.swapaxes(F, -1, -2) + accel_noise(dt, q)


def accel_noise(dt: Array, q: float) -> Array:
    """Q (..., 4, 4) of white acceleration of psd q [m^2/s^3] per axis over dt [s], on [px, py, vx, vy]."""
    d = np.asarray(dt, dtype=float)[..., None, None]
    return q * (d * d * d * _Q3 + d * d * _Q2 + d * _Q1)


def _inv2(S: Array) -> Array:
    """Inverse of (..., 2, 2) matrices in closed form."""
    a, b, c, d = S[..., 0, 0], S[..., 0, 1], S[..., 1, 0], S[..., 1, 1]
    det = a * d - b * c
    inv = np.empty(S.shape)
    inv[..., 0, 0], inv[..., 0, 1], inv[..., 1, 0], inv[..., 1, 1] = d, -b, -c, a
    return inv / det[..., None, None]


def kf_update_position(x: Array, P: Array, z: Array, sigma: float) -> tuple[Array, Array, Array]:
    """Kalman update with a position measurement z (..., 2) of noise sigma [m] per axis.

    Any state whose first two entries are the position (..., n). Returns (x, P, d2) with d2 the squared
    Mahalanobis distance of the innovation (for gating). Joseph form, so P stays symmetric positive definite whatever the rounding.
    """
    Rm = sigma * sigma * _EYE4[:2, :2]
    S = P[..., :2, :2] + Rm
    Si = _inv2(S)
    innov = z - x[..., :2]
    d2 = np.einsum("...i,...ij,...j->...", innov, Si, innov)
    K = P[..., :, :2] @ Si  # (..., 4, 2)
    xn = x + np.einsum("...ij,...j->...i", K, innov)
    n = x.shape[-1]  # 4, or 5 with the turn rate (agents/estimation/ct.py)
    IKH = (_EYE4 if n == 4 else np.eye(n)) - np.concatenate([K, np.zeros(K.shape[:-1] + (n - 2,))], axis=-1)
    Pn = IKH @ P @ np.swapaxes(IKH, -1, -2) + K @ Rm @ np.swapaxes(K, -1, -2)
    return xn, 0.5 * (Pn + np.swapaxes(Pn, -1, -2)), d2


def initial_state(z: Array, speed: Array, heading: Array, p: FilterParams) -> tuple[Array, Array]:
    """A new track at a measurement: position z (..., 2), velocity from the measured speed/heading."""
    speed, heading = np.asarray(speed, float), np.asarray(heading, float)
    x = np.concatenate([z, np.stack([speed * np.cos(heading), speed * np.sin(heading)], -1)], -1)
    diag = np.array([p.sigma_pos ** 2, p.sigma_pos ** 2, p.sigma_vel0 ** 2, p.sigma_vel0 ** 2])
    P = np.broadcast_to(np.diag(diag), x.shape[:-1] + (4, 4)).copy()
    return x, P


def position_sigma(P: Array) -> Array:
    """1-sigma position uncertainty [m]: sqrt of the larger eigenvalue of the position block."""
    a, b, d = P[..., 0, 0], P[..., 0, 1], P[..., 1, 1]
    half_tr, det = 0.5 * (a + d), a * d - b * b
    return np.sqrt(np.maximum(half_tr + np.sqrt(np.maximum(half_tr * half_tr - det, 0.0)), 0.0))
