"""D(Phi): all 16 combinations, and the decision layer's use of it."""
from __future__ import annotations

import itertools

import pytest

from agents.decision import D_TABLE, DecisionLayer, DecisionParams, decide
from protocol.messages import StateTuple

# SPEC sect. 3, written out independently of the implementation's table.
EXPECTED = {
    (0, 0, 1, 1): 2, (0, 1, 1, 0): 2, (0, 1, 1, 1): 2, (1, 0, 0, 1): 1, (1, 0, 1, 1): 2,
    (1, 1, 0, 0): 1, (1, 1, 0, 1): 1, (1, 1, 1, 0): 1, (1, 1, 1, 1): 0,
}


@pytest.mark.parametrize("phi", list(itertools.product((0, 1), repeat=4)))
def test_all_16_combinations(phi: tuple[int, int, int, int]) -> None:
    assert decide(phi) == EXPECTED.get(phi, -1)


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
