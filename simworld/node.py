"""`standoff world`: the world as a process on Zenoh.

Publishes per tick the ground truth, each UAV's pose and (when the LOS is clear and a
sample is due) its sensor reading, then the clock; integrates the vehicles with the
commands it gets back. Lockstep: tick k+1 starts only when every live agent has
answered tick k. Real time: a fixed-rate loop that uses each agent's latest command.

With [mavlink] enabled every UAV is also a MAVLink vehicle on its own UDP port
(`simworld.mavlink_vehicle`): telemetry each tick, and for UAVs whose adapter is
"mavlink" the speed and yaw rate flown are the ones commanded over MAVLink. Their Zenoh
`cmd` still closes the lockstep barrier (the adapter sends it after the vehicle acked).
"""
from __future__ import annotations

import argparse
import logging
import threading
import time
from typing import Any

import zenoh

from protocol.codec import encode
from protocol.frames import GeoOrigin
from protocol.keys import Keys
from protocol.messages import Clock, Command
from configs.scenario import Scenario
from runtime.health import HealthSampler
from runtime.inbox import Inbox
from runtime.lifecycle import stop_event
from runtime.roster import Roster, roles_from
from simworld.build import build_world
from runtime.transport import open_session, subscribe
from simworld.autopilot import AutopilotLink
from simworld.fleet import AutopilotFleet
from simworld.mavlink_vehicle import MavlinkVehicle

log = logging.getLogger("standoff.world")
BARRIER_TIMEOUT = 10.0  # [s] wall time to wait for one agent's command before declaring it lost
STARTUP_TIMEOUT = 60.0  # [s] wall time to wait for the processes in --wait-for


