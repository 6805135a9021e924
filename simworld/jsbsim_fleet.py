"""The UAVs as 6-DOF airframes in JSBSim ([vehicle] model = "jsbsim").

Each UAV is one `jsbsim.FGFDMExec` flying the project's aircraft
(simworld/jsbsim/aircraft/standoff_uav: an Aerosonde-class airframe with its inner loops
built from JSBSim flight-control components). Guidance stays at the world's tick; each tick
the fleet sets every aircraft's airspeed and heading-rate commands and the wind it flies in
(JSBSim's atmosphere gets the world's steady wind plus its seeded Dryden gusts, so the two
vehicle models fly in the same air and a lockstep run stays bit-for-bit reproducible), then
steps the FDM at its own rate (`rate_hz`, 120 by default) to the next tick.

Frames: the world is east-north (x east, y north, heading CCW from east); JSBSim is
north-east-down with the heading clockwise from north. Positions go through the geodetic
origin of the scenario ([mavlink] origin), exactly (protocol.frames.GeoOrigin).
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from agents.guidance.params import Limits
from protocol.frames import GeoOrigin, heading_to_yaw, yaw_rate_enu_to_ned
from protocol.messages import VehicleReport
from simworld.vehicle import VehicleState

ROOT = Path(__file__).resolve().parent / "jsbsim"  # JSBSim root: aircraft/standoff_uav/standoff_uav.xml
AIRCRAFT = "standoff_uav"
FT = 0.3048  # [m/ft]
TRIM_SECONDS = 30.0  # [s] of level flight that trim flies before the run


def _require_jsbsim() -> Any:
    try:
        import jsbsim
    except ImportError as e:  # it is in requirements.lock; a hand-made environment may lack it
        raise RuntimeError("[vehicle] model = \"jsbsim\" needs the jsbsim package (pip install -r requirements.lock)") from e
    return jsbsim


def new_fdm(rate_hz: float) -> Any:
    """A quiet JSBSim executive with the project's aircraft loaded, stepping at `rate_hz`."""
    jsbsim = _require_jsbsim()
    os.environ.setdefault("JSBSIM_DEBUG", "0")  # read by the constructor: no banner on stdout (it would break --json)
    fdm = jsbsim.FGFDMExec(str(ROOT), None)
    fdm.set_debug_level(0)
    if not fdm.load_model(AIRCRAFT):
        raise RuntimeError(f"JSBSim could not load {ROOT / 'aircraft' / AIRCRAFT / (AIRCRAFT + '.xml')}")
    fdm.set_dt(1.0 / rate_hz)
    return fdm


def _initial(fdm: Any, lat: float, lon: float, h_sl: float, psi_jsb: float, airspeed: float,
             trimmed: dict[str, float] | None = None, wind: tuple[float, float] = (0.0, 0.0)) -> None:
    """Initial conditions (heading psi_jsb [rad, clockwise from north], airspeed [m/s], in `wind` [m/s, east, north])
    and, with `trimmed`, the surfaces and throttle where trim left them (the first step's forces use them)."""
    tr = trimmed or {"alpha": 0.0, "elevator_pos": 0.0, "throttle": 0.0}
    fdm["atmosphere/wind-north-fps"] = wind[1] / FT
    fdm["atmosphere/wind-east-fps"] = wind[0] / FT
    fdm["ic/lat-geod-deg"] = lat
    fdm["ic/long-gc-deg"] = lon
    fdm["ic/h-sl-ft"] = h_sl / FT
    fdm["ic/psi-true-rad"] = psi_jsb
    fdm["ic/vt-fps"] = airspeed / FT
    fdm["ic/alpha-rad"] = tr["alpha"]
    fdm["ic/gamma-deg"] = 0.0
    fdm["ic/beta-rad"] = 0.0
    fdm["ic/phi-rad"] = 0.0
    fdm["ap/airspeed-cmd-mps"] = airspeed
    fdm["ap/altitude-cmd-m"] = h_sl
    fdm["ap/throttle-pos-norm"] = tr["throttle"]
    fdm["fcs/elevator-pos-rad"] = tr["elevator_pos"]
    if not fdm.run_ic():
        raise RuntimeError("JSBSim rejected the initial conditions")


def trim(airspeed: float, h_sl: float, limits: Limits, rate_hz: float) -> dict[str, float]:
    """Straight and level trim at `airspeed` [m/s] and `h_sl` [m above sea level], found by letting the inner loops
    fly a throw-away aircraft level for TRIM_SECONDS (JSBSim's own trim moves engine throttles; this airframe's
    thrust is a force of the FCS). What it returns starts the real aircraft in equilibrium: angle of attack [rad],
    elevator [rad] and throttle [0-1] as the loops' feed-forward."""
    fdm = new_fdm(rate_hz)
    _set_limits(fdm, limits)
    _initial(fdm, 0.0, 0.0, h_sl, 0.0, airspeed)
    for _ in range(int(TRIM_SECONDS * rate_hz)):
        fdm.run()
    alpha, theta = fdm["aero/alpha-rad"], fdm["attitude/theta-rad"]
    # The pitch loop's output at trim is elevator-trim + (-2)(theta_cmd - theta): carry its total as the feed-forward
    # so the real aircraft holds it with the loops' integrators at zero.
    return {"alpha": alpha, "elevator": fdm["fcs/elevator-pos-rad"] - 2.0 * theta, "elevator_pos": fdm["fcs/elevator-pos-rad"],
            "throttle": fdm["ap/throttle-pos-norm"]}


