"""The UAVs as the world sees them, behind one interface: simulated, or real autopilots' telemetry.

`World` asks its fleet for the vehicles' state each tick (positions, headings, speeds, turn
rates as arrays over the UAVs) and hands it the tick's commands to fly:

- `SimulatedFleet`: the unicycle flight controller under the airframe limits (SPEC sect. 1);
- `AutopilotFleet`: autopilots over MAVLink (ArduPlane SITL or a real aircraft). Their state is
  their newest telemetry; the agents command them directly, so `advance` does nothing.

`reports` gives what each vehicle's flight controller would tell a ground station (airspeed,
ground speed, roll, mode, wind) for the recording; `reporting` says whether that tells more
than the truth already does.
"""
from __future__ import annotations

import math
from typing import Mapping, Protocol

import numpy as np

from agents.guidance.params import Limits
from protocol.messages import VehicleReport
from simworld.autopilot import AutopilotLink
from simworld.vehicle import VehicleState, step_vehicle

G = 9.80665  # [m/s^2]


class Fleet(Protocol):
    ids: tuple[int, ...]
    reporting: bool
    flies_in_world_air: bool  # the world's wind carries it (simulated here), or it has its own (an autopilot's simulator)

    def state(self) -> VehicleState: ...

    def advance(self, speed_cmd: np.ndarray, yaw_rate_cmd: np.ndarray, dt: float, wind: np.ndarray | None = None) -> None: ...

    def reports(self, tick: int, t: float) -> list[VehicleReport]: ...


class SimulatedFleet:
    """Every UAV a unicycle under `limits`, all in one state of arrays (index = position in ids)."""

    flies_in_world_air = True

    def __init__(self, ids: tuple[int, ...], initial: Mapping[int, tuple[float, float, float, float]], limits: Limits,
                 altitude: float = 0.0, windy: bool = False) -> None:
        self.ids, self.limits, self.altitude = ids, limits, altitude
        self.reporting = windy  # in still air airspeed = ground speed and the truth says all
        self.vs = VehicleState(
            np.array([initial[i][:2] for i in ids], dtype=float),
            np.array([initial[i][2] for i in ids], dtype=float),
            np.array([initial[i][3] for i in ids], dtype=float),
            np.zeros(len(ids)),
        )

    def state(self) -> VehicleState:
        return self.vs

    def advance(self, speed_cmd: np.ndarray, yaw_rate_cmd: np.ndarray, dt: float, wind: np.ndarray | None = None) -> None:
        self.vs = step_vehicle(self.vs, speed_cmd, yaw_rate_cmd, self.limits, dt, wind)

    def reports(self, tick: int, t: float) -> list[VehicleReport]:
        v = self.vs
        g = v.ground_velocity()
        w = v.wind if v.wind is not None else np.zeros((len(self.ids), 2))
        # (a coordinated turn: tan(roll) = v_air * yaw rate / g; roll positive right wing down, so a left turn is negative)
        return [VehicleReport(i, tick, t, float(v.speed[n]), float(np.hypot(g[n, 0], g[n, 1])),
                              math.atan2(float(v.speed[n] * -v.yaw_rate[n]), G), self.altitude, "SIM", True,
                              float(w[n, 0]), float(w[n, 1]))
                for n, i in enumerate(self.ids)]


class AutopilotFleet:
    """Every UAV an autopilot on its own MAVLink link; the state is each one's newest telemetry."""

    reporting = True
    flies_in_world_air = False

    def __init__(self, links: Mapping[int, AutopilotLink]) -> None:
        self.links = dict(links)
        self.ids = tuple(sorted(self.links))
        self.last = VehicleState(np.zeros((len(self.ids), 2)), np.zeros(len(self.ids)), np.zeros(len(self.ids)),
                                 np.zeros(len(self.ids)))

    def state(self) -> VehicleState:
        pos, hdg, spd, rate = (a.copy() for a in (self.last.position, self.last.heading, self.last.speed, self.last.yaw_rate))
        for n, i in enumerate(self.ids):
            tm = self.links[i].snapshot()
            if tm.position is not None:
                x, y, _, vx, vy = tm.position
                pos[n] = (x, y)
                spd[n] = math.hypot(vx, vy)
                hdg[n] = math.atan2(vy, vx) if spd[n] > 1.0 else hdg[n]  # course over ground: what the agents steer
            if tm.attitude is not None:
                rate[n] = tm.attitude[2]
        self.last = VehicleState(pos, hdg, spd, rate)
        return self.last

    def advance(self, speed_cmd: np.ndarray, yaw_rate_cmd: np.ndarray, dt: float, wind: np.ndarray | None = None) -> None:
        pass  # the agents fly their autopilots themselves (and the autopilot's own simulator has the wind)

    def reports(self, tick: int, t: float) -> list[VehicleReport]:
        out = []
        for i in self.ids:
            tm = self.links[i].snapshot()
            wx, wy = tm.wind or (0.0, 0.0)
            out.append(VehicleReport(i, tick, t, max(0.0, tm.airspeed or 0.0), max(0.0, tm.groundspeed or 0.0),
                                     tm.attitude[0] if tm.attitude else 0.0, tm.position[2] if tm.position else 0.0,
                                     tm.mode, tm.armed, wx, wy))
        return out

    def close(self) -> None:
        for link in self.links.values():
            link.close()
