"""`standoff agent --id I`: one UAV as a process on Zenoh (the only module of `agents` that does I/O).

It knows only what arrives on its keys: its pose, its sensor, its peers' tuples and
target shares, the clock. Each tick it runs `Agent.step` (the same function the
in-process runner calls) and publishes its peer messages, status and command.

Lockstep: tick k is processed once the clock of k, the pose of k, the sensor reading of
k (if the clock announces one) and every peer message sent on tick k-1 (the clock carries
their count) have arrived. Peer messages then pass the emulated link into this UAV in
send order, exactly as in the in-process runner, so the run is reproducible bit for bit.
Real time: every pose triggers a step at the agent's own clock (wall time since the
world's epoch plus the configured offset); link delays are applied in that time.

Adapter "mavlink" (per UAV in the config): the pose comes from the vehicle's MAVLink
telemetry and the command goes to it over MAVLink (`agents.mavlink_adapter`); the Zenoh
`cmd` is still published (for the record and the lockstep barrier), after the vehicle
has accepted the command.
"""
from __future__ import annotations

import argparse
import heapq
import logging
import time
from collections import defaultdict
from dataclasses import replace
from typing import Any

import zenoh

from agents.agent import Agent
from protocol.codec import encode
from protocol.keys import Keys
from protocol.messages import Clock, PeerMessage, Pose, SensorReading, StateTuple
from standoff.config import Scenario
from standoff.inbox import Inbox, Received
from standoff.lifecycle import stop_event
from standoff.roster import Roster, roles_from
from standoff.runner import agent_config, link_emulators, with_link_counters
from standoff.transport import DEFAULT_EXPECT, open_session

log = logging.getLogger("standoff.agent")
BARRIER_TIMEOUT = 5.0  # [s] wall time to wait for a tick's inputs before going on without the missing ones
STARTUP_TIMEOUT = 60.0  # [s] to see every expected process
IDLE_TIMEOUT = 30.0  # [s] no clock for this long: the world is gone, keep waiting but say so
WORLD_TIMEOUT = 120.0  # [s] default wait for a world that is gone to come back (a restart) before exiting


