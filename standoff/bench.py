"""`standoff bench` (= `make bench`): speed of the in-process runner and of the batched guidance.

Results go to a Markdown file (-o; default docs/BENCHMARKS.md) and, with --json, to stdout (then to a file
only with -o).
Figures are ratios or rates measured in one run on this machine; they are not test
assertions (shared machines are noisy).
"""
from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import json
import os
import platform
import queue
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import zenoh

from agents.agent import Agent
from agents.estimation import FilteredTarget
from agents.guidance import GuidanceInput, GuidanceParams, guidance_step
from protocol.messages import Pose, SensorReading, TargetShare, TargetState
from simworld.vehicle import VehicleState, step_vehicle
from configs.scenario import load_scenario
from standoff.formations import with_n_uavs
from agents.config import agent_config
from standoff.runner import run_scenario
from runtime.session_config import zenoh_config
from runtime.transport import free_tcp_port

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
DEFAULT_RESULTS = Path("docs/BENCHMARKS.md")  # relative to where it runs, as `make bench` does from the checkout


def bench_runner(seconds: float = 200.0) -> dict[str, float]:
    sc = load_scenario(CONFIGS / "s3_occlusion.toml")
    sc = replace(sc, duration=seconds)
    t0 = time.perf_counter()
    run_scenario(sc)
    wall = time.perf_counter() - t0
    return {"inprocess_speed_factor": seconds / wall, "inprocess_wall_s": wall, "simulated_s": seconds}


def bench_agent_tick(ticks: int = 4000, model: str = "raw") -> float:
    """Mean wall time of one Agent.step (decision + guidance) [us]. With a target filter (`model` cv, ct, imm) the
    target moves, and every other tick brings an own reading (10 Hz) and, between them, a peer's share."""
    sc = load_scenario(CONFIGS / "s3_occlusion.toml")
    if model != "raw":
        sc = sc.with_filter(model)
    agent = Agent(agent_config(sc, 1))
    v_t = 0.0 if model == "raw" else 2.0  # [m/s] the target's speed, east (raw: as this bench always measured it)
    shares: dict[int, tuple[TargetShare, ...]] = {}
    if model != "raw":  # the peer's shares, made before the clock starts: only agent 1's work is timed
        peer = FilteredTarget(2, sc.target_filter)
        for k in range(1, ticks, 2):
            t = k * sc.dt
            peer.put_own(TargetState(t, 1000.0 + v_t * t + 0.5, 0.3, 2.0, 0.0, 2))
            share = peer.share(t)
            assert share is not None
            shares[k] = (TargetShare(2, k, t, share),)
    t0 = time.perf_counter()
    for k in range(ticks):
        t = k * sc.dt
        pose = Pose(1, k, t, 900.0 + 0.1 * k, 200.0, 0.3, 15.0)
        sensor = SensorReading(1, k, TargetState(t, 1000.0 + v_t * t, 0.0, 2.0, 0.0, 1)) if k % 2 == 0 else None
        agent.step(k, t, pose, sensor, shares.get(k, ()))
    return (time.perf_counter() - t0) / ticks * 1e6


def bench_decode(n: int = 5000) -> dict[str, float]:
    """Mean wall time of decoding (and validating) one message of each kind a lockstep tick carries most [us]."""
    from protocol.codec import decode, encode
    from protocol.messages import Command, Status, Truth, UavTruth

    uavs = (UavTruth(1, 660.0, 0.0, 0.0, 15.0, 0.0, True), UavTruth(2, 260.0, 0.0, 0.0, 15.0, 0.0, True))
    msgs = {"status": Status(1, 5, 0.25, "master", 1, "dual", 0, 1, 1, "own", 0.0, 0.0, 0.0, 10, 0, 0, 0, True),
            "truth": Truth(5, 0.25, 460.0, 0.0, 0.0, 2.0, uavs), "pose": Pose(1, 5, 0.25, 600.0, 100.0, 0.3, 15.0),
            "cmd": Command(1, 5, 0.25, 15.0, 0.01)}
    out = {}
    for kind, m in msgs.items():
        b = encode(m, 5)
        t0 = time.perf_counter()
        for _ in range(n):
            decode(b, expect_kind=kind)
        out[kind] = (time.perf_counter() - t0) / n * 1e6
    return out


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


