"""Decision layer of one UAV: observability, state tuples, the dt_sync filter, roles and modes.

Identity independence: every UAV runs this same class; which one is Master comes only
from the tuples. Decisions are taken on decision ticks (every T_pub), which is also when
the own tuple is published, so s(i,t-1) is the value of the previous decision tick.

Choices where SPEC is silent (documented in docs/DESIGN.md):
* Bootstrap: until the first valid decision (D = 1 or 2) exists, the Master is the
  lowest id among the UAVs that see the target. Without it, two UAVs that both see the
  target from the start would sit at D = 0 ("keep") with nothing to keep.
* A peer is *silent* when no tuple passed the dt_sync check for `peer_timeout`; Phi cannot
  be formed, which counts as undecidable (-1): the last valid decision is kept.
* A peer is *dead* when the transport saw its process go (liveliness): once every peer is
  dead the UAV is alone and Master of itself whenever it sees the target, as a lone UAV is;
  keeping "Slave of a dead Master" would leave it waiting for estimates that never come.
  A valid tuple from the peer makes it alive again (it rejoined).
* Phi is time-aligned: the peer's tuple is paired with *our own* tuple of the decision tick
  it was sent on (the newest own tuple not after its send time), not with our current one.
  Both UAVs then evaluate D on the same Phi, one link latency apart. Pairing a stale peer
  tuple with a fresh own one makes two UAVs that acquire the target together each compute
  themselves Master ((1,1,1,0) -> 1 on one side, (1,0,1,1) -> 2 on the other), and D = 0
  ("keep") then preserves the split.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from agents.decision.priority import INVALID, KEEP, arbitrate_one
from agents.decision.table import bootstrap_master
from protocol.messages import (
    MODE_DUAL,
    MODE_NONE,
    MODE_SINGLE,
    ROLE_MASTER,
    ROLE_NONE,
    ROLE_SLAVE,
    StateTuple,
)


@dataclass(frozen=True)
class DecisionParams:
    t_pub: float = 0.1  # [s] tuple period = decision period
    dt_sync: float = 0.2  # [s] a tuple is used only if |t_receiver - t_send| < dt_sync
    obs_timeout: float = 0.5  # [s] s = 1 while the own sensor delivered within this time
    peer_timeout: float = 1.0  # [s] no valid tuple for this long: the peer is silent
    clock_correction: bool = False  # real time: peer time stamps put on our clock by the measured offset before
    #                                 dt_sync (False: the paper's raw comparison of sender and receiver clocks)


def settle_ticks(p: DecisionParams) -> int:
    """Decision ticks a UAV's sensor needs to say whether it sees, obs_timeout / T_pub (5): while a UAV is up for
    fewer, it claims no transition and its "not seeing" is no news (DecisionLayer.decision_tick; the batch runner
    and standoff.metrics.ideal_masters the same)."""
    return max(1, round(p.obs_timeout / p.t_pub))


@dataclass
class DecisionCounters:
    tuples_received: int = 0
    tuples_discarded: int = 0  # failed the dt_sync check
    tuples_out_of_order: int = 0
    decisions_invalid: int = 0
    role_changes: int = 0


@dataclass
class DecisionLayer:
    uav_id: int
    peer_ids: tuple[int, ...]  # empty: a lone UAV, Master of itself whenever it sees the target
    params: DecisionParams
    s_now: int = 0
    s_prev: int = 0
    master: int = 0  # 0: no decision yet
    valid_decision_made: bool = False
    last_decision: int = KEEP
    last_obs_time: float = -math.inf  # [s] own clock
    seq: int = 0
    t_first: float | None = None  # [s] own clock, the first decision tick
    peer_tuples: dict[int, StateTuple] = field(default_factory=dict)  # newest valid tuple per peer
    peer_rx_time: dict[int, float] = field(default_factory=dict)  # [s] own clock, when it arrived
    counters: DecisionCounters = field(default_factory=DecisionCounters)
    streak: int = 0  # consecutive decision ticks with s = 1 (the observability history a tuple carries)
    history: deque[tuple[float, int, int, int, int]] = field(default_factory=lambda: deque(maxlen=64))  # own (t, s_now, s_prev, streak, settling)
    dead: set[int] = field(default_factory=set)  # peers whose process the transport saw go, not heard since
    lost_after: dict[int, float] = field(default_factory=dict)  # [s] a dead peer's tuples sent by then were in flight

    def note_observation(self, t_obs: float) -> None:
        """The own sensor delivered a target state measured at t_obs [s]."""
        self.last_obs_time = max(self.last_obs_time, t_obs)

    def receive_tuple(self, tup: StateTuple, now: float) -> bool:
        """Apply the dt_sync check (sender vs receiver clock); keep the newest valid tuple per peer."""
        self.counters.tuples_received += 1
        if tup.uav not in self.peer_ids:
            return False
        if not abs(now - tup.t_send) < self.params.dt_sync:
            self.counters.tuples_discarded += 1
            return False
        if tup.uav in self.dead and tup.t_send <= self.lost_after.get(tup.uav, -math.inf):
            return False  # sent before the process died, delivered after: not a sign of life
        cur = self.peer_tuples.get(tup.uav)
        if cur is not None and tup.seq <= cur.seq and not tup.t_send > cur.t_send:  # a newer t_send with a lower
            #                                     seq is a restarted sender (respawned), not a reordering
            self.counters.tuples_out_of_order += 1
            return False
        self.peer_tuples[tup.uav] = tup
        self.peer_rx_time[tup.uav] = now
        self.dead.discard(tup.uav)  # heard again: it rejoined
        return True

    def alive_peers(self, now: float) -> list[int]:
        return [j for j in self.peer_ids if j in self.peer_tuples
                and now - self.peer_rx_time.get(j, -math.inf) <= self.params.peer_timeout]

    def peer_alive(self, now: float) -> bool:
        """Every peer is heard (for two UAVs: the peer is)."""
        return bool(self.peer_ids) and len(self.alive_peers(now)) == len(self.peer_ids)

    def peer_lost(self, j: int) -> None:
        """The transport saw peer j's process die: silent from now on. Its tuples still in flight (sent up to dt_sync
        after the newest we have: anything later fails the dt_sync check on arrival) do not bring it back; a
        restarted process's do."""
        self.peer_rx_time[j] = -math.inf
        if j in self.peer_ids:
            self.dead.add(j)
            cur = self.peer_tuples.get(j)
            self.lost_after[j] = (cur.t_send if cur is not None else -math.inf) + self.params.dt_sync

    def observable(self, now: float) -> int:
        return int(now - self.last_obs_time <= self.params.obs_timeout)

    def decision_tick(self, now: float, x: float, y: float, heading: float, speed: float) -> StateTuple:
        """Update s, evaluate the role decision, and return the tuple to publish."""
        s = self.observable(now)
        # While its sensor has not had obs_timeout to deliver (its first settle_ticks ticks), a UAV claims no
        # transition (s(t-1) = s(t)), and its "not seeing" is no news (_decide). Read as "just acquired" or "blind",
        # the UAV whose process started later, or whose first reading came after its first tick, looked newer to the
        # target than its peer, D = 2 made the peer Master, and the run's first role change never came
        # (REALTIME.md, (d); the real-time burst cell of 2026-12-18).
        if self.t_first is None:
            self.t_first = now
        settling = now - self.t_first < (self.settle_ticks - 0.5) * self.params.t_pub  # its first settle_ticks ticks
        self.s_prev, self.s_now = (s if settling else self.s_now), s
        self.streak = self.streak + 1 if self.s_now else 0
        self.seq += 1
        self.history.append((now, self.s_now, self.s_prev, self.streak, int(settling)))
        out = StateTuple(self.uav_id, self.seq, now, self.s_now, self.s_prev, x, y, heading, speed, self.streak)
        if not self.peer_ids or self.dead >= set(self.peer_ids):
            d = self.uav_id if self.s_now else KEEP  # alone (or every peer dead): nothing to arbitrate
        else:
            d = self._decide(now)
        new_master = d if d > 0 else 0
        self.last_decision = d
        if d == INVALID:
            self.counters.decisions_invalid += 1
        if new_master:
            self._set_master(new_master)  # replacing a bootstrap Master is a real role change
            self.valid_decision_made = True
        elif not self.valid_decision_made:
            self._set_master(self._bootstrap_master(now), count=False)  # bootstrap corrections are not role changes
        return out

    def _decide(self, now: float) -> int:
        """The priority rule (agents/decision/priority.py; D(Phi) for n = 2) on time-aligned states.

        Every heard peer's newest tuple is paired with *our own* state of the decision tick
        it was sent on (the earliest send time if the peers' tuples differ), so all UAVs
        evaluate the same Phi, one link latency apart. Returns the Master id, KEEP or INVALID.
        """
        alive = self.alive_peers(now)
        if not alive:
            return INVALID
        tups = [self.peer_tuples[j] for j in alive]
        mine = self._own_at(min(tp.t_send for tp in tups))
        settle = self.settle_ticks
        if (mine[3] and mine[0] == 0) or any(tp.seq <= settle and tp.s_now == 0 for tp in tups):  # (a peer's: by seq)
            return INVALID  # a UAV up for less than obs_timeout that does not see may just not have had its reading
        ids = [self.uav_id, *alive]
        s_now = [mine[0], *(tp.s_now for tp in tups)]
        s_prev = [mine[1], *(tp.s_prev for tp in tups)]
        streak = [mine[2], *(tp.streak for tp in tups)]
        return arbitrate_one(s_now, s_prev, streak, ids, self.master)

    @property
    def settle_ticks(self) -> int:
        return settle_ticks(self.params)

    def _own_at(self, t: float) -> tuple[int, int, int, int]:
        """Own (s(t), s(t-1), streak, settling) of the decision tick a peer's tuple sent at t belongs with: the newest not
        after t + T_pub / 2 (the oldest kept if none). Lockstep times coincide exactly; in real time the UAVs
        take the same decision tick a few milliseconds apart, in either order."""
        best = self.history[0]
        limit = t + 0.5 * self.params.t_pub
        for h in self.history:
            if h[0] <= limit:
                best = h
            else:
                break
        return best[1], best[2], best[3], best[4]

    def _bootstrap_master(self, now: float) -> int:
        seers = [self.uav_id] if self.s_now else []
        seers += [j for j in self.alive_peers(now) if self.peer_tuples[j].s_now]
        return bootstrap_master(seers, self.master)

    def _set_master(self, m: int, count: bool = True) -> None:
        if count and m != self.master and self.master != 0 and m != 0:
            self.counters.role_changes += 1
        self.master = m

    def role(self) -> str:
        if self.master == 0:
            return ROLE_NONE
        return ROLE_MASTER if self.master == self.uav_id else ROLE_SLAVE

    def mode(self, now: float) -> str:
        seers = int(self.s_now) + sum(1 for j in self.alive_peers(now) if self.peer_tuples[j].s_now)
        return MODE_DUAL if seers >= 2 else MODE_SINGLE if seers == 1 else MODE_NONE

    def should_share(self, now: float) -> bool:
        """Single-Observer: the Master sends; Dual-Observer: both send. Only what one sees is sent.

        With a silent peer or no decision yet a UAV that sees shares anyway: a peer that
        cannot answer may still listen.
        """
        if not self.observable(now):
            return False
        return self.role() != ROLE_SLAVE or self.mode(now) == MODE_DUAL or not self.peer_alive(now)
