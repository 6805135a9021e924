"""The filter's two updates as pure functions, vectorised over leading dimensions.

The agent's FilteredTarget calls them on one track (shape ()), the batch runner on
runs x UAVs: one implementation of when a track starts, restarts, fuses or refuses.
A track with t_f = -inf does not exist yet.
"""
from __future__ import annotations

import numpy as np

from agents.estimation.cv import FilterParams, cv_predict, initial_state, kf_update_position
from agents.estimation.fusion import covariance_intersection
from agents.geometry import Array

STALE_OWN = 1.0  # [s] a share outside the gate is refused while our own sensor saw the target this recently


def own_update(x: Array, P: Array, t_f: Array, ok: Array, t: float, z: Array, speed: Array, heading: Array,
               p: FilterParams) -> tuple[Array, Array, Array, Array]:
    """Own position measurement z (..., 2) at t [s] where `ok`: start a track, or predict and update;
    a measurement outside the gate restarts the track there (our own sensor wins).
    Returns (x, P, t_f, restarted)."""
    x0, P0 = initial_state(z, speed, heading, p)
    has = np.isfinite(t_f)
    xp, Pp = cv_predict(x, P, np.where(has, np.maximum(t - t_f, 0.0), 0.0), p.accel_psd)
    xu, Pu, d2 = kf_update_position(xp, Pp, z, p.sigma_pos)
    restart = ~has | (d2 > p.gate)
    xn = np.where(restart[..., None], x0, xu)
    Pn = np.where(restart[..., None, None], P0, Pu)
    return (np.where(ok[..., None], xn, x), np.where(ok[..., None, None], Pn, P), np.where(ok, t, t_f),
            ok & has & restart)


def fuse_share(x: Array, P: Array, t_f: Array, last_own: Array, x2: Array, P2: Array, t2: Array, recv: Array,
               p: FilterParams) -> tuple[Array, Array, Array, Array]:
    """A peer's estimate (x2, P2) valid at t2 [s], where `recv`: both are brought to the later time and
    fused by covariance intersection. Without a track we adopt it; outside the gate we refuse it if
    our own sensor saw the target within STALE_OWN, and adopt it otherwise. Returns (x, P, t_f, used)."""
    has = np.isfinite(t_f)
    tc = np.where(has, np.maximum(t_f, t2), t2)
    x2, P2 = cv_predict(x2, P2, tc - t2, p.accel_psd)
    x1, P1 = cv_predict(x, P, np.where(has, tc - t_f, 0.0), p.accel_psd)
    x1 = np.where(has[..., None], x1, x2)
    P1 = np.where(has[..., None, None], P1, P2)
    xc, Pc, _ = covariance_intersection(x1, P1, x2, P2)
    innov = x2[..., :2] - x1[..., :2]
    d2 = np.einsum("...i,...ij,...j->...", innov, np.linalg.inv(P1[..., :2, :2] + P2[..., :2, :2]), innov)
    far = d2 > p.gate
    take = ~has | (far & (tc - last_own > STALE_OWN))
    xn = np.where(take[..., None], x2, np.where(far[..., None], x1, xc))
    Pn = np.where(take[..., None, None], P2, np.where(far[..., None, None], P1, Pc))
    use = recv & (take | ~far)
    return np.where(use[..., None], xn, x), np.where(use[..., None, None], Pn, P), np.where(use, tc, t_f), use
