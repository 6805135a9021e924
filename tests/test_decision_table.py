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
    return DecisionLayer(uid, peer, DecisionParams(t_pub=0.1, dt_sync=0.2, obs_timeout=0.5, peer_timeout=1.0))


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