def main(sc: Scenario, args: argparse.Namespace) -> int:
    keys = Keys(args.run or sc.name)
    stop = stop_event()
    inbox = Inbox(keys, "world")
    if sc.autopilots and not args.realtime:
        raise ValueError(f"[vehicle] source = {sc.vehicle_source!r}: autopilots fly in real time; add --realtime")
    fleet = autopilot_fleet(sc) if sc.autopilots else None  # connects first: SITL opens its other ports only then
    world = build_world(sc, fleet)
    wait_for = roles_from(args.wait_for, sc.uav_ids) - {"world"}
    roster = Roster(keys, on_change=inbox.on_presence)  # a restarted agent's ticks count afresh
    vehicles = mavlink_vehicles(sc, getattr(args, "mavlink_key", None))
    flown_by_mavlink = {u.id for u in sc.uavs if u.adapter == "mavlink"} & set(vehicles)  # the world's own MAVLink vehicles
    try:
        with open_session(args, is_world=True, user="world") as session:
            opts = dict(congestion_control=zenoh.CongestionControl.BLOCK, express=True)
            subs = [subscribe(session.declare_subscriber, keys.uav_any("cmd"), inbox.on_sample)]
            p_clock = session.declare_publisher(keys.clock, **opts)
            p_truth = session.declare_publisher(keys.truth, **opts)
            p_pose = {i: session.declare_publisher(keys.uav(i, "pose"), **opts) for i in sc.uav_ids}
            p_sensor = {i: session.declare_publisher(keys.uav(i, "sensor"), **opts) for i in sc.uav_ids}
            p_health = session.declare_publisher(keys.health("world"), **opts)
            health = HealthSampler("world")
            roster_sub = roster.subscribe(session)
            token = session.liveliness().declare_token(keys.alive("world"))
            cmds: dict[int, dict[int, Command]] = {}  # tick -> uav -> command

            def pump(timeout: float) -> None:
                r = inbox.get(timeout)
                if r is not None and r.kind == "cmd" and r.env is not None:
                    c: Command = r.env.body
                    cmds.setdefault(c.tick, {})[c.uav] = c

            def still_alive(ids: set[int]) -> set[int]:
                gone = {i for i in ids if not roster.is_alive(f"agent/{i}")}
                for i in sorted(gone):
                    log.warning("agent %d is gone; its UAV flies straight from now on", i)
                return ids - gone

            def readmit(ids: set[int], k: int) -> set[int]:
                """Agents that are back (restarted, or unfrozen and reconnected): waited for again from tick k."""
                back = {i for i in sc.uav_ids if i not in ids and roster.is_ready(f"agent/{i}")}
                for i in sorted(back):
                    log.warning("agent %d is back; waiting for its commands again from tick %d", i, k)
                return ids | back

            p_vehicle = {i: session.declare_publisher(keys.uav(i, "vehicle"), **opts) for i in sc.uav_ids}
            if fleet is not None:
                prepare_autopilots(sc, fleet, stop)
            missing = roster.wait("ready", wait_for, STARTUP_TIMEOUT, stop)
            if missing and not stop.is_set():
                log.error("start-up: still waiting for %s to be ready after %.0f s", sorted(missing), STARTUP_TIMEOUT)
                return 3
            log.info("start: %s (%s), %d ticks of %.3f s, %s", keys.run, "real time" if args.realtime else "lockstep",
                     sc.ticks, sc.dt, "everyone up" if wait_for else "not waiting for anyone")
            epoch = time.time()
            t_next = t_start = time.monotonic()
            prev_sent = tuple(0 for _ in sc.uav_ids)
            live = still_alive(set(sc.uav_ids)) if not args.realtime else set()
            rc = 0
            # where lockstep wall time goes: observe_s (the world's model and the encoding), publish_s (the puts),
            # wait_s (from the clock's put until every live agent's command is in), advance_s (integrating them)
            spent = {"observe_s": 0.0, "publish_s": 0.0, "wait_s": 0.0, "advance_s": 0.0}
            for k in range(sc.ticks):
                if stop.is_set():
                    rc = 130
                    break
                if not args.realtime and k > 0:  # before this tick's poses, so a returning agent gets all of tick k
                    live = readmit(live, k)
                t_work = time.monotonic()
                poses, readings, truth = world.observe(k)
                t_observed = time.monotonic()
                for u in truth.uavs:  # before the clock, so a MAVLink-flown agent has its pose when tick k opens
                    if u.uav in vehicles:
                        pz = poses[u.uav]
                        air = (pz.airspeed, pz.yaw) if pz.airspeed > 0.0 else (None, None)
                        vehicles[u.uav].telemetry(k, truth.t, u.x, u.y, u.heading, u.speed, u.yaw_rate, *air, (u.wind_x, u.wind_y))
                p_truth.put(encode(truth, k))
                if world.fleet.reporting:
                    for rep in world.fleet.reports(k, truth.t):
                        p_vehicle[rep.uav].put(encode(rep, k))
                for i in sc.uav_ids:
                    # the reading before the pose: a real-time agent steps as soon as a new pose is in, and would
                    # otherwise take this tick's reading one step (a period) late
                    if readings[i] is not None:
                        p_sensor[i].put(encode(readings[i], k))
                    p_pose[i].put(encode(poses[i], k))
                live = still_alive(live)
                sensors = tuple(i for i in sc.uav_ids if readings[i] is not None)
                p_clock.put(encode(Clock(k, world.time(k), epoch, sensors, prev_sent, tuple(sorted(live))), k))
                t_sent = time.monotonic()
                spent["observe_s"] += t_observed - t_work
                spent["publish_s"] += t_sent - t_observed
                if args.realtime:
                    health.worked(time.monotonic() - t_work)
                    h = health.sample(time.time() - epoch, inbox.q.qsize() + sum(len(c) for c in cmds.values()))
                    if h is not None:
                        p_health.put(encode(h, k))
                    t_next += sc.dt
                    while True:
                        pump(max(0.0, min(0.005, t_next - time.monotonic())))
                        if time.monotonic() >= t_next:
                            break
                    latest = {}
                    for tick in sorted(cmds):
                        latest.update(cmds[tick])
                    cmds = {k: latest} if latest else {}
                    tick_cmds = latest
                else:
                    waited = time.monotonic()
                    while not live <= set(cmds.get(k, {})) and not stop.is_set():
                        pump(0.5)
                        live = still_alive(live)
                        if time.monotonic() - waited > BARRIER_TIMEOUT:
                            missing = live - set(cmds.get(k, {}))
                            log.error("tick %d: no command from %s for %.0f s; flying them straight from now on",
                                      k, sorted(missing), BARRIER_TIMEOUT)
                            live -= missing
                    tick_cmds = cmds.pop(k, {})
                    for old in [t for t in cmds if t < k]:
                        del cmds[old]
                prev_sent = tuple(tick_cmds[i].peer_sent if i in tick_cmds else 0 for i in sc.uav_ids)
                tick_cmds = dict(tick_cmds)
                for i in flown_by_mavlink:
                    mc = vehicles[i].command_for(poses[i].heading, poses[i].speed)
                    if mc is None:
                        tick_cmds.pop(i, None)  # never commanded over MAVLink: it flies straight
                    else:
                        tick_cmds[i] = Command(i, k, truth.t, mc[0], mc[1])
                t_in = time.monotonic()
                world.advance(k, tick_cmds)
                spent["wait_s"] += t_in - t_sent
                spent["advance_s"] += time.monotonic() - t_in
            k_end = sc.ticks
            wall = time.monotonic() - t_start
            log.info("ran %d ticks (%.1f s simulated) in %.2f s wall: %.1f x real time; wall time: %s", k_end, k_end * sc.dt,
                     wall, k_end * sc.dt / max(wall, 1e-9), ", ".join(f"{n} {v:.2f}" for n, v in spent.items()))
            p_clock.put(encode(Clock(k_end, world.time(k_end), epoch, (), prev_sent, (), done=True), k_end))
            if inbox.rejected:
                log.warning("rejected payloads: %s", dict(inbox.rejected))
            time.sleep(0.2)  # let the done clock leave before the session closes
            del token, subs, roster_sub
    finally:
        for v in vehicles.values():
            log.info("UAV %d MAVLink: %s", v.uav, v.counters)
            v.close()
        if fleet is not None:
            fleet.close()
    return rc


