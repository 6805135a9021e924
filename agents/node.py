"""`standoff agent --id I`: one UAV as a process on Zenoh (the only module of `agents` that does I/O).

It knows only what arrives on its keys: its pose, its sensor, its peers' tuples and
target shares, the clock. Each tick it runs `Agent.step` (the same function the
in-process runner calls) and publishes its peer messages, status and command.

Lockstep: tick k is processed once the clock of k, the pose of k, the sensor reading of
k (if the clock announces one) and every peer message sent on tick k-1 (the clock carries
their count) have arrived. Peer messages then pass the emulated link into this UAV in
send order, exactly as in the in-process runner, so the run is reproducible bit for bit.
Real time: every new pose triggers a step at the agent's own clock (wall time since the
world's epoch plus the configured offset), or, if no pose comes, one period late (a deadline
miss); a step that would steer on a target state past the observability timeout first waits
up to NEWS_WAIT of a period for one in flight. Every input is kept with its time stamp on that
clock (`agents.inputs`): world-stamped poses and readings through the measured world clock
offset, the MAVLink vehicle's through its own; a step takes the newest pose and the freshest
reading whatever order they came in. Link delays are applied in that time. Peer tuples carry
NTP-style echoes, so each peer's clock offset is measured (`agents.timing`); with
`[decision] clock_correction` their times are put on our clock before dt_sync looks at them.

Adapter "mavlink" (per UAV in the config): the pose comes from the vehicle's MAVLink
telemetry and the command goes to it over MAVLink (`agents.mavlink_adapter`); the Zenoh
`cmd` is still published (for the record and the lockstep barrier), after the vehicle
has accepted the command.
"""
from __future__ import annotations

import argparse
import logging
import time
from collections import defaultdict
from typing import Any

import zenoh

from agents.agent import Agent
from agents.config import agent_config
from agents.inputs import InputBuffer, TickInputs
from agents.timing import PeerClocks, SourceClock, age
from configs.scenario import Scenario
from protocol.codec import encode
from protocol.keys import Keys
from protocol.messages import Clock, PeerMessage, StateTuple, TargetShare, evolve
from runtime.health import HealthSampler
from runtime.inbox import Inbox, Received
from runtime.lifecycle import stop_event
from runtime.links import link_emulators, with_link_counters
from runtime.roster import Roster, roles_from
from runtime.transport import DEFAULT_EXPECT, open_session, subscribe

log = logging.getLogger("standoff.agent")
BARRIER_TIMEOUT = 5.0  # [s] wall time to wait for a tick's inputs before going on without the missing ones
STARTUP_TIMEOUT = 60.0  # [s] to see every expected process
IDLE_TIMEOUT = 30.0  # [s] no clock for this long: the world is gone, keep waiting but say so
WORLD_TIMEOUT = 120.0  # [s] default wait for a world that is gone to come back (a restart) before exiting
# Real time: a step that would steer on a target state older than the observability timeout first waits this
# share of a period for one in flight (the world applies a command at its next tick, so the wait costs no
# control latency). Without it a share over a long link lands a few ms after the step that needed it.
NEWS_WAIT = 0.25


