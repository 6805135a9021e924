"""Real time: a step's inputs chosen by time, clocks measured from the traffic, timing health (issue 12).

The first test drives the agent process's own real-time loop (`AgentNode`, no Zenoh session:
its inbox is fed by hand and its publishers capture what it puts) with a sensor reading that
arrives *after* the pose of its tick, the normal case when the pose comes over MAVLink on
another socket. The rest test the pieces the loop is made of.
"""
from __future__ import annotations

import argparse
import math
import threading
import time
from dataclasses import replace
from typing import Any

import pytest

from conftest import scenario
from protocol.codec import decode, encode
from protocol.messages import Clock, Pose, SensorReading, StateTuple, TargetShare, TargetState
from agents.inputs import InputBuffer
from agents.timing import PeerClocks, SourceClock, StepTiming
from hand_fed import arrive, captures, pose, reading


def test_a_reading_that_arrives_after_its_pose_is_used() -> None:
    """The agent steps on pose 0 before reading 0 is in; the reading must still be used, on the next step.

    (The loop before this issue used a reading only if its tick equalled the newest pose's, and
    threw older ones away when a newer pose came: this reading was lost and s(1,t) dropped to 0.)
    """
    from agents.node import AgentNode

    sc = scenario("s3_occlusion")
    args = argparse.Namespace(run="rt_unit", realtime=True, world_timeout=5.0, mavlink=None, mavlink_key=None)
    node = AgentNode(sc, 1, args)
    seen: list[tuple[int, SensorReading | None]] = []
    stepped = threading.Event()
    real_step = node.agent.step

    def spy(tick: int, t: float, p: Pose, s: SensorReading | None, inbox: Any) -> Any:
        seen.append((tick, s))
        stepped.set()
        return real_step(tick, t, p, s, inbox)

    node.agent.step = spy  # type: ignore[method-assign]
    pubs = captures()
    stop = threading.Event()
    loop = threading.Thread(target=node._loop_realtime, args=(pubs, stop), daemon=True)
    epoch = time.time()

    arrive(node, "clock", None, Clock(0, 0.0, epoch, (1,), (0, 0), (1, 2)), 0)
    arrive(node, "pose", 1, pose(0), 0)
    loop.start()
    try:
        assert stepped.wait(5.0), "the agent never stepped on pose 0"
        assert seen[0][1] is None  # reading 0 was not there yet
        stepped.clear()
        arrive(node, "sensor", 1, reading(0), 0)  # ... it comes after the step on its pose
        time.sleep(0.06)
        arrive(node, "pose", 1, pose(1), 1)
        assert stepped.wait(5.0), "the agent never stepped on pose 1"
    finally:
        stop.set()
        loop.join(5.0)
    used = [s for _, s in seen if s is not None]
    assert used and used[0].target.x == reading(0).target.x, seen  # the late reading was used
    status = decode(pubs["status"].payloads[-1]).body
    assert status.sensor_age < 0.5  # observability held: a reading within the timeout


