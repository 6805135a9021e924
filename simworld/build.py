"""The world a scenario describes: its vehicles, sensors, target, obstacles and wind."""
from __future__ import annotations

from configs.scenario import Scenario
from protocol.frames import GeoOrigin
from simworld.fleet import Fleet
from simworld.world import World


def build_world(sc: Scenario, fleet: Fleet | None = None) -> World:
    """The scenario's world; `fleet`: who flies the UAVs (default: the world's own simulation, [vehicle] model)."""
    initial = {u.id: (u.x, u.y, u.heading, u.speed) for u in sc.uavs}
    if fleet is None and sc.vehicle_model == "jsbsim":
        from simworld.jsbsim_fleet import JsbsimFleet  # imports JSBSim only where it flies

        fleet = JsbsimFleet(sc.uav_ids, initial, sc.uavs[0].limits, GeoOrigin(*sc.mavlink.origin), sc.mavlink.altitude,
                            sc.fdm_rate, (float(sc.wind.steady[0]), float(sc.wind.steady[1])))
    return World(
        uav_ids=sc.uav_ids,
        initial=initial,
        limits=sc.uavs[0].limits,  # the config gives every UAV the [airframe] limits
        sensors={u.id: u.sensor for u in sc.uavs},
        target=sc.target,
        obstacles=sc.obstacles,
        dt=sc.dt,
        seed=sc.seed,
        fleet=fleet,
        wind=sc.wind,
        cruise=sc.uavs[0].guidance.v_cruise,
    )