def _set_limits(fdm: Any, limits: Limits) -> None:
    fdm["ap/heading-rate-max-rps"] = limits.omega_max
    fdm["ap/accel-max-mps2"] = limits.a_max


class JsbsimFleet:
    """Every UAV a JSBSim aircraft; the state arrays are rebuilt from the FDMs after each tick."""

    reporting = True  # roll, airspeed and sideslip are the airframe's, not derivable from the truth
    flies_in_world_air = True

    def __init__(self, ids: tuple[int, ...], initial: Mapping[int, tuple[float, float, float, float]], limits: Limits,
                 origin: GeoOrigin, altitude: float, rate_hz: float = 120.0, wind0: tuple[float, float] = (0.0, 0.0)) -> None:
        """`initial`: id -> (x [m], y [m], air heading [rad, CCW from east], airspeed [m/s]); `altitude` [m] above the
        origin; `wind0` [m/s, world frame] the air at the start (the steady wind)."""
        self.ids, self.limits, self.origin, self.altitude = ids, limits, origin, altitude
        self.rate_hz = rate_hz
        self.h_sl = origin.alt + altitude  # [m] WGS-84 altitude every UAV holds
        self.fdms: list[Any] = []
        trims: dict[float, dict[str, float]] = {}
        for i in ids:
            x, y, heading, speed = initial[i]
            if speed not in trims:  # one trim per start speed
                trims[speed] = trim(speed, self.h_sl, limits, rate_hz)
            tr = trims[speed]
            fdm = new_fdm(rate_hz)
            _set_limits(fdm, limits)
            fdm["ap/elevator-trim-rad"] = tr["elevator"]
            fdm["ap/throttle-trim-norm"] = tr["throttle"]
            lat, lon, _ = origin.to_geodetic(x, y, altitude)
            _initial(fdm, lat, lon, self.h_sl, heading_to_yaw(heading), speed, tr, wind0)
            self.fdms.append(fdm)
        self.vs = self._read(None)

    def _read(self, wind: np.ndarray | None) -> VehicleState:
        n = len(self.ids)
        pos, hdg, spd, rate = np.zeros((n, 2)), np.zeros(n), np.zeros(n), np.zeros(n)
        for k, f in enumerate(self.fdms):
            e, nn, _ = self.origin.to_local(f["position/lat-geod-deg"], f["position/long-gc-deg"], f["position/h-sl-ft"] * FT)
            pos[k] = (e, nn)
            # air velocity (what the heading and airspeed of the world mean): ground velocity minus the wind
            an = (f["velocities/v-north-fps"] - f["atmosphere/total-wind-north-fps"]) * FT
            ae = (f["velocities/v-east-fps"] - f["atmosphere/total-wind-east-fps"]) * FT
            hdg[k] = math.atan2(an, ae)
            spd[k] = math.hypot(an, ae)
            rate[k] = yaw_rate_enu_to_ned(f["velocities/psidot-rad_sec"])  # (the same sign flip either way)
        return VehicleState(pos, hdg, spd, rate, wind)

    def state(self) -> VehicleState:
        return self.vs

    def advance(self, speed_cmd: np.ndarray, yaw_rate_cmd: np.ndarray, dt: float, wind: np.ndarray | None = None) -> None:
        steps = round(dt * self.rate_hz)
        if abs(steps - dt * self.rate_hz) > 1e-9 or steps < 1:
            raise ValueError(f"the world's tick ({dt} s) is not a whole number of JSBSim steps at {self.rate_hz} Hz")
        lim = self.limits
        for k, f in enumerate(self.fdms):
            v = float(np.clip(np.nan_to_num(speed_cmd[k], nan=self.vs.speed[k]), lim.v_min, lim.v_max))
            f["ap/airspeed-cmd-mps"] = v
            f["ap/heading-rate-cmd-rps"] = yaw_rate_enu_to_ned(float(np.nan_to_num(yaw_rate_cmd[k], nan=0.0)))
            w = (0.0, 0.0) if wind is None else (float(wind[k, 0]), float(wind[k, 1]))
            f["atmosphere/wind-north-fps"] = w[1] / FT
            f["atmosphere/wind-east-fps"] = w[0] / FT
            for _ in range(steps):
                f.run()
        self.vs = self._read(wind)

    def reports(self, tick: int, t: float) -> list[VehicleReport]:
        out = []
        w = self.vs.wind if self.vs.wind is not None else np.zeros((len(self.ids), 2))
        for k, (i, f) in enumerate(zip(self.ids, self.fdms)):
            ground = math.hypot(f["velocities/v-north-fps"], f["velocities/v-east-fps"]) * FT
            out.append(VehicleReport(i, tick, t, f["velocities/vt-fps"] * FT, ground, f["attitude/phi-rad"],
                                     f["position/h-sl-ft"] * FT - self.origin.alt, "JSBSIM", True,
                                     float(w[k, 0]), float(w[k, 1])))
        return out
