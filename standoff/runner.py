"""In-process runner: world and agents in one loop, messages passed as objects.

Tick semantics (shared with the distributed lockstep runtime):
  1. the world publishes pose and sensor of tick k (time t_k);
  2. each agent handles the peer messages due at tick k, then its pose and sensor, and
     answers with its command and outgoing messages;
  3. messages sent on tick k are due at tick k + 1 on an ideal link, later or never through
     the link emulator (simworld/links.py, one per directed link, drawn in send order);
  4. the world integrates every vehicle over [t_k, t_k+1] with the commands of tick k.
"""
from __future__ import annotations

from dataclasses import replace
from typing import Any, Callable

from agents.agent import Agent, AgentConfig
from agents.inputs import InputBuffer
from protocol.messages import Command, Status
from protocol.frames import GeoOrigin
from simworld.fleet import Fleet
from simworld.links import LinkEmulator, LinkParams
from simworld.world import World
from standoff.config import Scenario
from standoff.trace import Trace, TraceBuilder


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


def agent_config(sc: Scenario, uav_id: int) -> AgentConfig:
    spec = next(u for u in sc.uavs if u.id == uav_id)
    return AgentConfig(uav_id=uav_id, uav_ids=sc.uav_ids, guidance=spec.guidance, decision=sc.decision, dt=sc.dt,
                       target_filter=sc.target_filter, neighbours=None if sc.graph is None else sc.graph[uav_id],
                       phasing=sc.phasing, obstacles=tuple((o.center[0], o.center[1], o.radius) for o in sc.obstacles))


def link_emulators(sc: Scenario, dst: int) -> dict[int, LinkEmulator]:
    """The emulators of every link into `dst`, keyed by sender (the receiver applies them)."""
    return {src: LinkEmulator(src, dst, sc.links.get((src, dst), LinkParams()), sc.seed) for src in sc.uav_ids if src != dst}


def with_link_counters(status: Status, links_in: dict[int, LinkEmulator], **more: Any) -> Status:
    """The status with the counters of the links into that UAV (the transport, not the agent, knows them), and
    any `more` fields the process knows, in one copy (a Status has ~40 fields: ~24 us a copy, under cProfile)."""
    return replace(status, link_offered=sum(e.counters.sent for e in links_in.values()),
                   link_dropped=sum(e.counters.dropped for e in links_in.values()),
                   link_delayed=sum(e.counters.delayed for e in links_in.values()), **more)


def run_scenario(sc: Scenario, progress: Callable[[int, int], None] | None = None) -> Trace:
    """Run `sc` in-process and return its trace."""
    world = build_world(sc)
    agents = {i: Agent(agent_config(sc, i)) for i in sc.uav_ids}
    inputs = {i: InputBuffer(sc.decision.obs_timeout) for i in sc.uav_ids}  # the agent process's inputs, by time
    links = {j: link_emulators(sc, j) for j in sc.uav_ids}
    builder = TraceBuilder(sc.uav_ids, sc.ticks)
    for k in range(sc.ticks):
        poses, readings, truth = world.observe(k)
        t = world.time(k)
        commands: dict[int, Command | None] = {}
        statuses: dict[int, Status | None] = {}
        for i, agent in agents.items():
            buf = inputs[i]
            buf.add_pose(poses[i])
            reading = readings[i]
            if reading is not None:
                buf.add_sensor(reading)
            inp = buf.take(t)
            out = agent.step(k, t, inp.pose, inp.sensor, [m for _, m in inp.peers])
            commands[i], statuses[i] = out.command, with_link_counters(out.status, links[i])
            for j in sc.uav_ids:
                if j == i:
                    continue
                for msg in out.outbox:
                    when = links[j][i].schedule_tick(k, t, sc.dt)
                    if when is not None:
                        inputs[j].add_peer(when * sc.dt, msg)
        builder.add(truth, commands, statuses)
        world.advance(k, commands)
        if progress is not None:
            progress(k + 1, sc.ticks)
    return builder.build()
