"""Guidance laws flown in closed loop with the vehicle, batched over random starts."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from agents.guidance import GuidanceInput, GuidanceParams, guidance_step
from agents.guidance.fields import holdable_circling_speed, lvf_velocity
from simworld.vehicle import VehicleState, step_vehicle

DT = 0.05


def fly(p: GuidanceParams, pos: np.ndarray, psi: np.ndarray, v: np.ndarray, seconds: float, pairs: bool = False):
    """Fly a batch of UAVs around a still target at the origin; return range and LOS histories.

    With pairs=True, UAVs (2k, 2k+1) are a coordinated pair (each the other's peer).
    """
    n = len(psi)
    s = VehicleState(pos, psi, v, np.zeros(n))
    integral = np.zeros(n)
    zeros = np.zeros((n, 2))
    ranges, thetas, speeds, rates = [], [], [], []
    partner = np.arange(n) ^ 1
    for _ in range(int(seconds / DT)):
        theta = np.arctan2(-s.position[:, 1], -s.position[:, 0])
        if pairs:
            peer_theta, adj = theta[partner][:, None], np.ones((n, 1))
            offset = np.where(np.arange(n) % 2 == 0, -math.pi, math.pi)[:, None]
        else:
            peer_theta = adj = offset = np.zeros((n, 0))
        g = GuidanceInput(s.position, s.heading, s.speed, zeros, zeros, peer_theta, adj, offset, integral)
        o = guidance_step(g, p, DT)
        integral = o.integral
        s = step_vehicle(s, o.speed_cmd, o.yaw_rate_cmd, p.limits, DT)
        ranges.append(np.hypot(s.position[:, 0], s.position[:, 1]))
        thetas.append(np.arctan2(-s.position[:, 1], -s.position[:, 0]))
        speeds.append(s.speed)
        rates.append(s.yaw_rate)
    return np.array(ranges), np.array(thetas), np.array(speeds), np.array(rates)


@pytest.mark.parametrize("direction", [1, -1])
def test_vvf_converges_from_random_starts(direction: int) -> None:
    rng = np.random.default_rng(11 + direction)
    n = 24
    r0 = rng.uniform(20.0, 900.0, n)
    a0 = rng.uniform(-math.pi, math.pi, n)
    pos = np.stack([r0 * np.cos(a0), r0 * np.sin(a0)], axis=1)
    psi = rng.uniform(-math.pi, math.pi, n)
    v = rng.uniform(7.0, 23.0, n)
    p = GuidanceParams(direction=direction)
    r, theta, speed, rate = fly(p, pos, psi, v, 240.0)
    last = r[-int(40 / DT):]  # the last 40 s
    assert np.all(np.abs(last - 200.0) < 1.0), np.max(np.abs(last - 200.0), axis=0)
    # circling in the configured direction: theta increases for CCW, decreases for CW
    dtheta = np.angle(np.exp(1j * (theta[-1] - theta[-2])))
    assert np.all(np.sign(dtheta) == direction)
    assert np.all(speed <= 23.0 + 1e-9) and np.all(np.abs(rate) <= math.radians(5.0) + 1e-12)


@pytest.mark.parametrize("law", ["vvf", "lvf"])
@pytest.mark.parametrize("direction", [1, -1])
def test_phase_converges_for_random_initial_phases(law: str, direction: int) -> None:
    rng = np.random.default_rng(5 if direction > 0 else 6)
    pairs = 8
    a0 = rng.uniform(-math.pi, math.pi, 2 * pairs)
    pos = 200.0 * np.stack([np.cos(a0), np.sin(a0)], axis=1)
    tangent = a0 + direction * math.pi / 2
    p = GuidanceParams(law=law, direction=direction)
    r, theta, _, _ = fly(p, pos, tangent, np.full(2 * pairs, 15.0), 400.0, pairs=True)
    err = np.angle(np.exp(1j * (theta[:, 0::2] - theta[:, 1::2] - math.pi)))
    assert np.all(np.abs(err[-1]) < math.radians(2.0)), np.degrees(err[-1])
    assert np.all(np.abs(err[-int(20 / DT):]) < math.radians(5.0))


def test_paper_literal_does_not_settle_from_s1_start() -> None:
    p = GuidanceParams(law="paper_literal")
    r, *_ = fly(p, np.array([[-479.2, 288.7]]), np.array([math.radians(-45)]), np.array([15.0]), 200.0)
    # It dives at the target at full speed and ends in a loop bigger than the circle.
    assert np.max(np.abs(r[-int(60 / DT):] - 200.0)) > 100.0


@pytest.mark.parametrize("c", [0.3, 1.0, 2.0, 4.0])
def test_lvf_c_field_has_speed_v0_everywhere(c: float) -> None:
    rng = np.random.default_rng(1)
    rel = rng.uniform(-1000, 1000, (200, 2))
    u = lvf_velocity(rel, np.zeros((200, 2)), np.full(200, 15.0), c, GuidanceParams())
    assert np.allclose(np.hypot(u[:, 0], u[:, 1]), 15.0)


def test_holdable_circling_speed_matches_the_yaw_limit() -> None:
    p = GuidanceParams()
    for w in [0.0, 1.0, 2.0, 2.5, 3.5]:  # holdable: the worst turn is exactly the allowed one
        u = float(holdable_circling_speed(np.array(w), p))
        worst_rate = u * u / (p.radius * (u - w))  # flying against the target
        assert worst_rate == pytest.approx(p.turn_margin * p.limits.omega_max, rel=1e-9)
        assert u - w >= p.limits.v_min
    assert float(holdable_circling_speed(np.array(0.0), p)) == pytest.approx(0.95 * math.radians(5) * 200)
    ws = np.linspace(0.0, 8.0, 801)
    us = holdable_circling_speed(ws, p)
    assert np.all(us - ws >= p.limits.v_min - 1e-9)  # ground speed stays flyable against the target
    assert np.max(np.abs(np.diff(us))) < 0.1  # continuous in w


def test_guidance_is_pure_and_broadcasts() -> None:
    p = replace(GuidanceParams(), law="vvf")
    pos = np.array([[300.0, 0.0], [0.0, -500.0]])
    g = GuidanceInput(pos, np.zeros(2), np.full(2, 15.0), np.zeros((2, 2)), np.zeros((2, 2)),
                      np.zeros((2, 0)), np.zeros((2, 0)), np.zeros((2, 0)), np.zeros(2))
    a, b = guidance_step(g, p, DT), guidance_step(g, p, DT)
    assert np.array_equal(a.speed_cmd, b.speed_cmd) and a.speed_cmd.shape == (2,)
    single = GuidanceInput(pos[1], np.array(0.0), np.array(15.0), np.zeros(2), np.zeros(2),
                           np.zeros(0), np.zeros(0), np.zeros(0), np.array(0.0))
    assert float(guidance_step(single, p, DT).yaw_rate_cmd) == pytest.approx(float(a.yaw_rate_cmd[1]))


@pytest.mark.parametrize("n", [3, 4])
def test_n_uavs_spread_to_2pi_over_n(n: int) -> None:
    """Complete graph, Delta_ij = (i - j) 2 pi / n: the phases spread evenly around the target."""
    rng = np.random.default_rng(n)
    a0 = rng.uniform(-math.pi, math.pi, n)
    s = VehicleState(200.0 * np.stack([np.cos(a0), np.sin(a0)], 1), a0 + math.pi / 2, np.full(n, 15.0), np.zeros(n))
    p = GuidanceParams()
    ids = np.arange(1, n + 1)
    others = np.array([[j for j in range(n) if j != i] for i in range(n)])  # (n, n-1)
    delta = (ids[:, None] - ids[others]) * 2 * math.pi / n
    integral, zeros = np.zeros(n), np.zeros((n, 2))
    for _ in range(int(500 / DT)):
        theta = np.arctan2(-s.position[:, 1], -s.position[:, 0])
        g = GuidanceInput(s.position, s.heading, s.speed, zeros, zeros, theta[others], np.ones((n, n - 1)), delta, integral)
        o = guidance_step(g, p, DT)
        integral = o.integral
        s = step_vehicle(s, o.speed_cmd, o.yaw_rate_cmd, p.limits, DT)
    theta = np.arctan2(-s.position[:, 1], -s.position[:, 0])
    err = np.angle(np.exp(1j * (theta[:, None] - theta[others] - delta)))
    assert np.all(np.abs(err) < math.radians(3.0)), np.degrees(err)
    assert np.all(np.abs(np.hypot(s.position[:, 0], s.position[:, 1]) - 200.0) < 1.0)


def test_fast_target_stations_are_distinct_and_match_the_consensus_offsets() -> None:
    """Every UAV picks its station on the target's track from the formation's phase as it sees it: two UAVs
    always pick stations 180 deg apart (the consensus offset), whatever their positions and the target's course."""
    from agents.guidance.fields import station

    rng = np.random.default_rng(3)
    p = GuidanceParams()
    for _ in range(2000):
        th1, th2, chi = rng.uniform(-np.pi, np.pi, 3)
        vel = np.array([7.0 * np.cos(chi), 7.0 * np.sin(chi)])
        s1, _ = station(np.array(th1), vel, np.array([th2]), np.ones(1), np.array([-np.pi]), p)
        s2, _ = station(np.array(th2), vel, np.array([th1]), np.ones(1), np.array([np.pi]), p)
        assert abs(np.cos(s1 - s2) + 1.0) < 1e-9  # 180 deg apart
        assert max(abs(np.sin(s1 - chi)), abs(np.sin(s2 - chi))) < 1e-9  # both on the target's track (behind, ahead)


@pytest.mark.parametrize("slow", [False, True], ids=["field_speed", "slow_saturated_turns"])
@pytest.mark.parametrize("peers", [0, 1, 3])
def test_the_agents_float_path_computes_what_guidance_step_does(peers: int, slow: bool) -> None:
    """agents/guidance/scalar.py is the VVF's tick on floats; it must agree with the law's definition over numpy
    wherever `eligible` sends the agent to it: on and off the circle, inside it, near the integral band, with
    saturating turns, target speeds up to the fast-target switch, 0-3 heard neighbours; with and without
    `slow_saturated_turns`."""
    from agents.guidance import orbits, scalar

    rng = np.random.default_rng(7)
    p = replace(GuidanceParams(), slow_saturated_turns=slow)
    worst = np.zeros(5)
    n_sat = n_int = 0
    for k in range(3000):
        band = k % 3  # a third near the circle (the integral band), a third within 60 m, a third anywhere
        r = p.radius + (rng.uniform(-1.5, 1.5) if band == 0 else rng.uniform(-60, 60) if band == 1 else rng.uniform(-190, 900))
        a = rng.uniform(-math.pi, math.pi)
        xt, yt = rng.uniform(-2000, 2000, 2)
        w, chi = rng.uniform(0.0, min(p.fast_lo, orbits.start_speed(p))), rng.uniform(-math.pi, math.pi)
        vt = (w * math.cos(chi), w * math.sin(chi))
        x, y = xt + r * math.cos(a), yt + r * math.sin(a)
        psi, v = rng.uniform(-math.pi, math.pi), rng.uniform(7.0, 23.0)
        if band == 0:  # on the circle, flying along it (CCW): the integral runs where nothing saturates
            los = math.atan2(yt - y, xt - x)
            psi, v, vt = math.atan2(-math.cos(los), math.sin(los)) + rng.normal(0.0, 0.02), rng.uniform(14.0, 16.0), (0.0, 0.0)
        th = list(rng.uniform(-math.pi, math.pi, peers))
        dl = list(rng.uniform(-math.pi, math.pi, peers))
        integral = rng.uniform(-400.0, 400.0)
        assert scalar.eligible(p, math.hypot(*vt), False, None)
        got = scalar.vvf_step(x, y, psi, v, xt, yt, vt[0], vt[1], th, dl, integral, p, DT)
        ref = guidance_step(GuidanceInput(np.array([x, y]), np.array(psi), np.array(v), np.array([xt, yt]), np.array(vt),
                                          np.array(th), np.ones(peers), np.array(dl), np.array(integral)), p, DT)
        want = [float(ref.speed_cmd), float(ref.yaw_rate_cmd), float(ref.integral), float(ref.range_error), float(ref.theta)]
        worst = np.maximum(worst, np.abs(np.array(got) - want))
        n_sat += bool(ref.saturated)
        n_int += want[2] != integral
    assert n_sat > 300 and n_int > 300  # both branches of the integral and of the limits were exercised
    # [m/s, rad/s, m s, m, rad]: libm's and numpy's sin/cos/atan2/exp may differ in the last bit, and the field's
    # central difference (a difference of near-equal angles over dt) amplifies that: 8.8e-12 m/s worst seen
    assert np.all(worst <= [1e-9, 1e-12, 1e-9, 1e-9, 1e-12]), worst


def test_slow_saturated_turns_fly_the_asked_turn_and_change_nothing_else() -> None:
    """`slow_saturated_turns`: where the yaw command saturates, the speed command is at most the speed whose
    turn at turn_margin * omega_max has the curvature asked for (w_raw / v), down to v_min; where it does not
    saturate, the commands are those without the option, to the bit."""
    rng = np.random.default_rng(3)
    off = GuidanceParams()
    on = replace(off, slow_saturated_turns=True)
    lim = off.limits
    n = 4000
    a = rng.uniform(-math.pi, math.pi, n)
    r = off.radius + rng.uniform(-150.0, 400.0, n)
    pos = np.stack([r * np.cos(a), r * np.sin(a)], -1)
    psi, v = rng.uniform(-math.pi, math.pi, n), rng.uniform(7.0, 23.0, n)
    along = np.arange(n) % 2 == 0  # half of them near the circle, flying along it (CCW): nothing saturates
    r[along] = off.radius + rng.uniform(-3.0, 3.0, along.sum())
    pos[along] = np.stack([r[along] * np.cos(a[along]), r[along] * np.sin(a[along])], -1)
    psi[along] = a[along] + math.pi / 2 + rng.normal(0.0, 0.01, along.sum())
    v[along] = rng.uniform(14.0, 16.0, along.sum())
    zeros = np.zeros((n, 2))
    g = GuidanceInput(pos, psi, v, zeros, zeros, np.zeros((n, 0)), np.zeros((n, 0)), np.zeros((n, 0)), np.zeros(n))
    o_off, o_on = guidance_step(g, off, DT), guidance_step(g, on, DT)
    assert np.array_equal(o_on.yaw_rate_cmd, o_off.yaw_rate_cmd)  # the turn asked is the same
    sat = np.abs(o_off.yaw_rate_cmd) >= lim.omega_max  # clamped: the loop asked for more than omega_max
    assert 1000 < sat.sum() < n - 1000
    assert np.array_equal(o_on.speed_cmd[~sat], o_off.speed_cmd[~sat])
    # |w_raw| > omega_max there, so the cap turn_margin omega_max v / |w_raw| is below turn_margin v
    assert np.all(o_on.speed_cmd[sat] <= np.maximum(np.minimum(o_off.speed_cmd[sat], off.turn_margin * v[sat]), lim.v_min))
    slower = o_on.speed_cmd[sat] < o_off.speed_cmd[sat]
    assert slower.mean() > 0.8, slower.mean()  # most saturated commands are slowed (not those at v_min already)


def test_slow_saturated_turns_bring_random_starts_to_the_circle_sooner() -> None:
    """S3 from 100 random starts (the batch runner, 200 s): with `slow_saturated_turns` the UAVs reach the circle
    sooner, mean approach time of the slower UAV (within 5 m of R from then on) at least 25 % shorter. Measured here:
    82.4 -> 49.1 s; over 800 s (`standoff montecarlo configs/s3_occlusion.toml --runs 400`): 86.0 -> 53.1 s mean,
    p95 140 -> 87 s."""
    from configs.scenario import load_scenario
    from standoff.batch import Randomise, run_batch
    from standoff.metrics import approach_time

    from conftest import CONFIGS

    base = replace(load_scenario(CONFIGS / "s3_occlusion.toml"), duration=200.0)
    mean = {}
    for slow in (False, True):
        sc = replace(base, uavs=tuple(replace(u, guidance=replace(u.guidance, slow_saturated_turns=slow)) for u in base.uavs))
        b = run_batch(sc, 100, 0, Randomise())
        t = np.arange(b.r.shape[-1]) * sc.dt
        per_run = [max(approach_time(t, b.r[k, i], sc.uavs[0].guidance.radius) or sc.duration for i in range(b.r.shape[1]))
                   for k in range(b.r.shape[0])]
        mean[slow] = float(np.mean(per_run))
    assert mean[True] <= 0.75 * mean[False], mean


def test_the_float_path_is_not_taken_where_the_law_does_more() -> None:
    from agents.guidance import scalar
    from agents.guidance.phasing import Approach, PhasingParams

    p = GuidanceParams()
    assert not scalar.eligible(p, 3.76, False, None)  # orbits (tests/test_orbits.py: at the library's first speed)
    p = replace(p, fast_orbits=False)
    assert scalar.eligible(p, p.fast_lo, False, None)
    assert not scalar.eligible(p, p.fast_lo + 1e-6, False, None)  # stations and weaving
    assert not scalar.eligible(p, 2.0, True, None)  # airspeed and heading-rate commands in wind
    assert not scalar.eligible(p.with_law("lvf"), 2.0, False, None)
    ap = Approach.of(replace(PhasingParams(), mode="occlusion_aware"), np.zeros((1, 2)), np.ones(1))
    assert ap is not None and not scalar.eligible(p, 2.0, False, ap)