def bench_montecarlo(runs: int, n_uavs: int = 2, seconds: float | None = None, workers: int = 0) -> dict[str, float]:
    """Wall time and UAV-steps/s of `standoff montecarlo` (batch runner + per-run metrics) on S3."""
    from standoff.montecarlo import montecarlo

    sc = load_scenario(CONFIGS / "s3_occlusion.toml")
    if n_uavs != 2:
        sc = with_n_uavs(sc, n_uavs)
    if seconds is not None:
        sc = replace(sc, duration=seconds)
    t0 = time.perf_counter()
    montecarlo(sc, runs, 0, workers=workers)
    wall = time.perf_counter() - t0
    return {"runs": runs, "uavs": n_uavs, "simulated_s": sc.duration, "wall_s": wall,
            "uav_steps_per_s": runs * n_uavs * sc.ticks / wall}


def echo(endpoint: str, n: int) -> None:
    """Child process of bench_latency: answer every ping on bench/ping with a pong."""
    q: queue.Queue[bytes] = queue.Queue()
    with zenoh.open(zenoh_config("peer", ["tcp/127.0.0.1:0"], [endpoint])) as s:
        sub = s.declare_subscriber("bench/ping", lambda smp: q.put(smp.payload.to_bytes()))
        pub = s.declare_publisher("bench/pong", express=True, congestion_control=zenoh.CongestionControl.BLOCK)
        tok = s.liveliness().declare_token("bench/echo")
        for _ in range(n + 1):
            pub.put(q.get(timeout=30))
        del sub, tok


def sink(endpoint: str, seconds: float) -> None:
    """Child process of bench_put: a subscriber to bench/sink/** that does nothing with what it gets."""
    with zenoh.open(zenoh_config("peer", ["tcp/127.0.0.1:0"], [endpoint])) as s:
        sub = s.declare_subscriber("bench/sink/**", lambda smp: None)
        tok = s.liveliness().declare_token("bench/sink")
        time.sleep(seconds)
        del sub, tok


@contextlib.contextmanager
def _peer_child(session: Any, endpoint: str, token: str, call: str) -> Iterator[None]:
    """A child process running `call` (a function of this module, e.g. "echo(ep, 100)") as a Zenoh peer of
    `session` at `endpoint`: entered once its liveliness `token` is seen and its subscriptions have had time to
    reach us; killed on the way out (it may have finished already)."""
    seen: queue.SimpleQueue[int] = queue.SimpleQueue()
    live = session.liveliness().declare_subscriber(token, lambda smp: seen.put(1), history=True)
    child = subprocess.Popen([sys.executable, "-c", f"from standoff.bench import {call.split('(')[0]}; {call}"])
    try:
        seen.get(timeout=30)
        time.sleep(0.3)  # let the child's subscription reach us
        yield
    finally:
        child.kill()
        child.wait()
        del live


def bench_put(bursts: int = 2000) -> dict[str, float]:
    """Wall time of one Zenoh put [us] to a subscriber in another process, as a lockstep tick makes them: bursts of
    6 puts (the world's per tick) every 1.5 ms, 120 B each; express (what the processes use: the caller writes to the
    socket) and batched (express=False: Zenoh's transmit thread writes)."""
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    out: dict[str, float] = {}
    with zenoh.open(zenoh_config("peer", [ep], [])) as s, _peer_child(s, ep, "bench/sink", f"sink({ep!r}, 60.0)"):
        for express in (True, False):
            pubs = [s.declare_publisher(f"bench/sink/{i}", express=express,
                                        congestion_control=zenoh.CongestionControl.BLOCK) for i in range(6)]
            per_put = []
            for _ in range(bursts):
                t0 = time.perf_counter()
                for pb in pubs:
                    pb.put(b"x" * 120)
                per_put.append((time.perf_counter() - t0) / len(pubs))
                time.sleep(0.0015)
            out["put_express_us" if express else "put_batched_us"] = float(np.median(per_put)) * 1e6
            for pb in pubs:
                pb.undeclare()
    return out


