"""A track as an interacting multiple model (IMM) mixture: pure functions, vectorised over leading dims.

Track = (mu, x, P): mode probabilities (..., M), per-mode states (..., M, n) and covariances
(..., M, n, n) over the modes of FilterParams.modes. With one mode (cv, ct) it is that model's
Kalman filter, and nothing is mixed (the cv track computes what agents/estimation/cv.py always did);
with two (imm: CV and CT on [px, py, vx, vy, omega]) each prediction first mixes the modes through
the mode-switching chain, each update reweights them by their measurement likelihoods (Blom &
Bar-Shalom 1988). The switching is a continuous-time Markov chain with mean sojourn times
(sojourn_cv, sojourn_ct), so a prediction over any dt, however long a target stays hidden, mixes
by the same law as many short ones would on average.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from agents.estimation.ct import ct_predict, cv5_predict
from agents.estimation.cv import FilterParams, _inv2, cv_predict, initial_state, kf_update_position
from agents.estimation.fusion import covariance_intersection
from agents.geometry import Array


class Track(NamedTuple):
    mu: Array  # (..., M) mode probabilities, summing to 1
    x: Array  # (..., M, n) [m, m/s (, rad/s), world frame] per mode
    P: Array  # (..., M, n, n)


def stationary(p: FilterParams) -> Array:
    """The chain's long-run mode probabilities (M,): what a new track, or one long unseen, believes."""
    if len(p.modes) == 1:
        return np.ones(1)
    return np.array([p.sojourn_cv, p.sojourn_ct]) / (p.sojourn_cv + p.sojourn_ct)


def start(z: Array, speed: Array, heading: Array, p: FilterParams) -> Track:
    """A new track at a measurement z (..., 2): velocity from the measured speed/heading, turn rate 0."""
    x, P = initial_state(z, speed, heading, p)
    if p.dim == 5:
        x, P = lift(x, P, p)
    return broadcast_modes(x, P, np.broadcast_to(stationary(p), x.shape[:-1] + (len(p.modes),)).copy(), p)


def lift(x: Array, P: Array, p: FilterParams) -> tuple[Array, Array]:
    """A 4-state estimate as a 5-state one: turn rate 0 with the prior's uncertainty, uncorrelated."""
    x5 = np.concatenate([x, np.zeros(x.shape[:-1] + (1,))], -1)
    P5 = np.zeros(P.shape[:-2] + (5, 5))
    P5[..., :4, :4] = P
    P5[..., 4, 4] = p.sigma_turn0 ** 2
    return x5, P5


def _predict_mode(mode: str, x: Array, P: Array, dt: Array, p: FilterParams) -> tuple[Array, Array]:
    if mode == "ct":
        return ct_predict(x, P, dt, p.mode_accel_psd, p.turn_psd)
    if p.dim == 5:
        return cv5_predict(x, P, dt, p.mode_accel_psd, p.sigma_turn0)
    return cv_predict(x, P, dt, p.accel_psd)


def transition(dt: Array, p: FilterParams) -> Array:
    """Pi (..., 2, 2): P(mode j after dt | mode i now), from the sojourn times."""
    a, b = 1.0 / p.sojourn_cv, 1.0 / p.sojourn_ct  # [1/s] rates cv -> ct, ct -> cv
    e = np.exp(-(a + b) * np.asarray(dt, dtype=float))
    to_ct, to_cv = a / (a + b) * (1.0 - e), b / (a + b) * (1.0 - e)
    Pi = np.empty(e.shape + (2, 2))
    Pi[..., 0, 0], Pi[..., 0, 1], Pi[..., 1, 0], Pi[..., 1, 1] = 1.0 - to_ct, to_ct, to_cv, 1.0 - to_cv
    return Pi


def _spread(w: Array, x: Array, P: Array, centre: Array) -> Array:
    """sum_i w_i (P_i + (x_i - c)(x_i - c)') over the mode axis: the moment-matched covariance."""
    d = x - centre[..., None, :]
    return np.einsum("...i,...ijk->...jk", w, P + d[..., :, None] * d[..., None, :])