class AgentNode:
    def __init__(self, sc: Scenario, uav_id: int, args: argparse.Namespace) -> None:
        self.sc, self.i, self.args = sc, uav_id, args
        self.keys = Keys(args.run or sc.name)
        self.agent = Agent(agent_config(sc, uav_id))
        self.links = link_emulators(sc.links, sc.uav_ids, uav_id, sc.seed)
        self.inbox = Inbox(self.keys, f"agent {uav_id}")
        spec = next(u for u in sc.uavs if u.id == uav_id)
        self.offset = spec.clock_offset
        self.world_timeout = float(getattr(args, "world_timeout", WORLD_TIMEOUT))  # [s]
        self.adapter = None
        if spec.adapter == "mavlink":
            self.adapter = self._mavlink_adapter()
        self.inputs = InputBuffer(sc.decision.obs_timeout)  # what a step takes, by time (lockstep: simulated)
        self.pose_ticks: set[int] = set()  # lockstep barrier: ticks whose pose / sensor reading has arrived
        self.sensor_ticks: set[int] = set()
        self.clocks: dict[int, Clock] = {}
        self.clock_at: dict[int, float] = {}  # [s, time.monotonic] when each open tick's clock was taken from the inbox
        self.peer_raw: dict[tuple[int, int], dict[int, PeerMessage]] = defaultdict(dict)  # (send tick, sender) -> index -> msg
        self.world_clock = SourceClock()  # real time: the world's clock (its stamps) against ours
        self.vehicle_clock = SourceClock()  # ... and the MAVLink vehicle's (time_boot_ms)
        self.peer_clocks = PeerClocks(uav_id)
        self.correct_clocks = sc.decision.clock_correction
        self.epoch: float | None = None  # [s] wall time of the world's tick 0, from the first clock
        self.fresh = True  # the first tick after (re)joining: the peers' messages of the tick before were not ours to see
        self.world_restarted = False
        self.world_gone_at: float | None = None  # [s, monotonic] since when the world's liveliness token is missing
        self.done = False
        self.barrier_timeouts = 0
        self.rejoins = 0
        self.health = HealthSampler(f"agent{uav_id}")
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
        endpoint = getattr(self.args, "mavlink", None) or (
            self.sc.links_of(self.i)[1] if self.sc.autopilots else f"udpout:{m.host}:{m.base_port + self.i}")

        def on_pose(p: Pose) -> None:  # on the adapter's thread: hand it to the loop like a Zenoh pose
            self.inbox.q.put(Received("pose", self.i, Envelope("pose", p.tick, 0, p), "mavlink"))

        spec = next(u for u in self.sc.uavs if u.id == self.i)
        return MavlinkAdapter(self.i, endpoint, m, self.sc.dt, on_pose, key, streams=self.sc.autopilots,
                              connect_timeout=STARTUP_TIMEOUT, heading_rate_commands=spec.guidance.wind_compensation)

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
        rt = self.args.realtime
        if r.kind == "clock":
            if self.epoch is not None and b.epoch != self.epoch:
                self._start_over(b.epoch, b.tick)
            if self.epoch is None:
                self.epoch = b.epoch
            if rt:  # real time needs only the epoch and the world's clock; lockstep keeps the open ticks
                self.world_clock.observe(b.t, self.own_time(r.rx))
            else:
                self.clocks[b.tick] = b
                self.clock_at[b.tick] = time.monotonic()
            self.done |= b.done
        elif r.kind == "pose" and r.uav == self.i:
            if not rt:
                self.pose_ticks.add(b.tick)
                self.inputs.add_pose(b)
            elif self.epoch is not None:  # before the first clock there is no time base to put it on
                src = self.vehicle_clock if r.key == "mavlink" else self.world_clock
                rx = self.own_time(r.rx)
                src.observe(b.t, rx)
                self.inputs.add_pose(evolve(b, t=b.t + src.offset))
        elif r.kind == "sensor" and r.uav == self.i:
            if not rt:
                self.sensor_ticks.add(b.tick)
                self.inputs.add_sensor(b)
            elif self.epoch is not None:
                rx = self.own_time(r.rx)
                self.world_clock.observe(b.target.t, rx)
                self.inputs.add_sensor(evolve(b, target=evolve(b.target, t=b.target.t + self.world_clock.offset)))
        elif r.kind in ("tuple", "target") and r.uav is not None and r.uav != self.i:
            if rt:
                if self.epoch is not None:
                    when = self.links[r.uav].schedule_time(self.own_time(r.rx))
                    if when is not None:
                        self.inputs.add_peer(when, b)
            else:
                self.peer_raw[(tick, r.uav)][r.env.index] = b

    def _start_over(self, epoch: float, tick: int) -> None:
        """A new world (new epoch) started the scenario again: so does this agent, from scratch."""
        log.warning("agent %d: the world restarted (new epoch, tick %d); starting over", self.i, tick)
        self.agent = Agent(agent_config(self.sc, self.i))
        self.links = link_emulators(self.sc.links, self.sc.uav_ids, self.i, self.sc.seed)
        # what already came from the new world (its poses precede its clock) stays; the old world's leftovers go
        if self.args.realtime:
            self.inputs.clear()
            self.world_clock.reset()
            self.vehicle_clock.reset()
            self.peer_clocks = PeerClocks(self.i)
        else:
            self.inputs.drop_after(tick * self.sc.dt)
            self.inputs.due.clear()
        self.pose_ticks = {t for t in self.pose_ticks if t <= tick}
        self.sensor_ticks = {t for t in self.sensor_ticks if t <= tick}
        self.peer_raw = defaultdict(dict, {key: m for key, m in self.peer_raw.items() if key[0] <= tick})
        self.clocks.clear()
        self.clock_at.clear()
        self.epoch, self.fresh, self.world_restarted = epoch, True, True

    def now(self) -> float:
        """This agent's clock [s]: wall time since the world's epoch, plus the injected offset."""
        return self.own_time(time.time())

    def own_time(self, wall: float) -> float:
        """A wall time (time.time()) on this agent's clock [s]."""
        return wall - (self.epoch if self.epoch is not None else wall) + self.offset

    # ---- lockstep
    def ready(self, k: int) -> bool:
        c = self.clocks.get(k)
        if c is None or k not in self.pose_ticks:
            return False
        if self.i in c.sensors and k not in self.sensor_ticks:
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
                    self.inputs.add_peer(when * self.sc.dt, msg)

    def run(self) -> int:
        stop = stop_event()
        args = self.args
        with open_session(args, user=f"agent{self.i}") as session:
            k = self.keys
            peer_keys = [k.uav(j, kind) for j in self.sc.uav_ids if j != self.i for kind in ("tuple", "target")]
            own_pose = [] if self.adapter is not None else [k.uav(self.i, "pose")]  # MAVLink-flown: the pose is the autopilot's
            subs = [subscribe(session.declare_subscriber, key, self.inbox.on_sample) for key in (
                k.clock, *own_pose, k.uav(self.i, "sensor"), *peer_keys)]
            opts: dict[str, Any] = dict(congestion_control=zenoh.CongestionControl.BLOCK, express=True)
            pubs = {kind: session.declare_publisher(k.uav(self.i, kind), **opts) for kind in ("cmd", "tuple", "target", "status")}
            pubs["health"] = session.declare_publisher(k.health(f"agent{self.i}"), **opts)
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

    def _publish(self, pubs: dict[str, Any], tick: int, out: Any, heading: float) -> None:
        rt = self.args.realtime
        echo = self.peer_clocks.echo() if rt else None
        for n, msg in enumerate(out.outbox):
            if isinstance(msg, StateTuple):
                if echo is not None:
                    msg = evolve(msg, echo_uav=echo[0], echo_t_send=echo[1], echo_t_rx=echo[2])
                pubs["tuple"].put(encode(msg, tick, n))
            else:
                pubs["target"].put(encode(msg, tick, n))
        offsets = [self.peer_clocks.offset(j) for j in self.sc.uav_ids if j != self.i]
        more: dict[str, Any] = dict(rejected_payloads=self.inbox.rejected_total, clock_offset=max(offsets, key=abs, default=0.0))
        if self.adapter is not None:
            ac = self.adapter.counters
            more.update(autopilot_acks=ac.acks_accepted, autopilot_refused=ac.acks_refused,
                        autopilot_unanswered=ac.ack_timeouts, autopilot_link_losses=ac.heartbeat_losses)
        pubs["status"].put(encode(with_link_counters(out.status, self.links, **more), tick))
        if self.adapter is not None:  # the vehicle takes it first; in lockstep, confirmed before the barrier closes
            c = out.command
            self.adapter.command(c.t, c.speed, c.yaw_rate, heading, confirm=not rt)
        pubs["cmd"].put(encode(evolve(out.command, peer_sent=len(out.outbox)), tick))

    def _drain(self, block: float) -> None:
        r = self.inbox.get(block)
        while r is not None:
            self.handle(r)
            r = self.inbox.get(0.0)

    def _stale(self, t: float) -> bool:
        """A step at `t` [s, own clock] would steer on no target state within the observability timeout."""
        held = self.inputs.newest_target_t(t, self.peer_clocks.offset if self.correct_clocks else lambda j: 0.0)
        newest = max(self.agent.targets.newest_t, held)  # the agent's store holds corrected times already
        return age(t, newest) > self.inputs.obs_timeout  # select's rule: fresh while age <= obs_timeout

    def _wait_for_news(self, now: float, until: float) -> float:
        """Take inputs until the target state is fresh again or `until` [s, own clock]; the time it stopped."""
        while now < until and not (self.world_restarted or self.done):
            due = self.inputs.next_due()
            self._drain(max(0.0, (due if due is not None and now < due < until else until) - now))
            now = self.now()
            if not self._stale(now):
                break
        return now

    def _step(self, pubs: dict[str, Any], tick: int, t: float) -> None:
        """One step at time t [s, own clock]: take the inputs, run Agent.step, publish."""
        inp: TickInputs = self.inputs.take(t)
        assert inp.pose is not None
        peers = self._delivered(inp.peers)
        t0 = time.monotonic()
        out = self.agent.step(tick, t, inp.pose, inp.sensor, peers)
        t1 = time.monotonic()
        self._publish(pubs, tick, out, inp.pose.heading)
        self.timing["step_s"] += t1 - t0
        self.timing["publish_s"] += time.monotonic() - t1
        self.health.worked(time.monotonic() - t0)

    def queued(self) -> int:
        """Inputs waiting in this process (a soak checks that this stays bounded)."""
        return self.inbox.q.qsize() + self.inputs.pending() + len(self.peer_raw) + len(self.clocks)

    def _delivered(self, peers: tuple[tuple[float, PeerMessage], ...]) -> list[PeerMessage]:
        """Peer messages as the agent sees them: clock offsets measured from the tuples (real time) and,
        with clock correction, every peer time stamp put on our clock (SPEC sect. 5)."""
        if not self.args.realtime:
            return [m for _, m in peers]
        out: list[PeerMessage] = []
        for at, m in peers:
            if isinstance(m, StateTuple):
                self.peer_clocks.observe(m, at)
            if self.correct_clocks:
                off = self.peer_clocks.offset(m.uav)
                if isinstance(m, StateTuple):
                    m = evolve(m, t_send=m.t_send - off)
                elif isinstance(m, TargetShare):
                    m = evolve(m, t_send=m.t_send - off, target=evolve(m.target, t=m.target.t - off))
            out.append(m)
        return out

    def _loop_lockstep(self, pubs: dict[str, Any], stop: Any) -> int:
        tick: int | None = None  # next tick to process; the first clock seen sets it
        since = mark = time.monotonic()
        block = 0.2  # [s] how long the next look at the inbox may wait
        while not stop.is_set():
            # After a tick is done (stepped or skipped) the next may be in already: look without waiting. A rejoining
            # agent is behind by the clocks that came while it started, and the world, having readmitted it, sends
            # nothing more until it answers; waiting 0.2 s for each of them kept it out for 10-54 s (CI 2026-12-18).
            self._drain(block)
            block = 0.2
            if self.world_restarted:
                tick, self.world_restarted = None, False
                # the barrier's clock starts again too: measured from the last step (before the world died,
                # seconds ago), tick 0's first incomplete look would count as 5 s late, and the agent
                # stepped on without a reading that was a millisecond away (fault matrix under load)
                since = mark = time.monotonic()
            if tick is None:
                if not self.clocks:
                    continue
                tick = max(self.clocks)  # a late joiner starts at the newest tick (at the start there is only tick 0)
            if self.done:
                log.info("agent %d: run over at tick %d (%d barrier timeouts, %d rejoins); wall time: %s", self.i, tick,
                         self.barrier_timeouts, self.rejoins, ", ".join(f"{k} {v:.2f}" for k, v in self.timing.items()))
                return 0
            behind = bool(self.clocks) and max(self.clocks) > tick
            if behind and (tick not in self.clocks or tick not in self.pose_ticks
                           or (self.i not in self.clocks[tick].live and not self.ready(tick))):  # left out
                # (a newer clock means the world is not waiting for us: we are not, or not yet again, in its barrier)
                # The world moved on without us (we were frozen, cut off and declared gone, or are a respawned
                # process whose first clocks are old): rejoin at the newest tick instead of waiting for ticks
                # that will never come, or for peer messages sent before we subscribed.
                newest = max(self.clocks)
                log.warning("agent %d: world is at tick %d, we were at %d; rejoining there", self.i, newest, tick)
                self.rejoins += 1
                self.clocks = {newest: self.clocks[newest]}
                self.clock_at = {t: v for t, v in self.clock_at.items() if t >= newest}
                self.pose_ticks = {t for t in self.pose_ticks if t >= newest}
                self.sensor_ticks = {t for t in self.sensor_ticks if t >= newest}
                self.inputs.drop_before(newest * self.sc.dt)
                self.inputs.due.clear()
                self.peer_raw.clear()
                self.fresh = True
                tick = newest
                since = time.monotonic()  # the barrier waits from here, not from our last step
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
            seen = self.clock_at.pop(tick, None)
            if seen is not None and seen > mark:  # the drain that brought the clock was still waiting for the world
                self.timing["wait_world_s"] += seen - mark
                mark = seen
            self.timing["wait_inputs_s"] += time.monotonic() - mark
            mark = time.monotonic()
            if self.i not in c.live:
                # The world is not waiting for us at this tick (we are rejoining, and it has not readmitted us yet):
                # follow its clock without stepping. A command or status here would be flown or recorded at
                # random, as the catch-up happens to meet the world's ticks.
                del self.clocks[tick]
                self.pose_ticks.discard(tick)
                self.sensor_ticks.discard(tick)
                tick += 1
                since = time.monotonic()
                block = 0.0 if tick in self.clocks else 0.2
                continue
            if not self.ready(tick):
                if tick not in self.pose_ticks or time.monotonic() - since < BARRIER_TIMEOUT:
                    continue
                self.barrier_timeouts += 1
                log.warning("agent %d: tick %d inputs incomplete after %.0f s; going on without them", self.i, tick, BARRIER_TIMEOUT)
            self.schedule_peer_messages(tick - 1)
            self._step(pubs, tick, c.t)
            del self.clocks[tick]
            self.pose_ticks.discard(tick)
            self.sensor_ticks.discard(tick)
            self.fresh = False
            tick += 1
            since = time.monotonic()
            block = 0.0 if tick in self.clocks else 0.2
            self.timing["compute_s"] += since - mark
            mark = since
        return 130

    def _loop_realtime(self, pubs: dict[str, Any], stop: Any) -> int:
        """Step on every new pose; if none comes for two periods, step anyway (a deadline miss).

        A step whose target state would be past the observability timeout first waits up to NEWS_WAIT of a
        period for news (`_wait_for_news`), keeping the tick of its pose.

        The tick of a step is the world's tick nearest to that moment (our clock through the
        measured world offset), so statuses line up with the world's truth in a recording even
        when this agent's clock is off. (Nearest, not current: a step follows its pose by a
        millisecond or so, and the offset estimate carries the transport's latency, so "current"
        would flip to the tick before at random.)
        """
        dt = self.sc.dt
        last_pose_t: float | None = None  # [s, own clock] of the pose the last step used
        last_step: float | None = None  # [s, own clock]
        while not stop.is_set():
            wait = 0.01 if last_step is None else min(0.01, max(0.0, last_step + 2.0 * dt - self.now()))
            self._drain(wait)
            if self.world_restarted:
                last_pose_t = last_step = None
                self.world_restarted = False
            if self.done:
                log.info("agent %d: run over (%d deadline misses); wall time: %s", self.i, self.agent.timing.deadline_misses,
                         ", ".join(f"{k} {v:.2f}" for k, v in self.timing.items()))
                return 0
            newest = self.inputs.newest_pose_t()
            if self.epoch is None or newest is None:
                continue  # no clock yet (no time base) or no pose to act on
            now = self.now()
            if last_pose_t is not None and newest <= last_pose_t and now - (last_step or now) < 2.0 * dt:
                continue  # nothing new, and not overdue
            tick = round((now - self.world_clock.offset) / dt)  # before any wait: the tick whose pose this is
            if self._stale(now):
                now = self._wait_for_news(now, now + NEWS_WAIT * dt)
                if self.world_restarted or self.done:
                    continue
            self._step(pubs, max(tick, 0), now)
            last_pose_t, last_step = newest, now
            h = self.health.sample(now, self.queued())
            if h is not None:
                pubs["health"].put(encode(h, max(tick, 0)))
        return 130


def main(sc: Scenario, uav_id: int, args: argparse.Namespace) -> int:
    if uav_id not in sc.uav_ids:
        raise ValueError(f"--id {uav_id}: the scenario has UAVs {list(sc.uav_ids)}")
    return AgentNode(sc, uav_id, args).run()


__all__ = ["main", "AgentNode"]
