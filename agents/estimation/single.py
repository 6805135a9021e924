"""One track on Python floats and unbatched arrays: the agent's twin of update.py's two updates.

The vectorised functions (update.py over imm.py, ct.py, cv.py) stay the definitions; the batch runner
calls them on runs x UAVs. An agent holds one track, and on one track numpy's per-call cost was most of
the filter's work: the vectorised code chooses with `np.where`, broadcasts and stacks, ~1-2 us a call on
0-d arrays, some 300 calls per tick (S4 in-process: a UAV's filter ~1 ms a tick, the rest of its
step ~0.1 ms). Here the scalars (turn terms, the mode chain, likelihoods, choices) are Python floats
and branches, the matrices unbatched numpy arrays (one 5x5 product is ~1 us either way). The track is
the same imm.Track (mu (M,), x (M, n), P (M, n, n)), so shares, tests and the batch read it alike.
The algebra is the same (the Joseph update, the same chain, covariance intersection mode by mode);
the rounding is not, so results agree with the vectorised ones to ~1e-12, not to the bit
(tests/test_estimation.py holds the two together over random tracks).
"""
from __future__ import annotations

import functools
import math

import numpy as np

from agents.estimation import imm
from agents.estimation.cv import FilterParams, _EYE4, _SHIFT, accel_noise
from agents.estimation.fusion import covariance_intersection
from agents.estimation.imm import Track
from agents.estimation.update import STALE_OWN
from agents.geometry import Array

_EYE5 = np.eye(5)
_NO_TIME = np.zeros(())  # [s] a step of 0 s, as imm._predict_none takes it
_SQRT2 = math.sqrt(2.0)
_SQRT2PI = math.sqrt(2.0 * math.pi)


@functools.lru_cache(maxsize=64)
def _cv_matrices(T: float, q: float) -> tuple[Array, Array]:
    """(F, Q) of the 4-state CV step over T [s]: an agent predicts over a few recurring dt (its tick, the
    sensor's period), and building them is most of a step's numpy calls. Read-only: callers never write."""
    F, Q = _EYE4 + T * _SHIFT, accel_noise(np.asarray(T), q)
    F.flags.writeable = Q.flags.writeable = False
    return F, Q


@functools.lru_cache(maxsize=64)
def _ct_noise(T: float, q: float, q_w: float) -> Array:
    Q = np.zeros((5, 5))
    Q[:4, :4], Q[4, 4] = accel_noise(np.asarray(T), q), q_w * T
    Q.flags.writeable = False
    return Q


def _outer(d: Array) -> Array:
    return d[:, None] * d[None, :]


def _cv4(x: Array, P: Array, T: float, q: float) -> tuple[Array, Array]:
    F, Q = _cv_matrices(T, q)
    return F @ x, F @ P @ F.T + Q


def _cv5(x: Array, P: Array, T: float, q: float, sigma_turn: float) -> tuple[Array, Array]:
    """ct.cv5_predict: the 4-state's step, the turn rate 0 with the prior's spread, uncorrelated."""
    x4, P4 = _cv4(x[:4], P[:4, :4], T, q)
    xp, Pp = np.zeros(5), np.zeros((5, 5))
    xp[:4], Pp[:4, :4], Pp[4, 4] = x4, P4, sigma_turn ** 2
    return xp, Pp


def _ct(x: Array, P: Array, T: float, q: float, q_w: float) -> tuple[Array, Array]:
    """ct.ct_predict: the mean exactly, the covariance through the Jacobian."""
    px, py, vx, vy, w = (float(v) for v in x)
    wT = w * T
    sn, cs = math.sin(wT), math.cos(wT)
    if abs(wT) < 1e-4:  # ct.SMALL_TURN: the series, no 0/0
        a, b = T - w * w * T**3 / 6.0, w * T * T / 2.0
        da, db = -w * T**3 / 3.0, T * T / 2.0 - w * w * T**4 / 8.0
    else:
        a, b = sn / w, (1.0 - cs) / w
        da, db = (T * cs * w - sn) / (w * w), (T * sn * w - (1.0 - cs)) / (w * w)
    xp = np.array([px + a * vx - b * vy, py + b * vx + a * vy, cs * vx - sn * vy, sn * vx + cs * vy, w])
    F = np.array([[1.0, 0.0, a, -b, da * vx - db * vy], [0.0, 1.0, b, a, db * vx + da * vy],
                  [0.0, 0.0, cs, -sn, -T * (sn * vx + cs * vy)], [0.0, 0.0, sn, cs, T * (cs * vx - sn * vy)],
                  [0.0, 0.0, 0.0, 0.0, 1.0]])
    return xp, F @ P @ F.T + _ct_noise(T, q, q_w)


def _predict_mode(mode: str, x: Array, P: Array, T: float, p: FilterParams) -> tuple[Array, Array]:
    if mode == "ct":
        return _ct(x, P, T, p.mode_accel_psd, p.turn_psd)
    if p.dim == 5:
        return _cv5(x, P, T, p.mode_accel_psd, p.sigma_turn0)
    return _cv4(x, P, T, p.accel_psd)


