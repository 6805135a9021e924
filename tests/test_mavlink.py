"""MAVLink: frames at the boundary, the world's vehicles, the agent's adapter, signing, and S3 flown over it.

Real UDP sockets and real pymavlink framing throughout; every port is one the OS handed out
(an in-process vehicle binds port 0), so parallel runs on one machine do not collide.
"""
from __future__ import annotations

import logging
import math
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from procs import ROOT, Procs, free_endpoint, free_udp_base, launch, with_text
from protocol.frames import GeoOrigin, enu_to_ned, heading_to_yaw, ned_to_enu, yaw_rate_enu_to_ned, yaw_to_heading
from protocol.mavlink import KEY_ENV, SigningKeyError, enable_signing, load_key, mav
from protocol.messages import Pose
from simworld.mavlink_vehicle import MavlinkVehicle
from configs.scenario import ConfigError, MavlinkParams, parse_scenario
from standoff.recording import load_recording

S3 = ROOT / "configs" / "s3_occlusion.toml"
ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)
KEY = bytes(range(32))


# ---- frames
@given(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4), st.floats(-1e3, 1e3))
def test_enu_ned_round_trip(x: float, y: float, z: float) -> None:
    n, e, d = enu_to_ned(x, y, z)
    assert (n, e, d) == (y, x, -z) and ned_to_enu(n, e, d) == (x, y, z)


@given(st.floats(-10.0, 10.0))
def test_heading_yaw_round_trip(h: float) -> None:
    assert math.isclose(math.remainder(yaw_to_heading(heading_to_yaw(h)) - h, 2 * math.pi), 0.0, abs_tol=1e-12)


def test_heading_yaw_and_turn_sense() -> None:
    assert heading_to_yaw(0.0) == pytest.approx(math.pi / 2)  # due east: NED yaw 90 deg
    assert heading_to_yaw(math.pi / 2) == pytest.approx(0.0)  # due north: yaw 0
    assert heading_to_yaw(math.pi) == pytest.approx(-math.pi / 2)  # west: -90 deg (270)
    assert yaw_rate_enu_to_ned(0.1) == -0.1  # a left (CCW) turn is a negative NED yaw rate


@settings(max_examples=200)
@given(st.floats(-20000, 20000), st.floats(-20000, 20000), st.floats(-100, 3000))
def test_local_geodetic_round_trip(e: float, n: float, u: float) -> None:
    back = ORIGIN.to_local(*ORIGIN.to_geodetic(e, n, u))
    assert max(abs(a - b) for a, b in zip(back, (e, n, u))) < 1e-6


def test_geodetic_directions() -> None:
    assert ORIGIN.to_geodetic(0, 0, 0) == pytest.approx((ORIGIN.lat, ORIGIN.lon, ORIGIN.alt))
    lat, lon, _ = ORIGIN.to_geodetic(0.0, 1000.0, 0.0)  # 1 km north
    assert lat - ORIGIN.lat == pytest.approx(1000.0 / 111_200.0, rel=2e-3) and abs(lon - ORIGIN.lon) < 1e-9
    lat, lon, _ = ORIGIN.to_geodetic(1000.0, 0.0, 0.0)  # 1 km east
    assert lon > ORIGIN.lon and abs(lat - ORIGIN.lat) < 1e-6


