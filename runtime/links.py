"""Emulated inter-UAV links: delay, jitter, random and burst loss, scheduled partitions.

There is no netem on these machines, so loss and latency are applied in the application,
at the receiver, per directed link. One seeded generator per link; draws happen in the
order messages were sent (send tick, then index in the sender's outbox), so a lockstep
run and the in-process runner make identical decisions for identical traffic.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

from protocol.messages import Status, evolve

from runtime.rng import STREAM_LINK, stream


@dataclass(frozen=True)
class LinkParams:
    delay: float = 0.0  # [s] fixed one-way delay added to the transport's
    jitter: float = 0.0  # [s] uniform extra delay in [0, jitter]
    drop: float = 0.0  # [-] independent drop probability (good state)
    burst_p_enter: float = 0.0  # [-] Gilbert-Elliott: P(good -> bad) per message
    burst_p_exit: float = 1.0  # [-] P(bad -> good) per message
    burst_drop: float = 1.0  # [-] drop probability in the bad state
    partitions: tuple[tuple[float, float], ...] = ()  # [s] (start, end): every message sent inside is lost


@dataclass
class LinkCounters:
    sent: int = 0
    dropped: int = 0
    delayed: int = 0  # delivered later than the next tick / later than it would be with no emulation


@dataclass
class LinkEmulator:
    src: int
    dst: int
    params: LinkParams
    seed: int
    counters: LinkCounters = field(default_factory=LinkCounters)

    def __post_init__(self) -> None:
        self.rng = stream(self.seed, STREAM_LINK, self.src, self.dst)
        self.bad = False

    def _draw(self, t_send: float) -> float | None:
        """Extra delay [s] for one message, or None if it is lost. Always draws the same numbers."""
        p = self.params
        u_state, u_drop, u_jit = self.rng.random(3)
        self.counters.sent += 1
        self.bad = (u_state < p.burst_p_enter) if not self.bad else not (u_state < p.burst_p_exit)
        lost = any(a <= t_send < b for a, b in p.partitions) or u_drop < (p.burst_drop if self.bad else p.drop)
        if lost:
            self.counters.dropped += 1
            return None
        extra = p.delay + p.jitter * u_jit
        if extra > 0:
            self.counters.delayed += 1
        return extra

    def schedule_tick(self, send_tick: int, t_send: float, dt: float) -> int | None:
        """Lockstep: the tick the message is delivered on (next tick + delay), or None if lost."""
        extra = self._draw(t_send)
        if extra is None:
            return None
        return send_tick + 1 + int(math.ceil(extra / dt - 1e-9))

    def schedule_time(self, t_arrival: float) -> float | None:
        """Real time: the local time [s] the message is handed to the agent, or None if lost."""
        extra = self._draw(t_arrival)
        return None if extra is None else t_arrival + extra


def link_emulators(links: Mapping[tuple[int, int], LinkParams], ids: Sequence[int], dst: int, seed: int) -> dict[int, LinkEmulator]:
    """The emulators of every link into `dst`, keyed by sender (the receiver applies them); `links`: the
    scenario's (src, dst) -> LinkParams, ideal where absent."""
    return {src: LinkEmulator(src, dst, links.get((src, dst), LinkParams()), seed) for src in ids if src != dst}


def with_link_counters(status: Status, links_in: dict[int, LinkEmulator], **more: Any) -> Status:
    """The status with the counters of the links into that UAV (the transport, not the agent, knows them), and
    any `more` fields the process knows, in one copy (messages.evolve)."""
    return evolve(status, link_offered=sum(e.counters.sent for e in links_in.values()),
                   link_dropped=sum(e.counters.dropped for e in links_in.values()),
                   link_delayed=sum(e.counters.delayed for e in links_in.values()), **more)
