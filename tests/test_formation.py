"""n UAVs: communication graphs, 2 pi / n spacing, priority roles, in-process and as processes (issue 7)."""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from agents import graph
from agents.agent import Agent
from conftest import CONFIGS
from procs import launch
from protocol.messages import Pose, SensorReading, StateTuple, TargetState
from configs.scenario import ConfigError, load_scenario, parse_scenario
from standoff.metrics import summarize
from standoff.recording import load_recording
from agents.config import agent_config
from standoff.runner import run_scenario


def test_ring_and_complete_graphs_and_strong_connectivity() -> None:
    ids = (1, 2, 3, 4)
    assert graph.ring(ids) == {1: (2, 4), 2: (1, 3), 3: (2, 4), 4: (1, 3)}
    assert graph.complete((1, 2, 3)) == {1: (2, 3), 2: (1, 3), 3: (1, 2)}
    assert graph.strongly_connected(graph.ring(ids))
    directed_cycle = graph.from_edges(ids, [(1, 2), (2, 3), (3, 4), (4, 1)])
    assert directed_cycle == {1: (4,), 2: (1,), 3: (2,), 4: (3,)} and graph.strongly_connected(directed_cycle)
    assert not graph.strongly_connected(graph.from_edges(ids, [(1, 2), (2, 3), (3, 4)]))  # 1 hears nobody


def _with_formation(table: str) -> str:
    text = (CONFIGS / "s6_three_uavs.toml").read_text()
    start = text.index("[formation]")
    end = text.index("[metrics]")
    return text[:start] + table + "\n\n" + text[end:]


@pytest.mark.parametrize(("table", "key", "message"), [
    ('[formation]\ngraph = "edges"\nedges = [[1, 2], [2, 3]]', "formation.edges", "strongly connected"),
    ('[formation]\ngraph = "edges"\nedges = [[1, 5]]', "formation.edges[0]", "two different UAV ids"),
    ('[formation]\ngraph = "edges"', "formation.edges", "exactly when"),
    ('[formation]\ngraph = "star"', "formation.graph", "star"),
])
def test_bad_graphs_are_config_errors_that_name_the_key(table: str, key: str, message: str) -> None:
    with pytest.raises(ConfigError) as exc:
        parse_scenario(_with_formation(table), "s6.toml")
    assert key in str(exc.value) and message in str(exc.value) and "s6.toml" in str(exc.value)


def test_consensus_uses_only_the_graph_neighbours() -> None:
    """In a ring of four, UAV 1 hears tuples from 2, 3 and 4 but coordinates its phase with 2 and 4 only."""
    sc = load_scenario(CONFIGS / "s7_four_uavs_ring.toml")
    agent = Agent(agent_config(sc, 1))
    inbox = [StateTuple(j, 1, 0.0, 1, 1, 100.0 * j, 0.0, 0.0, 15.0, 3) for j in (2, 3, 4)]
    agent.step(0, 0.0, Pose(1, 0, 0.0, 0.0, 0.0, 0.0, 15.0), SensorReading(1, 0, TargetState(0.0, 500.0, 0.0, 0.0, 0.0, 1)), inbox)
    theta, offset = agent._peer_phase(0.0, 500.0, 0.0)  # a_ij = 1 for each of them
    assert len(theta) == 2
    assert offset == pytest.approx([(1 - 2) * math.pi / 2, (1 - 4) * math.pi / 2])


@pytest.mark.parametrize(("name", "spacing_deg"), [("s6_three_uavs", 120.0), ("s7_four_uavs_ring", 90.0)])
def test_n_uavs_converge_to_even_spacing_and_hand_roles_over_within_the_bound(name: str, spacing_deg: float) -> None:
    sc = replace(load_scenario(CONFIGS / f"{name}.toml"), duration=300.0)
    tr = run_scenario(sc)
    s = summarize(sc, tr)
    assert s["spacing_converged_s"] is not None and s["spacing_converged_s"] < 250.0
    assert s["mean_spacing_error_after_deg"] < 5.0
    # every neighbour pair really is 2 pi / n apart at the end
    _, th = tr.range_and_los()
    order = np.argsort(np.mod(th[:, -1], 2 * math.pi))
    gaps = np.degrees(np.diff(np.mod(th[order, -1], 2 * math.pi), append=np.mod(th[order[0], -1], 2 * math.pi) + 2 * math.pi))
    assert np.all(np.abs(gaps - spacing_deg) < 10.0), gaps
    assert s["role_changes"] >= 2 and s["tau_within_bound"], s["tau_decision_s"]
    assert all(m["continuity"] == 1.0 for m in s["uav"].values())


@pytest.mark.parametrize(("name", "seconds"), [("s6_three_uavs", 50.0), ("s7_four_uavs_ring", 30.0)])
def test_n_uavs_as_separate_processes_equal_the_inprocess_run(name: str, seconds: float, tmp_path: Path) -> None:
    cfg = tmp_path / f"{name}.toml"
    cfg.write_text((CONFIGS / f"{name}.toml").read_text().replace("duration = 800.0", f"duration = {seconds}"))
    s = launch(cfg, tmp_path / "run.mcap")
    sc, tr = load_recording(tmp_path / "run.mcap")
    ref = run_scenario(load_scenario(cfg))
    assert len(tr.uav_ids) == len(sc.uavs) == len(ref.uav_ids)
    assert np.max(np.abs(tr.pos - ref.pos)) <= 1e-9
    assert np.array_equal(tr.master, ref.master)
    assert s["role_change_times_s"] == summarize(load_scenario(cfg), ref)["role_change_times_s"]
    assert s["tau_within_bound"]
