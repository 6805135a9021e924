"""A real autopilot in the loop: ArduPlane SITL (issue 13). Skipped where the binary is absent.

The binary is found from $STANDOFF_SITL, else at ../shared/sitl/arduplane beside the project
(where this workplace keeps it). These tests start real SITL processes on their own TCP ports
(the first instances whose ports are free), in their own process groups, and stop them even
when a test fails.
"""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from procs import ROOT, launch, ports_free, with_text
from protocol.frames import GeoOrigin
from protocol.mavlink import mav
from configs.scenario import SITL_PORT, SITL_PORT_STEP, load_scenario
from standoff.recording import iter_messages, load_recording

S3_SITL = ROOT / "configs" / "s3_sitl.toml"


def sitl_binary() -> Path | None:
    env = os.environ.get("STANDOFF_SITL")
    for p in ([Path(env)] if env else []) + [ROOT.parent / "shared" / "sitl" / "arduplane"]:
        if p.is_file() and os.access(p, os.X_OK):
            return p
    return None


BINARY = sitl_binary()
pytestmark = [pytest.mark.serial,  # real time, and each SITL instance is a busy process
              pytest.mark.skipif(BINARY is None, reason="no ArduPilot SITL binary (set STANDOFF_SITL or put it at "
                                                        "../shared/sitl/arduplane); the autopilot tests need one")]


def instances(count: int) -> int:
    """The first SITL instance k from 20 with `count` consecutive instances whose TCP ports (SERIAL0/1/2: 5760 + 10 k
    + 0/2/3) are free now: not another test's SITL, nor another run's on this machine. (It was 20 + pid % 30: two
    runs could draw the same.)"""
    for k in range(20, 500):
        if ports_free((SITL_PORT + SITL_PORT_STEP * i + d for i in range(k, k + count) for d in (0, 2, 3)), socket.SOCK_STREAM):
            return k
    raise RuntimeError("no free SITL instance ports from 5960 to 10750")


@pytest.fixture(scope="module")
def vehicle(tmp_path_factory: pytest.TempPathFactory):
    """One SITL plane (UAV 1), taken off to GUIDED by the world's AutopilotLink; stopped at the end."""
    from simworld.autopilot import AutopilotLink

    assert BINARY is not None
    sc = load_scenario(S3_SITL)
    k = instances(1)
    folder = tmp_path_factory.mktemp("sitl")
    origin = GeoOrigin(*sc.mavlink.origin)
    lat, lon, _ = origin.to_geodetic(sc.uavs[0].x, sc.uavs[0].y, 0.0)
    log = open(folder / "sitl.log", "wb")
    p = subprocess.Popen([str(BINARY), "--model", "plane", "--speedup", "1", "-w", "--defaults",
                          str(BINARY.with_name("plane.parm")), "-I", str(k), "--sysid", "1",
                          "--home", f"{lat},{lon},{origin.alt},90"], cwd=folder, stdout=log, stderr=subprocess.STDOUT,
                         stdin=subprocess.DEVNULL, start_new_session=True)
    link = None
    try:
        link = AutopilotLink(1, f"tcp:127.0.0.1:{SITL_PORT + SITL_PORT_STEP * k}", origin)
        t0 = time.monotonic()
        link.prepare(100.0, timeout=240.0)
        yield {"link": link, "port": SITL_PORT + SITL_PORT_STEP * k, "ready_s": time.monotonic() - t0, "sc": sc}
    finally:
        if link is not None:
            link.close()
        os.killpg(p.pid, signal.SIGINT)
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
        log.close()


def test_takeoff_to_guided_at_the_scenario_altitude(vehicle) -> None:
    link = vehicle["link"]
    time.sleep(8.0)  # let it settle on the altitude it was given
    tm = link.snapshot()
    assert tm.mode == "GUIDED" and tm.armed
    assert tm.position is not None and abs(tm.position[2] - 100.0) < 15.0, tm.position  # [m] above the origin
    assert tm.airspeed is not None and 10.0 <= tm.airspeed <= 30.0  # flying, within AIRSPEED_MIN..MAX
    assert vehicle["ready_s"] < 240.0


def test_a_guided_command_round_trip_from_the_agent_adapter(vehicle) -> None:
    """The agent's own adapter on SERIAL1: CHANGE_SPEED + CHANGE_HEADING accepted, and the plane turns as told."""
    from agents.mavlink_adapter import MavlinkAdapter

    sc = vehicle["sc"]
    poses = []
    ad = MavlinkAdapter(1, f"tcp:127.0.0.1:{vehicle['port'] + 2}", sc.mavlink, sc.dt, poses.append, streams=True)
    try:
        assert ad.start(30.0), "no heartbeat on SERIAL1"
        deadline = time.monotonic() + 10
        while not poses and time.monotonic() < deadline:
            time.sleep(0.05)
        assert poses, "no telemetry on SERIAL1 after asking for it"
        start = poses[-1]
        rate = 0.12  # [rad/s] ~6.9 deg/s to the left
        ok = ad.command(0.0, 18.0, rate, start.heading, confirm=True)
        assert ok and ad.counters.acks_accepted >= 2 and ad.counters.acks_refused == 0, ad.counters
        t_end = time.monotonic() + 12.0
        while time.monotonic() < t_end:  # stream the command like the agent does in real time
            ad.command(0.0, 18.0, rate, poses[-1].heading, confirm=False)
            time.sleep(0.1)
        turned = np.unwrap([start.heading, poses[-1].heading])[1] - start.heading  # [rad] CCW
        assert turned > 0.5, turned  # it turned left, roughly at the rate asked (12 s x 0.12 rad/s = 1.4 rad)
    finally:
        ad.close()


def test_s3_flown_by_two_sitl_autopilots_both_track(tmp_path: Path) -> None:
    """130 s of S3 (the first role change is at ~65 s) with both UAVs on ArduPlane SITL, every process separate."""
    k = instances(2)  # past the `vehicle` fixture's instance, which holds its ports while its module runs
    cfg = with_text(S3_SITL, tmp_path / "s3_sitl_short.toml", {"duration = 800.0": "duration = 130.0",
                                                                 "altitude_step = 10.0": f"altitude_step = 10.0\ninstance_base = {k}"})
    s = launch(cfg, tmp_path / "sitl.mcap", "--realtime", "--sitl", str(BINARY), timeout=600)
    sc, tr = load_recording(tmp_path / "sitl.mcap")
    r = tr.range_and_los()[0]
    for u in ("1", "2"):
        assert s["uav"][u]["continuity"] >= 0.99, s["uav"][u]["continuity"]
    assert np.max(np.abs(r[:, -400:] - 200.0)) < 40.0, np.max(np.abs(r[:, -400:] - 200.0), axis=1)  # both on the circle
    modes = {d["flight_mode"] for topic, _s, d, _n in iter_messages(tmp_path / "sitl.mcap") if topic.endswith("/vehicle")}
    assert modes == {"GUIDED"}  # the autopilots' own reports are in the recording, GUIDED throughout
    assert all(m["counters"].get("deadline_misses", 0) < 100 for m in s["uav"].values())