def predict(tr: Track, dt: float, p: FilterParams) -> Track:
    """imm.predict of one track over dt [s]: mix the modes through the chain, then each by its model."""
    mu, x, P = tr
    M = len(p.modes)
    if dt == 0.0 and all(m > 0.0 for m in mu):  # the CV mode's turn-rate reset is all a step of 0 s does
        return imm._predict_none(tr, _NO_TIME, p)
    if M > 1:  # imm.transition and the mixing, on floats
        a, b = 1.0 / p.sojourn_cv, 1.0 / p.sojourn_ct
        e = math.exp(-(a + b) * dt)
        to_ct, to_cv = a / (a + b) * (1.0 - e), b / (a + b) * (1.0 - e)
        m0, m1 = float(mu[0]), float(mu[1])
        joint = ((m0 * (1.0 - to_ct), m0 * to_ct), (m1 * to_cv, m1 * (1.0 - to_cv)))  # [i][j]
        c = (joint[0][0] + joint[1][0], joint[0][1] + joint[1][1])
        x0, P0 = np.empty_like(x), np.empty_like(P)
        DD = _outer(x[0] - x[1])
        for j in range(2):
            w0, w1 = joint[0][j] / max(c[j], 1e-300), joint[1][j] / max(c[j], 1e-300)  # mu_{i|j}
            x0[j] = w0 * x[0] + w1 * x[1]
            P0[j] = w0 * P[0] + w1 * P[1] + (w0 * w1) * DD  # _spread's sum, with w0 + w1 = 1
        mu, x, P = np.array(c), x0, P0
    xs, Ps = np.empty_like(x), np.empty_like(P)
    for k, mode in enumerate(p.modes):
        xs[k], Ps[k] = _predict_mode(mode, x[k], P[k], dt, p)
    return Track(mu, xs, Ps)


def combine(tr: Track) -> tuple[Array, Array]:
    """imm.combine of one track: its single mode, or the moment-matched mixture."""
    mu, x, P = tr
    if len(mu) == 1:
        return x[0], P[0]
    m0, m1 = float(mu[0]), float(mu[1])
    # sum_i m_i (P_i + d_i d_i'), d_i = x_i - xc: with m0 + m1 = 1, d_0 = m1 D and d_1 = -m0 D, D = x_0 - x_1
    return m0 * x[0] + m1 * x[1], m0 * P[0] + m1 * P[1] + (m0 * m1) * _outer(x[0] - x[1])


def _inv2(a: float, b: float, c: float, d: float) -> tuple[float, float, float, float, float]:
    """(inverse entries, determinant) of [[a, b], [c, d]]."""
    det = a * d - b * c
    return d / det, -b / det, -c / det, a / det, det


def _reweight(mu: Array, loglik: list[float]) -> Array:
    top = max(loglik)
    w = [float(m) * math.exp(ll - top) for m, ll in zip(mu, loglik)]
    s = sum(w)
    if not s > 0.0:  # imm._reweight: the likeliest mode is one held at probability 0, so weigh in logs
        lw = [math.log(m) + ll if m > 0.0 else -math.inf for m, ll in zip(mu, loglik)]
        w = [math.exp(v - max(lw)) for v in lw]
        s = sum(w)
    return np.array([v / s for v in w])


def _joseph(P: Array, K: Array, cols: slice, R: Array) -> Array:
    """(I - K H) P (I - K H)' + K R K' for H selecting `cols` of the state, symmetrised."""
    IKH = (_EYE4 if P.shape[0] == 4 else _EYE5).copy()
    IKH[:, cols] -= K
    Pu = IKH @ P @ IKH.T + K @ R @ K.T
    return 0.5 * (Pu + Pu.T)


def update_position(tr: Track, z: tuple[float, float], p: FilterParams) -> tuple[Track, float]:
    """imm.update_position of one track with a position z [m]: (track, d2 of the combined prediction)."""
    mu, x, P = tr
    r = p.sigma_pos ** 2
    R = r * _EYE4[:2, :2]
    xs, Ps, loglik = np.empty_like(x), np.empty_like(P), []
    d2 = 0.0
    for k in range(len(mu)):
        i00, i01, i10, i11, det = _inv2(P[k, 0, 0] + r, P[k, 0, 1], P[k, 1, 0], P[k, 1, 1] + r)
        e0, e1 = z[0] - x[k, 0], z[1] - x[k, 1]
        d2 = e0 * (i00 * e0 + i01 * e1) + e1 * (i10 * e0 + i11 * e1)
        K = P[k, :, :2] @ np.array([[i00, i01], [i10, i11]])
        xs[k] = x[k] + K @ np.array([e0, e1])
        Ps[k] = _joseph(P[k], K, slice(0, 2), R)
        loglik.append(-0.5 * (d2 + math.log(det)))
    if len(mu) == 1:
        return Track(mu, xs, Ps), float(d2)
    xc, Pc = combine(tr)
    i00, i01, i10, i11, _ = _inv2(Pc[0, 0] + r, Pc[0, 1], Pc[1, 0], Pc[1, 1] + r)
    e0, e1 = z[0] - xc[0], z[1] - xc[1]
    d2 = e0 * (i00 * e0 + i01 * e1) + e1 * (i10 * e0 + i11 * e1)
    return Track(_reweight(mu, loglik), xs, Ps), float(d2)