def autopilot_fleet(sc: Scenario) -> AutopilotFleet:
    """A MAVLink link to every UAV's autopilot (the world's own: SITL's SERIAL0, or the configured URL)."""
    origin = GeoOrigin(*sc.mavlink.origin)
    links = {}
    try:
        for i in sc.uav_ids:
            url = sc.links_of(i)[0]
            log.info("UAV %d: autopilot telemetry from %s", i, url)
            links[i] = AutopilotLink(i, url, origin)
    except BaseException:
        for link in links.values():
            link.close()
        raise
    return AutopilotFleet(links)


def prepare_autopilots(sc: Scenario, fleet: AutopilotFleet, stop: Any) -> None:
    """Every autopilot to GUIDED at its altitude, in parallel, before the scenario clock starts."""
    errors: list[BaseException] = []

    def one(i: int) -> None:
        try:
            u = next(x for x in sc.uavs if x.id == i)
            fleet.links[i].prepare(sc.altitude_of(i), sc.sitl.ready_timeout, start=(u.x, u.y))
        except BaseException as exc:  # noqa: BLE001 - reported below, in the main thread
            errors.append(exc)

    threads = [threading.Thread(target=one, args=(i,), daemon=True) for i in fleet.ids]
    for t in threads:
        t.start()
    for t in threads:
        while t.is_alive() and not stop.is_set():
            t.join(0.5)
    if errors:
        raise errors[0]
    log.info("every autopilot is in GUIDED; starting the scenario clock")


def mavlink_vehicles(sc: Scenario, key_file: str | None) -> dict[int, MavlinkVehicle]:
    """One MAVLink vehicle per UAV when [mavlink] is enabled (started), else none."""
    m = sc.mavlink
    if not m.enabled:
        return {}
    key = None
    if m.signing:
        from protocol.mavlink import key_id, load_key

        key = load_key(key_file)
        log.info("MAVLink signing on (key %s)", key_id(key))
    origin = GeoOrigin(*m.origin)
    return {u.id: MavlinkVehicle(u.id, m.host, m.base_port + u.id, origin, m.altitude, sc.dt, key,
                                 accept_commands=u.adapter == "mavlink").start() for u in sc.uavs}
