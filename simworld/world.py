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
from runtime.rng import STREAM_SENSOR, STREAM_WIND, stream
from simworld.sensor import Sensor, SensorParams
from simworld.fleet import Fleet, SimulatedFleet
from simworld.target import Target, TargetProfile
from simworld.wind import Wind, WindParams, generator_normal


class World:
    def __init__(
        self,
        *,
        uav_ids: tuple[int, ...],
        initial: Mapping[int, tuple[float, float, float, float]],  # id -> (x, y, heading [rad], speed)
        limits: Limits,  # one airframe for every UAV
        sensors: Mapping[int, SensorParams],
        target: TargetProfile,
        obstacles: tuple[Obstacle, ...],
        dt: float,
        seed: int,
        fleet: Fleet | None = None,  # who flies the UAVs; default: the world's own unicycles from `initial`
        wind: WindParams = WindParams(),  # the air the world's own vehicles fly in (an autopilot's simulator has its own)
        cruise: float = 15.0,  # [m/s] airspeed the gusts' time scale is set for
    ) -> None:
        self.ids = uav_ids
        self.dt = dt
        self.limits = limits
        self.obstacles = obstacles
        self.target = Target(target)
        # All vehicles in one state of arrays (index = position in uav_ids): one numpy call per tick.
        in_our_air = fleet is None or fleet.flies_in_world_air  # not an autopilot's own simulator
        self.wind = (Wind((len(uav_ids),), wind, cruise, dt, generator_normal(stream(seed, STREAM_WIND), len(uav_ids)))
                     if wind.active and in_our_air else None)
        self.fleet: Fleet = fleet if fleet is not None else SimulatedFleet(uav_ids, initial, limits, windy=self.wind is not None)
        self.vehicles = self.fleet.state()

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
        v = self.vehicles = self.fleet.state()
        visible_all = line_of_sight(v.position, p_t, self.obstacles)
        if self.wind is not None:  # the pose as GPS (course, ground speed) and pitot (airspeed) and compass see it
            course, ground, w = self.wind.ground_track(v)
        for n, i in enumerate(self.ids):
            visible = bool(visible_all[n])
            x, y = float(v.position[n, 0]), float(v.position[n, 1])
            if self.wind is None:
                heading, speed = float(v.heading[n]), float(v.speed[n])
                poses[i] = Pose(i, tick, t, x, y, heading, speed)
                wx = wy = 0.0
            else:
                heading, speed = float(course[n]), float(ground[n])
                poses[i] = Pose(i, tick, t, x, y, heading, speed, float(v.speed[n]), float(v.heading[n]))
                wx, wy = float(w[n, 0]), float(w[n, 1])
            meas = self.sensors[i].measure(tick, t, ts.x, ts.y, ts.speed, ts.heading, visible)
            readings[i] = SensorReading(i, tick, meas) if meas is not None else None
            uavs.append(UavTruth(i, x, y, heading, speed, float(v.yaw_rate[n]), visible, wx, wy))
        return poses, readings, Truth(tick, t, ts.x, ts.y, ts.heading, ts.speed, tuple(uavs))

    def advance(self, tick: int, commands: Mapping[int, Command | None]) -> None:
        """Integrate to tick + 1. A UAV without a command holds its speed and flies straight."""
        v = self.vehicles
        cmds = [commands.get(i) for i in self.ids]
        v_cmd = np.array([c.speed if c is not None else v.speed[n] for n, c in enumerate(cmds)])
        w_cmd = np.array([c.yaw_rate if c is not None else 0.0 for c in cmds])
        self.fleet.advance(v_cmd, w_cmd, self.dt, None if self.wind is None else self.wind.step(v.heading))
        self.vehicles = self.fleet.state()
        self.target.step(self.time(tick), self.dt)