def update_velocity(tr: Track, speed: float, heading: float, p: FilterParams) -> Track:
    """imm.update_velocity of one track: the sensor's (speed, heading), linearised at each mode's velocity."""
    mu, x, P = tr
    sg = p.sigma_speed
    xs, Ps, loglik = np.empty_like(x), np.empty_like(P), []
    for k in range(len(mu)):
        vx, vy = float(x[k, 2]), float(x[k, 3])
        v = math.hypot(vx, vy)
        c, s = (vx / v, vy / v) if v > 0 else (1.0, 0.0)
        v_eff = max(v, sg)
        u = v / sg  # imm.clipped_speed
        g = 0.5 * (1.0 + math.erf(u / _SQRT2))
        h = v * g + sg * math.exp(-0.5 * u * u) / _SQRT2PI
        along, cross = (sg / g) ** 2, (v_eff * p.sigma_heading) ** 2
        r00, r11, r01 = along * c * c + cross * s * s, along * s * s + cross * c * c, (along - cross) * c * s
        i00, i01, i10, i11, det = _inv2(P[k, 2, 2] + r00, P[k, 2, 3] + r01, P[k, 3, 2] + r01, P[k, 3, 3] + r11)
        d_speed = (speed - h) / g  # [m/s] along the predicted velocity
        d_cross = v * math.sin(heading - math.atan2(s, c))  # [m/s] across it
        e0, e1 = c * d_speed - s * d_cross, s * d_speed + c * d_cross
        K = P[k, :, 2:4] @ np.array([[i00, i01], [i10, i11]])
        xs[k] = x[k] + K @ np.array([e0, e1])
        Ps[k] = _joseph(P[k], K, slice(2, 4), np.array([[r00, r01], [r01, r11]]))
        d2 = e0 * (i00 * e0 + i01 * e1) + e1 * (i10 * e0 + i11 * e1)
        loglik.append(-0.5 * (d2 + math.log(det * (g / v_eff) ** 2)))
    if len(mu) == 1:
        return Track(mu, xs, Ps)
    return Track(_reweight(mu, loglik), xs, Ps)


def own_update(tr: Track, t_f: float, t: float, z: tuple[float, float], speed: float, heading: float,
               p: FilterParams) -> tuple[Track, float, bool]:
    """update.own_update of one track (t_f = -inf: none yet): (track, t_f, restarted)."""
    if not math.isfinite(t_f):
        return _start(z, speed, heading, p), t, False
    upd, d2 = update_position(predict(tr, max(t - t_f, 0.0), p), z, p)
    if p.uses_heading:
        upd = update_velocity(upd, speed, heading, p)
    if d2 > p.gate:  # our own sensor wins: the track restarts there
        return _start(z, speed, heading, p), t, True
    return upd, t, False


def _start(z: tuple[float, float], speed: float, heading: float, p: FilterParams) -> Track:
    return imm.start(np.array(z, dtype=float), np.array(speed), np.array(heading), p)


def fuse_share(tr: Track, t_f: float, last_own: float, share: Track, t2: float,
               p: FilterParams) -> tuple[Track, float, bool]:
    """update.fuse_share of one track with a peer's track (update.share_state) valid at t2 [s]:
    (track, t_f, used)."""
    has = math.isfinite(t_f)
    tc = max(t_f, t2) if has else t2
    theirs = predict(share, tc - t2, p)
    if not has:
        return theirs, tc, True
    ours = predict(tr, tc - t_f, p)
    x1, P1 = combine(ours)
    x2, P2 = combine(theirs)
    i00, i01, i10, i11, _ = _inv2(P1[0, 0] + P2[0, 0], P1[0, 1] + P2[0, 1], P1[1, 0] + P2[1, 0], P1[1, 1] + P2[1, 1])
    e0, e1 = float(x2[0] - x1[0]), float(x2[1] - x1[1])
    if e0 * (i00 * e0 + i01 * e1) + e1 * (i10 * e0 + i11 * e1) > p.gate:  # outside the gate
        if tc - last_own > STALE_OWN:
            return theirs, tc, True  # our sensor has not seen it lately: adopt theirs
        return tr, t_f, False
    return fuse(ours, theirs), tc, True


def fuse(tr: Track, other: Track) -> Track:
    """imm.fuse of one track: mode by mode by covariance intersection, the mode probabilities blended."""
    mu, x, P = tr
    xf, Pf, w = covariance_intersection(x, P, other.x, other.P)
    if len(mu) == 1:
        return Track(mu, xf, Pf)
    wbar = float(mu[0] * w[0] + mu[1] * w[1])
    m = [wbar * float(a) + (1.0 - wbar) * float(b) for a, b in zip(mu, other.mu)]
    s = m[0] + m[1]
    return Track(np.array([m[0] / s, m[1] / s]), xf, Pf)


__all__ = ["predict", "combine", "update_position", "update_velocity", "own_update", "fuse_share", "fuse"]
