"""Desired-velocity fields, as pure functions of the geometry (SPEC sect. 2).

Every function broadcasts over leading dimensions, so one call can evaluate one UAV
or a batch of UAVs x runs. Notation:
    rel    (..., 2)  UAV position relative to the target, p_i - p_t   [m, world frame]
    vel_t  (..., 2)  target velocity estimate                        [m/s, world frame]
    theta  (...)     LOS angle from the UAV to the target            [rad]
    peers  (..., m)  LOS angles theta_j of neighbours, adjacency a_ij, offsets Delta_ij
The result is the desired ground velocity V_i (..., 2) [m/s, world frame].
"""
from __future__ import annotations

import numpy as np

from agents.geometry import Array, clamp, smoothstep, stack_last, sum_last, wrap
from agents.guidance.params import GuidanceParams


def los_frame(rel: Array, direction: int) -> tuple[Array, Array, Array, Array]:
    """Range r [m], LOS angle theta [rad], LOS unit vector and circling unit vector.

    The circling vector is the LOS rotated by -90 deg for CCW ([sin, -cos]), +90 deg for CW.
    """
    r = np.hypot(rel[..., 0], rel[..., 1])
    theta = np.arctan2(-rel[..., 1], -rel[..., 0])
    c, s = np.cos(theta), np.sin(theta)
    los = stack_last(c, s)
    circ = direction * stack_last(s, -c)
    return r, theta, los, circ


def smoothing_lambda(e: Array, mu: float) -> Array:
    """lambda(e) = 2 / (1 + exp(|e|/mu)): 1 on the circle, -> 0 far away (SPEC's corrected form)."""
    x = np.minimum(np.abs(e) / mu, 700.0)  # exp overflow guard; lambda is ~0 there anyway
    return 2.0 / (1.0 + np.exp(x))


def paper_lambda(e: Array, mu: float) -> Array:
    """lambda as printed in the paper: 1 / (exp(1/|e/mu|) + 1) (-> 0 on the circle, 1/2 far away)."""
    with np.errstate(divide="ignore", over="ignore"):
        x = np.minimum(mu / np.abs(e), 700.0)
    return 1.0 / (np.exp(x) + 1.0)


def consensus_omega(theta: Array, theta_peers: Array, adj: Array, delta: Array) -> Array:
    """Phase consensus omega_c,i = -sum_j a_ij sin(theta_i - theta_j - Delta_ij) [-]."""
    err = theta[..., None] - theta_peers - delta
    return -sum_last(adj * np.sin(err))


def phase_errors(theta: Array, theta_peers: Array, adj: Array, delta: Array) -> Array:
    """Adjacency-weighted mean wrapped phase error to the neighbours [rad] (0 when alone)."""
    err = wrap(theta[..., None] - theta_peers - delta)
    deg = sum_last(adj)
    return np.where(deg > 0, sum_last(adj * err) / np.maximum(deg, 1e-12), 0.0)


def holdable_circling_speed(target_speed: Array, p: GuidanceParams) -> Array:
    """Relative circling speed u [m/s] to fly around a target moving at w [m/s].

    Circling at u relative to the target, the ground heading turns fastest where the UAV
    flies against the target: rate u^2 / (R (u - w)), with ground speed u - w there.
    * Holdable: with A = turn_margin * omega_max * R, rate <= A / R for u up to the larger
      root of u^2 - A u + A w = 0, u_hi = (A + sqrt(A^2 - 4 A w)) / 2, provided the ground
      speed there, u - w, is at least v_min. Then u = u_hi (A at w = 0).
    * Not holdable (w large): keep the ground speed flyable, u in [w + v_min, v_max - w], and
      take the u that minimises the turn-rate excess there (u = 2 w, clipped). The error
      then grows smoothly with w instead of the UAV stalling against the target.
    The two branches meet where u_hi = w + v_min, so the speed is continuous in w.
    """
    lim = p.limits
    A = p.turn_margin * lim.omega_max * p.radius
    w = np.asarray(target_speed, dtype=float)
    disc = A * A - 4.0 * A * w
    u_hi = 0.5 * (A + np.sqrt(np.maximum(disc, 0.0)))
    lo = w + lim.v_min
    hi = np.maximum(lim.v_max - w, lo)
    return np.where((disc >= 0.0) & (u_hi >= lo), u_hi, clamp(2.0 * w, lo, hi))