class AgentNode:
    def __init__(self, sc: Scenario, uav_id: int, args: argparse.Namespace) -> None:
        self.sc, self.i, self.args = sc, uav_id, args
        self.keys = Keys(args.run or sc.name)
        self.agent = Agent(agent_config(sc, uav_id))
        self.links = link_emulators(sc, uav_id)
        self.inbox = Inbox(self.keys, f"agent {uav_id}")
        spec = next(u for u in sc.uavs if u.id == uav_id)
        self.offset = spec.clock_offset
        self.world_timeout = float(getattr(args, "world_timeout", WORLD_TIMEOUT))  # [s]
        self.adapter = None
        if spec.adapter == "mavlink":
            self.adapter = self._mavlink_adapter()
        self.poses: dict[int, Pose] = {}
        self.sensors: dict[int, SensorReading] = {}
        self.clocks: dict[int, Clock] = {}
        self.peer_raw: dict[tuple[int, int], dict[int, PeerMessage]] = defaultdict(dict)  # (send tick, sender) -> index -> msg
        self.due: dict[int, list[PeerMessage]] = defaultdict(list)
        self.rt_due: list[tuple[float, int, PeerMessage]] = []  # real time: (deliver at, order, msg)
        self.rt_order = 0
        self.epoch: float | None = None  # [s] wall time of the world's tick 0, from the first clock
        self.fresh = True  # the first tick after (re)joining: the peers' messages of the tick before were not ours to see
        self.world_restarted = False
        self.world_gone_at: float | None = None  # [s, monotonic] since when the world's liveliness token is missing
        self.done = False
        self.barrier_timeouts = 0
        self.rejoins = 0
        # where lockstep wall time goes; compute_s includes step_s (Agent.step) and publish_s
        self.timing = {"wait_world_s": 0.0, "wait_inputs_s": 0.0, "compute_s": 0.0, "step_s": 0.0, "publish_s": 0.0}

    def _mavlink_adapter(self) -> Any:
        from agents.mavlink_adapter import MavlinkAdapter
        from protocol.codec import Envelope
        from protocol.mavlink import key_id, load_key

        m = self.sc.mavlink
        key = load_key(getattr(self.args, "mavlink_key", None)) if m.signing else None
        if key is not None:
            log.info("agent %d: MAVLink signing on (key %s)", self.i, key_id(key))
        endpoint = getattr(self.args, "mavlink", None) or f"{m.host}:{m.base_port + self.i}"

        def on_pose(p: Pose) -> None:  # on the adapter's thread: hand it to the loop like a Zenoh pose
            self.inbox.q.put(Received("pose", self.i, Envelope("pose", p.tick, 0, p), "mavlink"))

        return MavlinkAdapter(self.i, endpoint, m, self.sc.dt, on_pose, key)

    # ---- inputs
    def handle(self, r: Received) -> None:
        if r.kind == "alive":
            role = r.key
            if role == "world":
                log.warning("agent %d: the world is %s", self.i, "up" if r.alive else "gone; waiting for it to come back")
                self.world_gone_at = None if r.alive else time.monotonic()
            if not r.alive and role.startswith("agent/") and role != f"agent/{self.i}" and role[6:].isdigit():
                log.warning("agent %d: peer %s is gone (liveliness); treating it as silent", self.i, role)
                self.agent.peer_lost(int(role[6:]))
            return
        assert r.env is not None  # only liveliness samples carry no envelope
        b, tick = r.env.body, r.env.tick
        if r.kind == "clock":
            if self.epoch is not None and b.epoch != self.epoch and not self.args.realtime:
                self._start_over(b.epoch, b.tick)
            if self.epoch is None:
                self.epoch = b.epoch
            if not self.args.realtime:  # real time needs only the epoch; lockstep keeps the open ticks
                self.clocks[b.tick] = b
            self.done |= b.done
        elif r.kind == "pose" and r.uav == self.i:
            self.poses[b.tick] = b
        elif r.kind == "sensor" and r.uav == self.i:
            self.sensors[b.tick] = b
        elif r.kind in ("tuple", "target") and r.uav is not None and r.uav != self.i:
            if self.args.realtime:
                now = self.now()
                when = self.links[r.uav].schedule_time(now)
                if when is not None:
                    heapq.heappush(self.rt_due, (when, self.rt_order, b))
                    self.rt_order += 1
            else:
                self.peer_raw[(tick, r.uav)][r.env.index] = b

    def _start_over(self, epoch: float, tick: int) -> None:
        """A new world (new epoch) started the scenario again: so does this agent, from scratch."""
        log.warning("agent %d: the world restarted (new epoch, tick %d); starting over", self.i, tick)
        self.agent = Agent(agent_config(self.sc, self.i))
        self.links = link_emulators(self.sc, self.i)
        # what already came from the new world (its poses precede its clock) stays; the old world's leftovers go
        self.poses = {t: p for t, p in self.poses.items() if t <= tick}
        self.sensors = {t: x for t, x in self.sensors.items() if t <= tick}
        self.peer_raw = defaultdict(dict, {key: m for key, m in self.peer_raw.items() if key[0] <= tick})
        self.clocks.clear()
        self.due.clear()
        self.epoch, self.fresh, self.world_restarted = epoch, True, True

    def now(self) -> float:
        """This agent's clock [s]: wall time since the world's epoch, plus the injected offset."""
        return time.time() - (self.epoch if self.epoch is not None else time.time()) + self.offset

    # ---- lockstep
    def ready(self, k: int) -> bool:
        c = self.clocks.get(k)
        if c is None or k not in self.poses:
            return False
        if self.i in c.sensors and k not in self.sensors:
            return False
        if self.fresh:
            return True
        for j, n in zip(self.sc.uav_ids, c.peer_sent):
            if j != self.i and n and len(self.peer_raw.get((k - 1, j), {})) < n:
                return False
        return True

    def schedule_peer_messages(self, send_tick: int) -> None:
        """Pass tick `send_tick`'s peer messages through the links, in the runner's order."""
        t_send = send_tick * self.sc.dt
        for j in sorted(self.links):
            for idx, msg in sorted(self.peer_raw.pop((send_tick, j), {}).items()):
                when = self.links[j].schedule_tick(send_tick, t_send, self.sc.dt)
                if when is not None:
                    self.due[when].append(msg)

    def run(self) -> int:
        stop = stop_event()
        args = self.args
        with open_session(args, user=f"agent{self.i}") as session:
            k = self.keys
            peer_keys = [k.uav(j, kind) for j in self.sc.uav_ids if j != self.i for kind in ("tuple", "target")]
            own_pose = [] if self.adapter is not None else [k.uav(self.i, "pose")]  # MAVLink-flown: the pose is the autopilot's
            subs = [session.declare_subscriber(key, self.inbox.on_sample) for key in (
                k.clock, *own_pose, k.uav(self.i, "sensor"), *peer_keys)]
            opts: dict[str, Any] = dict(congestion_control=zenoh.CongestionControl.BLOCK, express=True)
            pubs = {kind: session.declare_publisher(k.uav(self.i, kind), **opts) for kind in ("cmd", "tuple", "target", "status")}
            roster = Roster(k, on_change=self.inbox.on_presence)
            roster_sub = roster.subscribe(session)
            expect = roles_from(args.expect or DEFAULT_EXPECT, self.sc.uav_ids)
            if self.adapter is not None:
                # the world's vehicles exist once the world is alive; the vehicle must know us before tick 0
                if roster.wait("alive", expect & {"world"}, STARTUP_TIMEOUT, stop) or not self.adapter.start(STARTUP_TIMEOUT):
                    log.error("agent %d: no MAVLink vehicle heartbeat on %s", self.i, self.adapter.endpoint)
                    return 3
                self.adapter.streaming = bool(args.realtime)
            tokens = roster.start_up(session, f"agent/{self.i}", expect, STARTUP_TIMEOUT, stop)
            log.info("agent %d up on %s (%s)", self.i, k.prefix, "real time" if args.realtime else "lockstep")
            try:
                return self._loop_realtime(pubs, stop) if args.realtime else self._loop_lockstep(pubs, stop)
            finally:
                if self.adapter is not None:
                    self.adapter.close()
                if self.inbox.rejected:
                    log.warning("agent %d rejected payloads: %s", self.i, dict(self.inbox.rejected))
                del tokens, subs, roster_sub

    def _publish(self, pubs: dict[str, Any], tick: int, out: Any, pose: Pose) -> None:
        for n, msg in enumerate(out.outbox):
            pubs["tuple" if isinstance(msg, StateTuple) else "target"].put(encode(msg, tick, n))
        status = with_link_counters(out.status, self.links)
        pubs["status"].put(encode(replace(status, rejected_payloads=self.inbox.rejected_total), tick))
        if self.adapter is not None:  # the vehicle takes it first; in lockstep, confirmed before the barrier closes
            c = out.command
            self.adapter.command(c.t, c.speed, c.yaw_rate, pose.heading, confirm=not self.args.realtime)
        pubs["cmd"].put(encode(replace(out.command, peer_sent=len(out.outbox)), tick))

    def _drain(self, block: float) -> None:
        r = self.inbox.get(block)
        while r is not None:
            self.handle(r)
            r = self.inbox.get(0.0)

    def _loop_lockstep(self, pubs: dict[str, Any], stop: Any) -> int:
        tick: int | None = None  # next tick to process; the first clock seen sets it
        since = mark = time.monotonic()
        while not stop.is_set():
            self._drain(0.2)
            if self.world_restarted:
                tick, self.world_restarted = None, False
            if tick is None:
                if not self.clocks:
                    continue
                tick = max(self.clocks)  # a late joiner starts at the newest tick (at the start there is only tick 0)
            if self.done:
                log.info("agent %d: run over at tick %d (%d barrier timeouts, %d rejoins); wall time: %s", self.i, tick,
                         self.barrier_timeouts, self.rejoins, ", ".join(f"{k} {v:.2f}" for k, v in self.timing.items()))
                return 0
            if (tick not in self.clocks or tick not in self.poses) and self.clocks and max(self.clocks) > tick:
                # (a newer clock means the world is not waiting for us: we are not, or not yet again, in its barrier)
                # The world moved on without us (we were frozen or cut off and declared gone):
                # rejoin at the newest tick instead of waiting for ticks that will never come.
                newest = max(self.clocks)
                log.warning("agent %d: world is at tick %d, we were at %d; rejoining there", self.i, newest, tick)
                self.rejoins += 1
                self.clocks = {newest: self.clocks[newest]}
                self.poses = {t: p for t, p in self.poses.items() if t >= newest}
                self.sensors = {t: x for t, x in self.sensors.items() if t >= newest}
                self.peer_raw.clear()
                self.due.clear()
                self.fresh = True
                tick = newest
            c = self.clocks.get(tick)
            if c is None and self.world_gone_at is not None and time.monotonic() - self.world_gone_at > self.world_timeout:
                log.error("agent %d: the world has been gone for %.0f s (its final clock may have passed while we were "
                          "cut off); giving up at tick %d", self.i, self.world_timeout, tick)
                return 0
            if c is None:
                self.timing["wait_world_s"] += time.monotonic() - mark
                mark = time.monotonic()
                if time.monotonic() - since > IDLE_TIMEOUT:
                    log.warning("agent %d: no tick %d from the world for %.0f s; still waiting", self.i, tick, IDLE_TIMEOUT)
                    since = time.monotonic()
                continue
            self.timing["wait_inputs_s"] += time.monotonic() - mark
            mark = time.monotonic()
            if not self.ready(tick):
                if tick not in self.poses or time.monotonic() - since < BARRIER_TIMEOUT:
                    continue
                self.barrier_timeouts += 1
                log.warning("agent %d: tick %d inputs incomplete after %.0f s; going on without them", self.i, tick, BARRIER_TIMEOUT)
            self.schedule_peer_messages(tick - 1)
            t0 = time.monotonic()
            pose = self.poses.pop(tick)
            out = self.agent.step(tick, c.t, pose, self.sensors.pop(tick, None), self.due.pop(tick, []))
            t1 = time.monotonic()
            self._publish(pubs, tick, out, pose)
            self.timing["step_s"] += t1 - t0
            self.timing["publish_s"] += time.monotonic() - t1
            del self.clocks[tick]
            self.fresh = False
            tick += 1
            since = time.monotonic()
            self.timing["compute_s"] += since - mark
            mark = since
        return 130

    def _loop_realtime(self, pubs: dict[str, Any], stop: Any) -> int:
        last = -1
        while not stop.is_set():
            self._drain(0.01)
            if self.done:
                return 0
            if self.epoch is None or not self.poses or max(self.poses) == last:
                continue  # no clock yet (no time base) or nothing new to act on
            k = max(self.poses)
            pose = self.poses.pop(k)
            self.poses.clear()
            sensor = self.sensors.pop(k, None)
            self.sensors = {t: s for t, s in self.sensors.items() if t > k}
            now = self.now()
            inbox: list[PeerMessage] = []
            while self.rt_due and self.rt_due[0][0] <= now:
                inbox.append(heapq.heappop(self.rt_due)[2])
            if sensor is not None:  # the measurement is time-stamped by the world's clock; re-stamp on ours
                sensor = replace(sensor, target=replace(sensor.target, t=now))
            out = self.agent.step(k, now, pose, sensor, inbox)
            self._publish(pubs, k, out, pose)
            last = k
        return 130


def main(sc: Scenario, uav_id: int, args: argparse.Namespace) -> int:
    if uav_id not in sc.uav_ids:
        raise ValueError(f"--id {uav_id}: the scenario has UAVs {list(sc.uav_ids)}")
    return AgentNode(sc, uav_id, args).run()


__all__ = ["main", "AgentNode"]
