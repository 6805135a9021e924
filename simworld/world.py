"""The simulated world: target, obstacles, one sensor and one flight controller per UAV.

Tick k: `observe(k)` gives each UAV its pose and (if any) its sensor reading at t_k, and
the ground truth; `advance(k, commands)` integrates every vehicle and the target to t_k+1.
"""
from __future__ import annotations

from typing import Mapping

import numpy as np

from agents.guidance.params import Limits
from protocol.messages import Command, Pose, SensorReading, Truth, UavTruth
from simworld.obstacles import Obstacle, line_of_sight
from simworld.rng import STREAM_SENSOR, stream
from simworld.sensor import Sensor, SensorParams
from simworld.target import Target, TargetProfile
from simworld.vehicle import VehicleState, step_vehicle


class World:
    def __init__(
        self,
        *,
        uav_ids: tuple[int, ...],
        initial: Mapping[int, tuple[float, float, float, float]],  # id -> (x, y, heading [rad], speed)
        limits: Mapping[int, Limits],
        sensors: Mapping[int, SensorParams],
        target: TargetProfile,
        obstacles: tuple[Obstacle, ...],
        dt: float,
        seed: int,
    ) -> None:
        self.ids = uav_ids
        self.dt = dt
        self.limits = dict(limits)
        self.obstacles = obstacles
        self.target = Target(target)
        self.vehicles = {
            i: VehicleState(np.array(initial[i][:2], dtype=float), np.array(initial[i][2]), np.array(initial[i][3]), np.array(0.0))
            for i in uav_ids
        }
        self.sensors = {i: Sensor(i, sensors[i], stream(seed, STREAM_SENSOR, i), dt) for i in uav_ids}

    def time(self, tick: int) -> float:
        return tick * self.dt

    def observe(self, tick: int) -> tuple[dict[int, Pose], dict[int, SensorReading | None], Truth]:
        t = self.time(tick)
        ts = self.target.state
        p_t = np.array([ts.x, ts.y])
        poses: dict[int, Pose] = {}
        readings: dict[int, SensorReading | None] = {}
        uavs = []
        for i in self.ids:
            v = self.vehicles[i]
            visible = bool(line_of_sight(v.position, p_t, self.obstacles))
            x, y = float(v.position[0]), float(v.position[1])
            poses[i] = Pose(i, tick, t, x, y, float(v.heading), float(v.speed))
            meas = self.sensors[i].measure(tick, t, ts.x, ts.y, ts.speed, ts.heading, visible)
            readings[i] = SensorReading(i, tick, meas) if meas is not None else None
            uavs.append(UavTruth(i, x, y, float(v.heading), float(v.speed), float(v.yaw_rate), visible))
        return poses, readings, Truth(tick, t, ts.x, ts.y, ts.heading, ts.speed, tuple(uavs))

    def advance(self, tick: int, commands: Mapping[int, Command | None]) -> None:
        """Integrate to tick + 1. A UAV without a command holds its speed and flies straight."""
        for i in self.ids:
            v = self.vehicles[i]
            c = commands.get(i)
            v_cmd, w_cmd = (c.speed, c.yaw_rate) if c is not None else (float(v.speed), 0.0)
            self.vehicles[i] = step_vehicle(v, np.array(v_cmd), np.array(w_cmd), self.limits[i], self.dt)
        self.target.step(self.time(tick), self.dt)
