"""Wind: the Dryden gusts' statistics, the wind triangle of the guidance, the agent's wind estimate,
and the vehicle carried by the air."""
from __future__ import annotations

import math

from dataclasses import replace

import numpy as np
import pytest

from conftest import run, scenario
from agents.estimation import wind_measurement, wind_update
from agents.geometry import wrap
from agents.guidance.laws import airspeed_for
from agents.guidance.params import GuidanceParams, Limits
from simworld.vehicle import VehicleState, step_vehicle
from simworld.wind import Gusts, WindParams, dryden_scales, generator_normal
from standoff.batch import Randomise, run_batch
from standoff.metrics import summarize
from standoff.runner import run_scenario

LIGHT = WindParams(speed=0.0, turbulence="light", altitude=100.0)


def test_dryden_scales_follow_mil_f_8785c_at_100_m() -> None:
    L, sigma = dryden_scales(100.0, "light")
    h = 100.0 / 0.3048  # [ft]
    f = 0.177 + 0.000823 * h
    assert L == pytest.approx(h / f**1.2 * 0.3048, rel=1e-12) and 250.0 < L < 275.0  # [m]
    assert sigma == pytest.approx(0.1 * 15 * 0.514444 / f**0.4, rel=1e-12)  # light: W20 = 15 kt
    assert dryden_scales(100.0, "moderate")[1] == pytest.approx(2 * sigma)
    assert dryden_scales(100.0, "none")[1] == 0.0


def test_dryden_gusts_have_the_intensity_and_the_spectral_shape_of_the_model() -> None:
    """Variance sigma^2 in both axes; autocorrelation at one time scale T = L / V: e^-1 (longitudinal,
    first order) and e^-1 / 2 (lateral: R_v(tau) = sigma^2 (1 - tau / 2T) e^(-tau / T))."""
    dt, V, n, k = 0.05, 15.0, 400, 3000
    g = Gusts((n,), LIGHT, V, dt, generator_normal(np.random.default_rng(5), n))
    T = g.L / V
    lag = round(T / dt)
    u, v = np.empty((k, n)), np.empty((k, n))
    for i in range(k):
        u[i], v[i] = g.step()
    s2 = g.sigma**2
    assert np.var(u) == pytest.approx(s2, rel=0.06) and np.var(v) == pytest.approx(s2, rel=0.06)
    ru = np.mean(u[lag:] * u[:-lag]) / s2
    rv = np.mean(v[lag:] * v[:-lag]) / s2
    assert ru == pytest.approx(math.exp(-1.0), abs=0.06)
    assert rv == pytest.approx(0.5 * math.exp(-1.0), abs=0.06)
    assert abs(np.mean(u * v)) / s2 < 0.05  # the axes are independent


def test_gusts_are_reproducible_from_the_seed() -> None:
    a = Gusts((2,), LIGHT, 15.0, 0.05, generator_normal(np.random.default_rng(7), 2))
    b = Gusts((2,), LIGHT, 15.0, 0.05, generator_normal(np.random.default_rng(7), 2))
    for _ in range(50):
        (ua, va), (ub, vb) = a.step(), b.step()
    assert np.array_equal(ua, ub) and np.array_equal(va, vb)


def test_steady_wind_direction_is_where_it_blows_from() -> None:
    w = WindParams(speed=6.0, from_deg=270.0).steady  # from the west: it blows east
    assert w == pytest.approx([6.0, 0.0], abs=1e-12)
    assert WindParams(speed=4.0, from_deg=0.0).steady == pytest.approx([0.0, -4.0], abs=1e-12)  # from the north