def fast_weight(target_speed: Array, p: GuidanceParams) -> Array:
    """sigma(w) in [0, 1]: how far the VVF has traded circling for station keeping (smoothstep over
    [fast_lo, fast_hi] of the target speed w [m/s]; 0 below, 1 above)."""
    x = clamp((np.asarray(target_speed, dtype=float) - p.fast_lo) / max(p.fast_hi - p.fast_lo, 1e-9), 0.0, 1.0)
    return smoothstep(x)


def below_v_min(target_speed: Array, p: GuidanceParams) -> Array:
    """1 while a UAV beside the target has no speed to spare to correct its range with: a target slower than v_min
    (the UAV cannot just fly beside it) and up to v_min itself (it can, but only as fast as the target: a UAV ahead
    of it could never fall back); 0 from v_min + 0.2 m/s on, where it can fly slower than the target (a linear
    ramp in between)."""
    return 1.0 - clamp((np.asarray(target_speed, dtype=float) - p.limits.v_min) / 0.2, 0.0, 1.0)


def station_weight(target_speed: Array, p: GuidanceParams) -> Array:
    """How far a UAV holds a station (and weaves there) rather than circles: fast_weight while the target is
    not faster than v_min; 0 from v_min + 0.2 m/s on, where it flies beside the target where it is. The field
    and guidance_step both take it from here."""
    return fast_weight(target_speed, p) * below_v_min(target_speed, p)


def station(theta: Array, vel_t: Array, theta_peers: Array, adj: Array, delta: Array, p: GuidanceParams) -> tuple[Array, Array]:
    """This UAV's station on the target's track: its LOS angle theta_s [rad] and how far past it we are, phi [rad].

    Stations: LOS angles chi_t + 2 pi k / n (chi_t the target's course; k = 0 behind the target,
    for two UAVs the other ahead of it). Which one is ours follows from the formation's phase as
    we and our neighbours see it, circmean(theta_i, theta_j + Delta_ij): every UAV computes the
    same phase up to its own offset, so they pick different stations, consistent with the
    consensus. phi > 0: past it in the circling direction.
    """
    chi = np.arctan2(vel_t[..., 1], vel_t[..., 0])
    n = 1.0 + sum_last(adj)
    phase = np.arctan2(np.sin(theta) + sum_last(adj * np.sin(theta_peers + delta)),
                       np.cos(theta) + sum_last(adj * np.cos(theta_peers + delta)))
    theta_s = chi + np.round(wrap(phase - chi) * n / (2.0 * np.pi)) * 2.0 * np.pi / n
    return theta_s, p.direction * wrap(theta - theta_s)


def station_speed(phi: Array, v_circ: Array, p: GuidanceParams) -> Array:
    """Tangential speed [m/s, along CIRC] that takes a UAV phi [rad] past its station back to it: the
    circling speed until within station_band, then a ramp to rest on it."""
    return v_circ * clamp(-phi / p.station_band, -1.0, 1.0)


def weave_velocity(V: Array, theta: Array, vel_t: Array, p: GuidanceParams) -> Array:
    """The field's velocity V (..., 2) [m/s, world frame], made flyable where it is slower than v_min.

    Holding a station beside a target slower than v_min, the UAV cannot fly V. The speed it has in
    excess goes along the circle's tangent (the one direction that leaves the range unchanged to
    first order): V + alpha CIRC with |V + alpha CIRC| = v_min, on the side the field's own
    tangential motion relative to the target points to. That motion changes sign at the station,
    so the UAV turns back each time it crosses it: a bang-bang weave along the circle. It is
    weighted by |cos(theta - chi_t)|: ahead of and behind the target the tangent runs across the
    track (a sideways swing the UAV can always fly); abeam it runs along it, where a swing would
    have to be a reversal.
    """
    cx, cy = p.direction * np.sin(theta), -p.direction * np.cos(theta)  # CIRC
    vc = V[..., 0] * cx + V[..., 1] * cy
    side = np.where((V[..., 0] - vel_t[..., 0]) * cx + (V[..., 1] - vel_t[..., 1]) * cy >= 0.0, 1.0, -1.0)
    vv = V[..., 0] ** 2 + V[..., 1] ** 2
    # |V + alpha c|^2 = v_min^2: alpha^2 + 2 vc alpha + |V|^2 - v_min^2 = 0, one root of each sign while |V| < v_min
    root = np.sqrt(np.maximum(vc * vc - vv + p.limits.v_min**2, 0.0))
    alpha = np.where(vv < p.limits.v_min**2, -vc + side * root, 0.0)
    chi = np.arctan2(vel_t[..., 1], vel_t[..., 0])
    alpha = alpha * np.abs(np.cos(theta - chi))
    return stack_last(V[..., 0] + alpha * cx, V[..., 1] + alpha * cy)


