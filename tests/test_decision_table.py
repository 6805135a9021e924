"""D(Phi): all 16 combinations, and the decision layer's use of it."""
from __future__ import annotations

import itertools

import numpy as np
import pytest

from agents.decision import D_TABLE, DecisionLayer, DecisionParams, decide
from agents.decision.priority import arbitrate
from agents.decision.table import master_of
from protocol.messages import StateTuple

# SPEC sect. 3, written out independently of the implementation's table.
EXPECTED = {
    (0, 0, 1, 1): 2, (0, 1, 1, 0): 2, (0, 1, 1, 1): 2, (1, 0, 0, 1): 1, (1, 0, 1, 1): 2,
    (1, 1, 0, 0): 1, (1, 1, 0, 1): 1, (1, 1, 1, 0): 1, (1, 1, 1, 1): 0,
}


@pytest.mark.parametrize("phi", list(itertools.product((0, 1), repeat=4)))
def test_all_16_combinations(phi: tuple[int, int, int, int]) -> None:
    assert decide(phi) == EXPECTED.get(phi, -1)


@pytest.mark.parametrize("phi", list(itertools.product((0, 1), repeat=4)))
@pytest.mark.parametrize("master", [0, 1, 2])
@pytest.mark.parametrize("streaks", [(0, 0), (5, 1), (1, 9)])
def test_priority_rule_for_two_uavs_is_the_table(phi: tuple[int, int, int, int], master: int,
                                                  streaks: tuple[int, int]) -> None:
    """The n-UAV priority rule, at n = 2, decides exactly what SPEC's table decides, whatever the
    current Master and whatever the observability histories (streaks) carried by the tuples."""
    expected = EXPECTED.get(phi, -1)
    want = master_of(expected, 1, 2) if expected > 0 else expected
    st = [min(streaks[0], phi[0] * 99), min(streaks[1], phi[2] * 99)]  # a streak is 0 while not seeing
    got = arbitrate([phi[0], phi[2]], [phi[1], phi[3]], st, [1, 2], [True, True], master)
    assert int(got) == want


def test_priority_rule_vectorised_equals_one_by_one() -> None:
    """One call over a batch of (runs x deciders) gives what the per-decision calls give."""
    rng = np.random.default_rng(1)
    s_now, s_prev = rng.integers(0, 2, (500, 4)), rng.integers(0, 2, (500, 4))
    streak = s_now * rng.integers(0, 5, (500, 4))
    heard = rng.random((500, 4)) < 0.9
    master = rng.integers(0, 5, 500)
    batch = arbitrate(s_now, s_prev, streak, [1, 2, 3, 4], heard, master)
    one = [int(arbitrate(s_now[k], s_prev[k], streak[k], [1, 2, 3, 4], heard[k], master[k])) for k in range(500)]
    assert batch.tolist() == one
    assert set(one) >= {-1, 0, 1, 2, 3, 4}  # every outcome is exercised


@pytest.mark.parametrize(
    ("s_now", "s_prev", "streak", "master", "want"),
    [
        ((1, 1, 1), (1, 1, 1), (3, 9, 9), 1, 0),  # the Master still sees continuously: keep
        ((0, 1, 1), (1, 1, 1), (0, 9, 9), 1, 2),  # Master lost it: longest streak, then lowest id
        ((0, 1, 1), (1, 1, 1), (0, 4, 9), 1, 3),  # ... the longest streak wins over the lower id
        ((0, 1, 1), (1, 1, 0), (0, 4, 1), 1, 2),  # only one continuous observer
        ((0, 0, 1), (1, 0, 0), (0, 0, 1), 1, 3),  # Master lost it, UAV 3 just acquired: hand over
        ((0, 1, 1), (1, 0, 0), (0, 1, 1), 1, 2),  # two just acquired: equal streaks, lowest id
        ((0, 0, 1), (0, 0, 0), (0, 0, 1), 1, -1),  # acquired with nobody losing: wait a tick (as n = 2)
        ((0, 0, 0), (0, 0, 1), (0, 0, 0), 3, -1),  # nobody sees: undecidable, the last decision stays
    ],
)
def test_priority_rule_three_uavs(s_now: tuple[int, ...], s_prev: tuple[int, ...], streak: tuple[int, ...],
                                  master: int, want: int) -> None:
    assert int(arbitrate(s_now, s_prev, streak, [1, 2, 3], [True] * 3, master)) == want


def test_silent_uavs_take_no_part_and_one_heard_is_undecidable() -> None:
    # UAV 2 (longest streak) is silent: UAV 3 is chosen among those heard.
    assert int(arbitrate((0, 1, 1), (1, 1, 1), (0, 50, 3), [1, 2, 3], [True, False, True], 1)) == 3
    assert int(arbitrate((1, 1, 1), (1, 1, 1), (5, 5, 5), [1, 2, 3], [True, False, False], 0)) == -1