@pytest.mark.parametrize("course_deg", [0.0, 37.0, 90.0, 200.0, -120.0])
def test_airspeed_and_heading_rate_in_wind_fly_the_ground_velocity_and_course_rate_asked(course_deg: float) -> None:
    """The two conversions of guidance_step in wind, checked on the vehicle model itself: the airspeed from
    airspeed_for flies the asked ground speed along the course (crabbing), and a heading rate of
    chi' v_g / (v_a cos(chi - psi)) turns the course at chi'."""
    lim = Limits(v_min=7.0, v_max=23.0, omega_max=1.0)
    wind = np.array([3.0, -4.0])
    chi, vg = math.radians(course_deg), 16.0
    va = float(airspeed_for(np.array(vg), np.array(chi), wind))
    c, s = math.cos(chi), math.sin(chi)
    psi = chi - math.asin((-wind[0] * s + wind[1] * c) / va)  # the crab that holds the course at that airspeed
    ground = va * np.array([math.cos(psi), math.sin(psi)]) + wind
    assert ground == pytest.approx(vg * np.array([c, s]), abs=1e-9)
    chi_rate = 0.05  # [rad/s] asked
    psi_rate = chi_rate * vg / (va * math.cos(chi - psi))
    st = VehicleState(np.zeros((1, 2)), np.array([psi]), np.array([va]), np.zeros(1))
    dt = 0.01
    st = step_vehicle(st, np.array([va]), np.array([psi_rate]), lim, dt, wind[None])
    g1 = st.ground_velocity()[0]
    assert float(wrap(math.atan2(g1[1], g1[0]) - chi)) / dt == pytest.approx(chi_rate, rel=1e-3)


def test_wind_estimate_recovers_a_known_wind_within_03_mps_in_60_s_of_circling() -> None:
    """A UAV circling R = 200 m at 15 m/s airspeed in 5 m/s of wind, with pitot (0.5 m/s), compass (2 deg) and
    GPS velocity (0.3 m/s) noise: the filtered estimate (the default time constant) is within 0.3 m/s after 60 s."""
    rng = np.random.default_rng(11)
    wind = WindParams(speed=5.0, from_deg=60.0).steady
    dt, tau, va, R = 0.05, GuidanceParams().wind_tau, 15.0, 200.0
    est = None
    errs = []
    for k in range(int(60.0 / dt)):
        psi = va / R * k * dt  # air heading turning at v_a / R
        ground = va * np.array([math.cos(psi), math.sin(psi)]) + wind + rng.normal(0.0, 0.3, 2)
        meas = wind_measurement(np.hypot(*ground), math.atan2(ground[1], ground[0]),
                                va + rng.normal(0.0, 0.5), psi + math.radians(rng.normal(0.0, 2.0)))
        est = wind_update(est, meas, dt, tau)
        errs.append(float(np.hypot(*(est - wind))))
    assert errs[-1] < 0.3
    assert max(errs[-200:]) < 0.3  # and stays there, not by luck at the last sample


def test_the_air_carries_the_vehicle() -> None:
    s = VehicleState(np.array([[0.0, 0.0]]), np.array([math.pi / 2]), np.array([15.0]), np.zeros(1))
    lim = Limits(v_min=7.0, v_max=23.0)
    w = np.array([[6.0, 0.0]])
    for _ in range(20):  # 1 s flying north in an east wind
        s = step_vehicle(s, np.array([15.0]), np.array([0.0]), lim, 0.05, w)
    assert s.position[0] == pytest.approx([6.0, 15.0], abs=1e-9)
    assert s.ground_velocity()[0] == pytest.approx([6.0, 15.0], abs=1e-9)
    assert float(s.speed[0]) == 15.0  # airspeed, unchanged by the wind


def _after(tr, a: float) -> np.ndarray:  # type: ignore[no-untyped-def]
    """|r - R| of both UAVs after time a [s]."""
    return np.abs(tr.range_and_los()[0][:, tr.t >= a] - 200.0)