def predict(tr: Track, dt: Array, p: FilterParams) -> Track:
    """Mix the modes over dt [s] (IMM only), then predict each by its own model."""
    dt = np.asarray(dt, dtype=float)
    mu, x, P = tr
    if not dt.any() and np.all(mu > 0.0):
        return _predict_none(tr, dt, p)
    if len(p.modes) > 1:
        Pi = transition(dt, p)  # (..., i, j)
        joint = mu[..., :, None] * Pi
        c = joint.sum(-2)  # (..., j) predicted mode probabilities
        cond = joint / np.maximum(c[..., None, :], 1e-300)  # mu_{i|j}
        x0 = np.einsum("...ij,...in->...jn", cond, x)
        d = x[..., None, :, :] - x0[..., :, None, :]  # (..., j, i, n)
        P0 = np.einsum("...ij,...jiab->...jab", cond, P[..., None, :, :, :] + d[..., :, None] * d[..., None, :])
        mu, x, P = c, x0, P0
    out = [_predict_mode(m, x[..., k, :], P[..., k, :, :], dt, p) for k, m in enumerate(p.modes)]
    if len(out) == 1:
        xs, Ps = out[0][0][..., None, :], out[0][1][..., None, :, :]
    else:
        xs, Ps = np.stack([o[0] for o in out], -2), np.stack([o[1] for o in out], -3)
    return Track(np.broadcast_to(mu, np.broadcast_shapes(mu.shape, dt.shape + (len(p.modes),))), xs, Ps)


def _predict_none(tr: Track, dt: Array, p: FilterParams) -> Track:
    """predict over dt = 0 everywhere, without the arithmetic: what it gives then, to the bit. The mixing
    is the identity (no time to switch; with every mode probable, a mode is mixed only with itself), so is
    each model's step, except that the CV mode of a 5-state sets its turn rate to 0 and its spread to
    sigma_turn0, uncorrelated, as cv5_predict always does. (An agent asks for its track at the time the
    track holds three times in five: the estimate it steers on, its uncertainty and its share. The one-track
    filter, agents/estimation/single.py, calls it too.)"""
    mu, x, P = tr
    lead = np.broadcast_shapes(mu.shape[:-1], dt.shape)
    if p.dim == 5 and "cv" in p.modes:
        k = p.modes.index("cv")
        x, P = x.copy(), P.copy()
        x[..., k, 4] = 0.0
        P[..., k, 4, :] = 0.0
        P[..., k, :, 4] = 0.0
        P[..., k, 4, 4] = p.sigma_turn0 ** 2
    if lead == mu.shape[:-1]:  # (one track, or dt of the track's shape: nothing to broadcast)
        return Track(mu, x, P)
    x = np.broadcast_to(x, lead + x.shape[-2:]).copy()
    P = np.broadcast_to(P, lead + P.shape[-3:]).copy()
    return Track(np.broadcast_to(mu, lead + mu.shape[-1:]), x, P)


def combine(tr: Track) -> tuple[Array, Array]:
    """The track as one Gaussian (..., n), (..., n, n): its single mode, or the IMM's moment-matched mixture."""
    mu, x, P = tr
    if mu.shape[-1] == 1:
        return x[..., 0, :], P[..., 0, :, :]
    xc = np.einsum("...i,...in->...n", mu, x)
    return xc, _spread(mu, x, P, xc)


def _reweight(mu: Array, loglik: Array) -> Array:
    ll = loglik - loglik.max(-1, keepdims=True)
    w = mu * np.exp(ll)
    s = w.sum(-1, keepdims=True)
    if not np.all(s > 0):  # the likeliest mode is one held at probability 0: weigh in logs there (0/0 before)
        with np.errstate(divide="ignore"):
            lw = np.log(mu) + loglik
        w = np.where(s > 0, w, np.exp(lw - lw.max(-1, keepdims=True)))
        s = w.sum(-1, keepdims=True)
    return w / s


