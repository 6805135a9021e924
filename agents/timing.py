"""Clocks and timing health of one agent: pure bookkeeping over time stamps, no I/O.

- `SourceClock`: the offset of a source's clock (the world's, a vehicle's) from ours, from
  one-way traffic: the smallest (receipt time - stamp) seen recently. The smallest is the
  sample with the least transport and scheduling delay, so it converges on offset + the
  minimum latency (~0.1-1 ms on one machine). Used to put world-stamped poses and sensor
  readings on the agent's clock: the sensor stands in for the UAV's own camera, whose
  readings carry the UAV's time.
- `PeerClocks`: each peer's clock offset from the state tuples, NTP style. A tuple echoes,
  for every peer, the send time of the newest tuple received from it and when it was
  received (`echo_*` fields); with our own receipt time that makes four time stamps, and
  offset = ((t2 - t1) + (t3 - t4)) / 2, round-trip delay = (t4 - t1) - (t3 - t2). Symmetric
  delays cancel; of the recent samples the one with the smallest delay is kept (the NTP
  clock filter). dt_sync uses it only when `[decision] clock_correction = true`.
- `StepTiming`: the loop period, the ages of the inputs at use and deadline misses (a step
  later than one period after it was due), which every status carries.
- `age`: how old a time stamp is, never below 0.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from protocol.messages import StateTuple

def age(now: float, stamp: float) -> float:
    """Age [s] at `now` of something stamped `stamp`, never below 0.

    A stamp ahead of our clock is a clock disagreement (a peer's clock ahead of ours, compared raw as the paper
    does), not news from the future: the thing is as new as now, neither reported with a negative age nor
    predicted backwards.
    """
    return max(0.0, now - stamp)


SOURCE_WINDOW = 10.0  # [s] a source's offset is the minimum over this long (a restarted source is followed within it)
PEER_SAMPLES = 32  # NTP samples kept per peer (3.2 s of tuples at T_pub = 0.1 s)


@dataclass
class SourceClock:
    """Offset [s] of our clock from a source's: our time = source time + offset."""

    window: float = SOURCE_WINDOW
    samples: deque[tuple[float, float]] = field(default_factory=deque)  # (receipt time, rx - stamp), increasing values

    def observe(self, stamp: float, rx: float) -> None:
        """A message stamped `stamp` (source clock) received at `rx` (our clock)."""
        d = rx - stamp
        q = self.samples
        while q and q[-1][1] >= d:  # a monotonic deque: the front is the window's minimum
            q.pop()
        q.append((rx, d))
        while q[0][0] < rx - self.window:
            q.popleft()

    @property
    def known(self) -> bool:
        return bool(self.samples)

    @property
    def offset(self) -> float:
        return self.samples[0][1] if self.samples else 0.0

    def reset(self) -> None:
        self.samples.clear()


@dataclass(frozen=True)
class OffsetSample:
    offset: float  # [s] peer clock - our clock
    delay: float  # [s] round trip, without the peer's hold time


@dataclass
class PeerClocks:
    uav_id: int
    last_rx: dict[int, tuple[float, float]] = field(default_factory=dict)  # peer -> (its t_send, our receipt time)
    samples: dict[int, deque[OffsetSample]] = field(default_factory=dict)

    def observe(self, tup: StateTuple, t4: float) -> None:
        """A tuple from a peer, delivered at `t4` [s, our clock] (its t_send still on the peer's clock)."""
        self.last_rx[tup.uav] = (tup.t_send, t4)
        for j, t1, t2 in zip(tup.echo_uav, tup.echo_t_send, tup.echo_t_rx):
            if j != self.uav_id:
                continue
            t3 = tup.t_send
            delay = (t4 - t1) - (t3 - t2)
            if delay < 0.0 or not math.isfinite(delay):
                continue  # not a round trip of ours (an echo of an older run, or a forged one)
            q = self.samples.setdefault(tup.uav, deque(maxlen=PEER_SAMPLES))
            q.append(OffsetSample(((t2 - t1) + (t3 - t4)) / 2.0, delay))

    def estimate(self, j: int) -> OffsetSample | None:
        q = self.samples.get(j)
        return min(q, key=lambda s: s.delay) if q else None

    def offset(self, j: int) -> float:
        """Peer j's clock minus ours [s] (0 until a round trip has been seen)."""
        e = self.estimate(j)
        return e.offset if e is not None else 0.0

    def echo(self) -> tuple[tuple[int, ...], tuple[float, ...], tuple[float, ...]]:
        """(echo_uav, echo_t_send, echo_t_rx) for the next tuple we send."""
        js = sorted(self.last_rx)
        return tuple(js), tuple(self.last_rx[j][0] for j in js), tuple(self.last_rx[j][1] for j in js)

    def forget(self, j: int) -> None:
        """Peer j restarted (its clock may have too)."""
        self.last_rx.pop(j, None)
        self.samples.pop(j, None)


@dataclass
class StepTiming:
    dt: float  # [s] the period the loop is meant to keep
    last_t: float | None = None  # [s] time of the previous step
    deadline_misses: int = 0

    def step(self, t: float) -> float:
        """The period since the previous step [s] (dt for the first one); counts a miss when a step
        comes more than one period after it was due (previous step + dt)."""
        period = self.dt if self.last_t is None else t - self.last_t
        if period > 2.0 * self.dt + 1e-9:
            self.deadline_misses += 1
        self.last_t = t
        return period