def test_s8_vvf_tracks_through_wind_gusts_and_occlusions() -> None:
    """Issue 14: continuity >= 99.9 % per UAV; max |r - R| <= 8 m with the VVF, here from the end of the approach
    (100 s) on, stricter than "after convergence", which gusts push late."""
    tr, s = run("s8_wind", "vvf")
    assert np.max(_after(tr, 100.0)) <= 8.0
    for u in ("1", "2"):
        m = s["uav"][u]
        assert m["continuity"] >= 0.999, (u, m["continuity"])
        assert m["max_error_after_convergence_m"] <= 8.0, (u, m["max_error_after_convergence_m"])
        assert m["occlusions"] >= 3
        assert m["wind"]["max_speed_mps"] > 7.0  # there were gusts on top of the 6 m/s
        assert m["wind"]["estimate_error_rms_mps"] < 0.8  # and the agent followed them
    assert s["role_changes"] >= 4  # the roles still swap at the occlusions


def test_a_windy_run_shorter_than_the_estimates_settling_time_has_no_estimate_figures() -> None:
    """(The summary of a 30 s windy run crashed: the estimate's error was taken over the empty stretch after 60 s.)"""
    sc = replace(scenario("s8_wind"), duration=30.0)
    w = summarize(sc, run_scenario(sc))["uav"]["1"]["wind"]
    assert w["estimate_error_rms_mps"] is None and w["estimate_error_max_mps"] is None
    assert w["mean_speed_mps"] > 4.0  # the wind itself is still reported


def test_s8_vvf_mean_error_is_below_frews_in_the_same_wind() -> None:
    v, f = run("s8_wind", "vvf")[0], run("s8_wind", "lvf")[0]
    assert np.mean(_after(v, 100.0)) < np.mean(_after(f, 100.0))


def test_s8_without_wind_compensation_the_range_error_grows() -> None:
    """Same seeds, same gusts: compensation lowers the VVF's mean error after 100 s by a fifth or more (0.38 vs
    0.57 m, measured with a throwaway script; Frew's worst error halves too, 17 vs 34 m: docs/REPRODUCTION.md)."""
    on, off = run("s8_wind", "vvf")[0], run("s8_wind", "vvf", wind_compensation=False)[0]
    assert np.mean(_after(on, 100.0)) < 0.8 * np.mean(_after(off, 100.0))
    assert np.max(_after(on, 100.0)) < np.max(_after(off, 100.0))


def test_a_batch_of_one_run_in_steady_wind_flies_like_the_inprocess_runner() -> None:
    """The batch runner's wind is the world's (gusts come from other random streams, so steady wind only)."""
    sc = scenario("s8_wind", "vvf")
    sc = replace(sc, duration=150.0, wind=replace(sc.wind, turbulence="none"))
    b = run_batch(sc, 1, 0, Randomise(start_jitter=0.0, heading_jitter=0.0))
    tr = run_scenario(sc)
    assert np.max(np.abs(b.r[0] - tr.range_and_los()[0])) < 1e-3
    assert np.array_equal(b.master[0], tr.master)


def test_the_world_in_wind_gives_gps_pitot_and_compass_poses_and_the_true_wind() -> None:
    from simworld.build import build_world

    sc = scenario("s8_wind", "vvf")
    sc = replace(sc, wind=replace(sc.wind, turbulence="none"))
    world = build_world(sc)
    for k in range(3):
        world.advance(k, {})  # no commands: straight at the start speed
    poses, _, truth = world.observe(3)
    w = sc.wind.steady
    for n, i in enumerate(sc.uav_ids):
        p, u = poses[i], truth.uavs[n]
        ground = p.airspeed * np.array([math.cos(p.yaw), math.sin(p.yaw)]) + w
        assert p.speed == pytest.approx(float(np.hypot(*ground))) and p.heading == pytest.approx(math.atan2(ground[1], ground[0]))
        assert p.airspeed == pytest.approx(sc.uavs[n].speed) and p.yaw == pytest.approx(sc.uavs[n].heading)
        assert (u.wind_x, u.wind_y) == pytest.approx(tuple(w)) and (u.heading, u.speed) == (p.heading, p.speed)
    reports = world.fleet.reports(3, truth.t)
    assert world.fleet.reporting and reports[0].airspeed == pytest.approx(poses[1].airspeed)
    assert reports[0].groundspeed == pytest.approx(poses[1].speed) and (reports[0].wind_x, reports[0].wind_y) == pytest.approx(tuple(w))