def update_position(tr: Track, z: Array, p: FilterParams) -> tuple[Track, Array]:
    """Kalman update of every mode with a position z (..., 2); (track, d2 of the combined prediction)."""
    mu, x, P = tr
    xu, Pu, d2m = kf_update_position(x, P, z[..., None, :], p.sigma_pos)
    if mu.shape[-1] == 1:
        return Track(mu, xu, Pu), d2m[..., 0]
    S = P[..., :2, :2] + p.sigma_pos ** 2 * np.eye(2)
    det = S[..., 0, 0] * S[..., 1, 1] - S[..., 0, 1] * S[..., 1, 0]
    xc, Pc = combine(tr)
    innov = z - xc[..., :2]
    Sc = Pc[..., :2, :2] + p.sigma_pos ** 2 * np.eye(2)
    d2 = np.einsum("...i,...ij,...j->...", innov, _inv2(Sc), innov)
    return Track(_reweight(mu, -0.5 * (d2m + np.log(det))), xu, Pu), d2


_erf = np.frompyfunc(math.erf, 1, 1)


def clipped_speed(v: Array, sigma: float) -> tuple[Array, Array]:
    """(d h / d v, h): h(v) [m/s] = E[max(0, v + n)], n ~ N(0, sigma^2), the mean speed reading of a sensor that
    clips its noisy speed at 0 (simworld/sensor.py), and its slope Phi(v / sigma) (>= 1/2 for v >= 0). Near
    standstill the readings average sigma sqrt(2/pi) (0.4 m/s at S4's noise) whatever the target does."""
    u = np.asarray(v, dtype=float) / sigma
    Phi = 0.5 * (1.0 + _erf(u / math.sqrt(2.0)).astype(float))
    phi = np.exp(-0.5 * u * u) / math.sqrt(2.0 * math.pi)
    return Phi, np.asarray(v) * Phi + sigma * phi


def update_velocity(tr: Track, speed: Array, heading: Array, p: FilterParams) -> Track:
    """Kalman update of every mode with the sensor's speed (...) and heading (...) (measure_heading): an
    extended Kalman update on (speed, heading) as the sensor makes them, linearised at each mode's predicted
    velocity v (speed |v|, heading psi) and written as an update of the velocity. Along v the innovation is
    (speed - h(|v|)) / h'(|v|), h the mean reading of a sensor that clips its speed at 0 (`clipped_speed`), with
    noise (sigma_speed / h')^2; across v it is |v| sin(heading - psi), with noise (v_eff sigma_heading)^2,
    v_eff = max(|v|, sigma_speed) (near standstill the heading says little, as the measurement deserves).
    Why not the measured velocity, speed x direction, as before:
    - its error across the track is speed x sin(heading error), so a fast reading pulled the heading harder (S5
      seed 13, 163.9 s: speed 2 sigma high and heading 2.6 sigma off made 0.83 m/s across the track where the
      noise model said 0.18; the turn mode went 0.49 -> 0.82 and the turn rate to -0.034 rad/s just before
      canopy A, 40 m off after it);
    - a parked target's readings average 0.4 m/s (S4's noise), and the track drove off on them (3 m in a minute).
    The frame is the predicted velocity's, not the measured one: a noise model that leans on the measured heading
    correlates R with the noise and biases the speed low (by 0.3 m/s at 2.5 m/s, S5's noise)."""
    mu, x, P = tr
    vx, vy = x[..., 2], x[..., 3]
    v = np.hypot(vx, vy)
    c, s = np.where(v > 0, vx / np.where(v > 0, v, 1.0), 1.0), np.where(v > 0, vy / np.where(v > 0, v, 1.0), 0.0)
    v_eff = np.maximum(v, p.sigma_speed)
    g, h = clipped_speed(v, p.sigma_speed)
    along, cross = (p.sigma_speed / g) ** 2, (v_eff * p.sigma_heading) ** 2
    R = np.empty(c.shape + (2, 2))
    R[..., 0, 0], R[..., 1, 1] = along * c * c + cross * s * s, along * s * s + cross * c * c
    R[..., 0, 1] = R[..., 1, 0] = (along - cross) * c * s
    S = P[..., 2:4, 2:4] + R
    Si = _inv2(S)
    d_speed = (np.asarray(speed)[..., None] - h) / g  # [m/s] along the predicted velocity
    d_cross = v * np.sin(np.asarray(heading)[..., None] - np.arctan2(s, c))  # [m/s] across it
    innov = np.stack([c * d_speed - s * d_cross, s * d_speed + c * d_cross], -1)
    K = P[..., :, 2:4] @ Si
    xu = x + np.einsum("...ij,...j->...i", K, innov)
    n = x.shape[-1]
    H = np.zeros((2, n))
    H[0, 2] = H[1, 3] = 1.0
    IKH = np.eye(n) - K @ H
    Pu = IKH @ P @ np.swapaxes(IKH, -1, -2) + K @ R @ np.swapaxes(K, -1, -2)
    Pu = 0.5 * (Pu + np.swapaxes(Pu, -1, -2))
    if mu.shape[-1] == 1:
        return Track(mu, xu, Pu)
    d2 = np.einsum("...i,...ij,...j->...", innov, Si, innov)
    det = (S[..., 0, 0] * S[..., 1, 1] - S[..., 0, 1] * S[..., 1, 0]) * (g / v_eff) ** 2  # of (speed, heading)
    return Track(_reweight(mu, -0.5 * (d2 + np.log(det))), xu, Pu)


