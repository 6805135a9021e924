"""A real autopilot as the world's vehicle: its telemetry is the UAV's state (ArduPlane, SITL or not).

With `[vehicle] source = "sitl"` or `"mavlink"` the world does not simulate the UAVs. Each one
is an autopilot on its own MAVLink connection (`AutopilotLink`, pymavlink on a reader thread):
the world takes the UAV's position, heading, speed and turn rate from its telemetry and
computes line of sight, sensor readings and truth from them exactly as for a simulated UAV.
The agents fly the autopilots themselves, through their MAVLink adapters; the world never
commands them during the run.

Before the scenario clock starts, `prepare` makes the vehicle ready, as a pilot would: wait
for the EKF to have a position, take off (TAKEOFF mode, arm), climb, switch to GUIDED and
hold the scenario altitude (MAV_CMD_GUIDED_CHANGE_ALTITUDE). What the autopilot reports
(airspeed, ground speed, roll, mode, its own wind estimate) goes into `VehicleReport`.
Frames are converted here, once: GLOBAL_POSITION_INT through the scenario's geodetic origin
(each autopilot's local NED frame has its own origin), yaw NED -> heading ENU.
"""
from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

from protocol.frames import GeoOrigin, yaw_rate_ned_to_enu, yaw_to_heading
from protocol.mavlink import AUTOPILOT_COMPONENT, connect, mav, request_intervals

from pymavlink import mavutil  # noqa: E402 - protocol.mavlink has chosen MAVLink 2 first

log = logging.getLogger("standoff.autopilot")
PLANE_MODES: dict[int, str] = dict(mavutil.mode_mapping_apm)  # ArduPlane custom_mode -> name ("GUIDED", ...)
PLANE_MODE_IDS = {v: k for k, v in PLANE_MODES.items()}  # name -> custom_mode
EKF_READY = mav.EKF_POS_HORIZ_ABS | mav.EKF_PRED_POS_HORIZ_ABS  # flags 0x10 and 0x08: a usable absolute position
STREAM_HZ = {  # telemetry the world asks for [Hz]
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 20.0, mav.MAVLINK_MSG_ID_ATTITUDE: 20.0, mav.MAVLINK_MSG_ID_VFR_HUD: 10.0,
    mav.MAVLINK_MSG_ID_WIND: 5.0, mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 2.0, mav.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
}


SAFE_HEIGHT = 40.0  # [m] above ground: from here on GUIDED may take over from TAKEOFF
ALT_TOLERANCE = 10.0  # [m] "at the scenario altitude"
START_TOLERANCE = 150.0  # [m] "at the start": loitering there (WP_LOITER_RAD is 80 m in SITL's plane.parm)


class AutopilotError(RuntimeError):
    """The vehicle could not be made ready (no heartbeat, no EKF, a refused command); the message says which."""


@dataclass
class Telemetry:
    """The newest of each message, in SI units and the world's ENU frame (None until it arrives)."""

    position: tuple[float, float, float, float, float] | None = None  # x [m], y [m], alt [m above origin], vx, vy [m/s]
    position_ms: int = -1  # time_boot_ms of it
    attitude: tuple[float, float, float] | None = None  # roll [rad], heading [rad ENU], yaw rate [rad/s ENU]
    airspeed: float | None = None  # [m/s] VFR_HUD
    groundspeed: float | None = None  # [m/s]
    wind: tuple[float, float] | None = None  # [m/s] east, north: where the air moves (the autopilot's estimate)
    mode: str = "?"
    armed: bool = False
    ekf_flags: int = 0
    heartbeats: int = 0
    received: int = 0
    texts: list[str] = field(default_factory=list)  # STATUSTEXT, the last few


