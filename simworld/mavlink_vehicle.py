"""A simulated UAV as a MAVLink 2 vehicle on its own UDP port (an ArduPlane-like autopilot in GUIDED).

It speaks to every client that has sent it a packet in the last CLIENT_TTL seconds (an
agent's adapter, a ground station, a logger): heartbeat (fixed wing, armed, GUIDED) once
a second of wall time; per world tick LOCAL_POSITION_NED, GLOBAL_POSITION_INT and
ATTITUDE, and VFR_HUD at VFR_HZ. It obeys what real fixed-wing autopilots accept:

- COMMAND_LONG / COMMAND_INT MAV_CMD_GUIDED_CHANGE_SPEED (airspeed only, as ArduPlane) and
  MAV_CMD_GUIDED_CHANGE_HEADING (course in [0, 360) deg, centripetal-acceleration limit),
  each answered with COMMAND_ACK;
- SET_POSITION_TARGET_LOCAL_NED with velocity + yaw rate (type mask 1479), echoed back as
  POSITION_TARGET_LOCAL_NED (as ArduPilot and PX4 report their current target).

The world reads `command_for` each tick and integrates under the same limits as ever.
Datagrams are served on a thread so acks go out while the world's loop waits; time stamps
(time_boot_ms) are simulated time, so a lockstep run is one on MAVLink too.
"""
from __future__ import annotations

import logging
import math
import socket
import threading
import time
from dataclasses import dataclass
from typing import Any

from protocol.frames import GeoOrigin, enu_to_ned, heading_to_yaw, yaw_rate_enu_to_ned, yaw_rate_ned_to_enu, yaw_to_heading
from protocol.mavlink import (
    AUTOPILOT_COMPONENT,
    BASE_MODE,
    PLANE_MODE_GUIDED,
    VELOCITY_YAW_RATE_MASK,
    enable_signing,
    mav,
)
from runtime.errors import EndpointError

log = logging.getLogger("standoff.mavlink.vehicle")
CLIENT_TTL = 10.0  # [s] a client that has been silent this long stops getting telemetry
HEARTBEAT_PERIOD = 1.0  # [s] wall time
VFR_HZ = 20.0  # [Hz] of simulated time: with every pose (the agent takes its airspeed with each; ArduPlane streams it at the rate asked)
G = 9.80665  # [m/s^2]


@dataclass
class Counters:
    received: int = 0
    commands: int = 0
    acks_accepted: int = 0
    acks_refused: int = 0
    setpoints: int = 0
    rejected_signature: int = 0  # unsigned or badly signed, with signing on
    garbage: int = 0  # datagrams that did not parse