def fuse(tr: Track, other: Track) -> Track:
    """A peer's track fused into ours mode by mode (its CV into our CV, its CT into our CT) by covariance
    intersection; the mode probabilities are blended with the same (probability-weighted) CI weight.
    Mode-matched, because fusing the peer's *combined* estimate into every mode pulls the modes together
    and the turn mode forgets its turn rate (S5 canopy C while tuning: 22.9 m against 16.1 m with no fusion)."""
    mu, x, P = tr
    xf, Pf, w = covariance_intersection(x, P, other.x, other.P)
    if mu.shape[-1] == 1:
        return Track(mu, xf, Pf)
    wbar = (mu * w).sum(-1, keepdims=True)
    m = wbar * mu + (1.0 - wbar) * other.mu
    return Track(m / m.sum(-1, keepdims=True), xf, Pf)


def broadcast_modes(x: Array, P: Array, mu: Array, p: FilterParams) -> Track:
    """One Gaussian (..., n) as a track whose every mode holds it, with mode probabilities mu (..., M)."""
    M = len(p.modes)
    return Track(mu, np.repeat(x[..., None, :], M, -2), np.repeat(P[..., None, :, :], M, -3))


def where(mask: Array, a: Track, b: Track) -> Track:
    """Element-wise choice of tracks over the leading dims: a where mask, else b."""
    m = np.asarray(mask)
    if m.ndim == 0 and a.mu.shape == b.mu.shape and a.x.shape == b.x.shape:  # one track (an agent's): a choice
        return a if m else b
    return Track(np.where(m[..., None], a.mu, b.mu), np.where(m[..., None, None], a.x, b.x),
                 np.where(m[..., None, None, None], a.P, b.P))


def empty(lead: tuple[int, ...], p: FilterParams) -> Track:
    """A placeholder track (the caller's t = -inf says there is none)."""
    M, n = len(p.modes), p.dim
    return Track(np.broadcast_to(stationary(p), lead + (M,)).copy(), np.zeros(lead + (M, n)),
                 np.broadcast_to(np.eye(n), lead + (M, n, n)).copy())


def turn_rate(x: Array) -> Array:
    """The estimate's turn rate [rad/s] (0 for a 4-state)."""
    return x[..., 4] if x.shape[-1] == 5 else np.zeros(x.shape[:-1])


__all__ = ["Track", "start", "lift", "predict", "combine", "update_position", "update_velocity", "fuse", "where",
           "broadcast_modes", "empty", "stationary", "transition", "turn_rate"]