def test_three_layers_agree_and_hand_over_by_priority() -> None:
    """Three decision layers exchanging tuples (one tick late) agree on one Master, and when it
    loses sight the role goes to the UAV that has observed continuously the longest."""
    params = DecisionParams(t_pub=0.1, dt_sync=0.3, obs_timeout=0.25, peer_timeout=1.0)
    ids = (1, 2, 3)
    layers = {i: DecisionLayer(i, tuple(j for j in ids if j != i), params) for i in ids}
    sees = {1: lambda t: t < 3.0, 2: lambda t: t >= 1.0, 3: lambda t: t >= 0.5}  # 3 acquires before 2
    pending: list[StateTuple] = []
    for n in range(60):
        t = round(0.1 * n, 3)
        for tp in pending:
            for i, d in layers.items():
                if tp.uav != i:
                    assert d.receive_tuple(tp, t)
        pending = []
        for i, d in layers.items():
            if sees[i](t):
                d.note_observation(t)
            pending.append(d.decision_tick(t, 0, 0, 0, 15))
        if t == 2.9:
            assert {d.master for d in layers.values()} == {1}  # 1 sees all along: it keeps the role
    assert {d.master for d in layers.values()} == {3}  # 1 lost sight at 3 s; 3's streak is longer than 2's
    assert all(d.counters.role_changes == 1 for d in layers.values())


def test_table_is_identity_independent() -> None:
    # Swapping the UAVs' slots swaps the Master: the same code serves both UAVs.
    for (a, b, c, d), v in D_TABLE.items():
        mirrored = decide((c, d, a, b))
        assert mirrored == {1: 2, 2: 1, 0: 0}[v]


def tup(uav: int, seq: int, t: float, s_now: int, s_prev: int) -> StateTuple:
    return StateTuple(uav, seq, t, s_now, s_prev, 0.0, 0.0, 0.0, 15.0)


def layer(uid: int = 1, peer: int = 2) -> DecisionLayer:
    return DecisionLayer(uid, (peer,), DecisionParams(t_pub=0.1, dt_sync=0.2, obs_timeout=0.5, peer_timeout=1.0))


def test_dt_sync_discards_old_tuples_and_counts_them() -> None:
    d = layer()
    assert d.receive_tuple(tup(2, 1, 10.0, 1, 1), now=10.19)
    assert not d.receive_tuple(tup(2, 2, 10.0, 1, 1), now=10.25)  # older than dt_sync
    assert not d.receive_tuple(tup(2, 3, 12.0, 1, 1), now=11.5)  # sender clock ahead
    assert d.counters.tuples_received == 3
    assert d.counters.tuples_discarded == 2


def test_master_moves_to_the_uav_that_keeps_sight_and_invalid_keeps_last() -> None:
    d = layer()
    # Both see from the start: bootstrap gives the lowest id.
    d.note_observation(0.0)
    d.receive_tuple(tup(2, 1, 0.0, 1, 0), now=0.0)
    d.decision_tick(0.0, 0, 0, 0, 15)
    assert d.master == 1 and d.role() == "master"
    # UAV 1 loses sight (no observation for > 0.5 s); UAV 2 still sees.
    d.receive_tuple(tup(2, 2, 1.0, 1, 1), now=1.0)
    d.decision_tick(1.0, 0, 0, 0, 15)  # Phi = (0, 1, 1, 1) -> 2
    assert d.last_decision == 2 and d.master == 2 and d.role() == "slave"
    assert d.counters.role_changes == 1
    # Nobody sees: Phi = (0, 0, 0, 1) -> -1, the last valid decision stays.
    d.receive_tuple(tup(2, 3, 1.1, 0, 1), now=1.1)
    d.decision_tick(1.1, 0, 0, 0, 15)
    assert d.last_decision == -1 and d.master == 2
    assert d.counters.decisions_invalid >= 1


def test_silent_peer_is_undecidable_and_keeps_the_role() -> None:
    d = layer()
    d.note_observation(0.0)
    d.receive_tuple(tup(2, 1, 0.0, 1, 1), now=0.0)
    d.decision_tick(0.0, 0, 0, 0, 15)
    master = d.master
    d.note_observation(5.0)
    d.decision_tick(5.0, 0, 0, 0, 15)  # no tuple for 5 s > peer_timeout
    assert not d.peer_alive(5.0)
    assert d.last_decision == -1 and d.master == master
    assert d.should_share(5.0)  # a UAV that sees shares even when its peer is silent


def test_a_dead_masters_last_tuple_in_flight_does_not_bring_it_back() -> None:
    """The Master's process dies; its last tuple, sent just before, is delivered after the transport reported the
    death (lockstep delivers a tick's messages at the next one). The Slave must take over, not stay the Slave of a
    dead Master; a restarted peer's tuples still bring it back."""
    d = layer()
    d.receive_tuple(tup(2, 1, 0.0, 1, 1), now=0.0)  # UAV 2 sees, we do not: Master 2
    d.decision_tick(0.0, 0, 0, 0, 15)
    d.receive_tuple(tup(2, 2, 1.0, 1, 1), now=1.0)
    d.decision_tick(1.0, 0, 0, 0, 15)
    assert d.master == 2
    d.peer_lost(2)
    assert not d.receive_tuple(tup(2, 3, 1.1, 1, 1), now=1.1)  # in flight when it died
    d.note_observation(1.2)
    d.decision_tick(1.2, 0, 0, 0, 15)
    assert d.master == 1 and d.role() == "master"  # alone and seeing: Master of itself
    assert d.receive_tuple(tup(2, 1, 5.0, 1, 1), now=5.0)  # a respawned process (new seq, later time) is heard
    assert 2 not in d.dead


