"""What one agent step gets: the inputs of a tick, chosen by time, the same way in every mode.

Every input is kept with its own time stamp on the agent's clock:

- poses: the newest pose not later than the step's time is used;
- own sensor readings: the freshest reading not later than the step's time and not older
  than the observability timeout, that no earlier step has used (SPEC sect. 5: a reading
  that arrives after its pose, or from another socket, is never lost);
- peer messages: every message whose (emulated) link has delivered it by the step's time,
  in delivery order (then arrival order, as the in-process runner appends them).

Lockstep, the in-process runner and real time all take a step's inputs through
`InputBuffer.take`; lockstep only first waits until the barrier says a tick is complete,
and there the times are simulated, so the choice is exactly "pose k, sensor k, messages due
at k". No I/O here: the agent process fills the buffer from whatever socket a message came.
"""
from __future__ import annotations

import heapq
from dataclasses import dataclass, field
from typing import Callable

from protocol.messages import PeerMessage, Pose, SensorReading, TargetShare

EPS = 1e-9  # [s] times are equal within this (simulated times are computed as tick * dt everywhere)


@dataclass(frozen=True)
class TickInputs:
    pose: Pose | None  # newest pose not after the step's time (None: none has ever arrived)
    sensor: SensorReading | None  # freshest unused own reading within the observability timeout
    peers: tuple[tuple[float, PeerMessage], ...]  # (delivery time [s, agent clock], message), in delivery order


@dataclass
class InputBuffer:
    obs_timeout: float  # [s] a reading older than this at the step's time is not an observation any more
    poses: list[Pose] = field(default_factory=list)  # arrived and not yet superseded, oldest first
    sensors: list[SensorReading] = field(default_factory=list)  # unused readings, any order
    due: list[tuple[float, int, PeerMessage]] = field(default_factory=list)  # heap of (delivery time, arrival order, msg)
    order: int = 0
    used_sensor_t: float = -float("inf")  # [s] time of the newest reading a step has used

    def add_pose(self, pose: Pose) -> None:
        """A pose, its `t` on the agent's clock."""
        self.poses.append(pose)

    def add_sensor(self, reading: SensorReading) -> None:
        """An own sensor reading, its `target.t` on the agent's clock (kept even if older than one used: a restarted
        world's readings come before its clock tells us to start over; `take` skips the stale ones)."""
        self.sensors.append(reading)

    def add_peer(self, deliver_at: float, msg: PeerMessage) -> None:
        """A peer message that its (emulated) link hands to the agent at `deliver_at` [s, agent clock]."""
        heapq.heappush(self.due, (deliver_at, self.order, msg))
        self.order += 1

    def take(self, t: float) -> TickInputs:
        """The inputs of a step at time `t` [s, agent clock]; what it uses (and anything older) is consumed."""
        pose = None
        ready = [p for p in self.poses if p.t <= t + EPS]
        if ready:
            pose = max(ready, key=lambda p: p.t)
            self.poses = [p for p in self.poses if p.t > pose.t] + [pose]  # the newest stays "the pose" until a newer one
        sensor = None
        fresh = [r for r in self.sensors if self.used_sensor_t < r.target.t <= t + EPS
                 and t - r.target.t <= self.obs_timeout + EPS]
        if fresh:
            sensor = max(fresh, key=lambda r: r.target.t)
            self.used_sensor_t = sensor.target.t
        # a reading not after t is now either used, older than the one used, or too old: none can be used again
        self.sensors = [r for r in self.sensors if r.target.t > t + EPS]
        peers = []
        while self.due and self.due[0][0] <= t + EPS:
            at, _, msg = heapq.heappop(self.due)
            peers.append((at, msg))
        return TickInputs(pose, sensor, tuple(peers))

    def next_due(self) -> float | None:
        """When the next held peer message is delivered [s, agent clock] (None: none held)."""
        return self.due[0][0] if self.due else None

    def newest_target_t(self, t: float, peer_offset: Callable[[int], float] = lambda j: 0.0) -> float:
        """Time stamp [s] of the newest target state a step at `t` would get from here: an own reading not after
        `t` and not used yet, or a peer's share delivered by `t`, its stamp put on our clock by `peer_offset(j)`
        (peer j's clock minus ours [s]; clock correction) (-inf: none)."""
        own = [r.target.t for r in self.sensors if self.used_sensor_t < r.target.t <= t + EPS]
        shared = [m.target.t - peer_offset(m.uav) for at, _, m in self.due if at <= t + EPS and isinstance(m, TargetShare)]
        return max(own + shared, default=-float("inf"))

    def newest_pose_t(self) -> float | None:
        """Time of the newest pose held [s] (None: none yet)."""
        return max((p.t for p in self.poses), default=None)

    def drop_after(self, t: float) -> None:
        """Forget poses and readings stamped after `t` (a restarted world's time base starts again)."""
        self.poses = [p for p in self.poses if p.t <= t + EPS]
        self.sensors = [r for r in self.sensors if r.target.t <= t + EPS]
        if self.used_sensor_t > t + EPS:
            self.used_sensor_t = -float("inf")  # used in the old time base: nothing of the new one is used yet

    def drop_before(self, t: float) -> None:
        """Forget poses and readings stamped before `t` (rejoining at a later tick)."""
        self.poses = [p for p in self.poses if p.t >= t - EPS]
        self.sensors = [r for r in self.sensors if r.target.t >= t - EPS]

    def clear(self) -> None:
        self.poses.clear()
        self.sensors.clear()
        self.due.clear()
        self.used_sensor_t = -float("inf")

    def pending(self) -> int:
        """Inputs held (poses, readings, undelivered peer messages): a soak watches that this stays bounded."""
        return len(self.poses) + len(self.sensors) + len(self.due)
