"""The VVF's guidance tick for one UAV on Python floats: the agent's hot path.

`laws.guidance_step` over numpy arrays is the law's definition (and what the batch runner flies).
On one UAV a numpy operation costs ~1.9 us against ~36 ns on floats (timeit, docs/DESIGN.md), and
guidance_step was ~65 % of the agent's 135 us step (cProfile of bench_agent_tick). This module is the same
arithmetic, in the same order, with `math` on floats, for the case every scenario's agents fly
most: the VVF, no wind estimate in the commands, no occlusion-aware approach, a target slower than
the fast-target switch. `eligible` says when it applies; the agent falls back to guidance_step
otherwise. tests/test_guidance.py checks the two agree over random states, on and off the circle
(within 1e-11 m/s: libm and numpy's SIMD sin/cos/exp may differ in the last bit, and the central
difference of the field's heading amplifies that).
"""
from __future__ import annotations

import math
from typing import Sequence

from agents.guidance import orbits
from agents.guidance.params import GuidanceParams

PI = math.pi
TWO_PI = 2.0 * math.pi


def wrap(a: float) -> float:
    """geometry.wrap on a float: (-pi, pi] [rad]."""
    w = (a + PI) % TWO_PI - PI  # float % has numpy's np.mod sign rule
    return PI if w == -PI else w


def eligible(p: GuidanceParams, target_speed: float, windy: bool, approach: object | None,
             mode_speed: float | None = None, orbit_start: float | None = None) -> bool:
    """This path computes what guidance_step would: the VVF, commands without wind, no approach terms, a target
    speed [m/s] at which fields.fast_weight is 0 (station keeping and weaving off), and no orbit followed
    (guidance.orbits: by mode_speed, GuidanceInput's; None: target_speed). orbit_start: orbits.start_speed(p),
    if the caller keeps it (the agent does: looking it up costs ~2 us, its cache hashes all of p)."""
    return (p.law == "vvf" and not windy and approach is None and target_speed <= p.fast_lo
            and (target_speed if mode_speed is None else mode_speed)
            <= (orbits.start_speed(p) if orbit_start is None else orbit_start))


def holdable_circling_speed(w: float, p: GuidanceParams) -> float:
    """fields.holdable_circling_speed for one target speed w [m/s] -> u [m/s]."""
    lim = p.limits
    A = p.turn_margin * lim.omega_max * p.radius
    disc = A * A - 4.0 * A * w
    u_hi = 0.5 * (A + math.sqrt(max(disc, 0.0)))
    lo = w + lim.v_min
    hi = max(lim.v_max - w, lo)
    return u_hi if (disc >= 0.0 and u_hi >= lo) else min(max(2.0 * w, lo), hi)


def vvf_velocity(rx: float, ry: float, vtx: float, vty: float, integral: float, v_circ: float,
                 peer_theta: Sequence[float], peer_offset: Sequence[float], p: GuidanceParams) -> tuple[float, float]:
    """fields.vvf_velocity at a slow target without approach terms (every a_ij = 1): the desired ground velocity
    (Vx, Vy) [m/s, world frame] at rel = (rx, ry) [m] from the target moving at (vtx, vty) [m/s]; v_circ [m/s] is
    min(v_cruise, holdable_circling_speed(|v_t|)), which does not depend on rel."""
    R = p.radius
    r = math.hypot(rx, ry)
    theta = math.atan2(-ry, -rx)
    cs, sn = math.cos(theta), math.sin(theta)
    e = r - R
    lam = 2.0 / (1.0 + math.exp(min(abs(e) / p.mu, 700.0)))
    v_pi = p.va_max * math.tanh((p.kp * e + p.ki * integral) / p.va_max)
    if e > 0.0:
        d = math.sqrt(max(r * r - R * R, 0.0))
        s = min(p.limits.v_max, math.sqrt(v_circ**2 + 2.0 * p.a_plan * d))
        r_safe = max(r, 1e-9)
        v_a = lam * v_pi + (1.0 - lam) * (s * d / r_safe)
        v_e = lam * v_circ + (1.0 - lam) * (s * R / r_safe)
    else:
        v_a, v_e = v_pi, lam * v_circ
    acc = 0.0  # consensus_omega: -sum_j sin(theta - theta_j - Delta_j), left to right as sum_last adds (not sum():
    for th, dl in zip(peer_theta, peer_offset):  # from Python 3.12 it compensates, a different rounding)
        acc += math.sin(theta - th - dl)
    w_c = -acc
    v_c = p.vc_max * math.tanh(p.direction * p.k_coord * lam * w_c * r / p.vc_max)
    w = v_e + v_c
    return vtx + v_a * cs + w * (p.direction * sn), vty + v_a * sn + w * (p.direction * -cs)


def vvf_step(x: float, y: float, heading: float, speed: float, xt: float, yt: float, vtx: float, vty: float,
             peer_theta: Sequence[float], peer_offset: Sequence[float], integral: float, p: GuidanceParams,
             dt: float) -> tuple[float, float, float, float, float]:
    """laws.guidance_step for the VVF where `eligible`: own position (x, y) [m, world frame], course [rad] and
    ground speed [m/s]; the target estimate (xt, yt) [m] and velocity (vtx, vty) [m/s]; the heard neighbours'
    LOS angles and offsets [rad]; the PI integral [m s].
    Returns (speed command [m/s], yaw-rate command [rad/s], new integral [m s], range error r - R [m], theta [rad])."""
    lim = p.limits
    rx, ry = x - xt, y - yt
    e = math.hypot(rx, ry) - p.radius
    theta = math.atan2(-ry, -rx)
    v_circ = min(p.v_cruise, holdable_circling_speed(math.hypot(vtx, vty), p))
    # the field's turn rate along the UAV's motion relative to the target: a central difference (laws.guidance_step)
    sx, sy = 0.5 * dt * (speed * math.cos(heading) - vtx), 0.5 * dt * (speed * math.sin(heading) - vty)
    Vx, Vy = vvf_velocity(rx, ry, vtx, vty, integral, v_circ, peer_theta, peer_offset, p)
    fx, fy = vvf_velocity(rx + sx, ry + sy, vtx, vty, integral, v_circ, peer_theta, peer_offset, p)
    bx, by = vvf_velocity(rx - sx, ry - sy, vtx, vty, integral, v_circ, peer_theta, peer_offset, p)
    heading_err = wrap(math.atan2(Vy, Vx) - heading)
    omega_ff = wrap(math.atan2(fy, fx) - math.atan2(by, bx)) / dt
    curvature = max(abs(omega_ff) / max(speed, 1.0), 1e-9)  # [1/m]
    v_raw = min(math.hypot(Vx, Vy), p.turn_margin * lim.omega_max / curvature)
    w_raw = omega_ff + p.k_psi * heading_err
    if p.slow_saturated_turns and abs(w_raw) > lim.omega_max:  # laws.slow_while_turn_saturated
        v_raw = min(v_raw, p.turn_margin * lim.omega_max * max(speed, 1.0) / abs(w_raw))
    v_cmd = min(max(v_raw, lim.v_min), lim.v_max)
    w_cmd = min(max(w_raw, -lim.omega_max), lim.omega_max)
    saturated = v_cmd != v_raw or w_cmd != w_raw
    if abs(e) < p.i_band and not saturated:  # laws._integral for the VVF
        i_lim = p.i_max / max(p.ki, 1e-12)
        integral = min(max(integral + e * dt, -i_lim), i_lim)
    return v_cmd, w_cmd, integral, e, theta