@pytest.mark.parametrize("lag_ticks", [1, 2, 3])
def test_two_uavs_agree_on_the_master_despite_tuple_latency(lag_ticks: int) -> None:
    """Both acquire together; tuples arrive `lag_ticks` decision ticks late. Phi is time-aligned,
    so both evaluate the same Phi and never hold different Masters for longer than the lag."""
    params = DecisionParams(t_pub=0.1, dt_sync=0.45, obs_timeout=0.5, peer_timeout=1.0)  # lags stay under dt_sync
    a, b = DecisionLayer(1, (2,), params), DecisionLayer(2, (1,), params)
    sent: list[tuple[int, StateTuple, StateTuple]] = []
    disagree_run = worst = 0
    for n in range(60):
        t = round(0.1 * n, 3)
        for d, visible in ((a, not 2.0 <= t < 3.0), (b, True)):  # UAV 1 loses sight 2-3 s
            if visible:
                d.note_observation(t)
        for _, ta, tb in [x for x in sent if x[0] == n]:
            assert a.receive_tuple(tb, t) and b.receive_tuple(ta, t)
        ta, tb = a.decision_tick(t, 0, 0, 0, 15), b.decision_tick(t, 0, 0, 0, 15)
        sent.append((n + lag_ticks, ta, tb))
        disagree_run = disagree_run + 1 if a.master != b.master else 0
        worst = max(worst, disagree_run)
    assert worst <= lag_ticks + 1
    assert a.master == b.master == 2  # UAV 1 lost sight, UAV 2 took over and keeps it (D = 0 after)


@pytest.mark.parametrize("first_seen", [0, 1, 4], ids=["reading-at-once", "reading-a-tick-late", "reading-0.4s-late"])
@pytest.mark.parametrize("late_ticks", [1, 2, 3])
def test_who_started_first_does_not_decide_the_master(late_ticks: int, first_seen: int) -> None:
    """Both UAVs see the target from the start; UAV 1's process starts `late_ticks` decision ticks after UAV 2's,
    its first reading comes `first_seen` ticks after its first decision tick, and the tuples take one tick (real
    time with a link delay). Its first tuples must not read as "just acquired" or "blind": s(t-1) = 0 gave
    Phi = (1, 0, 1, 1), and a UAV whose reading had not come yet sent (0, 0): D = 2 either way, UAV 2 Master for
    the whole run, and the first role change of REALTIME.md's run (d), and of the real-time burst cell of
    2026-12-18, never came. Like a lockstep start, the bootstrap gives UAV 1, and no role change is counted."""
    params = DecisionParams(t_pub=0.1, dt_sync=0.45, obs_timeout=0.5, peer_timeout=1.0)
    a, b = DecisionLayer(1, (2,), params), DecisionLayer(2, (1,), params)
    inbox: dict[int, list[tuple[DecisionLayer, StateTuple]]] = {}
    for n in range(20):
        t = round(0.1 * n, 3)
        running = [(b, 2)] + ([(a, 1)] if n >= late_ticks else [])
        b.note_observation(t)
        if n >= late_ticks + first_seen:
            a.note_observation(t)
        for d, tp in inbox.pop(n, []):
            d.receive_tuple(tp, t)
        for d, i in running:
            tp = d.decision_tick(t, 0, 0, 0, 15)
            inbox.setdefault(n + 1, []).append((b if i == 1 else a, tp))
    assert a.master == b.master == 1
    assert a.counters.role_changes == b.counters.role_changes == 0
    assert not a.valid_decision_made and not b.valid_decision_made  # (1, 1, 1, 1): keep, nothing decided yet


@pytest.mark.parametrize("n", [2, 3])
def test_the_agents_one_decision_equals_the_vectorised_rule_on_every_state(n: int) -> None:
    """priority.arbitrate_one (the agent's decision tick, on ints) against arbitrate, over every (s(t), s(t-1)) of
    every UAV, every Master held (none, or any of them) and streaks with ties and without."""
    from agents.decision.priority import arbitrate_one

    ids = list(range(1, n + 1))
    seen = set()
    for bits in itertools.product([0, 1], repeat=2 * n):
        s_now, s_prev = list(bits[:n]), list(bits[n:])
        for streak in itertools.product([0, 3, 7], repeat=n):
            for master in [0, *ids]:
                want = int(arbitrate(s_now, s_prev, list(streak), ids, [True] * n, master))
                assert arbitrate_one(s_now, s_prev, list(streak), ids, master) == want, (s_now, s_prev, streak, master)
                seen.add(want)
    assert seen == {-1, 0, *ids}  # every outcome occurred
    assert arbitrate_one([1], [1], [4], [1], 1) == -1  # alone: nothing to arbitrate, as arbitrate says