def vvf_velocity(
    rel: Array,
    vel_t: Array,
    integral: Array,
    theta_peers: Array,
    adj: Array,
    delta: Array,
    p: GuidanceParams,
    push: Array | None = None,
    approach_consensus: bool = False,
    hold: Array | None = None,
) -> Array:
    """Flyable VVF: V = V_t + v_a LOS + (v_e + v_c) CIRC, with the changes SPEC sect. 2 asks for.

    Changes to the printed law, each next to the term it modifies:
    * v_a: PI saturated smoothly, va_max * tanh((Kp e + Ki I) / va_max), so far from the
      circle the field does not dive radially at the speed limit.
    * outside the circle the field is blended (weight 1 - lambda) with the tangent-line
      field: direction along the tangent from the UAV to the circle (angle asin(R/r) off
      the LOS), relative speed from a braking schedule sqrt(v_cruise^2 + 2 a_plan d) capped at
      v_max, d = sqrt(r^2 - R^2) the tangent length. This is what the Dubins-like bound path
      does (head for the tangent, use the speed range, arrive tangentially at v_cruise); at
      r = R its components are exactly (0, v_cruise), so it joins the circling term smoothly.
    * v_e: lambda * min(v_cruise, u_hold(|v_t|)): the circling speed relative to the target is
      lowered to what the yaw limit can hold around a moving target (see
      holdable_circling_speed); otherwise the vehicle saturates on the side where it flies
      against the target's motion, a different side for each UAV, which shows up as a
      periodic phase error the consensus has to fight.
    * v_c: k_coord * lambda * omega_c * r, saturated smoothly at vc_max; its sign follows the
      circling direction so the phase error is driven to 0 for CW and CCW alike.
    * fast targets: beyond the speed where the circle can be held (holdable_circling_speed), the
      circling is given up, by fast_weight(|v_t|). While the target is slower than v_min the UAVs
      circle on to stations on its track (ahead of and behind it, station_speed) and stop there,
      where guidance_step weaves along the circle's tangent; from v_min on they fly beside the
      target wherever they are (no tangential term: exact).
    * occlusion-aware approach (not in the paper; phasing.Approach): `push` [m/s] (...), the tangential speed
      that moves a UAV out of an obstacle's shadow, added on the way in only (weight 1 - lambda, from 20 m
      outside the circle, full from 100 m); `approach_consensus` drops lambda from v_c, so the consensus
      spreads the UAVs before they reach the circle; `hold` [m/s] (...), the tangential speed that slows a UAV
      before a shadow while every peer is blind (phasing.shadow_hold), added everywhere, on the circle too.
    """
    # los_frame by components (the same arithmetic, without building the (..., 2) unit vectors)
    r = np.hypot(rel[..., 0], rel[..., 1])
    theta = np.arctan2(-rel[..., 1], -rel[..., 0])
    cs, sn = np.cos(theta), np.sin(theta)
    e = r - p.radius
    lam = smoothing_lambda(e, p.mu)
    v_pi = p.va_max * np.tanh((p.kp * e + p.ki * integral) / p.va_max)
    w_t = np.hypot(vel_t[..., 0], vel_t[..., 1])
    v_circ = np.minimum(p.v_cruise, holdable_circling_speed(w_t, p))

    outside = e > 0.0
    d = np.sqrt(np.maximum(r * r - p.radius * p.radius, 0.0))
    s = np.minimum(p.limits.v_max, np.sqrt(v_circ**2 + 2.0 * p.a_plan * d))
    r_safe = np.maximum(r, 1e-9)
    tan_a = s * d / r_safe
    tan_e = s * p.radius / r_safe

    v_a = np.where(outside, lam * v_pi + (1.0 - lam) * tan_a, v_pi)
    v_e = np.where(outside, lam * v_circ + (1.0 - lam) * tan_e, lam * v_circ)
    sigma = fast_weight(w_t, p)
    if (sigma > 0.0).any():  # a fast target (the scenarios' slow ones never pay for this): keep a station instead
        _, phi = station(theta, vel_t, theta_peers, adj, delta, p)
        v_e = (1.0 - sigma) * v_e + station_weight(w_t, p) * lam * station_speed(phi, v_circ, p)

    w_c = consensus_omega(theta, theta_peers, adj, delta)
    # occlusion-aware approach: the consensus spreads the UAVs on the way in (lambda weights it to the circle)
    v_c_raw = p.direction * p.k_coord * (1.0 if approach_consensus else lam) * w_c * r
    v_c = p.vc_max * np.tanh(v_c_raw / p.vc_max)

    w = v_e + v_c
    if push is not None:  # occlusion-aware approach (phasing.shadow_push): out of the shadows on the way in, not on the circle
        w = w + p.direction * push * (1.0 - lam) * clamp((e - 20.0) / 80.0, 0.0, 1.0)
    if hold is not None:  # occlusion-aware hold (phasing.shadow_hold): not into a shadow while every peer is blind
        w = w + p.direction * hold

    # = vel_t + v_a LOS + w CIRC, LOS = [cos, sin], CIRC = direction [sin, -cos]
    return stack_last(vel_t[..., 0] + v_a * cs + w * (p.direction * sn), vel_t[..., 1] + v_a * sn + w * (p.direction * -cs))