def bench_latency(n: int = 2000) -> dict[str, float]:
    """Round trip of a 100-byte message between two processes (Zenoh, loopback TCP, our callback->queue path)."""
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    q: queue.Queue[bytes] = queue.Queue()
    with zenoh.open(zenoh_config("peer", [ep], [])) as s:
        sub = s.declare_subscriber("bench/pong", lambda smp: q.put(smp.payload.to_bytes()))
        pub = s.declare_publisher("bench/ping", express=True, congestion_control=zenoh.CongestionControl.BLOCK)
        with _peer_child(s, ep, "bench/echo", f"echo({ep!r}, {n})"):
            rtt = []
            for _ in range(n + 1):
                t0 = time.perf_counter()
                pub.put(b"x" * 100)
                q.get(timeout=10)
                rtt.append(time.perf_counter() - t0)
        del sub
    r = np.sort(np.array(rtt[1:])) * 1e6
    return {"latency_p50_us": float(np.percentile(r, 50)) / 2, "latency_p99_us": float(np.percentile(r, 99)) / 2,
            "rtt_p50_us": float(np.percentile(r, 50)), "rtt_p99_us": float(np.percentile(r, 99))}


def bench_lockstep(n_uavs: int = 2, seconds: float = 200.0, config: str = "s3_occlusion.toml", record: bool = False,
                   graph: str | None = None) -> dict[str, float]:
    """Distributed lockstep run (world + n agents, with the recorder if `record`) of `config`, on the
    communication `graph` if given (\"ring\"): simulated s per wall s."""
    sc = load_scenario(CONFIGS / config)
    text = sc.text.replace("duration = 800.0", f"duration = {seconds}")
    with tempfile.TemporaryDirectory() as d:
        cfg = Path(d) / "bench.toml"
        if n_uavs != 2:
            text = _n_uav_text(with_n_uavs(sc, n_uavs), text)
        if graph is not None:
            text = _with_graph(text, graph)
        cfg.write_text(text)
        only = ["world"] + [f"agent:{i}" for i in range(1, n_uavs + 1)] + (["record"] if record else [])
        out = subprocess.run([sys.executable, "-m", "standoff.cli", "-v", "launch", str(cfg), "--only",
                              ",".join(only), "--run", f"bench{n_uavs}",
                              "-o", str(Path(d) / "b.mcap")], capture_output=True, text=True, timeout=1200)
        world_log = (Path(d) / "b.logs" / "world.log").read_text()
        m = re.search(r"in ([0-9.]+) s wall: ([0-9.]+) x real time", world_log)
        if out.returncode != 0 or m is None:
            raise RuntimeError(f"lockstep bench failed: {out.stderr[-2000:]}")
        agent_log = (Path(d) / "b.logs" / "agent1.log").read_text()
    ticks = seconds / sc.dt
    # where agent 1's wall time went (its "run over" log line, agents/node.py), per tick [ms]
    def per_tick(log: str) -> dict[str, float]:  # a "... wall time: a_s 1.23, b_s 4.56" line, per tick [ms]
        return {k: 1000.0 * float(v) / ticks for k, v in re.findall(r"(\w+)_s ([0-9.]+)", log.split("wall time:")[-1].splitlines()[0])}

    return {"wall_s": float(m.group(1)), "speed_factor": float(m.group(2)), "tick_ms": 1000 * float(m.group(1)) / ticks,
            "agent1_ms_per_tick": per_tick(agent_log), "world_ms_per_tick": per_tick(world_log)}


def _with_graph(text: str, graph: str) -> str:
    """Config text flying the communication graph `graph` (S3 has no [formation] table of its own)."""
    if re.search(r"^\[formation\]", text, flags=re.M):
        raise ValueError("the bench config already has a [formation] table")
    body = re.sub(r"\[\[uav\]\].*", "", text, count=1, flags=re.S).rstrip()  # everything before the first [[uav]]
    return body + f'\n\n[formation]\ngraph = "{graph}"\n\n' + text[len(body):].lstrip()


def _n_uav_text(sc: Any, text: str) -> str:
    """Config text with the [[uav]] tables replaced by those of `sc` (obstacles, target, gains unchanged)."""
    body = re.sub(r"\[\[uav\]\].*?(?=\n\[(?!\[uav))", "", text, flags=re.S)
    uavs = "".join(f"\n[[uav]]\nid = {u.id}\nposition = [{u.x!r}, {u.y!r}]\nheading_deg = 0.0\nspeed = 15.0\n" for u in sc.uavs)
    return body.rstrip() + "\n" + uavs


def results_file(output: str | None, as_json: bool) -> Path | None:
    """Where the Markdown results go: -o if given, else docs/BENCHMARKS.md, except that --json alone writes none
    (a person asking for the figures on stdout does not expect the committed results rewritten)."""
    if output is not None:
        return Path(output)
    return None if as_json else DEFAULT_RESULTS


