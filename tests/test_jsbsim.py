"""The 6-DOF airframe ([vehicle] model = "jsbsim"): the inner loops hold what they are asked, the world's frames and
wind carry over, and the scenarios fly on it as the issue asks (S1, S3; S8 is in docs/REPRODUCTION.md)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from agents.guidance.params import Limits
from procs import ROOT, launch, with_text
from protocol.frames import GeoOrigin
from simworld.fleet import G
from configs.scenario import ConfigError, load_scenario
from standoff.metrics import summarize
from standoff.runner import run_scenario

pytest.importorskip("jsbsim")
from simworld.jsbsim_fleet import JsbsimFleet  # noqa: E402

CONFIGS = ROOT / "configs"
ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)
DT = 0.05  # [s] the world's tick


def fly(fleet: JsbsimFleet, seconds: float, speed: float, rate: float, wind: tuple[float, float] | None = None) -> dict:
    """Fly every aircraft with constant commands; per tick: airspeed, heading rate, altitude, roll, positions."""
    n = len(fleet.ids)
    out: dict[str, list] = {"speed": [], "rate": [], "alt": [], "roll": [], "pos": [], "ground": []}
    w = None if wind is None else np.tile(np.array(wind, dtype=float), (n, 1))
    for k in range(round(seconds / DT)):
        fleet.advance(np.full(n, speed), np.full(n, rate), DT, w)
        v = fleet.state()
        reps = fleet.reports(k, k * DT)
        out["speed"].append(v.speed.copy())
        out["rate"].append(v.yaw_rate.copy())
        out["alt"].append([r.altitude for r in reps])
        out["roll"].append([r.roll for r in reps])
        out["pos"].append(v.position.copy())
        out["ground"].append(v.ground_velocity().copy())
    return {k: np.array(x) for k, x in out.items()}


def one(heading: float = 0.0, speed: float = 15.0, limits: Limits = Limits(), wind0=(0.0, 0.0)) -> JsbsimFleet:
    return JsbsimFleet((1,), {1: (0.0, 0.0, heading, speed)}, limits, ORIGIN, 100.0, 120.0, wind0)


def test_trimmed_start_holds_airspeed_and_altitude() -> None:
    r = fly(one(), 30.0, 15.0, 0.0)
    assert np.max(np.abs(r["speed"] - 15.0)) < 0.3  # trim: no dive, no speed loss at the start
    assert np.max(np.abs(r["alt"] - 100.0)) < 1.0
    assert np.max(np.abs(r["rate"])) < math.radians(0.2)
    # heading 0 in the world is east: it flew along +x, on the line y = 0
    assert r["pos"][-1, 0, 0] > 440 and abs(r["pos"][-1, 0, 1]) < 1.0


def test_a_commanded_turn_rate_is_flown_as_a_coordinated_bank_within_the_airframe_limit() -> None:
    f = one()
    lim = f.limits
    r = fly(f, 30.0, 15.0, 0.8 * lim.omega_max)
    settled = r["rate"][200:, 0]  # after 10 s
    assert abs(np.mean(settled) / (0.8 * lim.omega_max) - 1.0) < 0.02
    bank = math.atan(0.8 * lim.omega_max * 15.0 / G)
    assert abs(np.mean(r["roll"][200:, 0]) + bank) < math.radians(1.0)  # left turn: left wing down (negative roll)
    assert np.max(np.abs(r["alt"] - 100.0)) < 1.5  # altitude held through the roll-in
    # asked for twice the airframe's turn rate, it turns at its limit
    r2 = fly(one(), 30.0, 15.0, 2.0 * lim.omega_max)
    assert abs(np.mean(r2["rate"][200:, 0]) / lim.omega_max - 1.0) < 0.03


def test_an_airspeed_step_is_flown_at_no_more_than_the_airframe_acceleration() -> None:
    f = one()
    r = fly(f, 20.0, 20.0, 0.0)
    accel = np.diff(r["speed"][:, 0]) / DT
    assert np.max(accel) < f.limits.a_max * 1.15  # the command moves at a_max; the loop follows it
    assert abs(r["speed"][-1, 0] - 20.0) < 0.3  # there in 20 s
    assert np.max(np.abs(r["alt"] - 100.0)) < 2.0


def test_ground_velocity_is_air_velocity_plus_the_wind_it_was_given() -> None:
    wind = (4.0, -3.0)  # [m/s, east, north]
    r = fly(one(heading=math.radians(60.0), wind0=wind), 20.0, 15.0, 0.0, wind)
    dpos = (r["pos"][-1, 0] - r["pos"][-101, 0]) / (100 * DT)  # what the aircraft really did over the last 5 s
    assert np.allclose(dpos, r["ground"][-1, 0], atol=0.05)
    assert abs(r["speed"][-1, 0] - 15.0) < 0.3  # airspeed is held, not ground speed
    air = r["ground"][-1, 0] - np.array(wind)
    assert abs(math.degrees(math.atan2(air[1], air[0])) - 60.0) < 1.0  # the nose stays on its heading


def test_config_rejects_jsbsim_with_autopilots_and_a_rate_that_is_not_whole_steps(tmp_path: Path) -> None:
    text = (CONFIGS / "s1_jsbsim.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("rate_hz = 120.0", "rate_hz = 130.0"))
    with pytest.raises(ConfigError, match="rate_hz.*whole number of steps"):
        load_scenario(bad)
    bad.write_text(text.replace('model = "jsbsim"', 'model = "jsbsim"\nsource = "sitl"'))
    with pytest.raises(ConfigError, match="vehicle.model"):
        load_scenario(bad)


def test_s1_on_jsbsim_converges_within_35_s_with_steady_error_below_half_a_metre() -> None:
    sc = load_scenario(CONFIGS / "s1_jsbsim.toml")
    m = summarize(sc, run_scenario(sc))["uav"]["1"]
    assert m["convergence_time_s"] <= 35.0, m
    assert m["steady_state_error_m"] <= 0.5, m


def test_s3_on_jsbsim_as_processes_meets_the_goals(tmp_path: Path) -> None:
    """The full S3 on JSBSim, world and agents as separate processes over Zenoh in lockstep: continuity 100 %,
    max |r - R| after convergence <= 5 m, role changes within 2 of the unicycle's."""
    s = launch(CONFIGS / "s3_jsbsim.toml", tmp_path / "s3j.mcap", timeout=600)
    for u in ("1", "2"):
        assert s["uav"][u]["continuity"] == 1.0, s["uav"][u]
        assert s["uav"][u]["max_error_after_convergence_m"] <= 5.0, s["uav"][u]
    uni = load_scenario(CONFIGS / "s3_occlusion.toml")
    ref = summarize(uni, run_scenario(uni))
    assert abs(s["role_changes"] - ref["role_changes"]) <= 2, (s["role_changes"], ref["role_changes"])