class AutopilotLink:
    """One UAV's autopilot: a MAVLink connection (e.g. tcp:127.0.0.1:5760), read on its own thread."""

    def __init__(self, uav: int, endpoint: str, origin: GeoOrigin, *, connect_timeout: float = 60.0) -> None:
        self.uav, self.endpoint, self.origin = uav, endpoint, origin
        try:
            self.conn = connect(endpoint, connect_timeout, 250, mav.MAV_COMP_ID_MISSIONPLANNER)
        except ConnectionError as exc:
            raise AutopilotError(str(exc)) from None
        self.tm = Telemetry()
        self.lock = threading.Lock()
        self.cond = threading.Condition(self.lock)
        self.acks: dict[int, int] = {}
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._read, name=f"autopilot{uav}", daemon=True)
        self.thread.start()

    # ---- reading
    def _read(self) -> None:
        next_hb = 0.0
        while not self.stop.is_set():
            try:
                m = self.conn.recv_match(blocking=True, timeout=0.1)
            except (OSError, mav.MAVError) as exc:
                log.debug("UAV %d autopilot: receive: %s", self.uav, exc)
                m = None
            now = time.monotonic()
            if now >= next_hb:  # a GCS heartbeat: autopilots stream to and fail safe on who they hear from
                try:
                    self.conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE)
                except OSError:
                    pass
                next_hb = now + 1.0
            if m is None or m.get_srcSystem() != self.uav or m.get_srcComponent() != AUTOPILOT_COMPONENT:
                continue
            self._on(m)

    def _on(self, m: Any) -> None:
        kind = m.get_type()
        with self.cond:
            tm = self.tm
            tm.received += 1
            if kind == "GLOBAL_POSITION_INT":
                x, y, z = self.origin.to_local(m.lat / 1e7, m.lon / 1e7, m.alt / 1000.0)
                tm.position = (x, y, z, m.vy / 100.0, m.vx / 100.0)  # NED velocity -> ENU
                tm.position_ms = m.time_boot_ms
            elif kind == "ATTITUDE":
                tm.attitude = (m.roll, yaw_to_heading(m.yaw), yaw_rate_ned_to_enu(m.yawspeed))
            elif kind == "VFR_HUD":
                tm.airspeed, tm.groundspeed = m.airspeed, m.groundspeed
            elif kind == "WIND":  # direction the wind comes *from* [deg, compass]; speed [m/s]
                to = math.radians(m.direction) + math.pi
                tm.wind = (m.speed * math.sin(to), m.speed * math.cos(to))
            elif kind == "HEARTBEAT":
                tm.mode = PLANE_MODES.get(m.custom_mode, str(m.custom_mode))
                tm.armed = bool(m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
                tm.heartbeats += 1
            elif kind == "EKF_STATUS_REPORT":
                tm.ekf_flags = m.flags
            elif kind == "STATUSTEXT":
                tm.texts = (tm.texts + [m.text])[-8:]
                log.info("UAV %d autopilot: %s", self.uav, m.text)
            elif kind == "COMMAND_ACK":
                self.acks[m.command] = m.result
            self.cond.notify_all()

    def snapshot(self) -> Telemetry:
        with self.lock:
            return Telemetry(**vars(self.tm))

    def wait(self, what: str, done: Callable[[Telemetry], bool], timeout: float) -> Telemetry:
        deadline = time.monotonic() + timeout
        with self.cond:
            while not done(self.tm):
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AutopilotError(f"UAV {self.uav} ({self.endpoint}): no {what} within {timeout:.0f} s "
                                         f"(mode {self.tm.mode}, EKF flags 0x{self.tm.ekf_flags:x}, last texts {self.tm.texts[-3:]})")
                self.cond.wait(min(left, 0.5))
            return Telemetry(**vars(self.tm))

    # ---- commanding (before the run only)
    def command(self, cmd: int, *params: float, timeout: float = 5.0, frame: int | None = None) -> int:
        """COMMAND_LONG (or, given a frame, COMMAND_INT) and its ACK's result (AutopilotError if none comes)."""
        p = list(params) + [0.0] * (7 - len(params))
        with self.cond:
            self.acks.pop(cmd, None)
        if frame is None:
            self.conn.mav.command_long_send(self.uav, AUTOPILOT_COMPONENT, cmd, 0, *p)
        else:
            self.conn.mav.command_int_send(self.uav, AUTOPILOT_COMPONENT, frame, cmd, 0, 0, p[0], p[1], p[2], p[3],
                                           int(p[4]), int(p[5]), p[6])
        deadline = time.monotonic() + timeout
        with self.cond:
            while cmd not in self.acks:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AutopilotError(f"UAV {self.uav}: no COMMAND_ACK for command {cmd} within {timeout:.0f} s")
                self.cond.wait(left)
            return self.acks[cmd]

    def set_mode(self, name: str) -> None:
        r = self.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PLANE_MODE_IDS[name])
        if r != mav.MAV_RESULT_ACCEPTED:
            raise AutopilotError(f"UAV {self.uav}: mode {name} refused (result {r})")
        self.wait(f"mode {name}", lambda t: t.mode == name, 10.0)

    def prepare(self, altitude: float, timeout: float = 240.0, start: tuple[float, float] | None = None) -> None:
        """From power-on to GUIDED at `altitude` [m above the origin]: EKF, TAKEOFF, arm, climb, GUIDED, altitude;
        with `start` (x, y [m, world frame]) it then flies back there (DO_REPOSITION) and loiters, so the scenario
        begins near the positions it was written for, not where the climb happened to end."""
        t0 = time.monotonic()
        self.wait("heartbeat", lambda t: t.heartbeats > 0, 60.0)
        request_intervals(self.conn, self.uav, STREAM_HZ)
        self.wait("EKF position (flags 0x18)", lambda t: t.ekf_flags & EKF_READY == EKF_READY and t.position is not None,
                  timeout)
        if self.snapshot().mode != "GUIDED":
            self.set_mode("TAKEOFF")
            for attempt in range(30):  # pre-arm checks can take a few seconds more after the EKF
                if self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == mav.MAV_RESULT_ACCEPTED:
                    break
                time.sleep(2.0)
            else:
                raise AutopilotError(f"UAV {self.uav}: arming refused for a minute (last texts {self.snapshot().texts[-3:]})")
            ground = self.snapshot().position[2]  # type: ignore[index]
            safe = ground + min(0.8 * (altitude - ground), SAFE_HEIGHT)  # high enough to turn; TAKEOFF levels off lower
            self.wait("climb", lambda t: t.position is not None and t.position[2] > safe or t.mode != "TAKEOFF", timeout)
            self.set_mode("GUIDED")
        if start is None:
            # altitude above home (the home is at the origin's altitude); 0 as the rate: the autopilot's own limits
            r = self.command(mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, altitude,
                             frame=mav.MAV_FRAME_GLOBAL_RELATIVE_ALT)
            what = f"GUIDED_CHANGE_ALTITUDE to {altitude:g} m"
        else:
            lat, lon, _ = self.origin.to_geodetic(start[0], start[1], 0.0)
            r = self.command(mav.MAV_CMD_DO_REPOSITION, -1.0, 0.0, 0.0, 0.0, lat * 1e7, lon * 1e7, altitude,
                             frame=mav.MAV_FRAME_GLOBAL_RELATIVE_ALT)
            what = f"DO_REPOSITION to the start ({start[0]:.0f}, {start[1]:.0f}) m at {altitude:g} m"
        if r != mav.MAV_RESULT_ACCEPTED:
            raise AutopilotError(f"UAV {self.uav}: {what} refused (result {r})")

        def there(t: Telemetry) -> bool:
            if t.position is None or abs(t.position[2] - altitude) >= ALT_TOLERANCE:
                return False
            return start is None or math.hypot(t.position[0] - start[0], t.position[1] - start[1]) < START_TOLERANCE

        self.wait(what.split(" refused")[0], there, timeout)
        log.info("UAV %d ready in GUIDED at %.0f m after %.0f s", self.uav, self.snapshot().position[2],  # type: ignore[index]
                 time.monotonic() - t0)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=2.0)
        self.conn.close()
