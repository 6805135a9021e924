"""In-process runner: world and agents in one loop, messages passed as objects.

Tick semantics (shared with the distributed lockstep runtime):
  1. the world publishes pose and sensor of tick k (time t_k);
  2. each agent handles the peer messages due at tick k, then its pose and sensor, and
     answers with its command and outgoing messages;
  3. messages sent on tick k are due at tick k + 1 on an ideal link, later or never through
     the link emulator (runtime/links.py, one per directed link, drawn in send order);
  4. the world integrates every vehicle over [t_k, t_k+1] with the commands of tick k.
"""
from __future__ import annotations

from dataclasses import replace
from typing import Any, Callable

from agents.agent import Agent
from agents.config import agent_config
from agents.inputs import InputBuffer
from configs.scenario import Scenario
from protocol.messages import Command, Status
from runtime.links import link_emulators, with_link_counters
from simworld.build import build_world
from standoff.trace import Trace, TraceBuilder


def run_scenario(sc: Scenario, progress: Callable[[int, int], None] | None = None) -> Trace:
    """Run `sc` in-process and return its trace."""
    world = build_world(sc)
    agents = {i: Agent(agent_config(sc, i)) for i in sc.uav_ids}
    inputs = {i: InputBuffer(sc.decision.obs_timeout) for i in sc.uav_ids}  # the agent process's inputs, by time
    links = {j: link_emulators(sc.links, sc.uav_ids, j, sc.seed) for j in sc.uav_ids}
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
