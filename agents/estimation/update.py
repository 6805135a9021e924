"""The filter's two updates as pure functions, vectorised over leading dimensions.

The agent's FilteredTarget calls them on one track (shape ()), the batch runner on
runs x UAVs: one implementation of when a track starts, restarts, fuses or refuses, for
every model (cv, ct, imm: a track is an agents/estimation/imm.Track). A track with t_f = -inf
does not exist yet.
"""
from __future__ import annotations

import numpy as np

from agents.estimation import imm
from agents.estimation.cv import FilterParams
from agents.estimation.imm import Track
from agents.geometry import Array

STALE_OWN = 1.0  # [s] a share outside the gate is refused while our own sensor saw the target this recently


def own_update(tr: Track, t_f: Array, ok: Array, t: float, z: Array, speed: Array, heading: Array,
               p: FilterParams) -> tuple[Track, Array, Array]:
    """Own position measurement z (..., 2) (and, with measure_heading, its speed and heading) at t [s]
    where `ok`: start a track, or predict and update; a measurement outside the gate restarts the track
    there (our own sensor wins). Returns (track, t_f, restarted)."""
    has = np.isfinite(t_f)
    pred = imm.predict(tr, np.where(has, np.maximum(t - t_f, 0.0), 0.0), p)
    upd, d2 = imm.update_position(pred, z, p)
    if p.uses_heading:
        upd = imm.update_velocity(upd, speed, heading, p)
    restart = ~has | (d2 > p.gate)
    new = imm.where(restart, imm.start(z, speed, heading, p), upd) if restart.any() else upd
    return imm.where(ok, new, tr), np.where(ok, t, t_f), ok & has & restart


def share_state(x2: Array, P2: Array, mu2: Array | None, p: FilterParams) -> Track:
    """A peer's estimate as a track of this filter: per mode (x2 (..., M, n), P2 (..., M, n, n), an imm
    peer's) or one Gaussian (x2 (..., n), P2 (..., n, n)) held by every mode; a 4-state lifted (turn rate
    0, the prior's uncertainty), a 5-state cut to 4; mode probabilities of a peer without them: the chain's."""
    M = len(p.modes)
    per_mode = mu2 is not None and x2.ndim >= 2 and x2.shape[-2] == M and P2.ndim == x2.ndim + 1
    if x2.shape[-1] < p.dim:
        x2, P2 = imm.lift(x2, P2, p)
    elif x2.shape[-1] > p.dim:
        x2, P2 = x2[..., :p.dim], P2[..., :p.dim, :p.dim]
    lead = x2.shape[:-2] if per_mode else x2.shape[:-1]
    if mu2 is None or mu2.shape[-1] != M:
        mu2 = np.broadcast_to(imm.stationary(p), lead + (M,))
    mu2 = np.asarray(mu2, dtype=float)
    return Track(mu2, x2, P2) if per_mode else imm.broadcast_modes(x2, P2, mu2, p)


def fuse_share(tr: Track, t_f: Array, last_own: Array, share: Track, t2: Array, recv: Array,
               p: FilterParams) -> tuple[Track, Array, Array]:
    """A peer's track (see share_state) valid at t2 [s], where `recv`: both are brought to the later time
    and fused mode by mode by covariance intersection. Without a track we adopt it; outside the gate we
    refuse it if our own sensor saw the target within STALE_OWN, and adopt it otherwise.
    Returns (track, t_f, used)."""
    has = np.isfinite(t_f)
    tc = np.where(has, np.maximum(t_f, t2), t2)
    theirs = imm.predict(share, tc - t2, p)
    x2c, P2c = imm.combine(theirs)
    ours = imm.where(has, imm.predict(tr, np.where(has, tc - t_f, 0.0), p), theirs)
    x1, P1 = imm.combine(ours)
    innov = x2c[..., :2] - x1[..., :2]
    d2 = np.einsum("...i,...ij,...j->...", innov, np.linalg.inv(P1[..., :2, :2] + P2c[..., :2, :2]), innov)
    far = d2 > p.gate
    take = ~has | (far & (tc - last_own > STALE_OWN))
    fused = imm.fuse(ours, theirs) if (~far & ~take).any() else ours  # (where it is not wanted, unused)
    new = imm.where(take, theirs, imm.where(far, ours, fused))
    use = recv & (take | ~far)
    return imm.where(use, new, tr), np.where(use, tc, t_f), use
