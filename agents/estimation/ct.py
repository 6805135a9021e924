"""Coordinated-turn target model (nearly constant turn rate): pure functions, vectorised over leading dims.

State x = [px, py, vx, vy, omega] (..., 5) [m, m/s, rad/s, world frame]; covariance P (..., 5, 5).
The velocity turns at omega while its magnitude stays; the mean is propagated exactly, the
covariance through the Jacobian (an extended Kalman filter; Bar-Shalom, Li & Kirubarajan 2001,
sect. 11.7). Process noise: white acceleration of psd q [m^2/s^3] per axis, as the CV model,
plus a random walk of the turn rate of psd q_w [rad^2/s^3].

Also here: the CV model on the same 5-state (turn rate 0), so that an IMM mixes the two on one state.
"""
from __future__ import annotations

import numpy as np

from agents.estimation.cv import accel_noise, cv_predict
from agents.geometry import Array

SMALL_TURN = 1e-4  # [rad] below |omega dt| series expansions replace sin(wT)/w and friends (no 0/0)


def _turn_terms(w: Array, T: Array) -> tuple[Array, ...]:
    """sin(wT)/w, (1 - cos wT)/w, their derivatives in w, sin wT and cos wT."""
    wT = w * T
    small = np.abs(wT) < SMALL_TURN
    ws = np.where(small, 1.0, w)  # a safe divisor; where small, the series are used instead
    sn, cs = np.sin(wT), np.cos(wT)
    a = np.where(small, T - w * w * T**3 / 6.0, sn / ws)
    b = np.where(small, w * T * T / 2.0, (1.0 - cs) / ws)
    da = np.where(small, -w * T**3 / 3.0, (T * cs * ws - sn) / (ws * ws))
    db = np.where(small, T * T / 2.0 - w * w * T**4 / 8.0, (T * sn * ws - (1.0 - cs)) / (ws * ws))
    return a, b, da, db, sn, cs


def _noise(T: Array, q: float, q_w: float, shape: tuple[int, ...]) -> Array:
    Q = np.zeros(shape)
    Q[..., :4, :4] = accel_noise(T, q)
    Q[..., 4, 4] = q_w * T
    return Q


def ct_predict(x: Array, P: Array, dt: Array, q: float, q_w: float) -> tuple[Array, Array]:
    """Predict (x, P) of the coordinated-turn model forward by dt [s] (..., broadcast); dt = 0 leaves them."""
    T = np.asarray(dt, dtype=float)
    vx, vy, w = x[..., 2], x[..., 3], x[..., 4]
    a, b, da, db, sn, cs = _turn_terms(w, T)
    xp = np.stack([x[..., 0] + a * vx - b * vy, x[..., 1] + b * vx + a * vy,
                   cs * vx - sn * vy, sn * vx + cs * vy, w + 0.0 * T], -1)
    F = np.zeros(xp.shape + (5,))
    F[..., 0, 0] = F[..., 1, 1] = F[..., 4, 4] = 1.0
    F[..., 0, 2], F[..., 0, 3], F[..., 0, 4] = a, -b, da * vx - db * vy
    F[..., 1, 2], F[..., 1, 3], F[..., 1, 4] = b, a, db * vx + da * vy
    F[..., 2, 2], F[..., 2, 3], F[..., 2, 4] = cs, -sn, -T * (sn * vx + cs * vy)
    F[..., 3, 2], F[..., 3, 3], F[..., 3, 4] = sn, cs, T * (cs * vx - sn * vy)
    return xp, F @ P @ np.swapaxes(F, -1, -2) + _noise(T, q, q_w, F.shape)


def cv5_predict(x: Array, P: Array, dt: Array, q: float, sigma_turn: float) -> tuple[Array, Array]:
    """The constant-velocity model on the 5-state, as an IMM's straight mode: [px, py, vx, vy] as
    cv_predict, and the turn rate 0, uncorrelated, with the spread of turn rates the target may
    start turning at (std sigma_turn [rad/s]). Mixed into the turn mode, that prior is what lets the
    turn rate be learnt within seconds of a turn's start, however long the target drove straight."""
    T = np.asarray(dt, dtype=float)
    x4, P4 = cv_predict(x[..., :4], P[..., :4, :4], T, q)
    lead = np.broadcast_shapes(x4.shape[:-1], P4.shape[:-2])
    xp = np.concatenate([np.broadcast_to(x4, lead + (4,)), np.zeros(lead + (1,))], -1)
    Pp = np.zeros(lead + (5, 5))
    Pp[..., :4, :4] = P4
    Pp[..., 4, 4] = sigma_turn ** 2
    return xp, Pp
