"""One UAV's agent configuration, read from the scenario every process loads."""
from __future__ import annotations

from agents.agent import AgentConfig
from configs.scenario import Scenario


def agent_config(sc: Scenario, uav_id: int) -> AgentConfig:
    spec = next(u for u in sc.uavs if u.id == uav_id)
    return AgentConfig(uav_id=uav_id, uav_ids=sc.uav_ids, guidance=spec.guidance, decision=sc.decision, dt=sc.dt,
                       target_filter=sc.target_filter, neighbours=None if sc.graph is None else sc.graph[uav_id],
                       phasing=sc.phasing, obstacles=tuple((o.center[0], o.center[1], o.radius) for o in sc.obstacles))