def test_a_lockstep_jsbsim_run_is_reproducible_bit_for_bit(tmp_path: Path) -> None:
    """S8 on JSBSim (wind and seeded gusts through JSBSim's atmosphere) cut to 120 s: the process run equals the
    in-process run exactly."""
    cfg = with_text(CONFIGS / "s8_wind_jsbsim.toml", tmp_path / "s8j.toml", {"duration = 800.0": "duration = 120.0"})
    s = launch(cfg, tmp_path / "s8j.mcap", "--check-sim", timeout=300)
    assert s["max_position_difference_vs_sim_m"] == 0.0
    for u in ("1", "2"):  # the agents' wind estimates work on the airframe too (pitot, compass, GPS through JSBSim)
        assert s["uav"][u]["wind"]["estimate_error_rms_mps"] < 1.0, s["uav"][u]["wind"]


def test_s8_on_jsbsim_the_vvf_tracks_through_wind_gusts_and_occlusions() -> None:
    """Issue 14 on the airframe: continuity >= 99.9 % per UAV, max |r - R| <= 8 m after the approach (100 s), in
    S8's 6 m/s wind with light turbulence; the agents' wind estimate follows the gusts JSBSim flew in."""
    sc = load_scenario(CONFIGS / "s8_wind_jsbsim.toml")
    tr = run_scenario(sc)
    s = summarize(sc, tr)
    late = tr.t >= 100.0
    assert np.max(np.abs(tr.range_and_los()[0][:, late] - 200.0)) <= 8.0
    for u in ("1", "2"):
        assert s["uav"][u]["continuity"] >= 0.999, s["uav"][u]["continuity"]
        assert s["uav"][u]["wind"]["max_speed_mps"] > 7.0  # gusts on top of the 6 m/s
        assert s["uav"][u]["wind"]["estimate_error_rms_mps"] < 1.0
    assert s["role_changes"] >= 4


def test_montecarlo_on_a_jsbsim_scenario_says_the_batch_runner_flies_the_unicycle() -> None:
    import subprocess

    from procs import CLI

    r = subprocess.run(CLI + ["montecarlo", str(CONFIGS / "s1_jsbsim.toml"), "--runs", "4"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "batch runner flies the unicycle" in r.stderr and "model = 'jsbsim'" in r.stderr, r.stderr