def paper_velocity(
    rel: Array,
    vel_t: Array,
    integral: Array,
    theta_peers: Array,
    adj: Array,
    delta: Array,
    p: GuidanceParams,
) -> Array:
    """The law exactly as printed (paper Eqs. 7-13): unsaturated PI, printed lambda, v_c = lambda w_c r."""
    r, theta, los, circ = los_frame(rel, p.direction)
    e = r - p.radius
    lam = paper_lambda(e, p.mu)
    v_a = p.kp * e + p.ki * integral
    v_e = lam * p.v_cruise
    v_c = p.direction * lam * consensus_omega(theta, theta_peers, adj, delta) * r
    return vel_t + v_a[..., None] * los + (v_e + v_c)[..., None] * circ


def lvf_velocity(rel: Array, vel_t: Array, v0: Array, c: float, p: GuidanceParams) -> Array:
    """c-parameterised Lyapunov vector field (c = 2: Frew's LVF) plus target velocity.

        u = -v0 / (r sqrt(r^4 + (c^2 - 2) r^2 R^2 + R^4)) [(r^2-R^2) x + c r R y, (r^2-R^2) y - c r R x]

    |u| = v0 for every c. The sign of the circulation terms follows `direction`.
    """
    x, y = rel[..., 0], rel[..., 1]
    r = np.maximum(np.hypot(x, y), 1e-9)
    R = p.radius
    k = c * r * R * p.direction
    q = r * r - R * R
    den = r * np.sqrt(r**4 + (c * c - 2.0) * r * r * R * R + R**4)
    gain = -v0 / den
    u = stack_last(gain * (q * x + k * y), gain * (q * y - k * x))
    return vel_t + u


def lvf_phase_speed(theta: Array, theta_peers: Array, adj: Array, delta: Array, p: GuidanceParams) -> Array:
    """Frew's phase keeping by speed: v0_i = v0 (1 - k dir mean_j wrap(theta_i - theta_j - Delta_ij) / pi) [m/s]."""
    return p.lvf_v0 * (1.0 - p.lvf_k * p.direction * phase_errors(theta, theta_peers, adj, delta) / np.pi)