def main(args: argparse.Namespace) -> int:
    runner = bench_runner()
    lat = bench_latency()
    put = bench_put()
    s3 = bench_lockstep(2, 200.0)
    s3_jsbsim = bench_lockstep(2, 200.0, "s3_jsbsim.toml")
    s3_recorded = bench_lockstep(2, 200.0, record=True)
    scaling = {n: bench_lockstep(n, 30.0) for n in (2, 4, 8)}
    n16 = bench_lockstep(16, 30.0, graph="ring")
    mc_s3 = bench_montecarlo(1000)
    mc_n = [bench_montecarlo(r, 2, 120.0) for r in (50, 200, 1000, 4000)]
    mc_uavs = [bench_montecarlo(1000, n, 60.0) for n in (2, 3, 4, 8)]
    mc_one = bench_montecarlo(2000, 2, 120.0, workers=1)
    res: dict[str, Any] = {
        **runner,
        "lockstep_speed_factor": s3["speed_factor"],
        "lockstep_tick_ms": s3["tick_ms"],
        "lockstep_agent1_ms_per_tick": s3["agent1_ms_per_tick"],
        "lockstep_world_ms_per_tick": s3["world_ms_per_tick"],
        "lockstep_speed_factor_recorded": s3_recorded["speed_factor"],
        "lockstep_tick_ms_recorded": s3_recorded["tick_ms"],
        "lockstep_speed_factor_n16": n16["speed_factor"],
        "lockstep_tick_ms_n16": n16["tick_ms"],
        "lockstep_speed_factor_jsbsim": s3_jsbsim["speed_factor"],
        "lockstep_tick_ms_jsbsim": s3_jsbsim["tick_ms"],
        **lat,
        **put,
        "agent_tick_us": bench_agent_tick(),
        "agent_tick_imm_us": bench_agent_tick(model="imm"),
        "decode_us": bench_decode(),
        "batch_uav_steps_per_s": bench_batch(),
        "lockstep_scaling": {str(n): v for n, v in scaling.items()},
        "montecarlo_s3_1000": mc_s3, "montecarlo_by_runs": mc_n, "montecarlo_by_uavs": mc_uavs, "montecarlo_one_worker": mc_one,
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
        "date": _dt.date.today().isoformat(),
    }
    if args.json:
        print(json.dumps(res, indent=2))
    out = results_file(args.output, args.json)
    if out is None:
        return 0
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(
        "# Benchmarks\n\n"
        f"Produced by `make bench` (`standoff bench -o {out}`) on {res['date']}, {res['machine']}.\n\n"
        "| measure | value |\n|---|---|\n"
        f"| **lockstep, separate processes over Zenoh**, S3 (world + 2 agents, 20 Hz, 200 s simulated, no recorder) | "
        f"{res['lockstep_speed_factor']:.1f} x real time ({res['lockstep_tick_ms']:.2f} ms per tick; goal 100 x) |\n"
        f"| the same **with the recorder** (world + 2 agents + recorder writing MCAP) | "
        f"{res['lockstep_speed_factor_recorded']:.1f} x real time ({res['lockstep_tick_ms_recorded']:.2f} ms per tick; goal 50 x) |\n"
        f"| **16 agents**, ring graph (S3 obstacles and target, 30 s simulated, no recorder) | "
        f"{res['lockstep_speed_factor_n16']:.1f} x real time ({res['lockstep_tick_ms_n16']:.2f} ms per tick; goal 10 x) |\n"
        f"| the same on the **JSBSim airframe** (`configs/s3_jsbsim.toml`: 2 JSBSim aircraft at 120 Hz in the world) | "
        f"{res['lockstep_speed_factor_jsbsim']:.1f} x real time ({res['lockstep_tick_ms_jsbsim']:.2f} ms per tick; goal 10 x) |\n"
        f"| inter-process message latency, one way (half the round trip, 100 B, loopback TCP) | "
        f"p50 {res['latency_p50_us']:.0f} us, p99 {res['latency_p99_us']:.0f} us |\n"
        f"| one Zenoh put to a subscriber in another process, in bursts of 6 every 1.5 ms (median) | "
        f"express (as the processes publish) {res['put_express_us']:.1f} us, batched {res['put_batched_us']:.1f} us |\n"
        f"| in-process runner, S3 (2 UAVs, 20 Hz), simulated s per wall s | {res['inprocess_speed_factor']:.1f} x real time "
        f"({res['simulated_s']:.0f} s in {res['inprocess_wall_s']:.2f} s) |\n"
        f"| one agent tick (decision + guidance, Agent.step) | {res['agent_tick_us']:.0f} us "
        f"(with the imm target filter, a reading and a peer's share every 0.1 s: {res['agent_tick_imm_us']:.0f} us) |\n"
        "| decoding one validated message (codec) | " + ", ".join(f"{k} {v:.1f} us" for k, v in res["decode_us"].items()) + " |\n"
        f"| batched guidance + vehicle (4096 UAVs per numpy call) | {res['batch_uav_steps_per_s']:.3g} UAV-steps/s |\n\n"
        "\nLockstep tick cost with the number of agents (S3 obstacles and target, 30 s simulated, no recorder; complete graph up to 8):\n\n"
        "| agents | x real time | ms per tick |\n|---|---|---|\n"
        + "".join(f"| {n} | {v['speed_factor']:.1f} | {v['tick_ms']:.2f} |\n" for n, v in res["lockstep_scaling"].items())
        + f"| 16 (ring graph) | {res['lockstep_speed_factor_n16']:.1f} | {res['lockstep_tick_ms_n16']:.2f} |\n"
        + "\nAll processes share the machine's 2 cores, and the world waits for the slowest agent every tick. Where agent 1's\n"
        "wall time goes, per tick (its `run over` log line; S3, 2 agents, 200 s, the first row of this file):\n\n"
        "| waiting for the world's clock | clock to all inputs in | agent work | of which Agent.step | of which publishing |\n"
        "|---|---|---|---|---|\n"
        + "| {wait_world:.3f} ms | {wait_inputs:.3f} ms | {compute:.3f} ms | {step:.3f} ms | {publish:.3f} ms |\n".format(
            **res["lockstep_agent1_ms_per_tick"])
        + "\nAnd the world's (its `ran` log line, the same run). What neither side spends working is the hand-over: a\n"
        "message's way from one process's put to the other's loop, twice a tick:\n\n"
        "| its model and encoding | its puts | from the clock's put to every command in | integrating |\n|---|---|---|---|\n"
        + "| {observe:.3f} ms | {publish:.3f} ms | {wait:.3f} ms | {advance:.3f} ms |\n".format(**res["lockstep_world_ms_per_tick"])
        + "\n## Monte Carlo batch runner (`standoff montecarlo`, standoff/batch.py)\n\n"
        "Whole runs: world (target, LOS, sensor noise), decision, guidance and vehicle vectorised over runs x UAVs, "
        "plus the per-run metrics; one worker process per core, an even share of the runs each. Goals: >= 1e6 "
        "UAV-steps/s, 1000 runs of S3 in < 120 s.\n\n"
        f"| **1000 runs of S3** (800 s each, 2 UAVs, 20 Hz: {mc_s3['runs'] * 2 * 16000:.3g} UAV-steps) | "
        f"**{mc_s3['wall_s']:.1f} s** ({mc_s3['uav_steps_per_s']:.3g} UAV-steps/s) |\n|---|---|\n"
        f"| one worker, 2000 runs x 2 UAVs, 120 s | {mc_one['uav_steps_per_s']:.3g} UAV-steps/s |\n"
        f"| best of the sweep below (all workers) | **{max(m['uav_steps_per_s'] for m in mc_n):.3g} UAV-steps/s** |\n\n"
        "Cost with the number of runs N (S3, 2 UAVs, 120 s simulated, all workers; wall time includes starting the "
        "workers and the per-run metrics):\n\n"
        "| runs | wall [s] | UAV-steps/s |\n|---|---|---|\n"
        + "".join(f"| {m['runs']} | {m['wall_s']:.2f} | {m['uav_steps_per_s']:.3g} |\n" for m in mc_n)
        + "\nCost with the number of UAVs n (S3 target and obstacles, 1000 runs, 60 s, all workers; the consensus and "
        "the arbitration are (n x n) per run):\n\n"
        "| UAVs | wall [s] | UAV-steps/s |\n|---|---|---|\n"
        + "".join(f"| {m['uavs']} | {m['wall_s']:.2f} | {m['uav_steps_per_s']:.3g} |\n" for m in mc_uavs)
        + "\nSmall batches pay numpy's per-call cost (~1 us per array operation, a few hundred per step); from ~1000 "
        "UAVs per worker the cost per UAV-step is flat until the (n x n) terms grow.\n"
    )
    if not args.json:
        print(out.read_text())
    return 0
