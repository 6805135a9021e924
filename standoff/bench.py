"""`standoff bench` (= `make bench`): speed of the in-process runner and of the batched guidance.

Results go to a Markdown file (default docs/BENCHMARKS.md) and, with --json, to stdout.
Figures are ratios or rates measured in one run on this machine; they are not test
assertions (shared machines are noisy).
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from agents.agent import Agent
from agents.guidance import GuidanceInput, GuidanceParams, guidance_step
from protocol.messages import Pose, SensorReading, TargetState
from simworld.vehicle import VehicleState, step_vehicle
from standoff.config import load_scenario
from standoff.runner import agent_config, run_scenario

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def bench_runner(seconds: float = 200.0) -> dict[str, float]:
    sc = load_scenario(CONFIGS / "s3_occlusion.toml")
    sc = replace(sc, duration=seconds)
    t0 = time.perf_counter()
    run_scenario(sc)
    wall = time.perf_counter() - t0
    return {"inprocess_speed_factor": seconds / wall, "inprocess_wall_s": wall, "simulated_s": seconds}


def bench_agent_tick(ticks: int = 4000) -> float:
    """Mean wall time of one Agent.step (decision + guidance) [us]."""
    sc = load_scenario(CONFIGS / "s3_occlusion.toml")
    agent = Agent(agent_config(sc, 1))
    t0 = time.perf_counter()
    for k in range(ticks):
        t = k * sc.dt
        pose = Pose(1, k, t, 900.0 + 0.1 * k, 200.0, 0.3, 15.0)
        sensor = SensorReading(1, k, TargetState(t, 1000.0, 0.0, 2.0, 0.0, 1)) if k % 2 == 0 else None
        agent.step(k, t, pose, sensor, ())
    return (time.perf_counter() - t0) / ticks * 1e6


def bench_batch(batch: int = 4096, steps: int = 200) -> float:
    """UAV-steps per second of guidance + vehicle, vectorised over a batch of UAVs."""
    p = GuidanceParams()
    rng = np.random.default_rng(0)
    a = rng.uniform(-np.pi, np.pi, batch)
    s = VehicleState(300.0 * np.stack([np.cos(a), np.sin(a)], 1), rng.uniform(-np.pi, np.pi, batch), np.full(batch, 15.0), np.zeros(batch))
    integral, zeros, none = np.zeros(batch), np.zeros((batch, 2)), np.zeros((batch, 0))
    t0 = time.perf_counter()
    for _ in range(steps):
        o = guidance_step(GuidanceInput(s.position, s.heading, s.speed, zeros, zeros, none, none, none, integral), p, 0.05)
        integral = o.integral
        s = step_vehicle(s, o.speed_cmd, o.yaw_rate_cmd, p.limits, 0.05)
    return batch * steps / (time.perf_counter() - t0)


def main(args: argparse.Namespace) -> int:
    runner = bench_runner()
    res: dict[str, Any] = {
        **runner,
        "agent_tick_us": bench_agent_tick(),
        "batch_uav_steps_per_s": bench_batch(),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
        "date": _dt.date.today().isoformat(),
    }
    if args.json:
        print(json.dumps(res, indent=2))
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(
        "# Benchmarks\n\n"
        f"Produced by `make bench` (`standoff bench -o {out}`) on {res['date']}, {res['machine']}.\n\n"
        "| measure | value |\n|---|---|\n"
        f"| in-process runner, S3 (2 UAVs, 20 Hz), simulated s per wall s | {res['inprocess_speed_factor']:.1f} x real time "
        f"({res['simulated_s']:.0f} s in {res['inprocess_wall_s']:.2f} s) |\n"
        f"| one agent tick (decision + guidance, Agent.step) | {res['agent_tick_us']:.0f} us |\n"
        f"| batched guidance + vehicle (4096 UAVs per numpy call) | {res['batch_uav_steps_per_s']:.3g} UAV-steps/s |\n\n"
        "The distributed (Zenoh, multi-process) figures — lockstep speed, message latency, scaling with\n"
        "the number of agents — belong to the distributed runtime and are not measured yet.\n"
    )
    if not args.json:
        print(out.read_text())
    return 0