def test_a_blind_uav_waits_for_the_share_in_flight_rather_than_steer_on_one_past_the_timeout() -> None:
    """UAV 1 blind, UAV 2's shares (10 Hz) over a 0.4 s link, each landing 2 ms after the pose of its tick.

    Stepping on each pose, every other step found only the share of 0.5 s + a few ms ago: past the
    observability timeout, so the step steered on a prediction (the real-time delay_double cell: 97.75 %
    continuity, where lockstep lands on 0.500 s exactly). A step that would be stale now waits a quarter
    period for the share in flight (`agents.node.NEWS_WAIT`), so each step steers on a share 0.40-0.45 s old.
    """
    from agents.node import AgentNode
    from runtime.links import LinkParams

    dt, delay, lag = 0.05, 0.4, 0.002  # [s] tick, link delay 2 -> 1, share's arrival after the tick's pose
    sc = replace(scenario("s3_occlusion"), links={(2, 1): LinkParams(delay=delay)})
    args = argparse.Namespace(run="rt_news", realtime=True, world_timeout=5.0, mavlink=None, mavlink_key=None)
    node = AgentNode(sc, 1, args)
    pubs = captures()
    stop = threading.Event()
    loop = threading.Thread(target=node._loop_realtime, args=(pubs, stop), daemon=True)
    epoch = time.time()

    loop.start()
    ticks = 60
    try:
        for k in range(ticks):
            t_k = epoch + k * dt  # [s, wall] tick k
            time.sleep(max(0.0, t_k - time.time()))
            arrive(node, "clock", None, Clock(k, k * dt, epoch, (), (0, 0), (1, 2)), k)
            arrive(node, "pose", 1, pose(k), k)
            if k % 2 == 0:  # UAV 2 shares what its sensor read at tick k; stamped as arriving `lag` after the pose
                seen = reading(k, uav=2).target
                arrive(node, "target", 2, TargetShare(2, k // 2 + 1, k * dt, seen), k, rx=t_k + lag)
        time.sleep(2 * dt)
    finally:
        stop.set()
        loop.join(5.0)
    statuses = [decode(p).body for p in pubs["status"].payloads]
    # From the first share's delivery (0.4 s) on; a step the machine held up a period or more is not the point
    judged = [s for s in statuses if s.t > delay + 2 * dt and s.pose_age < 0.04]
    assert len(judged) >= 20, f"only {len(judged)} of {len(statuses)} steps on time"
    stale = [(round(s.t, 3), round(s.target_age, 4), s.target_source) for s in judged if s.target_age > 0.5]
    assert not stale, f"{len(stale)} of {len(judged)} steps on a target state past the 0.5 s timeout: {stale[:5]}"
    assert all(s.target_source == "shared" for s in judged)
    assert max(s.target_age for s in judged) < 0.5 - 0.02  # the share in flight, not the one 0.5 s ago


def test_freshest_unused_reading_within_the_timeout() -> None:
    buf = InputBuffer(obs_timeout=0.5)
    for k in (2, 0, 4):  # out of order
        buf.add_sensor(reading(k))
    buf.add_pose(pose(4))
    inp = buf.take(0.2)
    assert inp.sensor is not None and inp.sensor.tick == 4 and inp.pose is not None and inp.pose.tick == 4
    assert buf.take(0.25).sensor is None  # never used twice
    buf.add_sensor(reading(2))  # older than one already used: it can never be the freshest
    assert buf.take(0.3).sensor is None
    buf.add_sensor(reading(6))
    assert buf.take(0.9).sensor is None  # 0.6 s old: not an observation any more
    assert buf.pending() == 1  # only the pose is held


def test_a_restarted_worlds_readings_count_though_older_than_the_old_worlds() -> None:
    buf = InputBuffer(obs_timeout=0.5)
    buf.add_sensor(reading(200))
    assert buf.take(10.0).sensor is not None  # the old world, 10 s in
    buf.add_sensor(reading(0))  # the new world's first reading: before its clock says "start over"
    buf.drop_after(0.0)
    inp = buf.take(0.0)
    assert inp.sensor is not None and inp.sensor.tick == 0  # observable from the new world's first tick
    buf.add_sensor(reading(1))
    assert buf.take(0.05).sensor.tick == 1  # type: ignore[union-attr]


def test_a_step_takes_the_newest_pose_not_after_its_time() -> None:
    buf = InputBuffer(obs_timeout=0.5)
    for k in (3, 1, 2, 5):
        buf.add_pose(pose(k))
    assert buf.take(0.2).pose.tick == 3  # type: ignore[union-attr]
    assert buf.take(0.3).pose.tick == 5  # type: ignore[union-attr]
    assert buf.take(0.35).pose.tick == 5  # no newer pose: the newest stays the pose
    assert buf.newest_pose_t() == pytest.approx(0.25)


def test_peer_messages_come_out_in_delivery_order_at_their_time() -> None:
    buf = InputBuffer(obs_timeout=0.5)
    tup = StateTuple(2, 1, 0.0, 1, 1, 0.0, 0.0, 0.0, 15.0)
    share = TargetShare(2, 1, 0.0, reading(0, uav=2).target)
    buf.add_peer(0.10, tup)
    buf.add_peer(0.05, share)
    buf.add_peer(0.10, replace(tup, seq=2))
    buf.add_pose(pose(0))
    assert buf.take(0.04).peers == ()
    assert [m for _, m in buf.take(0.05).peers] == [share]
    assert [m.seq for _, m in buf.take(0.2).peers] == [1, 2]  # same delivery time: arrival order


def test_the_newest_target_state_a_step_would_get_counts_unused_readings_and_delivered_shares_on_our_clock() -> None:
    buf = InputBuffer(obs_timeout=0.5)
    assert buf.newest_target_t(1.0) == -math.inf and buf.next_due() is None
    buf.add_sensor(reading(4))  # stamped 0.2 s
    share = TargetShare(2, 1, 0.3, reading(6, uav=2).target)  # stamped 0.3 s on UAV 2's clock
    buf.add_peer(0.7, share)
    assert buf.next_due() == 0.7
    assert buf.newest_target_t(0.6) == pytest.approx(0.2)  # the share is not delivered yet
    assert buf.newest_target_t(0.7) == pytest.approx(0.3)
    buf.take(0.25)  # the reading is used: a later step cannot get it again
    assert buf.newest_target_t(0.6) == -math.inf
    assert buf.newest_target_t(0.7, lambda j: 0.5 if j == 2 else 0.0) == pytest.approx(-0.2)  # its clock 0.5 s ahead


def test_source_clock_follows_the_smallest_delay() -> None:
    c = SourceClock(window=10.0)
    for k, lat in enumerate([0.004, 0.0012, 0.03, 0.0011, 0.002]):
        c.observe(k * 0.05, k * 0.05 + 0.5 + lat)  # our clock runs 0.5 s ahead
    assert c.offset == pytest.approx(0.5011)
    c.observe(30.0, 30.0 + 0.7)  # the old minimum leaves the window
    assert c.offset == pytest.approx(0.7)


def test_peer_clock_offset_from_round_trips_within_5_ms() -> None:
    """Two peers whose clocks differ by 0.5 s, with asymmetric jittery delays: NTP's four stamps recover it."""
    import random

    rnd = random.Random(4)
    off = 0.5  # B's clock - A's clock [s]
    a, b = PeerClocks(1), PeerClocks(2)
    t = 0.0
    for n in range(60):
        t += 0.1
        tup_a = StateTuple(1, n, t, 1, 1, 0, 0, 0, 15, 0, *a.echo())  # A sends at its t
        b.observe(tup_a, t + off + 0.001 + rnd.random() * 0.02)  # ... B gets it
        t_b = t + off + 0.03
        tup_b = StateTuple(2, n, t_b, 1, 1, 0, 0, 0, 15, 0, *b.echo())
        a.observe(tup_b, t_b - off + 0.001 + rnd.random() * 0.05)
    assert a.offset(2) == pytest.approx(off, abs=5e-3)  # the delays are asymmetric: half of that asymmetry remains
    assert b.offset(1) == pytest.approx(-off, abs=5e-3)
    assert a.estimate(2).delay < 0.01  # type: ignore[union-attr]


def test_deadline_misses_count_steps_more_than_a_period_late() -> None:
    st = StepTiming(dt=0.05)
    periods = [st.step(t) for t in (0.0, 0.05, 0.11, 0.16, 0.27, 0.32)]
    assert periods[0] == 0.05 and periods[2] == pytest.approx(0.06)
    assert st.deadline_misses == 1  # only 0.16 -> 0.27 (0.11 s: due at 0.21, late by more than a period)


@pytest.mark.parametrize("target_filter", ["raw", "cv"])
def test_a_share_from_a_peer_clock_ahead_is_steered_on_as_new_and_its_status_is_recordable(target_filter: str) -> None:
    """UAV 2's clock 0.5 s ahead, compared raw (the paper): its share is stamped 0.5 s after UAV 1's now.

    It is used as a share of age 0 (not predicted backwards, not a negative age), and the status says so in a
    form the recorder takes. (Before, the status carried an age of -0.5 s: the recorder refused every status
    of the blind UAV, and the run's continuity read 94 % for a UAV that steered on shares all along.)
    """
    from agents.agent import Agent
    from agents.config import agent_config

    sc = scenario("s3_occlusion")
    if target_filter != "raw":
        sc = sc.with_overrides(target_filter, None)
    agent = Agent(agent_config(sc, 1))
    t = 66.0  # [s, UAV 1's clock] UAV 1 blind, UAV 2 sees the target at (500, 20) moving east at 2 m/s
    ahead = TargetState(t + 0.5, 500.0, 20.0, 2.0, 0.0, 2)
    out = agent.step(1320, t, Pose(1, 1320, t, 700.0, 0.0, 1.6, 15.0), None, [TargetShare(2, 1, t + 0.5, ahead)])
    st = out.status
    assert st.target_source == "shared" and st.target_age == 0.0
    env = decode(encode(st, 1320), expect_kind="status", expect_uav=1)  # the recorder's own check
    assert env.body.target_age == 0.0
    assert math.hypot(st.target_x - 500.0, st.target_y - 20.0) < 0.5  # not moved 1 m back along its track
