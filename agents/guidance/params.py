"""Parameters of the guidance laws and of the airframe they must respect."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

LAWS = ("vvf", "paper_literal", "lvf", "lvf_c")


@dataclass(frozen=True)
class Limits:
    """Airframe limits (SPEC sect. 1, paper Table 3). Enforced by the vehicle; known to guidance."""

    v_min: float = 7.0  # [m/s] minimum airspeed (stall margin)
    v_max: float = 23.0  # [m/s] maximum airspeed
    a_max: float = 2.0  # [m/s^2] |longitudinal acceleration|
    omega_max: float = math.radians(5.0)  # [rad/s] |yaw rate|


@dataclass(frozen=True)
class GuidanceParams:
    """Gains of every law; each UAV picks `law` by configuration."""

    law: str = "vvf"
    radius: float = 200.0  # [m] standoff distance R
    direction: int = 1  # +1 counter-clockwise, -1 clockwise circling about the target
    # --- VVF (Chen et al. 2025, made flyable; SPEC sect. 2) ---
    kp: float = 0.8  # [1/s] proportional gain on range error
    ki: float = 0.005  # [1/s^2] integral gain on range error
    mu: float = 4.0  # [m] width of the smoothing lambda(e)
    v_cruise: float = 15.0  # [m/s] nominal circling speed
    va_max: float = 12.0  # [m/s] smooth saturation of the PI approach term
    i_band: float = 1.0  # [m] the integral runs only while |e| < i_band (wider bands wind up on arrival)
    i_max: float = 2.0  # [m/s] clamp of Ki * integral
    a_plan: float = 1.5  # [m/s^2] deceleration the approach speed schedule plans with (< a_max)
    k_coord: float = 0.2  # [-] gain on the consensus term (paper: 1, unflyable at r = 200 m)
    vc_max: float = 6.0  # [m/s] smooth saturation of the coordination speed
    turn_margin: float = 0.95  # [-] fraction of omega_max the field may ask for
    k_psi: float = 0.8  # [1/s] heading loop gain (VVF: with feed-forward; LVF: alone)
    # while the yaw command saturates, fly at the speed that flies the asked turn (laws.slow_while_turn_saturated);
    # off by default: it changes the paper's scenarios' figures (S2's phase convergence 69.4 -> 81.9 s), DESIGN.md
    slow_saturated_turns: bool = False
    # --- VVF beyond the holdable circle (fast targets; not in SPEC: DESIGN.md "Fast targets") ---
    fast_lo: float = 6.64  # [m/s] target speed from which circling is traded for station keeping ...
    fast_hi: float = 6.65  # [m/s] ... and at which the trade is complete (smoothstep in between)
    station_band: float = 0.5  # [rad] a UAV slows from circling to rest within this angle of its station
    fast_orbits: bool = True  # between the holdable speed and v_min, follow the bound's orbits (guidance.orbits)
    # --- Frew LVF baseline and the c-parameterised family ---
    lvf_v0: float = 15.0  # [m/s] nominal speed of the LVF
    lvf_k: float = 1.0  # [-] Frew's phase-keeping speed gain
    lvf_c: float = 2.0  # [-] guidance parameter; 2 gives Frew's field
    lvf_k_psi: float = 1.0  # [1/s] heading gain reproducing the paper's Frew numbers
    # --- wind (used when the pose carries an airspeed) ---
    wind_compensation: bool = True  # estimate the wind; command the airspeed and heading rate that fly the field
    wind_tau: float = 2.0  # [s] time constant of the wind estimate's low-pass filter (gusts last ~L/V = 17 s)
    limits: Limits = field(default_factory=Limits)

    def with_law(self, law: str) -> "GuidanceParams":
        from dataclasses import replace

        return replace(self, law=law)
