"""From a desired-velocity field to (speed, yaw-rate) commands, one guidance tick.

`guidance_step` is the single entry point the agent, the batch runner and the tests use.
It is a pure function: state in (the PI integral), state out.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.geometry import Array, clamp, stack_last, wrap
from agents.guidance import fields, orbits
from agents.guidance.params import GuidanceParams
from agents.guidance.phasing import Approach, Shadows, shadow_hold, shadow_push, shadow_queue


@dataclass(frozen=True)
class GuidanceInput:
    """What one guidance tick needs. Arrays broadcast over leading (batch) dimensions."""

    position: Array  # (..., 2) own position [m, world frame]
    heading: Array  # (...) own course over the ground psi [rad] (GPS)
    speed: Array  # (...) own ground speed [m/s] (GPS)
    target_position: Array  # (..., 2) target estimate, predicted to now [m, world frame]
    target_velocity: Array  # (..., 2) target velocity estimate [m/s, world frame]
    peer_theta: Array  # (..., m) neighbours' LOS angles to the target [rad]
    peer_adjacency: Array  # (..., m) a_ij [-]
    peer_offset: Array  # (..., m) desired offsets Delta_ij [rad]
    integral: Array  # (...) integral of the range error [m s]
    # In wind (all three given): the commands become airspeed and the air heading's rate.
    wind: Array | None = None  # (..., 2) wind estimate [m/s, world frame]; None: commands as ground speed and course rate
    air_heading: Array | None = None  # (...) where the nose points [rad] (compass)
    airspeed: Array | None = None  # (...) [m/s] (pitot)
    # Occlusion-aware approach (phasing.Approach): out of the obstacles' shadows, spread before the circle.
    approach: Approach | None = None
    peers_blind: Array | None = None  # (...) bool: every peer heard reports no line of sight (tuples' s_now = 0); None: unknown
    # The target speed that picks the orbits (orbits.smooth_speed: |target_velocity| low-passed) [m/s]; None: |target_velocity|
    mode_speed: Array | None = None


@dataclass(frozen=True)
class GuidanceOutput:
    speed_cmd: Array  # (...) commanded speed [m/s] (with wind: airspeed), within the airframe limits
    yaw_rate_cmd: Array  # (...) commanded yaw rate [rad/s], within the airframe limits
    integral: Array  # (...) updated integral of the range error [m s]
    range_error: Array  # (...) r - R [m]
    theta: Array  # (...) own LOS angle to the target [rad]
    desired_velocity: Array  # (..., 2) field output V_i [m/s, world frame]
    saturated: Array  # (...) bool: a command was clipped at an airframe limit


def _velocity_field(rel: Array, g: GuidanceInput, p: GuidanceParams, theta: Array) -> Array:
    if p.law == "vvf":
        push, hold = _approach_terms(rel, g, p)
        return fields.vvf_velocity(rel, g.target_velocity, g.integral, g.peer_theta, g.peer_adjacency, g.peer_offset, p,
                                   push=push, approach_consensus=g.approach is not None and g.approach.consensus, hold=hold)
    if p.law == "paper_literal":
        return fields.paper_velocity(rel, g.target_velocity, g.integral, g.peer_theta, g.peer_adjacency, g.peer_offset, p)
    if p.law in ("lvf", "lvf_c"):
        v0 = fields.lvf_phase_speed(theta, g.peer_theta, g.peer_adjacency, g.peer_offset, p)
        c = 2.0 if p.law == "lvf" else p.lvf_c
        return fields.lvf_velocity(rel, g.target_velocity, v0, c, p)
    raise ValueError(f"unknown guidance law {p.law!r}")


def _approach_terms(rel: Array, g: GuidanceInput, p: GuidanceParams) -> tuple[Array | None, Array | None]:
    """The occlusion-aware approach's shadow push and shadow hold [m/s] (None where not asked for), on one
    computation of where the UAV is against the shadows."""
    ap = g.approach
    if ap is None:
        return None, None
    pushes, holds, queues = ap.pushes(), ap.holds() and g.peers_blind is not None, ap.queues()
    if not (pushes or holds or queues):
        return None, None
    at = Shadows.of(rel, g.target_position, ap)
    hold = shadow_hold(rel, g.target_position, ap, p.direction, g.peers_blind, at) if holds else None
    if queues:  # the stronger of the two slow-downs (they act the same way, against the circling)
        q = shadow_queue(rel, g.target_position, ap, p.direction, g.peer_theta, g.peer_adjacency, at)
        hold = q if hold is None else np.where(np.abs(q) > np.abs(hold), q, hold)
    return (shadow_push(rel, g.target_position, ap, at) if pushes else None, hold)


def _integral(integral: Array, e: Array, saturated: Array, p: GuidanceParams, dt: float) -> Array:
    """The PI state after one tick: VVF inside i_band, clamped, frozen while saturated; paper_literal always on."""
    if p.law == "vvf":
        run = (np.abs(e) < p.i_band) & ~saturated
        i_lim = p.i_max / max(p.ki, 1e-12)
        return np.where(run, clamp(integral + e * dt, -i_lim, i_lim), integral)
    if p.law == "paper_literal":
        return integral + e * dt
    return integral


def airspeed_for(ground_speed: Array, course: Array, wind: Array) -> Array:
    """[m/s] The airspeed that flies `ground_speed` [m/s] along `course` [rad] in `wind` (..., 2) [m/s, world
    frame]: |V_g - w|, the wind triangle (the heading that goes with it is the course loop's business)."""
    want_air = ground_speed[..., None] * stack_last(np.cos(course), np.sin(course)) - wind
    return np.hypot(want_air[..., 0], want_air[..., 1])


def slow_while_turn_saturated(v_raw: Array, w_raw: Array, speed: Array, p: GuidanceParams,
                              orbiting: Array | None = None) -> Array:
    """The VVF's speed [m/s] where its yaw-rate command w_raw [rad/s] is beyond omega_max (`slow_saturated_turns`):
    at most the speed that flies the path the command asks for, curvature w_raw / speed (speed [m/s] the UAV's own,
    airspeed in wind), at turn_margin * omega_max. The field's own cap keeps the field's turn flyable, but a large
    heading error (a start facing away, the estimate's jump when a hidden target is seen again) saturates the
    heading loop, and at v_max a 5 deg/s turn has a 260 m radius, wider than the standoff circle (v_min: 80 m).
    Where the loop's correction alone is beyond omega_max this brings the UAV down to v_min, at the airframe's
    deceleration. A UAV following an orbit (`orbiting`) keeps the orbit's speed: its paths are planned flyable."""
    lim = p.limits
    turning = np.abs(w_raw) > lim.omega_max
    if orbiting is not None:
        turning = turning & ~orbiting
    if not turning.any():
        return v_raw
    cap = p.turn_margin * lim.omega_max * np.maximum(speed, 1.0) / np.maximum(np.abs(w_raw), 1e-12)
    return np.where(turning, np.minimum(v_raw, cap), v_raw)


def guidance_step(g: GuidanceInput, p: GuidanceParams, dt: float) -> GuidanceOutput:
    """One tick of guidance: field -> heading loop -> commands within the limits.

    * vvf: omega = omega_ff + k_psi wrap(psi_d - psi), where omega_ff is the field's own
      turn rate along the UAV's relative motion (directional derivative of the field's
      heading, evaluated analytically on the field, so noisy measurements are not
      differentiated in time). The speed is capped so the turn the field asks for,
      |omega_ff| at that speed, stays within turn_margin * omega_max (on the circle of a
      still target: v <= 0.95 omega_max R = 16.6 m/s at R = 200 m). The integral runs only
      inside i_band, is clamped to +-i_max / Ki and frozen while a command saturates.
    * paper_literal: omega = wrap(psi_d - psi) / dt (SPEC's reconstruction of Eq. 14), integral
      always on, nothing clamped by guidance; the vehicle's limits do the clipping.
    * lvf / lvf_c: omega = k_psi wrap(psi_d - psi), no feed-forward (reproduces Frew's numbers).
    * In wind (`g.wind` given) the field still asks for a ground velocity and the loop above still
      closes on the measured course, but what is commanded is what an aircraft flies: the airspeed
      that makes the asked ground speed along the asked course (`airspeed_for`, with the estimated
      wind) and the heading rate that makes the asked course rate, psi' = chi' v_g / (v_a cos(chi -
      psi)) from the measured course, airspeed and heading. The VVF's speed cap keeps that heading
      rate within turn_margin * omega_max. The estimate enters only the speed command and the cap;
      the course loop needs none, so a lagging estimate in gusts cannot bias the course.
    """
    lim = p.limits
    orbiting = None
    rel = g.position - g.target_position
    r = np.hypot(rel[..., 0], rel[..., 1])  # as fields.los_frame, without its unit vectors
    theta = np.arctan2(-rel[..., 1], -rel[..., 0])
    e = r - p.radius
    o = rho = None
    full = False  # every UAV of the batch on an orbit: the VVF's field is not needed
    if p.law == "vvf":
        w_t = np.hypot(g.target_velocity[..., 0], g.target_velocity[..., 1])
        lib = orbits.library_for(p)
        rho = orbits.speed_weight(w_t if g.mode_speed is None else g.mode_speed, lib, p) if lib else None
        if rho is not None and (rho > 0.0).any():  # too fast to circle, too slow to fly beside: follow the orbits
            o = orbits.follow(rel, g.target_velocity, g.peer_theta, g.peer_adjacency, g.peer_offset, p, dt, lib)
            rho = rho * orbits.near_weight(o.cross_track)
            w_orbit = o.omega_ff + p.k_psi * wrap(np.arctan2(o.velocity[..., 1], o.velocity[..., 0]) - g.heading)
            orbiting = rho > 0.0
            full = bool(np.all(rho >= 1.0))
    if full:
        V = o.velocity
    elif p.law == "vvf":
        # Field turn rate seen by the UAV moving with its actual velocity relative to the target,
        # by a central difference on the field (a one-sided step leaves the circle to second order,
        # where the field already points back in, and over-states the turn rate: a ~omega dt / 2
        # inward bias). The three points are evaluated in one vectorised call.
        own_vel = g.speed[..., None] * stack_last(np.cos(g.heading), np.sin(g.heading))
        step = 0.5 * dt * (own_vel - g.target_velocity)
        V3 = _velocity_field(np.array([rel, rel + step, rel - step]), g, p, theta)  # np.stack, cheaper
        V, V_fwd, V_bwd = V3[0], V3[1], V3[2]
        sigma = fields.station_weight(w_t, p)
        if (sigma > 0.0).any():  # a target slower than v_min, held at a station: near it, weave
            Vw = fields.weave_velocity(V, theta, g.target_velocity, p)
            V = V + sigma[..., None] * (Vw - V)
    else:
        V = _velocity_field(rel, g, p, theta)
    psi_d = np.arctan2(V[..., 1], V[..., 0])
    v_des = np.hypot(V[..., 0], V[..., 1])
    heading_err = wrap(psi_d - g.heading)

    windy = g.wind is not None
    if windy:  # the course rate the law asks for is flown as a heading rate: psi' = chi' v_g / (v_a cos(chi - psi))
        crab_cos = np.maximum(np.cos(g.heading - g.air_heading), 0.3)  # (|crab| < 73 deg in any flyable wind)
        to_heading_rate = g.speed / (np.maximum(g.airspeed, 1.0) * crab_cos)
    if full:
        v_raw, w_raw = o.speed, w_orbit
    elif p.law == "vvf":
        omega_ff = wrap(np.arctan2(V_fwd[..., 1], V_fwd[..., 0]) - np.arctan2(V_bwd[..., 1], V_bwd[..., 0])) / dt
        curvature = np.maximum(np.abs(omega_ff) / np.maximum(g.speed, 1.0), 1e-9)  # [1/m] of the path the field asks for
        if windy:  # heading rate kappa v_g^2 / (v_a cos) with v_a ~ v_g - w_along, solved for v_g (still air: below)
            mw = p.turn_margin * lim.omega_max * crab_cos
            w_along = g.wind[..., 0] * np.cos(psi_d) + g.wind[..., 1] * np.sin(psi_d)
            disc = mw**2 - 4.0 * curvature * mw * w_along
            v_turn = np.where(disc > 0.0, mw + np.sqrt(np.maximum(disc, 0.0)), mw) / (2.0 * curvature)
        else:
            v_turn = p.turn_margin * lim.omega_max / curvature
        v_raw = np.minimum(v_des, v_turn)
        w_raw = omega_ff + p.k_psi * heading_err
        if o is not None:  # part orbit, part VVF (fading in, or out near the path's edge)
            v_raw = v_raw + rho * (o.speed - v_raw)
            w_raw = w_raw + rho * (w_orbit - w_raw)
            V = V + rho[..., None] * (o.velocity - V)
            psi_d = np.arctan2(V[..., 1], V[..., 0])
    elif p.law == "paper_literal":
        v_raw = v_des
        w_raw = heading_err / dt
    else:
        v_raw = v_des
        w_raw = p.lvf_k_psi * heading_err
    if windy:  # ground speed and course rate asked -> the airspeed and heading rate that fly them
        v_raw = airspeed_for(v_raw, psi_d, g.wind)
        w_raw = w_raw * to_heading_rate
    if p.law == "vvf" and p.slow_saturated_turns and not full:
        v_raw = slow_while_turn_saturated(v_raw, w_raw, g.airspeed if windy else g.speed, p, orbiting)

    v_cmd = clamp(v_raw, lim.v_min, lim.v_max)
    w_cmd = clamp(w_raw, -lim.omega_max, lim.omega_max)
    saturated = (v_cmd != v_raw) | (w_cmd != w_raw)

    # the PI integral is the circle's: frozen while an orbit is followed
    integral = _integral(g.integral, e, saturated if orbiting is None else saturated | orbiting, p, dt)

    return GuidanceOutput(
        speed_cmd=v_cmd,
        yaw_rate_cmd=w_cmd,
        integral=integral,
        range_error=e,
        theta=theta,
        desired_velocity=V,
        saturated=saturated,
    )