class MavlinkVehicle:
    """One UAV's MAVLink endpoint; `accept_commands=False` makes it refuse every command (tests, Zenoh-flown UAVs)."""

    def __init__(self, uav_id: int, host: str, port: int, origin: GeoOrigin, altitude: float, dt: float,
                 key: bytes | None = None, accept_commands: bool = True) -> None:
        self.uav, self.dt, self.origin, self.altitude = uav_id, dt, origin, altitude
        self.accept_commands = accept_commands
        # No SO_REUSEADDR: on UDP it would let a second vehicle (another world on the same base_port) bind the
        # same port beside this one and take its datagrams; the collision has to be an error instead.
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, port))
        except OSError as exc:
            self.sock.close()
            raise EndpointError(f"UAV {uav_id}'s MAVLink vehicle cannot listen on UDP {host}:{port} ({exc.strerror}); "
                                "set another [mavlink] base_port (UAV i listens on base_port + i)") from None
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.mav = mav.MAVLink(None, srcSystem=uav_id, srcComponent=AUTOPILOT_COMPONENT)
        self.mav.robust_parsing = True
        if key is not None:
            enable_signing(self.mav, key, link_id=uav_id % 256)
        self.clients: dict[tuple[str, int], float] = {}
        self.lock = threading.Lock()
        self.counters = Counters()
        self.heartbeats = True  # tests turn this off to play a vehicle that went quiet
        self.telemetry_on = True
        self.boot = time.monotonic()
        # what the vehicle is told (ENU, SI)
        self.target_speed: float | None = None  # [m/s]
        self.target_heading: float | None = None  # [rad, ENU]
        self.heading_accel: float = 0.0  # [m/s^2] centripetal limit for heading changes (0: the airframe's)
        self.setpoint: tuple[float, float, int] | None = None  # (speed [m/s], yaw rate [rad/s ENU], time_boot_ms)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._serve, name=f"mavlink-uav{uav_id}", daemon=True)

    # ---- lifecycle
    def start(self) -> "MavlinkVehicle":
        self.thread.start()
        log.info("UAV %d: MAVLink vehicle on udp %s:%d%s", self.uav, *self.sock.getsockname(),
                 " (signed)" if self.mav.signing.secret_key else "")
        return self

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=2.0)
        self.sock.close()

    # ---- the world's side
    def command_for(self, heading: float, speed: float) -> tuple[float, float] | None:
        """(speed [m/s], yaw rate [rad/s ENU]) for the tick now starting, or None if never commanded."""
        with self.lock:
            sp, ts, th, acc = self.setpoint, self.target_speed, self.target_heading, self.heading_accel
        if sp is not None:
            return sp[0], sp[1]
        if ts is None and th is None:
            return None
        v = ts if ts is not None else speed
        if th is None:
            return v, 0.0
        err = math.remainder(th - heading, 2 * math.pi)  # [rad] shortest turn to the target course
        rate = err / self.dt
        if acc > 0.0:
            limit = acc / max(v, 1e-6)  # [rad/s] a = V omega
            rate = max(-limit, min(limit, rate))
        return v, rate

    def telemetry(self, tick: int, t: float, x: float, y: float, heading: float, speed: float, yaw_rate: float,
                  airspeed: float | None = None, yaw_air: float | None = None, wind: tuple[float, float] = (0.0, 0.0)) -> None:
        """Telemetry of the state at simulated time t (ENU in, NED and geodetic out): heading/speed the course and
        ground speed; in wind also the airspeed, the air heading yaw_air [rad, ENU] (ATTITUDE's yaw, where the
        nose points) and the wind [m/s, ENU] (WIND, as ArduPilot reports its estimate)."""
        if not self.telemetry_on:
            return
        ms = int(round(t * 1000))
        n, e, d = enu_to_ned(x, y, self.altitude)
        vn, ve, vd = enu_to_ned(speed * math.cos(heading), speed * math.sin(heading), 0.0)
        yaw = heading_to_yaw(heading if yaw_air is None else yaw_air)
        v_air = speed if airspeed is None else airspeed
        yaw_ned_rate = yaw_rate_enu_to_ned(yaw_rate)
        lat, lon, alt = self.origin.to_geodetic(x, y, self.altitude)
        roll = math.atan2(v_air * yaw_ned_rate, G)  # coordinated turn: bank into the turn
        hdg_cdeg = int(round(math.degrees(yaw) * 100)) % 36000
        # attitude and air data before the position: the receiver's pose (made on the position) then has them
        msgs = [self.mav.attitude_encode(ms, roll, 0.0, yaw, 0.0, 0.0, yaw_ned_rate)]
        every = max(1, int(round(1.0 / (VFR_HZ * self.dt))))
        if tick % every == 0:
            msgs.append(self.mav.vfr_hud_encode(v_air, speed, hdg_cdeg // 100, 50, self.altitude, 0.0))
            if wind != (0.0, 0.0):  # direction it comes *from* [deg, compass]
                from_deg = (math.degrees(math.atan2(wind[0], wind[1])) + 180.0) % 360.0
                msgs.append(self.mav.wind_encode(from_deg, math.hypot(*wind), 0.0))
        msgs += [
            self.mav.local_position_ned_encode(ms, n, e, d, vn, ve, vd),
            self.mav.global_position_int_encode(ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
                                                int(round(self.altitude * 1000)), int(round(vn * 100)), int(round(ve * 100)),
                                                int(round(vd * 100)), hdg_cdeg),
        ]
        self._send(msgs)

    # ---- the MAVLink side
    def _send(self, msgs: list[Any]) -> None:
        now = time.monotonic()
        with self.lock:
            for addr in [a for a, seen in self.clients.items() if now - seen > CLIENT_TTL]:
                del self.clients[addr]
            # Pack *and* send under the lock: packing advances the signing timestamp, and a signed receiver drops
            # any message older than one it has seen, so the telemetry (world loop) and the acks and echoes (this
            # vehicle's thread) must leave in the order they were packed.
            data = [m.pack(self.mav) for m in msgs]
            for addr in list(self.clients):
                for b in data:
                    try:
                        self.sock.sendto(b, addr)
                    except OSError:
                        pass

    def _heartbeat(self) -> None:
        self._send([self.mav.heartbeat_encode(mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, BASE_MODE,
                                              PLANE_MODE_GUIDED, mav.MAV_STATE_ACTIVE)])

    def _serve(self) -> None:
        next_hb = time.monotonic()
        while not self.stop.is_set():
            if self.heartbeats and time.monotonic() >= next_hb:
                self._heartbeat()
                next_hb = time.monotonic() + HEARTBEAT_PERIOD
            try:
                data, addr = self.sock.recvfrom(4096)
            except socket.timeout:
                continue
            except OSError:
                return
            with self.lock:
                self.clients[addr] = time.monotonic()
            try:
                msgs = self.mav.parse_buffer(data) or []
            except mav.MAVError:
                msgs = []
            good = [m for m in msgs if m.get_type() != "BAD_DATA"]
            with self.lock:
                self.counters.received += 1
                for m in msgs:
                    if m.get_type() == "BAD_DATA":  # robust parsing reports bad signatures as BAD_DATA
                        if "signature" in str(getattr(m, "reason", "")):
                            self.counters.rejected_signature += 1
                        else:
                            self.counters.garbage += 1
                if not msgs:
                    self.counters.garbage += 1
            for m in good:
                self._handle(m, addr)

    def _handle(self, m: Any, addr: tuple[str, int]) -> None:
        kind = m.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            if m.target_system not in (0, self.uav):
                return
            result = self._command(m) if self.accept_commands else mav.MAV_RESULT_DENIED
            with self.lock:
                self.counters.commands += 1
                if result == mav.MAV_RESULT_ACCEPTED:
                    self.counters.acks_accepted += 1
                else:
                    self.counters.acks_refused += 1
                ack = self.mav.command_ack_encode(m.command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()).pack(self.mav)
                self.sock.sendto(ack, addr)  # under the lock: see _send
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            if m.target_system not in (0, self.uav) or not self.accept_commands:
                return
            if m.coordinate_frame != mav.MAV_FRAME_LOCAL_NED or m.type_mask != VELOCITY_YAW_RATE_MASK:
                return  # only the velocity + yaw-rate form is flown here
            speed = math.hypot(m.vx, m.vy)
            with self.lock:
                self.setpoint = (speed, yaw_rate_ned_to_enu(m.yaw_rate), m.time_boot_ms)
                self.counters.setpoints += 1
                echo = self.mav.position_target_local_ned_encode(
                    m.time_boot_ms, m.coordinate_frame, m.type_mask, 0, 0, 0, m.vx, m.vy, m.vz, 0, 0, 0, 0, m.yaw_rate).pack(self.mav)
                self.sock.sendto(echo, addr)  # under the lock: see _send

    def _command(self, m: Any) -> int:
        p1, p2, p3 = m.param1, m.param2, m.param3
        if m.command == mav.MAV_CMD_GUIDED_CHANGE_SPEED:
            if int(p1) != mav.SPEED_TYPE_AIRSPEED or not math.isfinite(p2) or p2 <= 0.0:
                return mav.MAV_RESULT_DENIED  # ArduPlane takes airspeed only (no wind here: airspeed = ground speed)
            with self.lock:
                self.target_speed, self.setpoint = float(p2), None
            return mav.MAV_RESULT_ACCEPTED
        if m.command == mav.MAV_CMD_GUIDED_CHANGE_HEADING:
            if not (math.isfinite(p2) and 0.0 <= p2 < 360.0) or int(p1) not in (mav.HEADING_TYPE_COURSE_OVER_GROUND,
                                                                                  mav.HEADING_TYPE_HEADING):
                return mav.MAV_RESULT_DENIED
            with self.lock:
                self.target_heading = yaw_to_heading(math.radians(p2))
                self.heading_accel = max(float(p3), 0.0) if math.isfinite(p3) else 0.0
                self.setpoint = None
            return mav.MAV_RESULT_ACCEPTED
        return mav.MAV_RESULT_UNSUPPORTED