# ---- keys and config
def test_signing_key_comes_from_a_file_or_the_environment_only(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    f = tmp_path / "key"
    f.write_text(KEY.hex() + "\n")
    assert load_key(str(f)) == KEY
    monkeypatch.setenv(KEY_ENV, KEY.hex())
    assert load_key(None) == KEY
    monkeypatch.delenv(KEY_ENV)
    with pytest.raises(SigningKeyError, match="--mavlink-key FILE or set"):
        load_key(None)
    f.write_text("not hex")
    with pytest.raises(SigningKeyError, match="64 hex digits"):
        load_key(str(f))
    text = S3.read_text() + "\n[mavlink]\nenabled = true\nsigning = true\nkey = \"00\"\n"
    with pytest.raises(ConfigError, match="secrets do not belong"):
        parse_scenario(text, "x.toml")
    bad = S3.read_text().replace('id = 1\n', 'id = 1\nadapter = "mavlink"\n', 1)
    with pytest.raises(ConfigError, match="needs \\[mavlink\\] enabled"):
        parse_scenario(bad, "x.toml")


# ---- the world's vehicle and the agent's adapter, in this process over real UDP
class Link:
    """A vehicle and an adapter talking over loopback UDP; closed at the end of the test."""

    def __init__(self, params: MavlinkParams, **vehicle: object) -> None:
        self.vehicle = MavlinkVehicle(1, "127.0.0.1", 0, ORIGIN, 100.0, 0.05, **vehicle).start()  # type: ignore[arg-type]
        self.port = self.vehicle.port
        from agents.mavlink_adapter import MavlinkAdapter

        self.poses: list[Pose] = []
        self.adapter = MavlinkAdapter(1, f"127.0.0.1:{self.port}", params, 0.05, self.poses.append,
                                      key=vehicle.get("key"))  # type: ignore[arg-type]

    def close(self) -> None:
        self.adapter.close()
        self.vehicle.close()


@pytest.fixture
def links():
    made: list[Link] = []
    yield lambda *a, **k: made.append(Link(*a, **k)) or made[-1]
    for link in made:
        link.close()


def test_adapter_turns_telemetry_into_poses_and_commands_into_vehicle_motion(links) -> None:
    link = links(MavlinkParams(enabled=True))
    assert link.adapter.start(5.0)
    link.vehicle.telemetry(3, 0.15, 120.0, -40.0, 0.3, 15.0, 0.02)
    deadline = time.monotonic() + 2
    while not link.poses and time.monotonic() < deadline:
        time.sleep(0.01)
    p = link.poses[-1]
    assert (p.tick, p.t) == (3, 0.15)
    assert abs(p.x - 120.0) < 1e-4 and abs(p.y + 40.0) < 1e-4 and abs(p.heading - 0.3) < 1e-6 and abs(p.speed - 15.0) < 1e-5
    assert link.adapter.command(0.15, 16.0, 0.05, 0.3, confirm=True)
    speed, rate = link.vehicle.command_for(0.3, 15.0)
    assert abs(speed - 16.0) < 1e-5 and abs(rate - 0.05) < 1e-6  # the autopilot slews at the commanded rate
    assert link.adapter.command(0.2, 15.0, -0.04, 0.3, confirm=True)
    assert abs(link.vehicle.command_for(0.3, 15.0)[1] + 0.04) < 1e-6


def test_setpoint_path_gives_the_same_speed_and_rate(links) -> None:
    link = links(MavlinkParams(enabled=True, command="setpoint"))
    assert link.adapter.start(5.0)
    assert link.adapter.command(1.0, 14.0, -0.07, 2.0, confirm=True)  # confirmed by the POSITION_TARGET echo
    speed, rate = link.vehicle.command_for(2.0, 15.0)
    assert abs(speed - 14.0) < 1e-5 and abs(rate + 0.07) < 1e-6


def test_adapter_survives_a_vehicle_that_refuses_commands(links, caplog: pytest.LogCaptureFixture) -> None:
    link = links(MavlinkParams(enabled=True), accept_commands=False)
    assert link.adapter.start(5.0)
    with caplog.at_level(logging.ERROR, "standoff.mavlink.adapter"):
        assert not link.adapter.command(0.0, 15.0, 0.01, 0.0, confirm=True)
        assert not link.adapter.command(0.05, 15.0, 0.01, 0.0, confirm=True)
    c = link.adapter.counters
    assert c.acks_refused == 4 and c.acks_accepted == 0 and c.refused_by_result == {"MAV_RESULT_DENIED": 4}
    assert "refused command" in caplog.text and "MAV_RESULT_DENIED" in caplog.text
    assert link.vehicle.command_for(0.0, 15.0) is None  # nothing was applied


def test_adapter_survives_heartbeat_loss_and_resumes(links, caplog: pytest.LogCaptureFixture) -> None:
    link = links(MavlinkParams(enabled=True, heartbeat_timeout=0.6, ack_timeout=0.3))
    assert link.adapter.start(5.0)
    with caplog.at_level(logging.WARNING, "standoff.mavlink.adapter"):
        link.vehicle.heartbeats = False
        link.vehicle.accept_commands = False
        time.sleep(1.5)
        assert not link.adapter.link_ok and link.adapter.counters.heartbeat_losses == 1
        assert "heartbeat lost" in caplog.text
        link.adapter.command(0.0, 15.0, 0.0, 0.0, confirm=True)  # still callable, still no exception
        link.vehicle.heartbeats = True
        time.sleep(1.5)
    assert link.adapter.link_ok and "heartbeat back" in caplog.text
    assert link.adapter.thread.is_alive()


def _client(p: int, key: bytes | None = None):  # a plain pymavlink client, as a ground station would be
    from pymavlink import mavutil

    c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{p}", source_system=250, source_component=190, dialect="ardupilotmega")
    if key is not None:
        enable_signing(c.mav, key, link_id=7)
    c.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    return c


def _ack(c, timeout: float = 1.5):
    return c.recv_match(type="COMMAND_ACK", blocking=True, timeout=timeout)


def test_in_wind_the_world_vehicle_reports_airspeed_air_heading_and_wind(links) -> None:
    """What ArduPilot would tell a ground station in wind: VFR_HUD airspeed vs ground speed, ATTITUDE yaw
    where the nose points (not the course), WIND where it blows from (the world's AutopilotLink reads it back)."""
    link = links(MavlinkParams(enabled=True))
    gcs = _client(link.port)
    time.sleep(0.2)  # the vehicle learns the ground station's address from its heartbeat
    got: dict[str, object] = {}
    deadline = time.monotonic() + 5
    while len(got) < 3 and time.monotonic() < deadline:
        link.vehicle.telemetry(0, 0.0, 10.0, 20.0, 0.5, 18.0, 0.0, airspeed=14.0, yaw_air=0.2, wind=(3.0, 4.0))
        m = gcs.recv_match(type=["VFR_HUD", "ATTITUDE", "WIND"], blocking=True, timeout=0.2)
        if m is not None:
            got[m.get_type()] = m
    gcs.close()
    hud, att, wind = got["VFR_HUD"], got["ATTITUDE"], got["WIND"]
    assert hud.airspeed == pytest.approx(14.0) and hud.groundspeed == pytest.approx(18.0)
    assert att.yaw == pytest.approx(heading_to_yaw(0.2), abs=1e-6)
    # (3, 4) ENU blows towards bearing atan2(3, 4) = 36.87 deg, so it comes from 216.87 deg
    assert wind.speed == pytest.approx(5.0) and wind.direction == pytest.approx(216.87, abs=0.01)


def test_in_wind_the_adapter_poses_course_and_air_data_and_flies_the_course_rate_a_heading_rate_stands_for(links) -> None:
    """The agent's wind estimate needs course + ground speed (GPS) and airspeed + yaw (pitot, compass) in one pose;
    its wind-compensated guidance commands a heading rate, which ArduPlane's course hold must get as the course
    rate chi' = psi' v_a cos(chi - psi) / v_g."""
    from agents.mavlink_adapter import TURN_LEAD

    link = links(MavlinkParams(enabled=True))
    assert link.adapter.start(5.0)
    link.vehicle.telemetry(4, 0.2, 10.0, 20.0, 0.5, 18.0, 0.0, airspeed=14.0, yaw_air=0.2, wind=(3.0, 4.0))
    deadline = time.monotonic() + 2
    while not link.poses and time.monotonic() < deadline:
        time.sleep(0.01)
    p = link.poses[-1]
    assert p.heading == pytest.approx(0.5, abs=1e-3) and p.speed == pytest.approx(18.0, abs=0.01)  # course, ground
    assert p.airspeed == pytest.approx(14.0) and p.yaw == pytest.approx(0.2, abs=1e-6)
    assert link.adapter.command(0.2, 14.0, 0.05, p.heading, confirm=True)
    course_rate = 0.05 * 14.0 * math.cos(0.5 - 0.2) / 18.0
    aimed = lambda: math.remainder(link.vehicle.target_heading - p.heading, 2 * math.pi)  # noqa: E731  [rad] the lead
    assert aimed() == pytest.approx(course_rate * TURN_LEAD, abs=1e-4)
    link.adapter.heading_rate_commands = False  # an agent without wind compensation commands course rates
    assert link.adapter.command(0.25, 14.0, 0.05, p.heading, confirm=True)
    assert aimed() == pytest.approx(0.05 * TURN_LEAD, abs=1e-4)


def test_with_signing_an_unsigned_command_is_rejected_and_a_signed_one_accepted() -> None:
    v = MavlinkVehicle(1, "127.0.0.1", 0, ORIGIN, 100.0, 0.05, key=KEY).start()
    try:
        unsigned = _client(v.port)
        unsigned.mav.command_long_send(1, 1, mav.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, 18.0, 0, 0, 0, 0, 0)
        assert _ack(unsigned) is None and v.target_speed is None and v.counters.rejected_signature >= 1
        wrong = _client(v.port, key=bytes(32))
        wrong.mav.command_long_send(1, 1, mav.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, 18.0, 0, 0, 0, 0, 0)
        assert _ack(wrong) is None and v.target_speed is None
        signed = _client(v.port, key=KEY)
        signed.mav.command_long_send(1, 1, mav.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, 18.0, 0, 0, 0, 0, 0)
        ack = _ack(signed)
        assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED and v.target_speed == 18.0
        # ArduPlane's own rules: a course outside [0, 360) or a ground-speed type is refused
        signed.mav.command_long_send(1, 1, mav.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 0, 400.0, 1.0, 0, 0, 0, 0)
        assert _ack(signed).result == mav.MAV_RESULT_DENIED
        signed.mav.command_long_send(1, 1, mav.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 1, 18.0, 0, 0, 0, 0, 0)
        assert _ack(signed).result == mav.MAV_RESULT_DENIED
        for c in (unsigned, wrong, signed):
            c.close()
    finally:
        v.close()


# ---- whole runs
def mav_config(tmp_path: Path, name: str, duration: float, extra: str = "") -> tuple[Path, int]:
    """S3 with MAVLink on: the config, and its base_port (UAV i on base_port + i, both free a moment ago)."""
    base = free_udp_base(2)
    return with_text(S3, tmp_path / f"{name}.toml", {"duration = 800.0": f"duration = {duration}"},
                     append=f"\n[mavlink]\nenabled = true\nbase_port = {base}\n{extra}"), base


def test_a_plain_pymavlink_client_sees_the_world_vehicles_match_the_truth(tmp_path: Path, procs: Procs) -> None:
    cfg, base = mav_config(tmp_path, "gcs", 60.0)
    ep = free_endpoint()
    net = ["--run", "gcs", "--connect", ep]
    rec = procs.start("record", ["record", str(cfg), "-o", str(tmp_path / "gcs.mcap"), *net])
    a1 = procs.start("agent1", ["agent", str(cfg), "--id", "1", *net])
    a2 = procs.start("agent2", ["agent", str(cfg), "--id", "2", *net])
    world = procs.start("world", ["-v", "world", str(cfg), "--run", "gcs", "--listen", ep, "--wait-for", "agents,record"])
    deadline = time.monotonic() + 30
    while "MAVLink vehicle on udp" not in procs.log("world") and time.monotonic() < deadline:
        time.sleep(0.05)
    gcs = _client(base + 1)
    beats, local, glob = [], {}, {}
    end = time.monotonic() + 40
    while time.monotonic() < end and world.poll() is None:
        m = gcs.recv_match(blocking=True, timeout=0.5)
        if m is None:
            gcs.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            continue
        if m.get_type() == "HEARTBEAT":
            beats.append(m)
        elif m.get_type() == "LOCAL_POSITION_NED":
            local[m.time_boot_ms] = m
        elif m.get_type() == "GLOBAL_POSITION_INT":
            glob[m.time_boot_ms] = m
    gcs.close()
    procs.wait_ok(world, 60)
    procs.wait_ok(rec, 30)
    procs.wait_ok(a1, 30)
    procs.wait_ok(a2, 30)
    hb = beats[-1]
    assert hb.type == mav.MAV_TYPE_FIXED_WING and hb.autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.custom_mode == 15 and hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED and hb.get_srcSystem() == 1
    sc, tr = load_recording(tmp_path / "gcs.mcap")
    assert len(local) > 500 and len(glob) > 500
    # The read loop can stop between two messages of one tick (its own deadline), and UDP may drop
    # a datagram on a loaded machine: compare the ticks both messages arrived for, and ask for nearly all.
    both = sorted(set(local) & set(glob))
    assert len(both) >= 0.99 * max(len(local), len(glob)), (len(both), len(local), len(glob))
    worst_local = worst_global = 0.0
    for ms in both:
        m, g = local[ms], glob[ms]
        k = int(round(ms / 1000 / sc.dt))
        x, y = tr.pos[0, k]
        worst_local = max(worst_local, abs(m.y - x), abs(m.x - y))  # NED: x north, y east
        e, n, _ = ORIGIN.to_local(g.lat / 1e7, g.lon / 1e7, g.alt / 1000)
        worst_global = max(worst_global, abs(e - x), abs(n - y))
    assert worst_local < 1e-3 and worst_global < 0.02  # float32 metres; degE7 integers (1.1 cm)


def _metrics(summary: dict) -> dict:
    return {u: (m["convergence_time_s"], m["max_error_after_convergence_m"], m["continuity"], m["occlusions"])
            for u, m in summary["uav"].items()}


@pytest.mark.parametrize("command", ["guided", "setpoint"])
def test_s3_flown_over_mavlink_tracks_like_the_zenoh_run(command: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    signed = command == "setpoint"  # one of the two runs also signs every MAVLink message, key from the environment
    cfg, _ = mav_config(tmp_path, f"s3{command}", 90.0, "signing = true\n" if signed else "")
    if signed:
        monkeypatch.setenv(KEY_ENV, KEY.hex())
    zen = launch(cfg, tmp_path / "zenoh.mcap")
    mv = launch(cfg, tmp_path / "mav.mcap", "--adapter", "mavlink", "--mavlink-command", command)
    if signed:  # the key is nowhere in what the run left behind
        for f in [tmp_path / "mav.mcap", *sorted((tmp_path / "mav.logs").glob("*.log"))]:
            data = f.read_bytes()
            assert KEY.hex().encode() not in data and KEY not in data, f
    assert mv["role_changes"] == zen["role_changes"] == 1 and mv["tau_decision_s"] == zen["tau_decision_s"]
    for u in ("1", "2"):
        a, b = mv["uav"][u], zen["uav"][u]
        assert a["continuity"] == b["continuity"] == 1.0 and a["occlusions"] == b["occlusions"]
        assert abs(a["convergence_time_s"] - b["convergence_time_s"]) <= 0.5
        assert abs(a["max_error_after_convergence_m"] - b["max_error_after_convergence_m"]) <= 0.5
    _, tz = load_recording(tmp_path / "zenoh.mcap")
    _, tm = load_recording(tmp_path / "mav.mcap")
    assert np.max(np.abs(tz.pos - tm.pos)) < 1.0  # float32 commands: the same flight to well under a metre


@pytest.mark.serial  # wall-clock timing: at normal priority, beside the niced computing tests (tests/suite.py)
def test_realtime_mavlink_flight_tracks_like_the_inprocess_run(tmp_path: Path) -> None:
    """130 s of S3 in real time, pose over MAVLink (another socket than the sensor): nothing lost, same roles."""
    from standoff.metrics import summarize
    from standoff.runner import run_scenario

    cfg, _ = mav_config(tmp_path, "rt", 130.0)
    s = launch(cfg, tmp_path / "rt.mcap", "--realtime", "--adapter", "mavlink", timeout=400)
    sc, tr = load_recording(tmp_path / "rt.mcap")
    ref = summarize(sc, run_scenario(sc))
    flown = ~np.isnan(tr.cmd_speed)
    assert flown[:, 20:].all()  # both agents commanded every tick after the first second
    assert np.all((tr.speed[:, 1:] >= 7.0 - 1e-9) & (tr.speed[:, 1:] <= 23.0 + 1e-9))  # under the airframe's limits
    for u in ("1", "2"):
        a, b = s["uav"][u], ref["uav"][u]
        # issue 12's bound for a loaded machine, which `make test` is: 99.5 % holds alone, but one make test
        # (2026-12-17) stalled every process of this run at once for ~0.75 s (world, recorder and agents all
        # late together: a stall of the machine, not of the path) and UAV 1 came out at 99.12 %
        assert a["continuity"] >= 0.99, (u, a["continuity"])
        assert abs(a["max_error_after_convergence_m"] - b["max_error_after_convergence_m"]) <= 1.0, (u, a, b)
        assert a["timing"]["period_ms"]["p50"] == pytest.approx(50.0, abs=5.0)  # it stepped at the pose rate
    assert abs(s["role_changes"] - ref["role_changes"]) <= 2 and s["tau_within_bound"], (s["role_change_times_s"], s["tau_decision_s"])
    # the short soak of `make test`: every process's health once a second, nothing growing (standoff soak's bounds).
    # Not the work time per iteration: it follows the load of the tests beside this one (1.56x between two
    # minutes of one run), so `standoff soak` judges it, on an idle machine (docs/SOAK.md)
    from standoff.soak import health_series, verdicts

    v = verdicts(health_series(tmp_path / "rt.mcap"), warmup=30.0, stretch=30.0, timing=False)
    assert set(v) == {"world", "agent1", "agent2", "record"}, set(v)
    assert all(x["ok"] for x in v.values()), {k: x.get("why") for k, x in v.items()}
