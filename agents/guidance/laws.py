"""From a desired-velocity field to (speed, yaw-rate) commands, one guidance tick.

`guidance_step` is the single entry point the agent, the batch runner and the tests use.
It is a pure function: state in (the PI integral), state out.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.geometry import Array, wrap
from agents.guidance import fields
from agents.guidance.params import GuidanceParams


@dataclass(frozen=True)
class GuidanceInput:
    """What one guidance tick needs. Arrays broadcast over leading (batch) dimensions."""

    position: Array  # (..., 2) own position [m, world frame]
    heading: Array  # (...) own heading psi [rad]
    speed: Array  # (...) own ground speed [m/s]
    target_position: Array  # (..., 2) target estimate, predicted to now [m, world frame]
    target_velocity: Array  # (..., 2) target velocity estimate [m/s, world frame]
    peer_theta: Array  # (..., m) neighbours' LOS angles to the target [rad]
    peer_adjacency: Array  # (..., m) a_ij [-]
    peer_offset: Array  # (..., m) desired offsets Delta_ij [rad]
    integral: Array  # (...) integral of the range error [m s]


@dataclass(frozen=True)
class GuidanceOutput:
    speed_cmd: Array  # (...) commanded speed [m/s], within the airframe limits
    yaw_rate_cmd: Array  # (...) commanded yaw rate [rad/s], within the airframe limits
    integral: Array  # (...) updated integral of the range error [m s]
    range_error: Array  # (...) r - R [m]
    theta: Array  # (...) own LOS angle to the target [rad]
    desired_velocity: Array  # (..., 2) field output V_i [m/s, world frame]
    saturated: Array  # (...) bool: a command was clipped at an airframe limit


def _velocity_field(rel: Array, g: GuidanceInput, p: GuidanceParams, theta: Array) -> Array:
    if p.law == "vvf":
        return fields.vvf_velocity(rel, g.target_velocity, g.integral, g.peer_theta, g.peer_adjacency, g.peer_offset, p)
    if p.law == "paper_literal":
        return fields.paper_velocity(rel, g.target_velocity, g.integral, g.peer_theta, g.peer_adjacency, g.peer_offset, p)
    if p.law in ("lvf", "lvf_c"):
        v0 = fields.lvf_phase_speed(theta, g.peer_theta, g.peer_adjacency, g.peer_offset, p)
        c = 2.0 if p.law == "lvf" else p.lvf_c
        return fields.lvf_velocity(rel, g.target_velocity, v0, c, p)
    raise ValueError(f"unknown guidance law {p.law!r}")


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
    """
    lim = p.limits
    rel = g.position - g.target_position
    r = np.hypot(rel[..., 0], rel[..., 1])  # as fields.los_frame, without its unit vectors
    theta = np.arctan2(-rel[..., 1], -rel[..., 0])
    e = r - p.radius
    if p.law == "vvf":
        # Field turn rate seen by the UAV moving with its actual velocity relative to the target,
        # by a central difference on the field (a one-sided step leaves the circle to second order,
        # where the field already points back in, and over-states the turn rate: a ~omega dt / 2
        # inward bias). The three points are evaluated in one vectorised call.
        own_vel = g.speed[..., None] * np.stack([np.cos(g.heading), np.sin(g.heading)], axis=-1)
        step = 0.5 * dt * (own_vel - g.target_velocity)
        V3 = _velocity_field(np.stack([rel, rel + step, rel - step]), g, p, theta)
        V, V_fwd, V_bwd = V3[0], V3[1], V3[2]
    else:
        V = _velocity_field(rel, g, p, theta)
    psi_d = np.arctan2(V[..., 1], V[..., 0])
    v_des = np.hypot(V[..., 0], V[..., 1])
    heading_err = wrap(psi_d - g.heading)

    if p.law == "vvf":
        omega_ff = wrap(np.arctan2(V_fwd[..., 1], V_fwd[..., 0]) - np.arctan2(V_bwd[..., 1], V_bwd[..., 0])) / dt
        curvature = np.abs(omega_ff) / np.maximum(g.speed, 1.0)  # [1/m] of the path the field asks for
        v_turn = p.turn_margin * lim.omega_max / np.maximum(curvature, 1e-9)
        v_raw = np.minimum(v_des, v_turn)
        w_raw = omega_ff + p.k_psi * heading_err
    elif p.law == "paper_literal":
        v_raw = v_des
        w_raw = heading_err / dt
    else:
        v_raw = v_des
        w_raw = p.lvf_k_psi * heading_err

    v_cmd = np.clip(v_raw, lim.v_min, lim.v_max)
    w_cmd = np.clip(w_raw, -lim.omega_max, lim.omega_max)
    saturated = (v_cmd != v_raw) | (w_cmd != w_raw)

    if p.law == "vvf":
        run = (np.abs(e) < p.i_band) & ~saturated
        i_lim = p.i_max / max(p.ki, 1e-12)
        integral = np.where(run, np.clip(g.integral + e * dt, -i_lim, i_lim), g.integral)
    elif p.law == "paper_literal":
        integral = g.integral + e * dt
    else:
        integral = g.integral

    return GuidanceOutput(
        speed_cmd=v_cmd,
        yaw_rate_cmd=w_cmd,
        integral=integral,
        range_error=e,
        theta=theta,
        desired_velocity=V,
        saturated=saturated,
    )
